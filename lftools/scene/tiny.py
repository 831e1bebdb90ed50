"""Tiny built-in scenes: scene documents (formats/scene.md) built from a few procedural parts.

A ball, a box and a floor (`ball`, `box`, `floor`: model entries), a camera, a point or spot
light, and the document that holds them (`scene_doc`); `bake_doc` turns a document into a
baked scene in memory. The failure sweeps (lftools.experiments.stability) and the tests build
their scenes from these, so that "a striped ball, uv 32², st 8²" means one thing everywhere.

Everything here is plain dicts of the scene file's fields, deterministic (no random
numbers), and small enough to bake in well under a second on two cores. Every builder
returns a fresh document: nothing it returns shares a list or a dict with another call.
"""
from __future__ import annotations

import copy

AMBIENT = (0.15, 0.15, 0.15)
"""Ambient light of a tiny scene, linear RGB."""
FOV_DEG = 40.0
"""Vertical field of view of a tiny scene's camera, degrees."""
RESOLUTION = (64, 48)
"""(width, height) of a tiny scene's frames, pixels: big enough for a silhouette of a few
hundred pixels, small enough that the ground truth renders a frame in milliseconds."""

STRIPES = {"kind": "stripes", "scale": 0.5, "axis": 1, "colors": [[0.9, 0.8, 0.2], [0.2, 0.5, 0.9]]}
CHECKER = {"kind": "checker", "scale": 0.25, "colors": [[0.95, 0.95, 0.9], [0.35, 0.3, 0.6]]}
FLOOR_STRIPES = {"kind": "stripes", "scale": 0.6, "axis": 0, "colors": [[0.95, 0.9, 0.8], [0.45, 0.5, 0.6]]}
CUBE_STRIPES = {"kind": "stripes", "scale": 0.5, "axis": 0, "colors": [[0.95, 0.6, 0.3], [0.3, 0.6, 0.9]]}
"""Textures. The stripes are smooth (band-limited) with a period of 8 or more uv cells at the
builders' default resolutions, so that the uv grid resolves them and a measurement sees its
own parameter, not texture aliasing; `CHECKER` (sharp edges, 4 uv cells at uv 32 on the 1 m
ball) is the contrast case."""

FLOOR_POSE = {"rotation": [-90, 0, 0]}
"""The object pose that lays a `floor` model in world y = 0, facing +y."""


def ball(radius: float = 0.5, *, uv: int = 32, st: int = 8, texture: dict | None = STRIPES, color=(1, 1, 1),
         depth_bits: int = 8, slabs=None, resolution: int = 48) -> dict:
    """A sphere model centred on its origin: all six slabs (or `slabs`), uv × uv and st × st
    samples; `resolution` is the procedural mesh's (open3d's sphere resolution)."""
    m = {"procedural": {"kind": "sphere", "radius": radius, "resolution": resolution}, "color": list(color),
         "bake": {"uv": [uv, uv], "st": [st, st], "depth_bits": depth_bits}}
    if texture is not None:
        m["texture"] = copy.deepcopy(texture)
    if slabs is not None:
        m["bake"]["slabs"] = list(slabs)
    return m


def box(size=(0.4, 0.4, 0.4), *, uv: int = 32, st: int = 8, color=(0.7, 0.35, 0.3), depth_bits: int = 8,
        texture: dict | None = None) -> dict:
    """An axis-aligned box model of `size` (x, y, z) metres centred on its origin, six slabs."""
    m = {"procedural": {"kind": "box", "size": list(size)}, "color": list(color),
         "bake": {"uv": [uv, uv], "st": [st, st], "depth_bits": depth_bits}}
    if texture is not None:
        m["texture"] = copy.deepcopy(texture)
    return m


def floor(size: float = 3.0, *, uv: int = 64, depth_bits: int = 8, texture: dict | None = FLOOR_STRIPES,
          color=(0.8, 0.8, 0.8)) -> dict:
    """A square plane in model z = 0 facing +z, one slab, st 1×1, normal channel (as the
    benchmark's walls and floor); posed with `FLOOR_POSE` it lies in y = 0 facing +y."""
    m = {"procedural": {"kind": "plane", "size": [size, size], "resolution": 3}, "color": list(color),
         "bake": {"slabs": ["+z"], "uv": [uv, uv], "st": [1, 1], "diffuse": "normal", "depth_bits": depth_bits}}
    if texture is not None:
        m["texture"] = copy.deepcopy(texture)
    return m


def camera(position, target=(0.0, 0.0, 0.0), *, fov_deg: float = FOV_DEG, resolution=RESOLUTION) -> dict:
    """The scene's camera (the frames' cameras take only pose and fov: `frame_camera`)."""
    return {**frame_camera(position, target, fov_deg=fov_deg), "resolution": list(resolution)}


def frame_camera(position, target=(0.0, 0.0, 0.0), *, fov_deg: float = FOV_DEG) -> dict:
    """A frame's camera override: position, target (world metres) and vertical fov (degrees)."""
    return {"position": [float(x) for x in position], "target": [float(x) for x in target], "fov_deg": fov_deg}


def point_light(position, color=(1.0, 1.0, 1.0)) -> dict:
    """A point light at `position` (world metres), linear RGB `color` (may exceed 1)."""
    return {"type": "point", "position": [float(x) for x in position], "color": list(color)}


def spot_light(position, direction, color=(1.0, 1.0, 1.0), *, inner_deg: float = 20.0, outer_deg: float = 30.0,
               falloff: str | None = None) -> dict:
    """A spot light at `position` pointing along `direction`: full inside `inner_deg`, none
    past `outer_deg`; `falloff` 'none' or 'inverse-square' (the scene file's default when None)."""
    d = {"type": "spot", "position": [float(x) for x in position], "direction": [float(x) for x in direction],
         "color": list(color), "inner_deg": inner_deg, "outer_deg": outer_deg}
    if falloff is not None:
        d["falloff"] = falloff
    return d


def scene_doc(models: dict, objects: dict, lights: dict, cam: dict, frames=None, *, ambient=AMBIENT,
              name: str = "tiny") -> dict:
    """A whole scene document: models (name → `ball`/`box`/`floor` entry), objects (name →
    {"model", and a pose}), lights (name → `point_light`/`spot_light`), the camera
    (`camera`) and optional per-frame overrides (formats/scene.md, [[frames]])."""
    doc = {"format": "lftools-scene", "version": 1, "name": name, "ambient": list(ambient), "camera": copy.deepcopy(cam),
           "models": copy.deepcopy(models), "objects": copy.deepcopy(objects), "lights": copy.deepcopy(lights)}
    if frames:
        doc["frames"] = copy.deepcopy(frames)
    return doc


def bake_doc(doc: dict):
    """Scene document → (scene, fields, meshes), every model baked in memory.

    scene: lftools.scene.model.Scene; fields: lftools.fields.container.Fields; meshes: model
    name → MeshData. The bake is imported here, on call, so that importing this module (and
    lftools.scene) does not load the fields package."""
    from lftools.fields.bake import bake_model
    from lftools.fields.container import Fields
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import scene_from_dict

    scene = scene_from_dict(doc)
    meshes = {n: load_mesh(m) for n, m in scene.models.items()}
    fields = Fields({n: bake_model(m, meshes[n]) for n, m in scene.models.items()}, scene_name=scene.name)
    return scene, fields, meshes


EDGE_CAMERA = {"position": [0.4, 1.2, 3.2], "target": [0.0, 0.3, 0.0], "fov_deg": 45, "resolution": [128, 96]}
"""The camera of the silhouette scenes (`ball_on_floor`, `column_on_floor`, `box_on_floor`)."""
EDGE_FLOOR = {"procedural": {"kind": "plane", "size": [4.0, 4.0], "resolution": 3}, "color": [0.8, 0.8, 0.8],
              "bake": {"slabs": ["+z"], "uv": [128, 128], "st": [1, 1], "diffuse": "normal"}}
"""Their untextured floor (uv 128², one slab): its edges are the objects' shadows alone."""


def _edge_doc(name: str, model: dict, translation, rotation=(0, 0, 0), frames=None) -> dict:
    """A silhouette scene: the floor, one object `name` of `model` posed on it, one point light."""
    return scene_doc({"floor": EDGE_FLOOR, name: model},
                     {"floor": {"model": "floor", **FLOOR_POSE},
                      name: {"model": name, "translation": list(translation), "rotation": list(rotation)}},
                     {"lamp": point_light([1.0, 3.0, 1.5])}, EDGE_CAMERA, frames)


def ball_on_floor() -> dict:
    """The silhouette study's ball (r 0.5 m, uv 24², st 8², six slabs) resting on the floor."""
    return _edge_doc("ball", {"procedural": {"kind": "sphere", "radius": 0.5, "resolution": 60}, "color": [0.9, 0.5, 0.3],
                              "bake": {"uv": [24, 24], "st": [8, 8]}}, (0, 0.5, 0))


def column_on_floor() -> dict:
    """A round column (r 0.25 m, 1.2 m) baked the paper's way: four side slabs with a 1x1 st
    grid each (pinholes), uv 64 × 128, normal channel."""
    return _edge_doc("column", {"procedural": {"kind": "cylinder", "radius": 0.25, "length": 1.2, "resolution": 48},
                                "color": [0.7, 0.7, 0.75],
                                "bake": {"slabs": ["+x", "-x", "+z", "-z"], "uv": [64, 128], "st": [1, 1],
                                         "diffuse": "normal"}}, (0, 0.6, 0), (0, 30, 0))
