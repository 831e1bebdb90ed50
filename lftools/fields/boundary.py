"""Per-ray signed distance to the silhouette, baked beside a slab's fields (prototype, issue [edges]).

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
distance fields does (Green, SIGGRAPH 2007).

How it is measured: the cells next to a hit/miss change (the *band*) are re-cast at
`factor` × `factor` sub-rays from the same st sample (factor odd, so that the middle sub-ray
is the baked ray itself and the sign always agrees with the baked hit flag); the other cells
keep their baked flag. A Euclidean distance transform of that supersampled mask (scipy)
gives each cell centre its distance to the nearest sub-ray of the other kind, less half a
sub-cell (the boundary lies between the two sub-rays). Accuracy: about 1 / (2 factor) of a
cell, plus whatever boundary wanders into a cell that is not in the band (features thinner
than a cell that no sample sees are lost, as they are today).
"""
from __future__ import annotations

import numpy as np

from lftools.fields.slabs import Slab

BOUNDARY_FACTOR = 5
"""Sub-rays per band cell along each uv axis (odd). 5 places the boundary to ~0.1 cell;
the band is ~7% of the benchmark's rays, so the extra casts are ~1.8x the bake's rays."""
BOUNDARY_RADIUS_CELLS = 2.0
"""Clamp of the stored distance, uv cells. It must exceed the silhouette's shift between
neighbouring st views (parallax), or the interpolated zero crossing moves towards the
clamped side. Benchmark, frames 0/8/16/23, 8 bits (docs/edges-study.md): 2 cells 34.84 dB,
4 cells 34.77, 8 cells 34.83, unquantised (12 bits, 8 cells) 34.88: 2 keeps the finest step."""
BOUNDARY_BITS = 8
"""Bits of the quantised distance per ray (1 B/ray at 8)."""
BOUNDARY_REFINE_STEPS = 6
"""Bisection casts that refine the distance of every sample within `BOUNDARY_REFINE_CELLS`
of the boundary, along the segment to its nearest sub-ray of the other kind: the sub-ray
grid alone places the boundary to ±1/(2 factor) of a cell, which opens cracks where two
models meet edge to edge (a room's walls); 6 steps: ±1/64 of that segment. 0: off."""
BOUNDARY_REFINE_CELLS = 1.5
"""Samples refined by bisection: those closer than this to the boundary, cells."""
BATCH_RAYS = 1 << 21
"""Sub-rays per cast_rays call."""


def band_cells(hit: np.ndarray) -> np.ndarray:
    """(Ns, Nt, Nu, Nv) bool: cells whose 4-neighbour in uv (same st view) has the other hit state."""
    e = np.zeros_like(hit)
    du = hit[:, :, 1:, :] != hit[:, :, :-1, :]
    dv = hit[:, :, :, 1:] != hit[:, :, :, :-1]
    e[:, :, 1:, :] |= du
    e[:, :, :-1, :] |= du
    e[:, :, :, 1:] |= dv
    e[:, :, :, :-1] |= dv
    return e


def _sub_rays(slab: Slab, cells: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """Origins and unit directions (n·factor², 3) of the sub-rays of band cells (n, 4) [s, t, u, v]."""
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    du = 2 * slab.uv_half[0] / slab.uv_res[0]
    dv = 2 * slab.uv_half[1] / slab.uv_res[1]
    off = (np.arange(factor) - (factor - 1) / 2) / factor  # middle offset is 0: the baked ray
    ou, ov = np.meshgrid(off * du, off * dv, indexing="ij")
    st = slab.plane_point("st", ss[cells[:, 0]], ts[cells[:, 1]])  # (n, 3)
    uv = slab.plane_point("uv", us[cells[:, 2]][:, None] + ou.reshape(1, -1), vs[cells[:, 3]][:, None] + ov.reshape(1, -1))
    d = uv - st[:, None, :]
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.broadcast_to(st[:, None, :], d.shape)
    return o.reshape(-1, 3), d.reshape(-1, 3)


def bake_boundary(scene, slab: Slab, hit: np.ndarray, *, factor: int = BOUNDARY_FACTOR,
                  radius_cells: float = BOUNDARY_RADIUS_CELLS, refine_steps: int = BOUNDARY_REFINE_STEPS,
                  refine_cells: float = BOUNDARY_REFINE_CELLS) -> np.ndarray:
    """Signed distance to the silhouette per ray of one slab.

    scene: open3d RaycastingScene of the model alone (lftools.fields.bake.raycasting_scene);
    hit: (Ns, Nt, Nu, Nv) bool, the baked hit flags (SlabFields.hit). Returns (Ns, Nt, Nu, Nv)
    float32, uv cells, > 0 exactly where `hit`, |value| <= radius_cells.
    """
    from scipy.ndimage import distance_transform_edt

    from lftools.fields.bake import cast

    if factor < 1 or factor % 2 == 0:
        raise ValueError(f"factor must be odd and positive, got {factor}")
    ns, nt, nu, nv = hit.shape
    cell_u = 2 * slab.uv_half[0] / nu
    cell_v = 2 * slab.uv_half[1] / nv
    cell = max(cell_u, cell_v)
    band = band_cells(hit)
    cells = np.argwhere(band)
    f2 = factor * factor
    sub = np.empty((len(cells), f2), bool)
    per = max(1, BATCH_RAYS // f2)
    for c0 in range(0, len(cells), per):
        o, d = _sub_rays(slab, cells[c0:c0 + per], factor)
        sub[c0:c0 + per] = np.isfinite(cast(scene, o, d)["t_hit"]).reshape(-1, f2)
    sub[:, f2 // 2] = hit[tuple(cells.T)]  # the middle sub-ray is the baked ray: keep its flag
    # Scatter per view: views are independent, so loop over those with a band.
    sdf = np.where(hit, radius_cells, -radius_cells).astype(np.float32)
    view = cells[:, 0] * nt + cells[:, 1]
    order = np.argsort(view, kind="stable")
    bounds = np.flatnonzero(np.diff(view[order])) + 1
    margin = int(np.ceil(radius_cells)) + 1
    half = factor // 2
    ref = []  # per view: (s, t, u, v, offset u, offset v in metres) of the samples to refine
    for grp in np.split(order, bounds):
        if grp.size == 0:
            continue
        s, t = cells[grp[0], 0], cells[grp[0], 1]
        cu, cv = cells[grp, 2], cells[grp, 3]
        u0, u1 = max(0, cu.min() - margin), min(nu, cu.max() + margin + 1)
        v0, v1 = max(0, cv.min() - margin), min(nv, cv.max() + margin + 1)
        h = hit[s, t, u0:u1, v0:v1]
        m = np.repeat(np.repeat(h, factor, axis=0), factor, axis=1)
        blk = sub[grp].reshape(-1, factor, factor)
        iu = (cu - u0)[:, None, None] * factor + np.arange(factor)[None, :, None]
        iv = (cv - v0)[:, None, None] * factor + np.arange(factor)[None, None, :]
        m[np.broadcast_to(iu, blk.shape), np.broadcast_to(iv, blk.shape)] = blk
        samp = (cell_u / factor / cell, cell_v / factor / cell)
        d_in = distance_transform_edt(m, sampling=samp)
        d_out = distance_transform_edt(~m, sampling=samp)
        centre = (slice(half, None, factor), slice(half, None, factor))
        sub_half = 0.5 * min(samp)
        val = np.where(h, d_in[centre] - sub_half, -(d_out[centre] - sub_half))
        # The boundary is at least half a sub-cell away from a sample of known state.
        val = np.where(h, np.maximum(val, sub_half), np.minimum(val, -sub_half))
        sdf[s, t, u0:u1, v0:v1] = np.clip(val, -radius_cells, radius_cells)
        if refine_steps > 0:
            # Bisect along the normal of the boundary, the gradient of the distance.
            ci, cj = np.nonzero(np.abs(val) < refine_cells)
            gu, gv = np.gradient(val) if min(val.shape) > 1 else (np.zeros_like(val), np.zeros_like(val))
            nu_m, nv_m = gu[ci, cj] / (cell_u / cell), gv[ci, cj] / (cell_v / cell)  # d(cells)/d(cells), metric
            norm = np.hypot(nu_m, nv_m)
            ok = norm > 1e-6
            ci, cj, nu_m, nv_m, norm = ci[ok], cj[ok], nu_m[ok], nv_m[ok], norm[ok]
            length = (np.abs(val[ci, cj]) + 0.5) * cell  # metres: past the boundary
            step = -np.sign(val[ci, cj]) * length / norm
            ref.append(np.stack([np.full(len(ci), s), np.full(len(ci), t), ci + u0, cj + v0,
                                 step * nu_m, step * nv_m], axis=1))
    if refine_steps > 0 and ref:
        _refine(scene, slab, hit, sdf, np.concatenate(ref), refine_steps, cell, radius_cells)
    return sdf


def _refine(scene, slab: Slab, hit, sdf, rows, steps: int, cell: float, radius_cells: float) -> None:
    """Bisect, for each row (s, t, u, v, du, dv), the segment from sample (u, v) of view
    (s, t) to the uv point du, dv metres away (along the boundary's normal, past it) for the
    hit/miss change, and write the distance to it (cells, signed) into sdf. Rows whose far
    end is not of the other kind keep the value they have."""
    from lftools.fields.bake import cast

    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    s, t, u, v = (rows[:, i].astype(np.int64) for i in range(4))
    off = rows[:, 4:6]
    state = hit[s, t, u, v]
    st = slab.plane_point("st", ss[s], ts[t])
    base = np.stack([us[u], vs[v]], axis=1)

    def probe(lam):
        p = base + lam[:, None] * off
        uv = slab.plane_point("uv", p[:, 0], p[:, 1])
        got = np.empty(len(lam), bool)
        for c0 in range(0, len(lam), BATCH_RAYS):
            d = uv[c0:c0 + BATCH_RAYS] - st[c0:c0 + BATCH_RAYS]
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            got[c0:c0 + BATCH_RAYS] = np.isfinite(cast(scene, st[c0:c0 + BATCH_RAYS], d)["t_hit"])
        return got

    crosses = probe(np.ones(len(rows))) != state
    lo, hi = np.zeros(len(rows)), np.ones(len(rows))
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        same = probe(mid) == state
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    dist = 0.5 * (lo + hi) * np.linalg.norm(off, axis=1) / cell
    dist = np.clip(np.maximum(dist, 1e-3), 0, radius_cells)
    sel = crosses
    sdf[s[sel], t[sel], u[sel], v[sel]] = np.where(state[sel], dist[sel], -dist[sel])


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
