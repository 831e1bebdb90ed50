"""Scenes: what is in the world and how it moves.

`model` is the scene file's data model and reader (TOML checked against
`formats/scene.schema.json`, then semantic checks) and writer; `meshes` loads a model's mesh
(PLY/OBJ or procedural) and defines the surface a ray hits (`surface_at`: normal and
albedo, shared by the bake and the ground truth); `builtin` builds the benchmark scene, the
paper's room with a walking girl, with its meshes generated here; `selection` picks the
frames a stage works on.
"""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["Scene", "Model", "Light", "Camera", "Frame", "ObjectState", "Pose", "Texture",
                     "BakeSettings", "CodecSettings", "read_scene", "scene_from_dict", "write_scene",
                     "rotation_matrix", "SLAB_NAMES"], "model"),
    **dict.fromkeys(["MeshData", "load_mesh", "surface_at", "texture_factor"], "meshes"),
    "build_benchmark": "builtin",
    "frame_indices": "selection",
})
