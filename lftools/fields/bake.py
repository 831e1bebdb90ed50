"""Bake a model's sub-light-fields with open3d ray casting (docs/design.md §2–4).

Each model is baked alone in its own model frame (no other object, as the paper requires).
Per ray: the albedo at the first hit (ambient field), the diffuse response to a unit white
light placed on the ray itself, ``r = max(0, n · -d)`` (the paper's "viewpoint and spot
light overlapped"), or the shading normal, and the signed depth from the uv crossing; then,
when the model's `boundary_bits` > 0, every ray's signed distance to the silhouette of its st
view (lftools.fields.boundary, docs/design.md §10).
"""
from __future__ import annotations

import numpy as np

from lftools import shading
from lftools.fields.container import ModelFields, SlabFields
from lftools.scene.meshes import MeshData, surface_at
from lftools.scene.model import Model
from lftools.fields.slabs import Slab, make_slabs, model_box, oct_encode

BATCH_RAYS = 1 << 21
"""Rays per cast_rays call: large enough to amortise the call, small enough for memory (~200 MB)."""
DEPTH_MIN_STEP_FRACTION = 1e-6
"""Smallest depth step, × the slab's st distance D: a flat model's depths differ only by the
float32 rounding of t_hit (~1e-7 × t), which must not be spread over the whole code range
(it would be noise in the field and cost bits in the quantiser)."""
DEPTH_RANGE_OBLIQUENESS = 1.25
"""Depth codes span the hits of rays with |d_b/d_a| up to this; steeper rays (never chosen
for their slab, only reached by interpolation at its edge) are clipped to that range."""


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
              progress=None, engine: str = "numba", boundary_bits: int = 0) -> SlabFields:
    """Bake one slab. `progress(n_rays)` is called after each batch.

    engine 'numba' generates rays and shades hits in lftools.fields.bake_kernels (meshes with texture
    images fall back to numpy); 'numpy' is the reference it is tested against. Both shade
    with the functions of lftools.shading (the numpy path through `surface_at`).
    boundary_bits > 0: also the boundary codes (`with_boundary`).
    """
    from lftools.fields import bake_kernels as bake_fast

    ns, nt, nu, nv = slab.shape
    shape = slab.shape
    ambient = np.zeros(shape + (3,), np.uint8)
    diff = np.zeros(shape if diffuse == "ratio" else shape + (2,), np.uint8)
    depth_f = np.full(shape, np.nan, np.float32)
    rows = max(1, BATCH_RAYS // (nt * nu * nv))
    if engine == "numba" and bake_fast.supported(mesh):
        _bake_slab_fast(scene, mesh, model, slab, diffuse, rows, ambient, diff, depth_f, progress)
        depth, offset, scale = quantize_depth(depth_f, slab, depth_bits)
        return with_boundary(scene, SlabFields(slab, ambient, diff, depth, offset, scale, depth_bits), boundary_bits)
    for s0 in range(0, ns, rows):
        sl = slice(s0, min(ns, s0 + rows))
        o, d, length = slab.grid_rays(sl)
        o, d, length = o.reshape(-1, 3), d.reshape(-1, 3), length.reshape(-1)
        hit = cast(scene, o, d)
        t = hit["t_hit"]
        ok = np.isfinite(t)
        idx = np.flatnonzero(ok)
        p = o[idx] + t[idx, None] * d[idx]
        n, albedo = surface_at(mesh, model, hit["prim"][idx].astype(np.int64), hit["bary"][idx].astype(np.float64), p)
        blk_amb = np.zeros((len(t), 3), np.uint8)
        blk_amb[idx] = np.rint(albedo * 255)
        ambient[sl] = blk_amb.reshape(ambient[sl].shape)
        if diffuse == "ratio":
            r = np.zeros(len(t), np.uint8)
            r[idx] = np.rint(np.minimum(shading.lambert_array(n, d[idx]), 1.0) * 255)
        else:
            r = np.zeros((len(t), 2), np.uint8)
            r[idx] = np.rint((oct_encode(n) + 1) * 127.5)
        diff[sl] = r.reshape(diff[sl].shape)
        dep = np.full(len(t), np.nan, np.float32)
        dep[idx] = t[idx] - length[idx]
        depth_f[sl] = dep.reshape(depth_f[sl].shape)
        if progress is not None:
            progress(len(t))
    depth, offset, scale = quantize_depth(depth_f, slab, depth_bits)
    return with_boundary(scene, SlabFields(slab, ambient, diff, depth, offset, scale, depth_bits), boundary_bits)


def with_boundary(scene, sf: SlabFields, bits: int) -> SlabFields:
    """`sf` with its boundary codes baked (`bits` bits, lftools.fields.boundary; the whole
    slab as one chunk of st views); `sf` itself when bits == 0."""
    from dataclasses import replace

    from lftools.fields.boundary import BOUNDARY_RADIUS_CELLS, bake_boundary, quantize_boundary

    if bits == 0:
        return sf
    sdf = bake_boundary(scene, sf.slab, sf.hit, radius_cells=BOUNDARY_RADIUS_CELLS)
    return replace(sf, boundary=quantize_boundary(sdf, bits=bits, radius_cells=BOUNDARY_RADIUS_CELLS), boundary_bits=bits,
                   boundary_radius_cells=BOUNDARY_RADIUS_CELLS)


def _bake_slab_fast(scene, mesh, model, slab, diffuse, rows, ambient, diff, depth_f, progress):
    import open3d as o3d

    from lftools.fields import bake_kernels as bake_fast

    ns, nt, nu, nv = slab.shape
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    tex = model.texture
    empty = np.zeros((1, 3))
    mesh_args = (mesh.vertices, mesh.triangles, mesh.normals if mesh.normals is not None else empty, mesh.normals is not None,
                 mesh.colors if mesh.colors is not None else empty, mesh.colors is not None, np.asarray(model.color, np.float64),
                 shading.TEXTURE_KINDS[None if tex is None else tex.kind], 1.0 if tex is None else float(tex.scale),
                 1 if tex is None else int(tex.axis), np.asarray(tex.colors[0] if tex else (1, 1, 1), np.float64),
                 np.asarray(tex.colors[1] if tex else (1, 1, 1), np.float64), diffuse == "normal")
    center = np.asarray(slab.center, np.float64)
    for s0 in range(0, ns, rows):
        sl = slice(s0, min(ns, s0 + rows))
        n = (sl.stop - sl.start) * nt * nu * nv
        rays = np.empty((n, 6), np.float32)
        length = np.empty(n, np.float64)
        bake_fast.gen_rays(center, slab.axis, float(slab.sign), slab.distance, ss[sl], ts, us, vs, rays, length)
        out = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        bake_fast.shade_hits(rays, length, out["t_hit"].numpy(), out["primitive_ids"].numpy(), out["primitive_uvs"].numpy(),
                             *mesh_args, ambient[sl].reshape(n, 3), diff[sl].reshape(n, -1), depth_f[sl].reshape(n))
        if progress is not None:
            progress(n)


def quantize_depth(depth_f: np.ndarray, slab: Slab, bits: int) -> tuple[np.ndarray, float, float]:
    """Depth in metres (NaN = MISS) → codes; codes 0..2**bits-2 span the relevant hits."""
    miss = (1 << bits) - 1
    # Range over the rays a lookup can reach: obliqueness |d_b/d_a| <= DEPTH_RANGE_OBLIQUENESS,
    # i.e. |s - u| and |t - v| both within DEPTH_RANGE_OBLIQUENESS × D (separable masks).
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    lim = DEPTH_RANGE_OBLIQUENESS * slab.distance
    su = np.abs(ss[:, None] - us[None, :]) <= lim  # (Ns, Nu)
    tv = np.abs(ts[:, None] - vs[None, :]) <= lim  # (Nt, Nv)
    rel = su[:, None, :, None] & tv[None, :, None, :]
    fin = np.isfinite(depth_f)
    vals = depth_f[rel & fin]
    if vals.size == 0:
        vals = depth_f[fin]
    lo, hi = (float(vals.min()), float(vals.max())) if vals.size else (0.0, 0.0)
    scale = max((hi - lo) / (miss - 1), DEPTH_MIN_STEP_FRACTION * slab.distance)
    dtype = np.uint8 if bits <= 8 else np.uint16
    q = np.full(depth_f.shape, miss, dtype)
    q[fin] = np.clip(np.rint((depth_f[fin] - lo) / scale), 0, miss - 1).astype(dtype)
    return q, lo, scale


def bake_model(model: Model, mesh: MeshData, *, progress=None, slab_done=None) -> ModelFields:
    """Bake every slab of `model` from `mesh` (model frame). Returns its ModelFields."""
    b = model.bake
    bmin, bmax = mesh.bounds
    center, half = model_box(bmin, bmax)
    slabs = make_slabs(center, half, b.slabs, b.uv, b.st, b.st_distance)
    scene = raycasting_scene(mesh)
    mf = ModelFields(name=model.name, bounds_min=bmin, bounds_max=bmax, center=center, half=half, diffuse_kind=b.diffuse,
                     bake={"slabs": list(b.slabs), "uv": list(b.uv), "st": list(b.st), "diffuse": b.diffuse,
                           "depth_bits": b.depth_bits, "st_distance": b.st_distance, "boundary_bits": b.boundary_bits})
    for name, slab in slabs.items():
        mf.slabs[name] = bake_slab(scene, mesh, model, slab, depth_bits=b.depth_bits, diffuse=b.diffuse, progress=progress,
                                   boundary_bits=b.boundary_bits)
        if slab_done is not None:
            slab_done(model.name, name)
    return mf
