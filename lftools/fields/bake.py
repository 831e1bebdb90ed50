"""Bake a model's sub-light-fields with open3d ray casting (docs/design.md §2–4).

Each model is baked alone in its own model frame (no other object, as the paper requires).
Per ray: the albedo at the first hit (ambient field), the diffuse response to a unit white
light placed on the ray itself, ``r = max(0, n · -d)`` (the paper's "viewpoint and spot
light overlapped"), or the shading normal, and the signed depth from the uv crossing.
"""
from __future__ import annotations

import numpy as np

from lftools import shading
from lftools.fields.container import ModelFields, SlabFields
from lftools.scene.meshes import MeshData, surface_at
from lftools.scene.model import Model
from lftools.fields.depth import DEPTH_MIN_STEP_FRACTION, DEPTH_RANGE_OBLIQUENESS, DepthRange, depth_codes, depth_reach  # noqa: F401 - public names here too
from lftools.fields.slabs import Slab, make_slabs, model_box, oct_encode

BATCH_RAYS = 1 << 21
"""Rays per chunk (one cast_rays call; at least one st view): large enough to amortise the
call, small enough for memory (about 56 bytes a ray while a chunk is baked: ~120 MB)."""
def raycasting_scene(mesh: MeshData):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.triangles.astype(np.uint32)))
    return scene


def cast(scene, origins: np.ndarray, dirs: np.ndarray) -> dict:
    """cast_rays on (N, 3) float arrays; returns numpy t_hit (N,), prim (N,), bary (N, 2)."""
    import open3d as o3d

    rays = np.concatenate([origins, dirs], axis=-1).astype(np.float32, copy=False)
    out = scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays)))
    return {"t_hit": out["t_hit"].numpy(), "prim": out["primitive_ids"].numpy(), "bary": out["primitive_uvs"].numpy()}


def bake_slab(scene, mesh: MeshData, model: Model, slab: Slab, *, depth_bits: int = 8, diffuse: str = "ratio",
              progress=None, engine: str = "numba") -> SlabFields:
    """Bake one slab in memory, chunk by chunk (`bake_chunk`). `progress(n_rays)` is called after each chunk."""
    shape = slab.shape
    ambient = np.zeros(shape + (3,), np.uint8)
    diff = np.zeros(shape if diffuse == "ratio" else shape + (2,), np.uint8)
    depth_f = np.full(shape, np.nan, np.float32)
    for si, ti in st_chunks(slab):
        ambient[si, ti], diff[si, ti], depth_f[si, ti] = bake_chunk(scene, mesh, model, slab, si, ti, diffuse=diffuse, engine=engine)
        if progress is not None:
            progress(depth_f[si, ti].size)
    depth, offset, scale = quantize_depth(depth_f, slab, depth_bits)
    return SlabFields(slab, ambient, diff, depth, offset, scale, depth_bits)


def st_chunks(slab: Slab, max_rays: int | None = None) -> list[tuple[slice, slice]]:
    """The slab's st views in chunks of at most `max_rays` (default BATCH_RAYS) rays (but at least one view):
    (s rows, t columns) slices, whole rows of s while a row fits, else runs of t within
    one row; in s-major order, covering every view once."""
    max_rays = BATCH_RAYS if max_rays is None else max_rays
    ns, nt, nu, nv = slab.shape
    view = nu * nv
    if nt * view <= max_rays:
        rows = max(1, max_rays // (nt * view))
        return [(slice(s0, min(ns, s0 + rows)), slice(0, nt)) for s0 in range(0, ns, rows)]
    cols = max(1, max_rays // view)
    return [(slice(s, s + 1), slice(t0, min(nt, t0 + cols))) for s in range(ns) for t0 in range(0, nt, cols)]


def bake_chunk(scene, mesh: MeshData, model: Model, slab: Slab, s_index: slice, t_index: slice, *, diffuse: str = "ratio",
               engine: str = "numba") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fields of st rows `s_index` × columns `t_index` of `slab`: ambient (ns, nt, Nu, Nv, 3)
    uint8, diffuse (ns, nt, Nu, Nv) or (..., 2) uint8, depth (ns, nt, Nu, Nv) float32
    metres from the uv crossing (NaN = MISS). Every ray is computed on its own, so chunks
    give the same values as the whole slab.

    engine 'numba' generates rays and shades hits in lftools.fields.bake_kernels (meshes with texture
    images fall back to numpy); 'numpy' is the reference it is tested against. Both shade
    with the functions of lftools.shading (the numpy path through `surface_at`).
    """
    from lftools.fields import bake_kernels as bake_fast

    _, _, nu, nv = slab.shape
    ss, ts = slab.sample_coords("st")
    shape = (len(ss[s_index]), len(ts[t_index]), nu, nv)
    n = int(np.prod(shape))
    ambient = np.zeros((n, 3), np.uint8)
    diff = np.zeros((n, 1 if diffuse == "ratio" else 2), np.uint8)
    depth_f = np.full(n, np.nan, np.float32)
    if engine == "numba" and bake_fast.supported(mesh):
        _shade_fast(scene, mesh, model, slab, ss[s_index], ts[t_index], diffuse, ambient, diff, depth_f)
    else:
        _shade_numpy(scene, mesh, model, slab, s_index, t_index, diffuse, ambient, diff, depth_f)
    return (ambient.reshape(shape + (3,)), diff.reshape(shape if diffuse == "ratio" else shape + (2,)),
            depth_f.reshape(shape))


def _shade_numpy(scene, mesh, model, slab, s_index, t_index, diffuse, ambient, diff, depth_f):
    o, d, length = slab.grid_rays(s_index)
    o, d, length = o[:, t_index].reshape(-1, 3), d[:, t_index].reshape(-1, 3), length[:, t_index].reshape(-1)
    hit = cast(scene, o, d)
    t = hit["t_hit"]
    idx = np.flatnonzero(np.isfinite(t))
    p = o[idx] + t[idx, None] * d[idx]
    n, albedo = surface_at(mesh, model, hit["prim"][idx].astype(np.int64), hit["bary"][idx].astype(np.float64), p)
    ambient[idx] = np.rint(albedo * 255)
    if diffuse == "ratio":
        diff[idx, 0] = np.rint(np.minimum(shading.lambert_array(n, d[idx]), 1.0) * 255)
    else:
        diff[idx] = np.rint((oct_encode(n) + 1) * 127.5)
    depth_f[idx] = t[idx] - length[idx]


def _shade_fast(scene, mesh, model, slab, ss, ts, diffuse, ambient, diff, depth_f):
    import open3d as o3d

    from lftools.fields import bake_kernels as bake_fast

    us, vs = slab.sample_coords("uv")
    tex = model.texture
    empty = np.zeros((1, 3))
    mesh_args = (mesh.vertices, mesh.triangles, mesh.normals if mesh.normals is not None else empty, mesh.normals is not None,
                 mesh.colors if mesh.colors is not None else empty, mesh.colors is not None, np.asarray(model.color, np.float64),
                 shading.TEXTURE_KINDS[None if tex is None else tex.kind], 1.0 if tex is None else float(tex.scale),
                 1 if tex is None else int(tex.axis), np.asarray(tex.colors[0] if tex else (1, 1, 1), np.float64),
                 np.asarray(tex.colors[1] if tex else (1, 1, 1), np.float64), diffuse == "normal")
    n = len(depth_f)
    rays = np.empty((n, 6), np.float32)
    length = np.empty(n, np.float64)
    bake_fast.gen_rays(np.asarray(slab.center, np.float64), slab.axis, float(slab.sign), slab.distance, ss, ts, us, vs, rays, length)
    out = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
    bake_fast.shade_hits(rays, length, out["t_hit"].numpy(), out["primitive_ids"].numpy(), out["primitive_uvs"].numpy(),
                         *mesh_args, ambient, diff, depth_f)


def quantize_depth(depth_f: np.ndarray, slab: Slab, bits: int) -> tuple[np.ndarray, float, float]:
    """Depth in metres (NaN = MISS) → codes; codes 0..2**bits-2 span the relevant hits."""
    rng = DepthRange()
    rng.add(depth_f, depth_reach(slab))
    lo, scale = rng.quantizer(slab, bits)
    return depth_codes(depth_f, lo, scale, bits), lo, scale


def model_layout(model: Model, mesh: MeshData) -> tuple[ModelFields, dict]:
    """(the model's ModelFields without slabs, its slabs name → Slab) for `mesh` (model frame)."""
    b = model.bake
    bmin, bmax = mesh.bounds
    center, half = model_box(bmin, bmax)
    mf = ModelFields(name=model.name, bounds_min=bmin, bounds_max=bmax, center=center, half=half, diffuse_kind=b.diffuse,
                     bake={"slabs": list(b.slabs), "uv": list(b.uv), "st": list(b.st), "diffuse": b.diffuse,
                           "depth_bits": b.depth_bits, "st_distance": b.st_distance})
    return mf, make_slabs(center, half, b.slabs, b.uv, b.st, b.st_distance)


def bake_model(model: Model, mesh: MeshData, *, progress=None, slab_done=None) -> ModelFields:
    """Bake every slab of `model` from `mesh` (model frame) in memory. Returns its ModelFields."""
    mf, slabs = model_layout(model, mesh)
    scene = raycasting_scene(mesh)
    for name, slab in slabs.items():
        mf.slabs[name] = bake_slab(scene, mesh, model, slab, depth_bits=model.bake.depth_bits, diffuse=model.bake.diffuse,
                                   progress=progress)
        if slab_done is not None:
            slab_done(model.name, name)
    return mf
