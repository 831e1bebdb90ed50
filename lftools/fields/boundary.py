"""Per-ray signed distance to the silhouette, baked beside a slab's fields (docs/design.md §10).

For each st view (s, t) of a slab, the silhouette of the model in the uv plane is the
boundary of the set of uv points whose ray from (s, t) hits the model. The baked hit flags
sample that set at the uv cell centres only, so a renderer that blends them can place the
boundary no better than about half a cell. Here every ray also gets its signed Euclidean
distance, in the uv plane of its own st view, to that boundary:

    sdf[s, t, u, v] > 0  where the ray hits (inside), < 0 where it misses; units: uv cells
    (the larger of the two cell sides, as the renderer's `_Lut.cell`), clamped to ±`radius_cells`.

Interpolated like any other channel and thresholded at 0, it places a straight edge
exactly, also across st views where the edge moves with parallax (a linearly moving straight
edge has a signed distance linear in (u, v, s, t)), as alpha-tested magnification of glyph
distance fields does (Green, SIGGRAPH 2007). Stored as 8-bit codes (`quantize_boundary`)
in the fields container's `boundary` dataset (formats/fields.md, version 3).

How it is measured (`bake_boundary`): every edge between two neighbouring samples of a view
whose hit flags differ is bisected by `BOUNDARY_REFINE_STEPS` casts from the same st sample,
which places the hit/miss change on it to 2^-(steps + 1) of a cell; the crossings are joined
square by square of four sample centres into a polyline (marching squares), and each sample
within the clamp gets its Euclidean distance to that polyline (numba,
lftools.fields.bake_kernels.edge_distance), signed by its own baked hit flag. Accuracy: the
bisection's 1/128 cell plus the chord's sagitta, ~1/(8 ρ) cells on a silhouette of radius ρ
cells (0.018 cells on tests/fields/test_boundary.py's circle of 9 cells); features that no
sample sees (thinner than a cell, between two samples of one kind) are lost, as they are
without boundary data. Cost: `steps` casts per crossing edge, 0.65 crossing edges per band
cell: 21 M casts on the benchmark beside its 75 M fields rays. The study's prototype
(docs/edges-study.md §4) cast 5 × 5 sub-rays per band cell, took a distance transform of
that supersampled mask and bisected along its gradient: about 6 times the casts, for codes
equal on 80% of the rays and within one step on 94% (docs/design.md §10).
"""
from __future__ import annotations

import numpy as np

from lftools.fields.slabs import Slab

BOUNDARY_FACTOR = 1
"""Sub-rays per sample along each uv axis that the bake casts before it bisects (the
container's `boundary_factor`, provenance): 1, none; every crossing edge is bisected
directly (the study's prototype cast 5 × 5 per band cell)."""
BOUNDARY_RADIUS_CELLS = 2.0
"""Clamp of the stored distance, uv cells. It must exceed the silhouette's shift between
neighbouring st views (parallax), or the interpolated zero crossing moves towards the
clamped side. Benchmark, frames 0/8/16/23, 8 bits (docs/edges-study.md): 2 cells 34.84 dB,
4 cells 34.77, 8 cells 34.83, unquantised (12 bits, 8 cells) 34.88: 2 keeps the finest step."""
BOUNDARY_BITS = 8
"""Bits of the quantised distance per ray (1 B/ray at 8)."""
BOUNDARY_REFINE_STEPS = 6
"""Bisection casts per edge between a hit and a miss sample: the change is placed to
2^-7 = 1/128 of a cell, below the 8-bit code's step (2R / 255 = 1/64 cell at R = 2). Without
a precise boundary two models that meet edge to edge (a room's walls) show cracks."""
BATCH_RAYS = 1 << 21
"""Rays per test_occlusions call."""


def band_cells(hit: np.ndarray) -> np.ndarray:
    """(Ns, Nt, Nu, Nv) bool: cells whose 4-neighbour in uv (same st view) has the other hit
    state (the ends of the edges `bake_boundary` bisects)."""
    e = np.zeros_like(hit)
    du = hit[:, :, 1:, :] != hit[:, :, :-1, :]
    dv = hit[:, :, :, 1:] != hit[:, :, :, :-1]
    e[:, :, 1:, :] |= du
    e[:, :, :-1, :] |= du
    e[:, :, :, 1:] |= dv
    e[:, :, :, :-1] |= dv
    return e


def bake_boundary(scene, slab: Slab, hit: np.ndarray, *, s0: int = 0, t0: int = 0,
                  radius_cells: float = BOUNDARY_RADIUS_CELLS, refine_steps: int = BOUNDARY_REFINE_STEPS) -> np.ndarray:
    """Signed distance to the silhouette per ray of a chunk of st views of one slab.

    scene: open3d RaycastingScene of the model alone (lftools.fields.bake.raycasting_scene);
    hit: (ns, nt, Nu, Nv) bool, the baked hit flags (SlabFields.hit; a finite depth) of st
    rows s0 … s0 + ns - 1 × columns t0 … t0 + nt - 1 (the whole slab, or one chunk of a
    streaming bake: views are independent, so a chunk needs nothing outside itself).
    Returns (ns, nt, Nu, Nv) float32, uv cells, > 0 exactly where `hit`,
    1e-3 <= |value| <= radius_cells.
    """
    from lftools.fields import bake_kernels as kern

    ns, nt, nu, nv = hit.shape
    cell_u, cell_v = 2 * slab.uv_half[0] / slab.uv_res[0], 2 * slab.uv_half[1] / slab.uv_res[1]
    cell = max(cell_u, cell_v)
    eu = np.argwhere(hit[:, :, 1:, :] != hit[:, :, :-1, :])  # the lower sample of each crossing edge
    ev = np.argwhere(hit[:, :, :, 1:] != hit[:, :, :, :-1])
    rows = np.concatenate([eu, ev])
    off = np.zeros((len(rows), 2))
    off[:len(eu), 0], off[len(eu):, 1] = cell_u, cell_v
    lam = _crossings(scene, _geometry(slab, s0, ns, t0, nt), rows, off, hit[tuple(rows.T)], refine_steps)
    lam_u = np.full((ns, nt, max(nu - 1, 0), nv), np.nan, np.float32)
    lam_v = np.full((ns, nt, nu, max(nv - 1, 0)), np.nan, np.float32)
    lam_u[tuple(eu.T)], lam_v[tuple(ev.T)] = lam[:len(eu)], lam[len(eu):]
    sdf = np.empty(hit.shape, np.float32)
    kern.edge_distance(hit, lam_u, lam_v, cell_u / cell, cell_v / cell, float(radius_cells), sdf)
    return sdf


def _geometry(slab: Slab, s0: int, ns: int, t0: int, nt: int) -> tuple:
    """(center, axis, sign, D, ss, ts, us, vs) of st rows s0 … s0 + ns - 1 × columns
    t0 … t0 + nt - 1, for the kernels."""
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    return (np.asarray(slab.center, np.float64), slab.axis, float(slab.sign), float(slab.distance),
            np.ascontiguousarray(ss[s0:s0 + ns]), np.ascontiguousarray(ts[t0:t0 + nt]), us, vs)


def _occluded(scene, rays: np.ndarray) -> np.ndarray:
    """(n,) bool: each of the (n, 6) float32 rays hits the scene (any hit: open3d's
    test_occlusions, the hit flag of cast_rays without finding the nearest hit)."""
    import open3d as o3d

    return scene.test_occlusions(o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays))).numpy()


def _crossings(scene, geom, rows: np.ndarray, off: np.ndarray, state: np.ndarray, steps: int) -> np.ndarray:
    """Where the hit flag changes along each edge: rows (n, 4) [s, t, u, v] the sample at
    the edge's start (hit flag `state`), off (n, 2) metres along u, v to the sample at its
    end (of the other kind). `steps` bisection steps, each one batched cast over every edge
    of the chunk; returns the fraction along the edge (n,) float32, the middle of the last
    bracket (to 2^-(steps + 1) of the edge)."""
    from lftools.fields import bake_kernels as kern

    lo, hi = np.zeros(len(rows)), np.ones(len(rows))
    rays = np.empty((min(len(rows), BATCH_RAYS), 6), np.float32)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        same = np.empty(len(rows), bool)
        for c0 in range(0, len(rows), BATCH_RAYS):
            c1 = min(len(rows), c0 + BATCH_RAYS)
            kern.gen_probe_rays(*geom, rows[c0:c1], off[c0:c1], mid[c0:c1], rays[:c1 - c0])
            same[c0:c1] = _occluded(scene, rays[:c1 - c0]) == state[c0:c1]
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    return (0.5 * (lo + hi)).astype(np.float32)


def quantize_boundary(sdf: np.ndarray, *, bits: int = BOUNDARY_BITS, radius_cells: float = BOUNDARY_RADIUS_CELLS) -> np.ndarray:
    """Signed distance (cells) → codes 0 … 2**bits-1; codes >= 2**(bits-1) are hits, the rest
    misses, so the sign (the coverage) survives any quantisation. uint8."""
    levels = 1 << bits
    step = 2 * radius_cells / (levels - 1)
    q = np.rint(np.clip(sdf, -radius_cells, radius_cells) / step + (levels - 1) / 2)
    mid = levels // 2
    q = np.where(sdf > 0, np.maximum(q, mid), np.minimum(q, mid - 1))
    return q.astype(np.uint8 if bits <= 8 else np.uint16)


def dequantize_boundary(q: np.ndarray, *, bits: int = BOUNDARY_BITS, radius_cells: float = BOUNDARY_RADIUS_CELLS) -> np.ndarray:
    """Codes → signed distance in cells, float32 (the centre of each code's bin)."""
    levels = 1 << bits
    step = 2 * radius_cells / (levels - 1)
    return ((q.astype(np.float32) - (levels - 1) / 2) * step).astype(np.float32)


def requantize_boundary(q: np.ndarray, *, bits: int, to_bits: int, radius_cells: float = BOUNDARY_RADIUS_CELLS) -> np.ndarray:
    """`bits`-bit codes as `to_bits`-bit codes (to_bits <= bits) of the same clamp: each code's
    distance requantized to the nearest coarser level. The sign, so the hit flag, is kept
    (a hit's distance is at least half a step above 0). uint8."""
    if not 1 <= to_bits <= bits:
        raise ValueError(f"boundary codes of {bits} bits cannot become {to_bits} bits")
    return quantize_boundary(dequantize_boundary(q, bits=bits, radius_cells=radius_cells), bits=to_bits, radius_cells=radius_cells)
