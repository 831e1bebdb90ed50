"""Light fields: slab geometry, the bake, and the fields container.

`slabs` is the two-plane geometry (a ray ↔ (s, t, u, v), which slab a direction uses,
octahedral normals); `bake` casts every slab's rays with open3d and quantises ambient,
diffuse and depth to 8 bits (`bake_kernels`: its numba ray generation and hit shading;
`depth`: the depth codes; `boundary`: the per-ray signed distance to the silhouette);
`stream` bakes chunk by chunk into the container's streaming writer after `estimate`'s
preflight; `container` holds the in-memory `Fields` and reads and writes the fields container
(`formats/fields.md`; `packing`: a slab's rays in the numba renderer's layout, for its packed
read); `load` gives `Fields` from either container (a compressed one decoded) and describes
them in the paper's accounting.
"""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["Slab", "make_slabs", "model_box", "choose_slab", "oct_encode", "oct_decode"], "slabs"),
    **dict.fromkeys(["bake_model", "bake_slab", "raycasting_scene"], "bake"),
    **dict.fromkeys(["Fields", "ModelFields", "SlabFields", "read_fields", "write_fields"], "container"),
    **dict.fromkeys(["load_light_fields", "describe_fields"], "load"),
})
