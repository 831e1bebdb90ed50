"""A slab's depth range and its depth codes (docs/design.md §3.4), over a whole slab or fed
chunk by chunk (the streaming bake): what `lftools.fields.bake.quantize_depth` and the
container's writer share. Imports nothing of lftools but the slab geometry.
"""
from __future__ import annotations

import numpy as np

from lftools.fields.slabs import Slab

DEPTH_MIN_STEP_FRACTION = 1e-6
"""Smallest depth step, × the slab's st distance D: a flat model's depths differ only by the
float32 rounding of t_hit (~1e-7 × t), which must not be spread over the whole code range
(it would be noise in the field and cost bits in the quantiser)."""
DEPTH_RANGE_OBLIQUENESS = 1.25
"""Depth codes span the hits of rays with |d_b/d_a| up to this; steeper rays (never chosen
for their slab, only reached by interpolation at its edge) are clipped to that range."""


def depth_reach(slab: Slab, s_index: slice = slice(None), t_index: slice = slice(None)) -> np.ndarray:
    """(ns, nt, Nu, Nv) bool over st rows `s_index` × columns `t_index`: the rays a lookup
    can reach, obliqueness |d_b/d_a| <= DEPTH_RANGE_OBLIQUENESS, i.e. |s - u| and |t - v|
    both within DEPTH_RANGE_OBLIQUENESS × D (separable masks)."""
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    lim = DEPTH_RANGE_OBLIQUENESS * slab.distance
    su = np.abs(ss[s_index, None] - us[None, :]) <= lim  # (ns, Nu)
    tv = np.abs(ts[t_index, None] - vs[None, :]) <= lim  # (nt, Nv)
    return su[:, None, :, None] & tv[None, :, None, :]


class DepthRange:
    """Running min and max of depths in metres, over the reachable hits and over all hits,
    fed chunk by chunk (`add`); `quantizer` then gives the slab's (offset, scale), the
    same as over the whole slab at once."""

    def __init__(self):
        self.rel = [np.inf, -np.inf]
        self.all = [np.inf, -np.inf]

    def add(self, depth_f: np.ndarray, reach: np.ndarray) -> None:
        """depth_f: float32 metres, NaN = MISS; reach: depth_reach of the same rays."""
        fin = np.isfinite(depth_f)
        for acc, vals in ((self.rel, depth_f[reach & fin]), (self.all, depth_f[fin])):
            if vals.size:
                acc[0], acc[1] = min(acc[0], float(vals.min())), max(acc[1], float(vals.max()))

    def quantizer(self, slab: Slab, bits: int) -> tuple[float, float]:
        """(offset lo, scale) in metres: codes 0..2**bits-2 span the reachable hits (all hits
        when none is reachable; 0 when there is no hit)."""
        miss = (1 << bits) - 1
        lo, hi = self.rel if self.rel[0] <= self.rel[1] else self.all
        lo, hi = (lo, hi) if lo <= hi else (0.0, 0.0)
        return lo, max((hi - lo) / (miss - 1), DEPTH_MIN_STEP_FRACTION * slab.distance)


def depth_codes(depth_f: np.ndarray, lo: float, scale: float, bits: int) -> np.ndarray:
    """Depth in metres (NaN = MISS) → codes of `bits` bits (uint8, uint16 above 8): round((d - lo) / scale)
    clipped to 0..2**bits-2; 2**bits - 1 at MISS."""
    miss = (1 << bits) - 1
    dtype = np.uint8 if bits <= 8 else np.uint16
    fin = np.isfinite(depth_f)
    q = np.full(depth_f.shape, miss, dtype)
    q[fin] = np.clip(np.rint((depth_f[fin] - lo) / scale), 0, miss - 1).astype(dtype)
    return q
