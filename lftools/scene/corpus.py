"""A corpus of built-in scenes of other kinds than the benchmark (issue 14 [scenes]).

Each builder returns ``(document, meshes)`` like `lftools.scene.builtin.build_benchmark`:
the scene document (formats/scene.md) and model name → `MeshData` in model coordinates,
everything procedural and deterministic (numpy; the one random generator is seeded). The
`scene` stage (pipelines/scene.py) writes them: PLY for meshes with vertex colours, OBJ +
MTL + PNG for meshes with a texture image. The `corpus` stage (pipelines/corpus.py) plans,
bakes, renders and verifies every scene here.

Every scene is small (160×120 frames, 4–6 of them, a few models) so that the corpus runs
in minutes on two cores, and each tests one thing a user's scene may do that the
benchmark does not. The builder docstrings say what. The bake settings in each document are
the scene's *own settings*, what a user might write by hand, against which the planner's
plan is compared (README "Scene corpus").

Conventions as in builtin.py: world y up, metres; vertex colours are linear albedo.
"""
from __future__ import annotations

import math

import numpy as np

from lftools.scene.builtin import _mesh, _mix, _pose_entry, _smooth_band, _vec, frustum, grid_plane, quaternion, revolve, rot
from lftools.scene.meshes import MeshData

RESOLUTION = (160, 120)
"""Frame size of every corpus scene, pixels (the issue: 160×120 or 320×240, few frames)."""
FRAMES = 6
"""Frames per scene unless a builder says otherwise."""


# ---------------------------------------------------------------------------------------
# Mesh builders (numpy only; the figure's helpers come from builtin.py)


def box_mesh(size, n: int = 8, color_fn=None, color=(0.8, 0.8, 0.8)) -> MeshData:
    """An axis-aligned box of `size` (sx, sy, sz) centred at the origin, n × n quads per face,
    each face with its own vertices (vertex normals = face normals). color_fn(v) → (V, 3)
    linear albedo, else the uniform `color`."""
    v, f, nrm = frustum(1.0, 1.0, 1.0, n)  # the unit cube, y from 0 to 1
    v = (v - [0.0, 0.5, 0.0]) * np.asarray(size, np.float64)  # axis scaling keeps face normals
    col = color_fn(v) if color_fn is not None else np.tile(color, (len(v), 1))
    return _mesh(v, f, col, normals=nrm)


def sphere_mesh(radius: float, n_lat: int = 32, n_around: int = 48, color_fn=None, bumps=None) -> MeshData:
    """A UV sphere about y (revolve), optionally displaced radially by bumps(v_unit) → (V,) metres."""
    th = np.linspace(0.0, np.pi, n_lat + 1)
    pos, r = -radius * np.cos(th), radius * np.sin(th)
    r[0] = r[-1] = 0.0
    v, f = revolve(pos, r, r, n_around, axis=1)
    if bumps is not None:
        u = v / np.linalg.norm(v, axis=1, keepdims=True)
        v = v + u * bumps(u)[:, None]
    col = color_fn(v) if color_fn is not None else np.full((len(v), 3), 0.8)
    return _mesh(v, f, col)


def torus_mesh(major: float, minor: float, n_major: int = 64, n_minor: int = 24, color_fn=None) -> MeshData:
    """A torus about model y (the ring in the xz plane), tube radius `minor`; smooth normals."""
    a = np.arange(n_major) * (2 * np.pi / n_major)
    b = np.arange(n_minor) * (2 * np.pi / n_minor)
    A, B = np.meshgrid(a, b, indexing="ij")
    ring = major + minor * np.cos(B)
    v = np.stack([ring * np.cos(A), minor * np.sin(B), ring * np.sin(A)], -1).reshape(-1, 3)
    nrm = np.stack([np.cos(B) * np.cos(A), np.sin(B), np.cos(B) * np.sin(A)], -1).reshape(-1, 3)
    idx = np.arange(n_major * n_minor).reshape(n_major, n_minor)
    i1, j1 = np.roll(idx, -1, axis=0), np.roll(idx, -1, axis=1)
    ij = np.roll(i1, -1, axis=1)
    f = np.concatenate([np.stack([idx, j1, ij], -1).reshape(-1, 3), np.stack([idx, ij, i1], -1).reshape(-1, 3)])
    # orient outward: the first triangle's normal must agree with the analytic one
    fn = np.cross(v[f[0, 1]] - v[f[0, 0]], v[f[0, 2]] - v[f[0, 0]])
    if fn @ nrm[f[0, 0]] < 0:
        f = f[:, ::-1].copy()
    col = color_fn(v) if color_fn is not None else np.full((len(v), 3), 0.8)
    return _mesh(v, f.astype(np.int64), col, normals=nrm)


def merge(*meshes: MeshData) -> MeshData:
    """One mesh of several (vertex colours and normals kept; all must carry them)."""
    off = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return MeshData(np.concatenate([m.vertices for m in meshes]), np.concatenate([m.triangles + o for m, o in zip(meshes, off)]),
                    np.concatenate([m.normals for m in meshes]), np.concatenate([m.colors for m in meshes]))


def moved(mesh: MeshData, t=(0.0, 0.0, 0.0), r: np.ndarray | None = None) -> MeshData:
    """The mesh rotated by r (3, 3) then translated by t (normals turned with it)."""
    r = np.eye(3) if r is None else np.asarray(r)
    return MeshData(mesh.vertices @ r.T + np.asarray(t, np.float64), mesh.triangles,
                    None if mesh.normals is None else mesh.normals @ r.T, mesh.colors, mesh.uvs, mesh.texture)


def soft_checker(a, b, period: float, c0, c1, sharpness: float = 3.0) -> np.ndarray:
    """(V, 3) a band-limited checker of `period` metres over coordinates a, b."""
    ba, bb = _smooth_band(a, period, sharpness), _smooth_band(b, period, sharpness)
    return _mix(c0, c1, ba * bb + (1 - ba) * (1 - bb))


def textured_box(size, texture: np.ndarray) -> MeshData:
    """A box whose six faces each show the whole `texture` (H, W, 3) image, upright on the
    side faces; per-corner texture coordinates in open3d's convention (v = 0: image row 0,
    the bottom row of the file, `meshes._sample_bilinear`)."""
    v, f, nrm = frustum(1.0, 1.0, 1.0, 1)  # per face: 4 corners p00, p10, p01, p11 (a, b grid), 2 triangles
    v = (v - [0.0, 0.5, 0.0]) * np.asarray(size, np.float64)
    # frustum's per-face grid: vertex (i, j) at a = i/n, b = j/n with p00 → p10 along a and p00 → p01 along b
    ab = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]])  # (a, b) of the 4 vertices of a face, n = 1
    uv_v = np.tile(ab, (6, 1))
    uvs = uv_v[f]  # (F, 3, 2): u along a, v along b (b runs up the side faces)
    return MeshData(v, f, nrm, None, uvs, texture)


def cylinder_uv(radius: float, height: float, texture: np.ndarray, n_around: int = 48, n_up: int = 8) -> MeshData:
    """A closed cylinder along y, centred; the side wraps `texture` once around (u) and up (v),
    the caps show a disc of the image's centre. Smooth side normals, flat cap normals."""
    a = np.linspace(0, 2 * np.pi, n_around + 1)  # the seam duplicated: u runs 0 → 1
    y = np.linspace(-height / 2, height / 2, n_up + 1)
    A, Y = np.meshgrid(a, y, indexing="ij")
    side = np.stack([radius * np.cos(A), Y, -radius * np.sin(A)], -1).reshape(-1, 3)
    side_n = np.stack([np.cos(A), np.zeros_like(A), -np.sin(A)], -1).reshape(-1, 3)
    side_uv = np.stack([A / (2 * np.pi), (Y + height / 2) / height], -1).reshape(-1, 2)
    idx = np.arange(side.shape[0]).reshape(n_around + 1, n_up + 1)
    q0, q1, q2, q3 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f_side = np.concatenate([np.stack([q0, q1, q2], 1), np.stack([q0, q2, q3], 1)])
    verts, norms, uvv, faces = [side], [side_n], [side_uv], [f_side]
    off = len(side)
    for sgn in (1.0, -1.0):
        ring = np.stack([radius * np.cos(a[:-1]), np.full(n_around, sgn * height / 2), -radius * np.sin(a[:-1])], 1)
        cv = np.concatenate([[[0.0, sgn * height / 2, 0.0]], ring])
        cuv = 0.5 + 0.3 * np.concatenate([[[0.0, 0.0]], np.stack([np.cos(a[:-1]), np.sin(a[:-1])], 1)])
        k = np.arange(n_around)
        tri = np.stack([np.zeros(n_around, int), 1 + k, 1 + (k + 1) % n_around], 1)
        if sgn < 0:
            tri = tri[:, ::-1]
        # orient with the cap's outward normal
        fn = np.cross(cv[tri[0, 1]] - cv[tri[0, 0]], cv[tri[0, 2]] - cv[tri[0, 0]])
        if fn[1] * sgn < 0:
            tri = tri[:, ::-1]
        verts.append(cv)
        norms.append(np.tile([0.0, sgn, 0.0], (len(cv), 1)))
        uvv.append(cuv)
        faces.append(tri + off)
        off += len(cv)
    v, n, uv, f = np.concatenate(verts), np.concatenate(norms), np.concatenate(uvv), np.concatenate(faces).astype(np.int64)
    # the side's outward orientation: check the first triangle against its normal
    fn = np.cross(v[f[0, 1]] - v[f[0, 0]], v[f[0, 2]] - v[f[0, 0]])
    if fn @ n[f[0, 0]] < 0:
        f[: len(f_side)] = f[: len(f_side), ::-1]
    return MeshData(v, f, n, None, uv[f], texture)


# ---------------------------------------------------------------------------------------
# Texture images (the textured scene's OBJ files carry them as PNG)


def crate_texture(size: int = 256) -> np.ndarray:
    """(size, size, 3) linear albedo: planks with grain, a frame, a diagonal brace, a painted disc."""
    y, x = (np.mgrid[0:size, 0:size] + 0.5) / size
    plank = np.floor(y * 5) % 2
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (x * 3 + 0.15 * np.sin(2 * np.pi * y * 7)) * 4)
    img = _mix((0.55, 0.36, 0.18), (0.72, 0.50, 0.26), 0.6 * plank[..., None][..., 0] + 0.4 * grain)
    frame = (np.minimum.reduce([x, y, 1 - x, 1 - y]) < 0.08)
    brace = np.abs(x - y) < 0.06
    img[frame | brace] = (0.36, 0.22, 0.10)
    disc = (x - 0.7) ** 2 + (y - 0.3) ** 2 < 0.12 ** 2
    img[disc] = (0.85, 0.15, 0.10)
    return np.clip(img, 0, 1)


def label_texture(size: int = 256) -> np.ndarray:
    """(size, size, 3) linear albedo: a striped can with a pale label band and dark marks."""
    y, x = (np.mgrid[0:size, 0:size] + 0.5) / size
    img = _mix((0.12, 0.30, 0.62), (0.20, 0.55, 0.75), _smooth_band(x, 1 / 12, 2.0))
    band = (y > 0.35) & (y < 0.65)
    img[band] = (0.92, 0.88, 0.74)
    marks = band & (np.abs(((x * 8) % 1) - 0.5) < 0.12) & (np.abs(y - 0.5) < 0.08)
    img[marks] = (0.15, 0.12, 0.10)
    return np.clip(img, 0, 1)


# ---------------------------------------------------------------------------------------
# The document


def _document(name: str, models: dict, objects: dict, lights: dict, cameras: list, frames_extra: list | None = None,
              *, resolution=RESOLUTION, fov_deg: float = 45.0, ambient=(0.15, 0.15, 0.15)) -> dict:
    """A scene document: cameras is one (position, target) per frame; frames_extra[f] adds
    objects/lights entries to frame f (frame 0's go into the top-level state)."""
    n = len(cameras)
    frames_extra = frames_extra or [{} for _ in range(n)]
    pos, target = cameras[0]
    camera = {"position": _vec(pos), "target": _vec(target), "up": [0.0, 1.0, 0.0], "fov_deg": float(fov_deg),
              "resolution": [int(resolution[0]), int(resolution[1])]}
    frames = []
    for f in range(n):
        if f == 0:
            frames.append({})
            continue
        fr = {"camera": {"position": _vec(cameras[f][0]), "target": _vec(cameras[f][1])}}
        fr.update(frames_extra[f])
        frames.append(fr)
    return {"format": "lftools-scene", "version": 1, "name": name, "ambient": list(ambient), "models": models,
            "objects": objects, "lights": lights, "camera": camera, "frames": frames}


def _model(mesh: str, *, slabs=None, uv=(64, 64), st=(16, 16), diffuse="ratio", block=(2, 2, 2, 2), codewords=4096) -> dict:
    bake = {"uv": list(uv), "st": list(st), "diffuse": diffuse}
    if slabs is not None:
        bake["slabs"] = list(slabs)
    return {"mesh": mesh, "bake": bake, "codec": {"block": list(block), "codewords": int(codewords)}}


def _flat(mesh: str, slab: str, uv) -> dict:
    """Own settings of a flat model: one slab, st 1×1, stored normals (formats/scene.md)."""
    return _model(mesh, slabs=[slab], uv=uv, st=(1, 1), diffuse="normal", block=(2, 2, 1, 1), codewords=4096)


def _orbit(center, radius: float, height: float, deg0: float, deg1: float, n: int, *, target_dy: float = 0.0):
    c = np.asarray(center, np.float64)
    out = []
    for a in np.radians(np.linspace(deg0, deg1, n)):
        out.append((c + [radius * math.sin(a), height, radius * math.cos(a)], c + [0.0, target_dy, 0.0]))
    return out


def _frames(n):
    return max(2, int(n))


# ---------------------------------------------------------------------------------------
# The scenes


def build_room(*, frames: int = FRAMES, resolution=RESOLUTION, mesh_dir: str = "meshes"):
    """Thin-box floor and walls (the issue's scene, measured as a new user would build it).

    Tests: a floor modelled as a 4 × 0.05 × 4 m box (not a plane) and two 4 × 2.5 × 0.05 m box
    walls: plane-like at 1–2% thickness, seen at grazing angles, where the dominant axis of
    the camera rays is horizontal; a box table with a torus and a sphere on it; two
    inverse-square point lights; an orbiting camera. Own settings: what the issue's user
    wrote by hand (floor and walls one slab, st 1×1, stored normals; the rest uv 64², st 16²).
    """
    n = _frames(frames)
    floor = box_mesh((4.0, 0.05, 4.0), 64, lambda v: soft_checker(v[:, 0], v[:, 2], 0.5, (0.92, 0.90, 0.86), (0.30, 0.27, 0.25)))
    wall = box_mesh((4.0, 2.5, 0.05), 48, lambda v: np.where(
        (v[:, 1] < -0.45)[:, None], np.array([0.45, 0.32, 0.22]),
        _mix((0.86, 0.82, 0.70), (0.62, 0.70, 0.82), _smooth_band(v[:, 0], 0.4, 1.5))))
    wood = lambda v: _mix((0.50, 0.32, 0.18), (0.66, 0.46, 0.26), _smooth_band(v[:, 0] + 0.3 * v[:, 2], 0.12, 1.5))
    top = moved(box_mesh((1.2, 0.05, 0.8), 12, wood), (0.0, 0.725, 0.0))
    legs = [moved(box_mesh((0.06, 0.7, 0.06), 4, color=(0.35, 0.22, 0.12)), (sx * 0.54, 0.35, sz * 0.34))
            for sx in (-1, 1) for sz in (-1, 1)]
    table = merge(top, *legs)
    torus = torus_mesh(0.14, 0.05, 64, 24, lambda v: _mix((0.85, 0.20, 0.15), (0.95, 0.80, 0.20),
                                                          _smooth_band(np.arctan2(v[:, 2], v[:, 0]), 2 * np.pi / 10)))
    ball = sphere_mesh(0.12, 24, 40, lambda v: _mix((0.15, 0.35, 0.80), (0.90, 0.92, 0.95), _smooth_band(v[:, 1], 0.06)))
    meshes = {"floor": floor, "wall": wall, "table": table, "torus": torus, "ball": ball}
    models = {
        "floor": _flat(f"{mesh_dir}/floor.ply", "+y", (256, 256)),
        "wall": _flat(f"{mesh_dir}/wall.ply", "+z", (256, 160)),
        "table": _model(f"{mesh_dir}/table.ply"), "torus": _model(f"{mesh_dir}/torus.ply"),
        "ball": _model(f"{mesh_dir}/ball.ply"),
    }
    objects = {
        "floor": {"model": "floor", "translation": [0.0, -0.025, 0.0]},
        "wall_back": {"model": "wall", "translation": [0.0, 1.25, -2.025]},
        "wall_left": {"model": "wall", **_pose_entry(rot("y", 90.0), (-2.025, 1.25, 0.0))},
        "table": {"model": "table", "translation": [0.0, 0.0, -0.3]},
        "torus": {"model": "torus", **_pose_entry(rot("x", 20.0), (-0.25, 0.81, -0.35))},
        "ball": {"model": "ball", "translation": [0.3, 0.87, -0.2]},
    }
    lights = {"lamp": {"type": "point", "position": [1.0, 2.2, 1.0], "color": [3.2, 3.0, 2.8], "falloff": "inverse-square"},
              "fill": {"type": "point", "position": [-1.4, 1.6, 0.8], "color": [1.3, 1.4, 1.8], "falloff": "inverse-square"}}
    cams = _orbit((0.0, 0.7, -0.3), 2.6, 0.9, 15.0, 65.0, n)
    doc = _document("room: thin-box floor and walls, a table, two inverse-square lights", models, objects, lights, cams,
                    resolution=resolution, fov_deg=55.0)
    return doc, meshes


def build_closeup(*, frames: int = FRAMES, resolution=RESOLUTION, mesh_dir: str = "meshes"):
    """A close-up that fills the frame.

    Tests: a 1.2 × 0.9 m tiled relief (bumps up to ±15 mm: plane-like at 2.5% thickness, but
    not flat) with 16 mm stripes over its tiles (a solid texture: about 4 px at 0.5 m, so
    that uv density shows) and the camera 0.45–0.6 m in front of it, so that the model covers every
    pixel, its largest scale on screen is its nearest point, the camera is inside its slab
    volume and its bumps are seen up to 30° off their normal (they hide each other a little
    at the frame's edges); a point light that moves across it, so that the bumps' shading
    comes from stored normals. Own settings: uv 128², st 16², all six slabs (the defaults'
    kind). A ball filling the frame instead needs st above the planner's 32 (README "Scene
    corpus").
    """
    n = _frames(frames)
    v, f = grid_plane(1.2, 0.9, 144, 108)
    x, y = v[:, 0], v[:, 1]
    v[:, 2] = 0.015 * np.sin(2 * np.pi * x / 0.15) * np.sin(2 * np.pi * y / 0.15)
    tiles = soft_checker(x + 0.0375, y + 0.0375, 0.15, (0.80, 0.70, 0.45), (0.25, 0.45, 0.60), sharpness=2.0)
    ring = _smooth_band(np.hypot(x - 0.2, y + 0.1), 0.12, 2.0)
    col = _mix(tiles, (0.75, 0.25, 0.20), 0.35 * ring)
    panel = _mesh(v, f, col)
    meshes = {"panel": panel}
    models = {"panel": _model(f"{mesh_dir}/panel.ply", uv=(128, 128), st=(16, 16))}
    # fine detail at the pixel scale: stripes of 16 mm (about 4 px at 0.5 m) over the tiles
    models["panel"]["texture"] = {"kind": "stripes", "scale": 0.016, "axis": 0, "colors": [[1.0, 1.0, 1.0], [0.55, 0.55, 0.6]]}
    objects = {"panel": {"model": "panel", "translation": [0.0, 1.0, 0.0]}}
    extra = [{"lights": {"lamp": {"position": _vec((-0.6 + 1.2 * k / max(n - 1, 1), 1.4, 0.7))}}} for k in range(n)]
    lights = {"lamp": {"type": "point", "position": _vec((-0.6, 1.4, 0.7)), "color": [0.9, 0.88, 0.82]}}
    cams = [((-0.12 + 0.24 * k / max(n - 1, 1), 1.0 + 0.05 * math.sin(k), 0.6 - 0.15 * k / max(n - 1, 1)),
             (0.05 * k / max(n - 1, 1), 1.0, 0.0)) for k in range(n)]
    doc = _document("closeup: a tiled relief filling the frame, camera 0.45-0.6 m from it", models, objects, lights, cams, extra,
                    resolution=resolution, fov_deg=50.0, ambient=(0.25, 0.25, 0.25))
    return doc, meshes


def build_far_object(*, frames: int = 4, resolution=RESOLUTION, mesh_dir: str = "meshes"):
    """A small far object.

    Tests: a 1.2 m tower 18 m away (about 15 px tall) and a ball rolling 11 m away (about 10
    px), over a 30 × 30 m ground plane with a backdrop 27 m away (a skyline) that fill the
    frame, a distant sun: tiny models whose own settings (uv 64², st 16², six slabs) are far
    more than their pixels need, and a large flat model whose screen scale varies tenfold.
    """
    n = _frames(frames)
    prof = np.array([0.0, 0.0, 0.05, 0.35, 0.80, 0.95, 1.05, 1.10, 1.20, 1.20])
    rad = np.array([0.0, 0.22, 0.22, 0.14, 0.11, 0.16, 0.16, 0.09, 0.09, 0.0])
    v, f = revolve(prof, rad, rad, 32, axis=1)
    tower = _mesh(v, f, _mix((0.92, 0.92, 0.90), (0.80, 0.12, 0.10), _smooth_band(v[:, 1], 0.3, 4.0)))
    ball = sphere_mesh(0.25, 20, 32, lambda v: _mix((0.95, 0.75, 0.10), (0.15, 0.15, 0.55), _smooth_band(v[:, 0], 0.12)))
    gv, gf = grid_plane(30.0, 30.0, 240, 240)
    ground = _mesh(gv, gf, soft_checker(gv[:, 0], gv[:, 1], 0.75, (0.62, 0.68, 0.40), (0.30, 0.38, 0.22)),
                   normals=np.tile([0.0, 0.0, 1.0], (len(gv), 1)))
    bv, bf = grid_plane(40.0, 14.0, 200, 70)
    hills = 3.0 + 1.5 * np.sin(bv[:, 0] / 2.3) + 0.8 * np.sin(bv[:, 0] / 0.9 + 1.0)  # a skyline, metres above the ground
    sky = _mix((0.55, 0.70, 0.90), (0.85, 0.90, 0.95), np.clip((bv[:, 1] + 7.0) / 14.0, 0, 1))
    land = _mix((0.35, 0.42, 0.30), (0.50, 0.52, 0.40), _smooth_band(bv[:, 0] + 0.5 * bv[:, 1], 1.2, 2.0))
    backdrop = _mesh(bv, bf, np.where((bv[:, 1] + 7.0 < hills)[:, None], land, sky), normals=np.tile([0.0, 0.0, 1.0], (len(bv), 1)))
    meshes = {"tower": tower, "ball": ball, "ground": ground, "backdrop": backdrop}
    models = {"tower": _model(f"{mesh_dir}/tower.ply"), "ball": _model(f"{mesh_dir}/ball.ply"),
              "ground": _flat(f"{mesh_dir}/ground.ply", "+z", (512, 512)),
              "backdrop": _flat(f"{mesh_dir}/backdrop.ply", "+z", (512, 192))}
    objects = {"ground": {"model": "ground", **_pose_entry(rot("x", -90.0), (0.0, 0.0, -12.0))},
               "backdrop": {"model": "backdrop", "translation": [0.0, 7.0, -27.0]},
               "tower": {"model": "tower", "translation": [1.5, 0.0, -16.0]},
               "ball": {"model": "ball", "translation": [-2.0, 0.25, -9.0]}}
    extra = []
    for k in range(n):
        a = k / max(n - 1, 1)
        x = -2.0 + 2.4 * a
        extra.append({"objects": {"ball": {"translation": [x, 0.25, -9.0], "rotation": [0.0, 0.0, -math.degrees(2.4 * a / 0.25)]}}})
    lights = {"sun": {"type": "point", "position": [30.0, 40.0, 20.0], "color": [1.1, 1.05, 0.95]}}
    cams = [((0.3 * k / max(n - 1, 1), 1.6, 2.0), (0.5, 0.6, -14.0)) for k in range(n)]
    doc = _document("far_object: a 15-px tower and a 10-px ball over a 30 m ground plane, a skyline behind", models, objects, lights, cams, extra,
                    resolution=resolution, fov_deg=30.0, ambient=(0.25, 0.25, 0.28))
    return doc, meshes


def build_textured(*, frames: int = FRAMES, resolution=RESOLUTION, mesh_dir: str = "meshes"):
    """A mesh with an image texture read from OBJ (`map_Kd`).

    Tests: albedo from texture images (written by the project as PNG beside the OBJ and its
    MTL, read back through open3d), with sharp edges in the image (the crate's frame and
    brace, the can's label marks) that the uv grid must resolve; the numpy bake path (the
    numba bake has no image lookup). Own settings: uv 64², st 16², six slabs; floor one slab.
    """
    n = _frames(frames)
    crate = textured_box((0.6, 0.6, 0.6), crate_texture())
    can = cylinder_uv(0.2, 0.55, label_texture())
    gv, gf = grid_plane(4.0, 4.0, 64, 64)
    floor = _mesh(gv, gf, soft_checker(gv[:, 0], gv[:, 1], 0.4, (0.80, 0.78, 0.74), (0.55, 0.53, 0.50)),
                  normals=np.tile([0.0, 0.0, 1.0], (len(gv), 1)))
    meshes = {"crate": crate, "can": can, "floor": floor}
    models = {"crate": _model(f"{mesh_dir}/crate.obj"), "can": _model(f"{mesh_dir}/can.obj"),
              "floor": _flat(f"{mesh_dir}/floor.ply", "+z", (256, 256))}
    objects = {"floor": {"model": "floor", **_pose_entry(rot("x", -90.0), (0.0, 0.0, 0.0))},
               "crate": {"model": "crate", **_pose_entry(rot("y", 25.0), (-0.35, 0.3, 0.0))},
               "can": {"model": "can", "translation": [0.45, 0.275, 0.2]}}
    lights = {"lamp": {"type": "point", "position": [1.2, 2.0, 1.5], "color": [0.95, 0.92, 0.85]}}
    cams = _orbit((0.0, 0.3, 0.0), 2.0, 0.9, -35.0, 35.0, n)
    doc = _document("textured: a crate and a can with OBJ texture images (map_Kd)", models, objects, lights, cams,
                    resolution=resolution, fov_deg=45.0, ambient=(0.25, 0.25, 0.25))
    return doc, meshes


CROWD = (6, 6)
"""Rows × columns of the crowd's pawns (36 instances of one model)."""


def build_crowd(*, frames: int = FRAMES, resolution=RESOLUTION, mesh_dir: str = "meshes"):
    """Many instances of one model.

    Tests: 36 objects of one model (a pawn, 0.3 m, vertex-coloured bands), each turned a
    different way about y, on a floor, a camera flying over from the front to the side: one
    set of fields serves every instance, near and far, so the planner must take the nearest
    instance's scale and every instance's view directions; a spot from above. Own settings:
    uv 32², st 8², six slabs.
    """
    n = _frames(frames)
    prof = np.array([0.0, 0.0, 0.03, 0.05, 0.16, 0.19, 0.21, 0.25, 0.29, 0.30])
    rad = np.array([0.0, 0.08, 0.08, 0.05, 0.035, 0.055, 0.04, 0.055, 0.035, 0.0])
    v, f = revolve(prof, rad, rad, 28, axis=1)
    phi = np.arctan2(v[:, 2], v[:, 0])
    col = _mix((0.85, 0.82, 0.75), (0.20, 0.25, 0.45), _smooth_band(v[:, 1], 0.08, 2.0))
    col[(np.abs(phi) < 0.5) & (v[:, 1] > 0.2)] = (0.85, 0.15, 0.10)  # a face: the pawn has a front
    pawn = _mesh(v, f, col)
    gv, gf = grid_plane(3.0, 3.0, 60, 60)
    floor = _mesh(gv, gf, soft_checker(gv[:, 0], gv[:, 1], 0.35, (0.85, 0.85, 0.82), (0.45, 0.42, 0.40)),
                  normals=np.tile([0.0, 0.0, 1.0], (len(gv), 1)))
    meshes = {"pawn": pawn, "floor": floor}
    models = {"pawn": _model(f"{mesh_dir}/pawn.ply", uv=(32, 32), st=(8, 8), block=(2, 2, 1, 1), codewords=1024),
              "floor": _flat(f"{mesh_dir}/floor.ply", "+z", (256, 256))}
    objects = {"floor": {"model": "floor", **_pose_entry(rot("x", -90.0), (0.0, 0.0, 0.0))}}
    rows, cols = CROWD
    for i in range(rows):
        for j in range(cols):
            k = i * cols + j
            objects[f"pawn_{k:02d}"] = {"model": "pawn", **_pose_entry(rot("y", 37.0 * k), ((j - 2.5) * 0.4, 0.0, (i - 2.5) * 0.4))}
    lights = {"spot": {"type": "spot", "position": [0.3, 3.0, 0.5], "direction": [-0.1, -1.0, -0.15], "color": [1.1, 1.05, 1.0],
                       "inner_deg": 25.0, "outer_deg": 40.0},
              "fill": {"type": "point", "position": [-2.0, 1.5, 2.0], "color": [0.3, 0.32, 0.4]}}
    cams = _orbit((0.0, 0.0, 0.0), 2.6, 1.5, 0.0, 80.0, n)
    doc = _document("crowd: 36 instances of one pawn model", models, objects, lights, cams, resolution=resolution, fov_deg=50.0)
    return doc, meshes


def build_tilted(*, frames: int = FRAMES, resolution=RESOLUTION, mesh_dir: str = "meshes", seed: int = 7):
    """Models at arbitrary, non-axis rotations.

    Tests: a brick, a ring and a rod posed by random unit quaternions (numpy generator seeded
    with `seed`) and tumbling 14° a frame about random axes, so that the camera and the
    light see every model from directions between its slab axes (45° edges included);
    the brick's faces are the model's axes, the rod is long along x. Own settings: uv 64²,
    st 16², six slabs.
    """
    n = _frames(frames)
    rng = np.random.default_rng(seed)
    face = lambda v: _mix((0.85, 0.30, 0.20), (0.95, 0.85, 0.60), _smooth_band(v[:, 0] + v[:, 1] + v[:, 2], 0.1, 2.0))
    brick = box_mesh((0.5, 0.2, 0.3), 10, face)
    ring = torus_mesh(0.25, 0.07, 64, 20, lambda v: _mix((0.20, 0.60, 0.35), (0.92, 0.92, 0.85),
                                                         _smooth_band(np.arctan2(v[:, 2], v[:, 0]), 2 * np.pi / 12)))
    x = np.concatenate([[-0.35], np.linspace(-0.35, 0.35, 30), [0.35]])
    r = np.full(len(x), 0.06)
    r[0] = r[-1] = 0.0
    rv, rf = revolve(x, r, r, 24, axis=0)
    rod = _mesh(rv, rf, _mix((0.30, 0.30, 0.85), (0.95, 0.95, 0.95), _smooth_band(rv[:, 0], 0.1, 2.0)))
    gv, gf = grid_plane(4.0, 4.0, 40, 40)
    floor = _mesh(gv, gf, np.tile((0.6, 0.6, 0.62), (len(gv), 1)), normals=np.tile([0.0, 0.0, 1.0], (len(gv), 1)))
    meshes = {"brick": brick, "ring": ring, "rod": rod, "floor": floor}
    models = {"brick": _model(f"{mesh_dir}/brick.ply"), "ring": _model(f"{mesh_dir}/ring.ply"),
              "rod": _model(f"{mesh_dir}/rod.ply"), "floor": _flat(f"{mesh_dir}/floor.ply", "+z", (256, 256))}

    def rand_rot():
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, a, b, c = q
        return np.array([[1 - 2 * (b * b + c * c), 2 * (a * b - c * w), 2 * (a * c + b * w)],
                         [2 * (a * b + c * w), 1 - 2 * (a * a + c * c), 2 * (b * c - a * w)],
                         [2 * (a * c - b * w), 2 * (b * c + a * w), 1 - 2 * (a * a + b * b)]])

    def axis_rot(axis, deg):  # Rodrigues
        k = axis / np.linalg.norm(axis)
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        t = math.radians(deg)
        return np.eye(3) + math.sin(t) * kx + (1 - math.cos(t)) * kx @ kx

    places = {"brick": (-0.55, 0.45, 0.0), "ring": (0.05, 0.5, -0.3), "rod": (0.6, 0.45, 0.15)}
    start = {k: rand_rot() for k in places}
    spin = {k: rng.normal(size=3) for k in places}
    objects = {"floor": {"model": "floor", **_pose_entry(rot("x", -90.0), (0.0, 0.0, 0.0))}}
    objects.update({k: {"model": k, **_pose_entry(start[k], places[k])} for k in places})
    extra = [{"objects": {k: {"rotation": quaternion(axis_rot(spin[k], 14.0 * f) @ start[k])} for k in places}} for f in range(n)]
    lights = {"lamp": {"type": "point", "position": [1.0, 2.2, 1.6], "color": [0.95, 0.92, 0.88]}}
    cams = _orbit((0.0, 0.45, 0.0), 2.2, 0.6, -25.0, 25.0, n)
    doc = _document("tilted: a brick, a ring and a rod at random non-axis rotations, tumbling", models, objects, lights, cams,
                    extra, resolution=resolution, fov_deg=45.0, ambient=(0.2, 0.2, 0.2))
    return doc, meshes


def build_fly_through(*, frames: int = FRAMES, resolution=RESOLUTION, mesh_dir: str = "meshes"):
    """A camera that enters an object's slab volume.

    Tests: the camera flies at the centre height of a standing ring (a 2.36 m torus, a
    gate) from 5 m in front of it to 0.4 m past it: it comes within D of the ring's box
    (inside the slab volume: between the st plane and the uv plane), then inside the box
    itself (the ring's hole, frame 4) where no slab's st plane is behind it, and out the
    other side; a ball beyond the gate and a floor. Own settings: ring uv 128², st 16²;
    ball uv 64², st 16²; floor one slab.
    """
    n = _frames(frames)
    ring = torus_mesh(1.0, 0.18, 96, 24, lambda v: _mix((0.80, 0.55, 0.20), (0.35, 0.20, 0.12),
                                                        _smooth_band(np.arctan2(v[:, 2], v[:, 0]), 2 * np.pi / 16, 2.0)))
    ball = sphere_mesh(0.4, 28, 44, lambda v: _mix((0.85, 0.85, 0.90), (0.25, 0.45, 0.80), _smooth_band(v[:, 1] + v[:, 0], 0.15)))
    gv, gf = grid_plane(8.0, 12.0, 64, 96)
    floor = _mesh(gv, gf, soft_checker(gv[:, 0], gv[:, 1], 1.0, (0.75, 0.72, 0.66), (0.40, 0.38, 0.36)),
                  normals=np.tile([0.0, 0.0, 1.0], (len(gv), 1)))
    meshes = {"ring": ring, "ball": ball, "floor": floor}
    models = {"ring": _model(f"{mesh_dir}/ring.ply", uv=(128, 128), st=(16, 16)), "ball": _model(f"{mesh_dir}/ball.ply"),
              "floor": _flat(f"{mesh_dir}/floor.ply", "+z", (256, 384))}
    objects = {"floor": {"model": "floor", **_pose_entry(rot("x", -90.0), (0.0, 0.0, -1.0))},
               "ring": {"model": "ring", **_pose_entry(rot("x", 90.0), (0.0, 1.3, 0.0))},  # the ring in the xy plane
               "ball": {"model": "ball", "translation": [0.3, 0.4, -3.0]}}
    zs = np.interp(np.linspace(0, 1, n), [0.0, 0.5, 0.8, 1.0], [5.0, 1.6, 0.1, -0.4]) if n >= 4 else np.linspace(5.0, -0.4, n)
    cams = [((0.05 * k, 1.3, float(z)), (0.2, 0.9, -4.0)) for k, z in enumerate(zs)]
    lights = {"lamp": {"type": "point", "position": [1.5, 3.0, 2.0], "color": [0.95, 0.92, 0.88]},
              "back": {"type": "point", "position": [-1.5, 2.0, -4.5], "color": [0.35, 0.35, 0.45]}}
    doc = _document("fly_through: the camera flies through a ring's slab volume and box", models, objects, lights, cams,
                    resolution=resolution, fov_deg=50.0, ambient=(0.2, 0.2, 0.2))
    return doc, meshes


def build_light_between(*, frames: int = FRAMES, resolution=RESOLUTION, mesh_dir: str = "meshes"):
    """A light that passes between objects.

    Tests: an inverse-square point light that moves along a line through the 0.5 m gap
    between two pillars at half their height, from in front of them to behind, so that it
    is closer to each pillar than its size, lights their inner faces at grazing angles, is
    inside both pillars' slab volumes, and casts long shadows on the floor and from one
    pillar onto a ball; a dim high fill light; a fixed camera. Own settings: pillars uv 64²,
    st 8²; ball uv 64², st 16²; floor one slab.
    """
    n = _frames(frames)
    stone = lambda v: _mix((0.78, 0.74, 0.68), (0.55, 0.52, 0.48), _smooth_band(v[:, 1], 0.2, 1.5))
    pillar = box_mesh((0.3, 1.6, 0.3), 16, stone)
    ball = sphere_mesh(0.2, 24, 40, lambda v: _mix((0.85, 0.30, 0.25), (0.95, 0.90, 0.80), _smooth_band(v[:, 1], 0.08)))
    gv, gf = grid_plane(5.0, 5.0, 80, 80)
    floor = _mesh(gv, gf, soft_checker(gv[:, 0], gv[:, 1], 0.5, (0.85, 0.84, 0.80), (0.55, 0.55, 0.58)),
                  normals=np.tile([0.0, 0.0, 1.0], (len(gv), 1)))
    meshes = {"pillar": pillar, "ball": ball, "floor": floor}
    models = {"pillar": _model(f"{mesh_dir}/pillar.ply", st=(8, 8), block=(2, 2, 1, 1)), "ball": _model(f"{mesh_dir}/ball.ply"),
              "floor": _flat(f"{mesh_dir}/floor.ply", "+z", (256, 256))}
    objects = {"floor": {"model": "floor", **_pose_entry(rot("x", -90.0), (0.0, 0.0, 0.0))},
               "pillar_l": {"model": "pillar", "translation": [-0.4, 0.8, 0.0]},
               "pillar_r": {"model": "pillar", "translation": [0.4, 0.8, 0.0]},
               "ball": {"model": "ball", "translation": [-1.0, 0.2, -0.9]}}
    zs = np.linspace(1.2, -1.5, n)  # frame 2 of 6 between the pillars (z = 0.12, inside their z range)
    extra = [{"lights": {"lamp": {"position": _vec((0.0, 0.8, z))}}} for z in zs]
    lights = {"lamp": {"type": "point", "position": _vec((0.0, 0.8, zs[0])), "color": [1.6, 1.5, 1.3], "falloff": "inverse-square"},
              "fill": {"type": "point", "position": [2.0, 4.0, 3.0], "color": [0.25, 0.25, 0.3]}}
    cams = [((1.9, 2.0, 2.6), (-0.1, 0.5, -0.2))] * n
    doc = _document("light_between: a point light passing between two pillars", models, objects, lights, cams, extra,
                    resolution=resolution, fov_deg=50.0, ambient=(0.12, 0.12, 0.12))
    return doc, meshes


DEFAULT_TARGET_DB = 30.0
"""The corpus's target, mean rendered PSNR (8-bit sRGB against the ground truth): within reach
of every kind here under the planner's 2 GB cap (a ball that fills the frame is not, README
"Scene corpus"), and about what the issue's user got by hand on the room (29.75 dB)."""
TARGETS: dict = {"far_object": 34.0}
"""Scene name → its own target where DEFAULT_TARGET_DB is out of its range. far_object: its
frame is smooth ground and sky, and at the planner's floor (0.25 uv samples a pixel, st 1×1)
it still renders 33.5 dB (0.6 MB), so 30 dB cannot be held from above."""

CORPUS = {"room": build_room, "closeup": build_closeup, "far_object": build_far_object, "textured": build_textured,
          "crowd": build_crowd, "tilted": build_tilted, "fly_through": build_fly_through, "light_between": build_light_between}
"""Scene name → builder(*, frames, resolution, mesh_dir) → (document, meshes)."""


def build_corpus_scene(name: str, *, frames: int | None = None, resolution=None, mesh_dir: str = "meshes"):
    """The corpus scene `name`: (document, meshes). frames / resolution: None for the scene's own."""
    kw = {"mesh_dir": mesh_dir}
    if frames is not None:
        kw["frames"] = int(frames)
    if resolution is not None:
        kw["resolution"] = tuple(int(x) for x in resolution)
    return CORPUS[name](**kw)
