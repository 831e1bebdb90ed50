"""The scene model: models (meshes + bake settings), posed objects, lights, camera, frames.

A *model* is a mesh with its albedo and its bake settings; it owns one set of light fields.
An *object* is a posed instance of a model (the girl's left and right thighs are two objects
of one model). A *frame* is the fully resolved state of every object, light and camera.

The file format is specified in ``formats/scene.md`` and ``formats/scene.schema.json``;
`read_scene` is its one validated reader. Conventions:

- world and model coordinates are metres, right-handed, +y up;
- a pose maps model coordinates to world coordinates: ``x_world = R @ x_model + t``;
- a rotation of 3 numbers is XYZ Euler angles in degrees, ``R = Rz @ Ry @ Rx``
  (rotate about x first); of 4 numbers a quaternion ``[w, x, y, z]`` (normalised on read).
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from lftools.errors import SceneError

SCENE_FORMAT = "lftools-scene"
SCENE_VERSION = 1
SLAB_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")
"""The six slabs a model may bake (formats/scene.md), defined here only: `lftools.fields.slabs`
reads each one's axis and sign off its name, the numba engine indexes slabs in this order."""
SCHEMA_PATH = Path(__file__).with_name("scene.schema.json")
"""The scene schema, shipped as package data (in the checkout a link to formats/scene.schema.json)."""




# ---------------------------------------------------------------------------------------
# Rotations


def rotation_matrix(rotation) -> np.ndarray:
    """(3,3) rotation from 3 Euler angles in degrees (R = Rz Ry Rx) or a quaternion [w,x,y,z]."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape == (3, 3):
        return r
    if r.shape == (3,):
        ax, ay, az = np.radians(r)
        cx, sx, cy, sy, cz, sz = math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay), math.cos(az), math.sin(az)
        rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        return rz @ ry @ rx
    if r.shape == (4,):
        norm = float(np.linalg.norm(r))
        if not norm > 0 or not math.isfinite(norm):
            raise ValueError("quaternion has zero or non-finite norm")
        w, x, y, z = r / norm
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])
    raise ValueError(f"expected 3 or 4 numbers, got {r.size}")


@dataclass(frozen=True)
class Pose:
    """Rigid pose, model → world: ``x_world = rotation @ x_model + translation``."""

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map (..., 3) model points to world."""
        return points @ self.rotation.T + self.translation

    def inverse_apply(self, points: np.ndarray) -> np.ndarray:
        """Map (..., 3) world points to model."""
        return (points - self.translation) @ self.rotation

    def apply_dir(self, dirs: np.ndarray) -> np.ndarray:
        return dirs @ self.rotation.T

    def inverse_apply_dir(self, dirs: np.ndarray) -> np.ndarray:
        return dirs @ self.rotation


# ---------------------------------------------------------------------------------------
# Scene parts


@dataclass(frozen=True)
class Texture:
    """Procedural solid texture, evaluated at the hit point in model coordinates.

    kind: 'checker' (cubes of edge `scale`) or 'stripes' (smooth sinusoidal bands of
    period `scale` along `axis`); the albedo is multiplied by a mix of `colors`.
    """

    kind: str
    scale: float = 0.1
    axis: int = 1
    colors: tuple = ((1.0, 1.0, 1.0), (0.5, 0.5, 0.5))


@dataclass(frozen=True)
class BakeSettings:
    """Per-model bake settings (formats/scene.md, [models.NAME.bake])."""

    slabs: tuple = SLAB_NAMES
    """Slab names to bake, a subset of +x -x +y -y +z -z."""
    uv: tuple = (32, 32)
    """(Nu, Nv) samples on the uv plane (near the object)."""
    st: tuple = (16, 16)
    """(Ns, Nt) samples on the st plane (the viewer's side)."""
    diffuse: str = "ratio"
    """'ratio' (the paper's diffuse light field, 1 byte) or 'normal' (octahedral, 2 bytes)."""
    depth_bits: int = 8
    """Bits of the depth code; the top code is MISS."""
    st_distance: float = 2.0
    """Distance of the st plane from the uv plane, in units of the largest half extent."""
    boundary_bits: int = 8
    """Bits of the baked signed distance to the silhouette per ray (lftools.fields.boundary);
    0: no boundary data (the renderer then decides coverage the paper's way)."""


@dataclass(frozen=True)
class CodecSettings:
    """Per-model compression settings (formats/scene.md, [models.NAME.codec])."""

    block: tuple = (2, 2, 2, 2)
    """(bu, bv, bs, bt) samples per block vector; 2x2x2x2x5 = 80 dimensions."""
    codewords: int = 16384
    """Codebook size; 0 stores the model raw (no quantisation)."""


@dataclass(frozen=True)
class Model:
    name: str
    mesh: Path | None = None
    procedural: dict | None = None
    color: tuple = (0.8, 0.8, 0.8)
    texture: Texture | None = None
    bake: BakeSettings = BakeSettings()
    codec: CodecSettings = CodecSettings()


@dataclass(frozen=True)
class Light:
    """A point or spot light. `color` is linear RGB and may exceed 1.

    Spot factor: 1 inside `inner_deg` of `direction`, smoothstep to 0 at `outer_deg`.
    Falloff: 'none' (the paper) or 'inverse-square' (1/|L-P|^2).
    """

    name: str
    kind: str = "point"
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    color: np.ndarray = field(default_factory=lambda: np.ones(3))
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.0, 0.0]))
    inner_deg: float = 20.0
    outer_deg: float = 30.0
    falloff: str = "none"
    on: bool = True


@dataclass(frozen=True)
class Camera:
    position: np.ndarray
    target: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    fov_deg: float = 45.0
    """Vertical field of view in degrees."""
    resolution: tuple = (320, 240)
    """(width, height) in pixels."""

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """(forward, right, up, half_w, half_h): the unit view axes (world, (3,) each) and the
        image plane's half extents at distance 1 (tan of the half field of view)."""
        w, h = self.resolution
        forward = self.target - self.position
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        right = right / np.linalg.norm(right)
        up = np.cross(right, forward)
        half_h = math.tan(math.radians(self.fov_deg) / 2)
        return forward, right, up, half_h * w / h, half_h

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel-centre rays: origins (H, W, 3) and unit directions (H, W, 3), row 0 at the top."""
        w, h = self.resolution
        forward, right, up, half_w, half_h = self.basis()
        xs = ((np.arange(w) + 0.5) / w * 2 - 1) * half_w
        ys = (1 - (np.arange(h) + 0.5) / h * 2) * half_h
        d = forward + xs[None, :, None] * right + ys[:, None, None] * up
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return np.broadcast_to(self.position, d.shape).copy(), d


@dataclass(frozen=True)
class ObjectState:
    name: str
    model: str
    pose: Pose


@dataclass(frozen=True)
class Frame:
    """Everything that changes per frame, fully resolved."""

    index: int
    objects: tuple  # of ObjectState, in scene order
    lights: tuple  # of Light, in scene order (off lights included, with on=False)
    camera: Camera


@dataclass(frozen=True)
class Scene:
    name: str
    path: Path | None
    ambient: np.ndarray
    models: dict  # name -> Model
    frames: tuple  # of Frame; frame 0 is the rest state when the file has no frames

    @property
    def object_models(self) -> dict:
        """Object name → model name."""
        return {o.name: o.model for o in self.frames[0].objects}


# ---------------------------------------------------------------------------------------
# Reading


def _schema() -> dict:
    return json.loads(SCHEMA_PATH.read_text())


def _field_path(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


NAME_PATTERN = "^[A-Za-z_][A-Za-z0-9_-]*$"
"""Names of models, objects and lights (they become HDF5 group names and field-path parts)."""


def _explain(err) -> tuple[list, str]:
    """Turn a jsonschema error into (extra path parts, short human message), no schema jargon.

    A missing or unknown field is reported at its own path (``lights.sun.position: missing
    required field``), so that every message names the field it is about.
    """
    v, inst, sch = err.validator, err.instance, err.schema
    if v in ("minItems", "maxItems") and isinstance(inst, list):
        lo, hi = sch.get("minItems"), sch.get("maxItems")
        what = "numbers" if sch.get("items", {}).get("type") in ("number", "integer") else "items"
        if lo is None or hi is None:
            want = f"at least {lo}" if hi is None else f"at most {hi}"
        else:
            want = f"{lo}" if lo == hi else (f"{lo} or {hi}" if hi - lo == 1 else f"{lo} to {hi}")
        return [], f"expected {want} {what}, got {len(inst)}"
    if v == "type":
        want = sch["type"]
        want = {"object": "a table", "array": "an array", "number": "a number", "integer": "an integer",
                "string": "a string", "boolean": "a boolean"}.get(want, want) if isinstance(want, str) else want
        return [], f"expected {want}, got {type(inst).__name__} {json.dumps(inst, default=str)[:40]}"
    if v == "required":
        missing = [k for k in sch["required"] if k not in inst]
        return [missing[0]], "missing required field"
    if v == "additionalProperties":
        extra = sorted(set(inst) - set(sch.get("properties", {})))
        if extra:
            return [extra[0]], f"unknown field (known: {', '.join(sch.get('properties', {}))})"
        return [], err.message
    if v == "pattern" and sch.get("pattern") == NAME_PATTERN:
        return [], f"name {inst!r} is not allowed: use letters, digits, '_' and '-', starting with a letter or '_'"
    if v == "enum":
        return [], f"expected one of {', '.join(map(str, sch['enum']))}; got {inst!r}"
    if v == "const":
        return [], f"expected {sch['const']!r}, got {inst!r}"
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        op = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}[v]
        return [], f"must be {op} {sch[v]}, got {inst}"
    if v == "minProperties":
        return [], "must not be empty"
    if v == "uniqueItems":
        return [], "items must be unique"
    if v == "minLength":
        return [], "must not be empty"
    return [], err.message


FLOAT32_LIMIT = 1e18
"""Largest magnitude a scene number may have: the renderers compute in float32, where squares
and sums of three squares of |x| ≤ 1e18 stay finite (float32 max ≈ 3.4e38)."""
FLOAT32_TINY = 1e-18
"""Smallest non-zero magnitude: its square stays a normal float32 (≥ 1.2e-38), not 0."""


def _unrepresentable(node, path=()):
    """(path, value, why) of the first number the renderers' float32 cannot carry: NaN or
    infinite (TOML and JSON allow them), or beyond FLOAT32_LIMIT / below FLOAT32_TINY."""
    if isinstance(node, (int, float)) and not isinstance(node, bool):
        if isinstance(node, float) and not math.isfinite(node):
            return list(path), node, "must be a finite number"
        if abs(node) > FLOAT32_LIMIT:
            return list(path), node, f"must be within ±{FLOAT32_LIMIT:g} (the renderers compute in float32)"
        if node != 0 and abs(node) < FLOAT32_TINY:
            return list(path), node, f"must be 0 or at least {FLOAT32_TINY:g} in magnitude (the renderers compute in float32)"
        return None
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        found = _unrepresentable(v, path + (k,))
        if found is not None:
            return found
    return None


MESH_SUFFIXES = (".ply", ".obj", ".gltf", ".glb", ".off", ".stl")
"""Mesh files open3d reads for lftools (formats/scene.md, 'Mesh files')."""
PROCEDURAL_NEEDS = {"sphere": ("radius",), "box": ("size",), "plane": ("size",), "cylinder": ("radius", "length"),
                    "capsule": ("radius", "length")}
"""The fields each procedural kind needs; others given with it are ignored."""


def read_scene(path, *, check_meshes: bool = True) -> Scene:
    """Read and validate a scene file (TOML or JSON). Raises SceneError naming file and field.

    check_meshes: refuse a scene whose mesh files are missing. The light field renderer
    reads no mesh (only poses, lights and camera), so `lftools render` passes False; the
    mesh paths are resolved either way."""
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as e:
        raise SceneError(f"{path.name}: cannot read: {e.strerror}") from None
    try:
        if path.suffix == ".json":
            raw = json.loads(text)
        else:
            raw = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SceneError(f"{path.name}: not a valid {'JSON' if path.suffix == '.json' else 'TOML'} file: {e}") from None
    return scene_from_dict(raw, name=path.name, base=path.parent, check_meshes=check_meshes)


def scene_from_dict(raw: dict, *, name: str = "<scene>", base: Path | None = None, check_meshes: bool = True) -> Scene:
    """Validate a parsed scene document and resolve it into a `Scene`; mesh paths are
    relative to `base`, and checked to exist when `base` is given and `check_meshes`."""
    import jsonschema

    if not isinstance(raw, dict):
        raise SceneError(f"{name}: (top level): expected a table/object")
    if raw.get("format") == SCENE_FORMAT and isinstance(raw.get("version"), int) and raw["version"] > SCENE_VERSION:
        raise SceneError(f"{name}: version: file is version {raw['version']}, this lftools reads version {SCENE_VERSION}")
    # Before the schema: jsonschema's range checks pass NaN (every comparison with NaN is false).
    bad = _unrepresentable(raw)
    if bad is not None:
        raise SceneError(f"{name}: {_field_path(bad[0])}: {bad[2]}, got {bad[1]}")
    validator = jsonschema.Draft202012Validator(_schema())
    errors = sorted(validator.iter_errors(raw), key=lambda e: (list(map(str, e.absolute_path)), e.validator))
    if errors:
        err = jsonschema.exceptions.best_match(errors)
        # 2.5 where an integer >= 3 is wanted: say "integer", not "must be >= 3"
        err = next((e for e in errors if e.absolute_path == err.absolute_path and e.validator == "type"), err)
        extra, msg = _explain(err)
        raise SceneError(f"{name}: {_field_path(list(err.absolute_path) + extra)}: {msg}")

    def fail(where, msg):
        raise SceneError(f"{name}: {where}: {msg}")

    def finite(where, values):
        arr = np.asarray(values, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            fail(where, "must be finite numbers")
        return arr

    def rot(where, values):
        finite(where, values)
        try:
            return rotation_matrix(values)
        except ValueError as e:
            fail(where, str(e))

    check_files = base is not None and check_meshes
    scene_path = None if base is None else Path(base) / name
    base = Path(base) if base is not None else Path(".")
    models = {}
    for mname, m in raw["models"].items():
        where = f"models.{mname}"
        if ("mesh" in m) == ("procedural" in m):
            fail(where, "give exactly one of 'mesh' or 'procedural'")
        tex = None
        if "texture" in m:
            t = m["texture"]
            tex = Texture(kind=t["kind"], scale=float(t.get("scale", Texture.scale)), axis=int(t.get("axis", Texture.axis)),
                          colors=tuple(tuple(map(float, c)) for c in t.get("colors", Texture.colors)))
        b = m.get("bake", {})
        ints = lambda xs: tuple(int(x) for x in xs)  # the schema accepts 2.0 as an integer
        bake = BakeSettings(
            slabs=tuple(b.get("slabs", SLAB_NAMES)), uv=ints(b.get("uv", BakeSettings.uv)),
            st=ints(b.get("st", BakeSettings.st)), diffuse=b.get("diffuse", BakeSettings.diffuse),
            depth_bits=int(b.get("depth_bits", BakeSettings.depth_bits)),
            st_distance=float(b.get("st_distance", BakeSettings.st_distance)),
            boundary_bits=int(b.get("boundary_bits", BakeSettings.boundary_bits)))
        c = m.get("codec", {})
        codec = CodecSettings(block=ints(c.get("block", CodecSettings.block)),
                              codewords=int(c.get("codewords", CodecSettings.codewords)))
        proc = m.get("procedural")
        if proc is not None:
            kind = proc["kind"]
            for k in PROCEDURAL_NEEDS[kind]:
                if k not in proc:
                    fail(f"{where}.procedural.{k}", f"missing required field (kind '{kind}' needs it)")
            if "size" in proc and kind in ("box", "plane"):
                want = 3 if kind == "box" else 2
                if len(proc["size"]) != want:
                    fail(f"{where}.procedural.size", f"expected {want} numbers for kind '{kind}', got {len(proc['size'])}")
            proc = {k: (int(v) if k == "resolution" else v) for k, v in proc.items()}
        mesh_path = None
        if "mesh" in m:
            mesh_path = base / m["mesh"]
            if mesh_path.suffix.lower() not in MESH_SUFFIXES:
                fail(f"{where}.mesh", f"unsupported mesh format {mesh_path.suffix!r} (expected one of {', '.join(MESH_SUFFIXES)})")
            if check_files and not mesh_path.is_file():
                fail(f"{where}.mesh", f"file not found: {m['mesh']} (paths are relative to the scene file)")
        models[mname] = Model(name=mname, mesh=mesh_path, procedural=proc,
                              color=tuple(map(float, m.get("color", Model.color))), texture=tex, bake=bake, codec=codec)

    objects = {}
    for oname, o in raw["objects"].items():
        where = f"objects.{oname}"
        if o["model"] not in models:
            fail(f"{where}.model", f"no model named '{o['model']}'")
        pose = Pose(rot(f"{where}.rotation", o.get("rotation", [0, 0, 0])),
                    finite(f"{where}.translation", o.get("translation", [0, 0, 0])))
        objects[oname] = ObjectState(oname, o["model"], pose)

    lights = {}
    for lname, l in raw.get("lights", {}).items():
        where = f"lights.{lname}"
        outer = float(l.get("outer_deg", Light.outer_deg))
        # an unset inner cone never contradicts a given outer one
        inner = float(l.get("inner_deg", min(Light.inner_deg, outer)))
        if l["type"] == "spot":
            if "direction" not in l:
                fail(f"{where}.direction", "missing required field (spot lights need it)")
            if inner > outer:
                fail(f"{where}.inner_deg", f"must be <= outer_deg ({outer}), got {inner}")
        direction = finite(f"{where}.direction", l.get("direction", [0, -1, 0]))
        if not np.linalg.norm(direction) > 0:
            fail(f"{where}.direction", "must not be the zero vector")
        lights[lname] = Light(name=lname, kind=l["type"], position=finite(f"{where}.position", l["position"]),
                              color=finite(f"{where}.color", l["color"]), direction=direction / np.linalg.norm(direction),
                              inner_deg=inner, outer_deg=outer, falloff=l.get("falloff", "none"), on=bool(l.get("on", True)))

    cam_raw = raw["camera"]
    camera = _camera(fail, "camera", cam_raw, None, finite)

    frames = []
    frames_raw = raw.get("frames") or [{}]
    cur_objects, cur_lights, cur_camera = dict(objects), dict(lights), camera
    for i, fr in enumerate(frames_raw):
        where = f"frames[{i}]"
        for oname, p in fr.get("objects", {}).items():
            if oname not in cur_objects:
                fail(f"{where}.objects.{oname}", f"no object named '{oname}'")
            old = cur_objects[oname]
            pose = Pose(rot(f"{where}.objects.{oname}.rotation", p["rotation"]) if "rotation" in p else old.pose.rotation,
                        finite(f"{where}.objects.{oname}.translation", p["translation"]) if "translation" in p else old.pose.translation)
            cur_objects[oname] = replace(old, pose=pose)
        for lname, st in fr.get("lights", {}).items():
            if lname not in cur_lights:
                fail(f"{where}.lights.{lname}", f"no light named '{lname}'")
            upd = {}
            for k in ("position", "color", "direction"):
                if k in st:
                    upd[k] = finite(f"{where}.lights.{lname}.{k}", st[k])
            if "direction" in upd:
                n = np.linalg.norm(upd["direction"])
                if not n > 0:
                    fail(f"{where}.lights.{lname}.direction", "must not be the zero vector")
                upd["direction"] = upd["direction"] / n
            if "on" in st:
                upd["on"] = bool(st["on"])
            cur_lights[lname] = replace(cur_lights[lname], **upd)
        if "camera" in fr:
            cur_camera = _camera(fail, f"{where}.camera", fr["camera"], cur_camera, finite)
        frames.append(Frame(i, tuple(cur_objects.values()), tuple(cur_lights.values()), cur_camera))

    ambient = finite("ambient", raw.get("ambient", [0.2, 0.2, 0.2]))
    return Scene(name=raw.get("name", name), path=scene_path, ambient=ambient,
                 models=models, frames=tuple(frames))


def _camera(fail, where, c, prev: Camera | None, finite) -> Camera:
    get = lambda k, default: finite(f"{where}.{k}", c[k]) if k in c else default
    position = get("position", None if prev is None else prev.position)
    target = get("target", None if prev is None else prev.target)
    up = get("up", np.array([0.0, 1.0, 0.0]) if prev is None else prev.up)
    fov = float(c.get("fov_deg", 45.0 if prev is None else prev.fov_deg))
    res = tuple(int(x) for x in c.get("resolution", (320, 240) if prev is None else prev.resolution))
    fwd = target - position
    if not np.linalg.norm(fwd) > 0:
        fail(f"{where}.target", "must differ from position")
    if not np.linalg.norm(np.cross(fwd, up)) > 1e-9 * np.linalg.norm(fwd) * max(np.linalg.norm(up), 1e-300):
        fail(f"{where}.up", "must not be parallel to the viewing direction")
    return Camera(position=position, target=target, up=up, fov_deg=fov, resolution=res)


def write_scene(path, doc: dict) -> None:
    """Write a scene document as TOML (atomically) after validating it."""
    import tomli_w

    from lftools.atomic import atomic_write_bytes

    path = Path(path)
    scene_from_dict(doc, name=path.name, base=path.parent)
    atomic_write_bytes(path, _compact_toml(tomli_w.dumps(doc)).encode())


_SCALAR_ARRAY = re.compile(r"\[\n((?:    [^\[\]\n{}]+,\n)+)\]")


def _compact_toml(text: str) -> str:
    """Put arrays of scalars on one line (tomli_w writes one element per line).

    Kept only if the result parses to the same document, so a string that happens to
    contain brackets can never change the meaning.
    """
    compact = _SCALAR_ARRAY.sub(lambda m: "[" + ", ".join(x.strip().rstrip(",") for x in m.group(1).splitlines()) + "]", text)
    return compact if tomllib.loads(compact) == tomllib.loads(text) else text
