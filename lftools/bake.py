"""Bake a model's sub-light-fields with open3d ray casting (DESIGN.md §2–4).

Each model is baked alone in its own model frame (no other object, as the paper requires).
Per ray: the albedo at the first hit (ambient field), the diffuse response to a unit white
light placed on the ray itself, ``r = max(0, n · -d)`` (the paper's "viewpoint and spot
light overlapped"), or the shading normal, and the signed depth from the uv crossing.
"""
from __future__ import annotations

import numpy as np

from .fields import ModelFields, SlabFields
from .meshes import MeshData, surface_at
from .scene import Model
from .slabs import Slab, make_slabs, model_box, oct_encode

BATCH_RAYS = 1 << 21
"""Rays per cast_rays call: large enough to amortise the call, small enough for memory (~200 MB)."""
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
              progress=None) -> SlabFields:
    """Bake one slab. `progress(n_rays)` is called after each batch."""
    ns, nt, nu, nv = slab.shape
    shape = slab.shape
    ambient = np.zeros(shape + (3,), np.uint8)
    diff = np.zeros(shape if diffuse == "ratio" else shape + (2,), np.uint8)
    depth_f = np.full(shape, np.nan, np.float32)
    rows = max(1, BATCH_RAYS // (nt * nu * nv))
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
            r[idx] = np.rint(np.clip(-(n * d[idx]).sum(axis=1), 0, 1) * 255)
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
    return SlabFields(slab, ambient, diff, depth, offset, scale, depth_bits)


def quantize_depth(depth_f: np.ndarray, slab: Slab, bits: int) -> tuple[np.ndarray, float, float]:
    """Depth in metres (NaN = MISS) → codes; codes 0..2**bits-2 span the relevant hits."""
    miss = (1 << bits) - 1
    # Range over the rays a lookup can reach: obliqueness |d_b/d_a| <= DEPTH_RANGE_OBLIQUENESS.
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    obl = np.maximum(np.abs(ss[:, None, None, None] - us[None, None, :, None]),
                     np.abs(ts[None, :, None, None] - vs[None, None, None, :])) / slab.distance
    rel = np.isfinite(depth_f) & (obl <= DEPTH_RANGE_OBLIQUENESS)
    vals = depth_f[rel] if rel.any() else depth_f[np.isfinite(depth_f)]
    if vals.size == 0:
        lo, hi = 0.0, 0.0
    else:
        lo, hi = float(vals.min()), float(vals.max())
    scale = (hi - lo) / (miss - 1) if hi > lo else 1.0
    dtype = np.uint8 if bits <= 8 else np.uint16
    q = np.full(depth_f.shape, miss, dtype)
    fin = np.isfinite(depth_f)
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
                           "depth_bits": b.depth_bits, "st_distance": b.st_distance})
    for name, slab in slabs.items():
        mf.slabs[name] = bake_slab(scene, mesh, model, slab, depth_bits=b.depth_bits, diffuse=b.diffuse, progress=progress)
        if slab_done is not None:
            slab_done(model.name, name)
    return mf
