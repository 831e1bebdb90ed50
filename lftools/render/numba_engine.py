"""The light field renderer's hot loop in numba: one pass per tile of pixels, no temporaries.

Same algorithm, options and results as the numpy reference `lftools.render.reference` (it is tested
against it pixel by pixel); only the order of work differs: per pixel, objects nearest the
viewer first with early termination, then per light the self-shadow lookup and the other
objects nearest the light first, stopping at the first occluder. Fields stay uint8 (5 bytes
per ray) and are decoded on the fly, so the working set is the container itself.

The kernel does not re-derive the shading: it calls the scalar functions of `lftools.shading`
(spot factor and falloff, cosine, octahedral decode) that the reference runs over its arrays.

Boundaries (issue [edges], docs/edges-study.md §3-§6; the numpy semantics are
`lftools.experiments.edges.EdgeRenderer` with the study's recommended variant): with
``RenderOptions.coverage = "auto"`` a slab that carries baked signed distances
(`SlabFields.boundary`, codes in `bnd`, one dequantisation table per slab in `btab`) decides
its hits by their quadrilinear blend (> 0, and some hit sample has weight); with
``pinhole = "march"`` a 1x1 st slab is ray-marched through its depth image
(`_march_pinhole`) and a ray that misses there is looked up in the model's other pinhole
slabs, best facing first (`_model_lookup`), in the view, self-shadow and occluder lookups
alike. coverage "classic" and pinhole "classic" are the paper's lookups, as before.

What makes it fast (README, "Where a frame's time goes"; the kernel before these changes is
frozen in lftools/experiments/numba_engine_v0.py, and the bench times both in one loop):

- The image is cut into tiles of `TILE_PX` × `TILE_PX` pixels, the unit of culling and of
  parallel work. Per tile, an object is tested at all only when its bounding box reaches
  into the tile's pyramid of pixel rays (`_tile_objects`), and per tile and light, an
  occluder only when its box can meet a segment from the light to one of the tile's lit
  points (`_tile_occluders`); a pixel's walk stops at the first box that lies beyond its
  current hit (both lists are sorted by box distance). All of it is conservative: it skips
  only box tests that would fail, and the per-pixel tests that remain are the old kernel's,
  so the pixels do not change (tests/render/test_numba_engine.py).
- Pixel rays are generated in the kernel (`_pixel_dir`: `Camera.rays`' arithmetic, bit for
  bit), and what is constant over a frame (the camera and the lights in every model frame,
  the boxes' distances and corners) is computed once, in `_frame_setup`.
- The hot helpers are inlined (``inline="always"``; the compiled kernels are cached on disk,
  ``cache=True``), and the arrays they receive are borrowed without their reference count
  (`_borrow`). A lookup blends only the channels its caller reads (`want`: all five for the
  view ray, the diffuse ratio for a ratio model's self-shadow line, none for an occluder),
  and each thread allocates its tiles' scratch arrays once per frame (`_workspace`).
- The calling thread and numba.get_num_threads() - 1 helper threads take tiles one at a
  time (`_main_tiles`, `_helper_tiles`), so tiles of unequal cost do not leave a thread
  idle, and the calling thread never waits for a helper that another process keeps off its
  core. Optionally (off: not measured faster) each thread claims tiles in a band of its own
  (`BANDS`, `_next_tile`) and its lookup scratch lies in cache lines of its own
  (`SCRATCH_COLS`).
- The quadrilinear blend keeps its channel sums in registers (`_uv_blend_ch`), not in the
  scratch array: the same operations in the same order.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np
import numba
from numba import njit
from numba.core import cgutils, types
from numba.extending import intrinsic

from lftools.fields.boundary import dequantize_boundary
from lftools.errors import ContainerError
from lftools.fields.container import Fields, ModelFields
from lftools.fields.packing import pack_rays as _pack  # one slab's rays into the kernel's layout (chan, depth)
from lftools.render.reference import (DC_CONVERGED, FALLBACK_MIN_SCORE, INTERPOLATORS, RenderOptions, check_render_inputs, is_flat, is_pinhole,
                                      view_order)
from lftools.render.result import RenderResult
from lftools.render.shading import light_terms
from lftools.scene.model import SLAB_NAMES, Frame
from lftools.shading import lambert, light_factor, oct_decode

MODES = {name: i for i, name in enumerate(INTERPOLATORS)}
NEAREST, BILINEAR_UV, QUADRILINEAR, DEPTH_CORRECTED = range(4)
# slab parameter columns
(P_CX, P_CY, P_CZ, P_AXIS, P_SIGN, P_DIST, P_UH0, P_UH1, P_SH0, P_SH1, P_NS, P_NT, P_NU, P_NV,
 P_OFF, P_DOFF, P_DSCALE, P_MISS, P_CELL, P_PIN, P_FLAT, P_HX, P_HY, P_HZ, P_BND, P_BOFF, P_MODEL, P_NCOL) = range(28)
"""P_BND: 1 where the slab's hits are decided by its baked signed distance (codes in `bnd` from
P_BOFF, table row `btab[slab]`), 2 where moreover its diffuse channel is a ratio read with the
terminator factor (RenderOptions.terminator 'sqrt': `_lookup`); P_MODEL: the slab's model index
(its box bounds the march)."""
P_SHAPE = (P_NS, P_NT, P_NU, P_NV)
# opts entries (FastRenderer.render) past the shadow biases, depth correction and background (0-9)
O_MARCH, O_STEPS, O_TOL, O_REFINE = range(10, 14)
WANT_NONE, WANT_RATIO, WANT_ALL = range(3)
"""A lookup's `want`: which of out[0..4] it fills: none (hit and depth only: the occluders),
the diffuse ratio out[3] alone (a ratio model's self-shadow line: its cos θ), or all five
(the view ray). The channels a lookup does not fill keep what they held."""
BTAB_LEVELS = 256
"""Columns of the dequantisation tables: codes of up to 8 bits."""

TILE_PX = 16
"""Tile edge in pixels: the unit of culling and of parallel work. Measured on the benchmark
(frames 0, 6, 11, 17, 22, one thread, CPU time relative to 16): 8 px 1.05, 24 px 1.03,
32 px 1.05 (smaller tiles repeat the per-tile culling, larger ones cull less)."""
CULL_PAD = 1e-5
"""Metres added around every box in the tile culling tests: far more than the per-pixel box
test's own 1e-6 pad plus float rounding, so that culling never drops an object that a
pixel's own test would keep."""


SCRATCH_COLS = 10
"""Columns of the per-thread scratch rows (float64) that hold a lookup's outputs: 32 (256
bytes) puts each thread's 10 used columns (8 to 17) in cache lines no other thread writes
(rows of 10 columns, 80 bytes, share a line between neighbouring threads); below 32, the
10 columns from 0. 10: 32 was not measured faster on a loaded machine (README, "Where a
frame's time goes", third round); since the lookups' sums stay in registers, the rows are
written once a lookup."""
BANDS = False
"""True: threads claim tiles in bands of their own (`_next_tile`); False: all take the next
tile from one counter. False: bands were not measured faster on a loaded machine (README,
third round); a quiet-machine comparison may say otherwise."""
_POOL: list = []


def _pool():
    """The helper threads that render tiles beside the calling thread (created on first use)."""
    if not _POOL:
        from concurrent.futures import ThreadPoolExecutor

        _POOL.append(ThreadPoolExecutor(max_workers=max(1, (os.cpu_count() or 2) - 1), thread_name_prefix="lftools-tiles"))
    return _POOL[0]


class FastRenderer:
    """Drop-in for `LightFieldRenderer` (same constructor and `render`).

    EDGE_MODES: it renders every RenderOptions.coverage and .pinhole (make_renderer)."""

    EDGE_MODES = True

    def __init__(self, fields: Fields, object_models: dict, ambient, options: RenderOptions | None = None, *,
                 tile_px: int = TILE_PX):
        self.options = options or RenderOptions()
        check_render_inputs(fields, object_models, self.options)
        self.tile_px = int(tile_px)
        names = sorted(set(object_models.values()))
        self.model_index = {n: i for i, n in enumerate(names)}
        self.object_models = dict(object_models)
        self.ambient = np.asarray(ambient, np.float64)
        params, slab_of = [], np.full((len(names), 6), -1, np.int64)
        kinds = np.zeros(len(names), np.int64)
        boxes = np.zeros((len(names), 6))
        total = sum(sf.slab.rays for name in names for sf in fields.models[name].slabs.values())
        sdf = self.options.coverage == "auto"
        total_b = sum(sf.slab.rays for name in names for sf in fields.models[name].slabs.values()
                      if sdf and sf.has_boundary())
        # One pass over the fields into the arrays the kernel reads (filled by `_pack`, which
        # writes every byte: no zeroing, no per-slab temporaries, no concatenation); from a
        # chunked compressed container (lftools.codec.access), chunk by chunk as frames read
        # them (lftools.render.access).
        self.cache = fields.renderer_cache(total, total_b) if hasattr(fields, "spans") else None
        # Fields read in the kernel's layout (read_fields(packed=True): every slab's arrays are
        # views of the shared arrays of a lftools.fields.container.PackedRays) are used as they
        # are, each slab at its own offset: nothing is copied.
        packed = getattr(fields, "packed", None)
        self.adopted = (self.cache is None and packed is not None
                        and all(packed.holds(name, sname, sf) for name in names for sname, sf in fields.models[name].slabs.items()))
        if self.cache is not None:
            self.chan, self.depth, self.bnd = self.cache.chan, self.cache.depth, self.cache.bnd
        elif self.adopted:
            self.chan, self.depth, self.bnd = packed.chan, packed.depth, packed.bnd
        else:
            self.chan = np.empty((total, 5), np.uint8)
            self.depth = np.empty(total, np.uint16)
            self.bnd = np.empty(total_b, np.uint8)  # boundary codes of the slabs that use them (P_BND)
        tables = []
        off = boff = 0
        for mi, name in enumerate(names):
            mf = fields.models[name]
            kinds[mi] = 1 if mf.diffuse_kind == "normal" else 0
            boxes[mi, :3], boxes[mi, 3:] = mf.bounds_min, mf.bounds_max
            for sname, sf in mf.slabs.items():
                s = sf.slab
                if self.adopted:
                    off, pboff = packed.offsets[name, sname]
                    boff = max(pboff, 0)
                ns, nt, nu, nv = s.shape
                cell = max(2 * s.uv_half[0] / nu, 2 * s.uv_half[1] / nv)
                slab_of[mi, SLAB_NAMES.index(sname)] = len(params)
                use_b = sdf and sf.has_boundary()
                # P_FLAT is read for 'normal' models only (a ratio model's self-shadow always
                # looks up): the scan over every depth code is skipped for the others (most rays).
                flat = kinds[mi] == 1 and is_flat(sf, cell, self.options)
                bnd_flag = (2.0 if kinds[mi] == 0 and self.options.terminator == "sqrt" else 1.0) if use_b else 0.0
                params.append([*s.center, s.axis, s.sign, s.distance, *s.uv_half, *s.st_half, ns, nt, nu, nv, off,
                               sf.depth_offset, sf.depth_scale, sf.depth_miss, cell, float(is_pinhole(sf, cell, self.options)),
                               float(flat), *s.half, bnd_flag, boff, mi])
                tables.append(_boundary_table(sf) if use_b else np.zeros(BTAB_LEVELS))
                if self.cache is not None:
                    self.cache.add_slab(name, sname, len(params) - 1, off, s.shape, boff if use_b else -1)
                elif not self.adopted:
                    _pack(np.ascontiguousarray(sf.ambient).reshape(-1, 3), np.ascontiguousarray(sf.diffuse).reshape(s.rays, -1),
                          np.ascontiguousarray(sf.depth).reshape(-1), self.chan[off:off + s.rays], self.depth[off:off + s.rays])
                if use_b:
                    if self.cache is None:
                        bad = _pack_boundary(np.ascontiguousarray(sf.boundary).reshape(-1), self.depth[off:off + s.rays],
                                             sf.depth_miss, 1 << (sf.boundary_bits - 1), self.bnd[boff:boff + s.rays])
                        if bad:
                            raise ContainerError(f"models/{name}/slabs/{sname}/boundary: {bad} of {s.rays} codes disagree "
                                                 f"with the depth's hit flags (codes >= {1 << (sf.boundary_bits - 1)} must be the hits)")
                    boff += s.rays
                off += s.rays
        if self.cache is not None:
            self.cache.finish()
        self.params = np.asarray(params, np.float64)
        self.btab = np.stack(tables)
        self.slab_of = slab_of
        self.kinds = kinds
        self.boxes = boxes
        self.mode = MODES[self.options.interp]

    def replace_model(self, mf: ModelFields) -> bool:
        """Put `mf` in place of the same-named model's fields, without rebuilding the other
        models' arrays (a sweep over one model's decoded fields).

        The slab parameters and arrays come from a renderer built on `mf` alone, so every
        per-slab flag is derived by the constructor's own code, then copied into this
        renderer's rows and offsets. Possible only when `mf` has the same slabs with the same
        shapes as the model it replaces; returns False (nothing changed) otherwise, and the
        caller builds a renderer. tests/experiments/test_bench.py checks that a renderer
        after the swap renders what a freshly built one does."""
        mi = self.model_index.get(mf.name)
        if mi is None or self.cache is not None:
            return False
        if self.adopted:  # the arrays are the fields' own: written here only as copies
            self.chan, self.depth, self.bnd, self.adopted = self.chan.copy(), self.depth.copy(), self.bnd.copy(), False
        small = FastRenderer(Fields(models={mf.name: mf}), {"_": mf.name}, self.ambient, self.options)
        if small.params.shape[1] != self.params.shape[1] or \
                set(np.flatnonzero(small.slab_of[0] >= 0)) != set(np.flatnonzero(self.slab_of[mi] >= 0)):
            return False
        same_cols = list(P_SHAPE) + [P_BND]  # the boundary codes' room in `bnd` too
        pairs = []
        for k in np.flatnonzero(small.slab_of[0] >= 0):
            src, dst = int(small.slab_of[0, k]), int(self.slab_of[mi, k])
            if not np.array_equal(small.params[src, same_cols], self.params[dst, same_cols]):
                return False
            pairs.append((src, dst))
        for src, dst in pairs:
            s_off, d_off = int(small.params[src, P_OFF]), int(self.params[dst, P_OFF])
            n = int(np.prod(small.params[src, list(P_SHAPE)]))
            self.chan[d_off:d_off + n] = small.chan[s_off:s_off + n]
            self.depth[d_off:d_off + n] = small.depth[s_off:s_off + n]
            row = small.params[src].copy()
            row[P_OFF], row[P_BOFF], row[P_MODEL] = d_off, self.params[dst, P_BOFF], mi
            if row[P_BND] > 0:
                sb, db = int(small.params[src, P_BOFF]), int(row[P_BOFF])
                self.bnd[db:db + n] = small.bnd[sb:sb + n]
                self.btab[dst] = small.btab[src]
            self.params[dst] = row
        return True

    @staticmethod
    def kernels_compiled() -> int:
        """Kernel signatures this process compiled instead of loading them from numba's
        on-disk cache (``cache=True``): nonzero after a first frame on a cold cache."""
        return sum(sum(k.stats.cache_misses.values()) for k in (_main_tiles, _helper_tiles, _frame_setup, _pack, _pack_boundary))

    def render(self, frame: Frame) -> RenderResult:
        t0 = time.perf_counter()
        if self.cache is not None:
            self.cache.prepare(self, frame)
        cam = frame.camera
        w, h = (int(x) for x in cam.resolution)
        forward, right, up, half_w, half_h = cam.basis()
        view = np.array([*forward, *right, *up, half_w, half_h], np.float64)
        origin = np.asarray(cam.position, np.float64).copy()
        objs = frame.objects
        nobj = len(objs)
        om = np.array([self.model_index[ob.model] for ob in objs], np.int64)
        rot = np.stack([ob.pose.rotation for ob in objs]).astype(np.float64)
        tra = np.stack([ob.pose.translation for ob in objs]).astype(np.float64)
        boxes = {n: (self.boxes[i, :3], self.boxes[i, 3:]) for n, i in self.model_index.items()}
        order = view_order(objs, boxes, cam.position).astype(np.int64)
        lights = frame.lights
        nl = len(lights)
        lp = np.zeros((nl, 16))
        light_order = np.zeros((nl, nobj), np.int64)
        for li, l in enumerate(lights):
            spot, ci, co, inverse_square = light_terms(l)
            lp[li] = [*l.position, *l.color, *l.direction, float(l.on), float(spot), ci, co, float(inverse_square), 0.0, 0.0]
            # Nearest the light first only finds a blocker sooner: blocked or not does not
            # depend on the order.
            light_order[li] = view_order(objs, boxes, l.position)
        opt = self.options
        opts = np.array([opt.shadow_bias_steps, opt.shadow_bias_cells, opt.shadow_slope_max, opt.occluder_bias_cells,
                         opt.consistency_cells, float(opt.dc_iterations), 1.0 if opt.dc_coverage == "agreement" else 0.0,
                         *opt.background, float(opt.pinhole == "march"), float(opt.march_steps), opt.march_tol_cells,
                         float(opt.march_refine)])
        n = w * h
        tile = self.tile_px
        ntx = -(-w // tile)
        ntiles = ntx * -(-h // tile)
        helpers = max(0, numba.get_num_threads() - 1)
        frame_arrays = _frame_setup(origin, view, om, rot, tra, lp, self.boxes)
        scene = (ntx, tile, origin, view, w, h, om, rot, tra, order, lp, light_order, self.params, self.chan, self.depth,
                 self.bnd, self.btab, self.slab_of, self.kinds, self.boxes, self.ambient, self.mode, opts, *frame_arrays,
                 np.zeros((helpers + 1, SCRATCH_COLS)))
        # Every tile writes all of its pixels (`_render_tile`): no output needs clearing. The
        # helpers render into buffers of their own (index k - 1 for helper k).
        rgb, obj_id, tout = np.empty((n, 3), np.float32), np.empty(n, np.int16), np.empty(n)
        shadow, cast = np.empty((nl, n), np.bool_), np.empty((nl, n), np.bool_)
        h_rgb, h_id, h_t = np.empty((helpers, n, 3), np.float32), np.empty((helpers, n), np.int16), np.empty((helpers, n))
        h_shadow, h_cast = np.empty((helpers, nl, n), np.bool_), np.empty((helpers, nl, n), np.bool_)
        nxt, done = np.zeros(ntiles if BANDS and ntiles > 1 else 1, np.int64), np.zeros(ntiles, np.int64)
        # This thread and the helpers take tiles (`_next_tile`) until none is left; then
        # this thread copies the helpers' finished tiles and renders again, itself, any tile
        # a helper has not finished. It never waits for a helper: on a loaded machine a
        # helper that gets no core in time costs nothing (numba's prange, which waits for
        # every worker thread it wakes, measured slower with two threads than with one).
        # A late helper writes only into its own buffers, which nothing reads any more.
        for k in range(1, helpers + 1):
            _pool().submit(_helper_tiles, nxt, done, k, scene, h_rgb[k - 1], h_id[k - 1], h_shadow[k - 1], h_cast[k - 1],
                           h_t[k - 1])
        _main_tiles(nxt, done, scene, rgb, obj_id, shadow, cast, tout, h_rgb, h_id, h_shadow, h_cast, h_t)
        dt = time.perf_counter() - t0
        return RenderResult(rgb=rgb.reshape(h, w, 3), object_id=obj_id.reshape(h, w), shadow=shadow.reshape(nl, h, w),
                            seconds=dt, extra={"t": tout.reshape(h, w), "cast_shadow": cast.reshape(nl, h, w)})


def _boundary_table(sf) -> np.ndarray:
    """(BTAB_LEVELS,) float64: the signed distance (uv cells) of each boundary code of slab
    fields sf (`dequantize_boundary`'s float32 values; codes past 2**bits unused, 0)."""
    out = np.zeros(BTAB_LEVELS)
    levels = 1 << sf.boundary_bits
    out[:levels] = dequantize_boundary(np.arange(levels), bits=sf.boundary_bits, radius_cells=sf.boundary_radius_cells)
    return out


# ---------------------------------------------------------------------------------------
# Kernels: the renderer's arrays


@njit(cache=True)
def _pack_boundary(codes, depth, miss, mid, out):
    """One slab's boundary codes (R,) uint8 into out (R,); returns how many break the
    contract's invariant (code >= mid exactly where depth (R,) != miss), which the lookups'
    shortcut relies on (`_uv_distance`)."""
    bad = 0
    for r in range(codes.shape[0]):
        out[r] = codes[r]
        if (codes[r] >= mid) != (depth[r] != miss):
            bad += 1
    return bad


# ---------------------------------------------------------------------------------------
# Kernels: lookups


@njit(cache=True, inline="always")
def _corner(g, n, nearest):
    """(i0, i1, w1) along one axis: clamped indices and the weight of i1."""
    if nearest:
        i = min(max(int(np.rint(g)), 0), n - 1)  # half to even, as np.rint in the reference
        return i, i, 0.0
    f0 = math.floor(g)
    f = g - f0
    i0 = int(f0)
    a, b = min(max(i0, 0), n - 1), min(max(i0 + 1, 0), n - 1)
    return a, b, (0.0 if a == b else f)


@njit(cache=True, inline="always")
def _choose(slab_of_m, params, dx, dy, dz):
    """The most head-on baked slab for direction (dx, dy, dz), or -1."""
    nrm = math.sqrt(dx * dx + dy * dy + dz * dz)
    best, best_k = 1e-9, -1
    for k in range(6):
        si = slab_of_m[k]
        if si < 0:
            continue
        a = int(params[si, P_AXIS])
        comp = dx if a == 0 else (dy if a == 1 else dz)
        sc = -params[si, P_SIGN] * comp / nrm
        if sc > best:
            best, best_k = sc, si
    return best_k


@njit(cache=True, inline="always")
def _channels(want):
    """The range [c0, c1) of out's channels that a lookup with `want` (WANT_*) fills."""
    if want == WANT_ALL:
        return 0, 5
    if want == WANT_RATIO:
        return 3, 4
    return 0, 0


@njit(cache=True, inline="always")
def _uv_blend(p, chan, depth, si, ist, gu, gv, nearest, want, out):
    """Coverage-aware blend of the (1 or 4) uv samples around (gu, gv) in st sample ist.
    out[c0..c1) = channels (`_channels(want)`); returns (hit, depth, coverage, part): part is whether a
    sample of positive weight misses (only then can the baked distances decide otherwise
    than "coverage > 0": see `_uv_distance`). `_uv_blend_ch`, its channels written to out."""
    h, dep, cov, part, a0, a1, a2, a3, a4 = _uv_blend_ch(p, chan, depth, si, ist, gu, gv, nearest, want)
    _put_channels(out, want, a0, a1, a2, a3, a4)
    return h, dep, cov, part


@njit(cache=True, inline="always")
def _put_channels(out, want, a0, a1, a2, a3, a4):
    """out[c0..c1) = the channels `_channels(want)` names, from a0 … a4."""
    if want == WANT_ALL:
        out[0], out[1], out[2], out[3], out[4] = a0, a1, a2, a3, a4
    elif want == WANT_RATIO:
        out[3] = a3


@njit(cache=True, inline="always")
def _uv_blend_ch(p, chan, depth, si, ist, gu, gv, nearest, want):
    """The blend `_uv_blend` writes, with the channels returned as scalars:
    (hit, depth, coverage, part, a0, a1, a2, a3, a4), the channels `_channels(want)` names
    blended, the others 0. The sums stay in registers (stores to a scratch array may alias
    the fields' loads, so the compiler would keep every partial sum in memory)."""
    nu, nv = int(p[si, P_NU]), int(p[si, P_NV])
    inside = gu >= -0.5 and gu <= nu - 0.5 and gv >= -0.5 and gv <= nv - 0.5
    u0, u1, fu = _corner(gu, nu, nearest)
    v0, v1, fv = _corner(gv, nv, nearest)
    base = int(p[si, P_OFF]) + ist * nu * nv
    miss = int(p[si, P_MISS])
    doff, dsc = p[si, P_DOFF], p[si, P_DSCALE]
    cov = 0.0
    dsum = 0.0
    part = False
    a0 = a1 = a2 = a3 = a4 = 0.0
    if not inside:
        return False, 0.0, 0.0, False, a0, a1, a2, a3, a4
    for k in range(4):
        iu = u0 if k < 2 else u1
        iv = v0 if (k % 2) == 0 else v1
        w = (1.0 - fu if k < 2 else fu) * (1.0 - fv if (k % 2) == 0 else fv)
        if nearest and k > 0:
            break
        idx = base + iu * nv + iv
        q = depth[idx]
        if q == miss and w > 0.0:
            part = True
        if q == miss or w == 0.0:
            continue
        cov += w
        dsum += w * (doff + dsc * q)
        if want == WANT_ALL:
            a0 += w * chan[idx, 0]
            a1 += w * chan[idx, 1]
            a2 += w * chan[idx, 2]
            a3 += w * chan[idx, 3]
            a4 += w * chan[idx, 4]
        elif want == WANT_RATIO:
            a3 += w * chan[idx, 3]
    if cov > 0:
        dsum /= cov
        if want == WANT_ALL:
            a0 /= cov
            a1 /= cov
            a2 /= cov
            a3 /= cov
            a4 /= cov
        elif want == WANT_RATIO:
            a3 /= cov
    return cov >= 0.5 - 1e-9, dsum, cov, part, a0, a1, a2, a3, a4


@njit(cache=True, inline="always")
def _uv_distance(p, bnd, btab, si, ist, gu, gv, nearest):
    """The bilinear blend (`_uv_blend`'s corners and weights) of the baked signed distances of
    the uv samples around (gu, gv) in st sample ist, hit or miss: uv cells, > 0 inside.

    A slab with boundary codes (P_BND) hits where the quadrilinear blend of these is > 0 and
    some hit sample has weight (EdgeRenderer's sdf lookup). Codes >= 2**(bits-1) are exactly
    the hit samples (the contract's invariant, checked by `_pack_boundary`) and their
    distances are > 0, so where every sample of positive weight hits the blend is > 0 and
    where none does the coverage is 0: only a lookup that straddles the silhouette reads
    the codes. (gu, gv) must be on the grid (`_uv_blend`'s inside). Returns (the blend, the
    same over the hit samples alone: their distances are the positive ones)."""
    nu, nv = int(p[si, P_NU]), int(p[si, P_NV])
    u0, u1, fu = _corner(gu, nu, nearest)
    v0, v1, fv = _corner(gv, nv, nearest)
    base = int(p[si, P_BOFF]) + ist * nu * nv
    dist = 0.0
    inside = 0.0
    for k in range(1 if nearest else 4):
        iu = u0 if k < 2 else u1
        iv = v0 if (k % 2) == 0 else v1
        w = (1.0 - fu if k < 2 else fu) * (1.0 - fv if (k % 2) == 0 else fv)
        x = btab[si, bnd[base + iu * nv + iv]]
        dist += w * x
        if x > 0:
            inside += w * x
    return dist, inside


@njit(cache=True, inline="always")
def _lookup(p, chan, depth, bnd, btab, boxes, si, ox, oy, oz, dx, dy, dz, mode, want, opts, out, tmp):
    """Interpolate slab si along the line o + λ d (model frame, d unit).
    Returns (hit, t) with t the ray parameter of the surface point; the channels that `want`
    names (WANT_*) in out as raw codes (0-255; the caller scales them). A pinhole slab is ray-marched
    (`_march_pinhole`, pinhole 'march') or depth-corrected ('classic'); elsewhere the hit is
    the blended signed distance > 0 with some coverage where the slab has boundary codes
    (P_BND), else coverage >= 1/2, and mode 'depth-corrected' corrects the values of that hit
    (the reference's `lookup`). Where P_BND is 2 and the lookup straddles the silhouette, the
    ratio out[3] is scaled by the terminator factor sqrt(x / x̄) (the reference's
    `terminator_factor`, which it applies to the light's lines: a view lookup's ratio is not
    read)."""
    pinhole = p[si, P_PIN] > 0
    if pinhole and opts[O_MARCH] > 0:
        return _march_pinhole(p, chan, depth, bnd, btab, boxes, si, (ox, oy, oz), (dx, dy, dz), want, opts, out)
    a = int(p[si, P_AXIS])
    sign = p[si, P_SIGN]
    cen = (p[si, P_CX], p[si, P_CY], p[si, P_CZ])
    b0 = 1 if a == 0 else 0
    b1 = 1 if a == 2 else 2
    o3 = (ox, oy, oz)
    d3 = (dx, dy, dz)
    da = d3[a]
    lam = (cen[a] - o3[a]) / da
    lst = (cen[a] + sign * p[si, P_DIST] - o3[a]) / da
    u = o3[b0] + lam * d3[b0] - cen[b0]
    v = o3[b1] + lam * d3[b1] - cen[b1]
    s = o3[b0] + lst * d3[b0] - cen[b0]
    t = o3[b1] + lst * d3[b1] - cen[b1]
    ns, nt, nu, nv = int(p[si, P_NS]), int(p[si, P_NT]), int(p[si, P_NU]), int(p[si, P_NV])
    uh0, uh1, sh0, sh1 = p[si, P_UH0], p[si, P_UH1], p[si, P_SH0], p[si, P_SH1]
    gu = (u + uh0) / (2 * uh0) * nu - 0.5
    gv = (v + uh1) / (2 * uh1) * nv - 0.5
    gs = (s + sh0) / (2 * sh0) * ns - 0.5
    gt = (t + sh1) / (2 * sh1) * nt - 0.5
    st_nearest = mode == NEAREST or mode == BILINEAR_UV
    s0, s1, fs = _corner(gs, ns, st_nearest)
    t0, t1, ft = _corner(gt, nt, st_nearest)
    nearest_uv = mode == NEAREST
    sdf_hit = p[si, P_BND] > 0 and not pinhole
    dc = pinhole or mode == DEPTH_CORRECTED
    # quadrilinear (or fewer) blend: coverage over all corners at once (the channel sums in
    # registers, `_uv_blend_ch`; then written to the channels of out that `want` names)
    cov = 0.0
    dsum = 0.0
    part = False
    b0_ = b1_ = b2_ = b3_ = b4_ = 0.0
    ist4 = (s0 * nt + t0, s0 * nt + t1, s1 * nt + t0, s1 * nt + t1)
    wst4 = ((1 - fs) * (1 - ft), (1 - fs) * ft, fs * (1 - ft), fs * ft)
    nk = 1 if st_nearest else 4
    for k in range(nk):
        wk = 1.0 if st_nearest else wst4[k]
        if wk == 0.0:
            continue
        h, dk, ck, pk, x0, x1, x2, x3, x4 = _uv_blend_ch(p, chan, depth, si, ist4[k], gu, gv, nearest_uv, want)
        part = part or pk
        if ck <= 0:
            continue
        cov += wk * ck
        dsum += wk * ck * dk
        if want == WANT_ALL:
            b0_ += wk * ck * x0
            b1_ += wk * ck * x1
            b2_ += wk * ck * x2
            b3_ += wk * ck * x3
            b4_ += wk * ck * x4
        elif want == WANT_RATIO:
            b3_ += wk * ck * x3
    if cov > 0:
        dsum /= cov
        if want == WANT_ALL:
            b0_ /= cov
            b1_ /= cov
            b2_ /= cov
            b3_ /= cov
            b4_ /= cov
        elif want == WANT_RATIO:
            b3_ /= cov
    _put_channels(out, want, b0_, b1_, b2_, b3_, b4_)
    factor = 1.0
    if not sdf_hit:
        hit = cov >= 0.5 - 1e-9
    elif cov > 0 and part:  # straddles the silhouette: the blended distance decides
        sdf = 0.0
        xin = 0.0
        for k in range(nk):
            wk = 1.0 if st_nearest else wst4[k]
            if wk != 0.0:
                dk_, xk_ = _uv_distance(p, bnd, btab, si, ist4[k], gu, gv, nearest_uv)
                sdf += wk * dk_
                xin += wk * xk_
        hit = sdf > 0
        if hit and want and p[si, P_BND] > 1:
            factor = math.sqrt(sdf / (xin / cov))
    else:
        hit = cov > 0
    if not dc:
        out[3] *= factor
        return hit, lam + dsum
    hit, t = _depth_corrected(p, chan, depth, si, o3, d3, lam, ist4, wst4, dsum, cov, hit, pinhole, want, opts, out, tmp)
    out[3] *= factor
    return hit, t


@njit(cache=True, inline="always")
def _model_lookup(p, chan, depth, bnd, btab, boxes, slab_of_m, si, ox, oy, oz, dx, dy, dz, mode, want, opts, out, tmp):
    """`_lookup` of a model's line in slab si (`_choose`'s for d); with pinhole 'march', a line
    that misses in a pinhole slab is looked up in the model's other pinhole slabs that face
    it by more than FALLBACK_MIN_SCORE, best facing first (equal scores: the slab stored
    first), until one hits: the surface the chosen pinhole never sees (docs/edges-study.md §3).
    Returns (hit, t, the slab that hit, or si)."""
    hit, t = _lookup(p, chan, depth, bnd, btab, boxes, si, ox, oy, oz, dx, dy, dz, mode, want, opts, out, tmp)
    if hit or opts[O_MARCH] <= 0 or p[si, P_PIN] <= 0:
        return hit, t, si
    return _fallback(p, chan, depth, bnd, btab, boxes, slab_of_m, si, ox, oy, oz, dx, dy, dz, mode, want, opts, out, tmp)


@njit(cache=True)
def _fallback(p, chan, depth, bnd, btab, boxes, slab_of_m, si, ox, oy, oz, dx, dy, dz, mode, want, opts, out, tmp):
    """`_model_lookup`'s fallback (out of line: rare, and the kernel stays smaller)."""
    nrm = math.sqrt(dx * dx + dy * dy + dz * dz)
    t = np.inf
    tried = 0  # bit k: slab_of_m[k] looked up
    while True:
        best_k, best = -1, 0.0
        for k in range(6):
            sk = slab_of_m[k]
            if sk < 0 or sk == si or (tried >> k) & 1 or p[sk, P_PIN] <= 0:
                continue
            a = int(p[sk, P_AXIS])
            comp = dx if a == 0 else (dy if a == 1 else dz)
            sc = -p[sk, P_SIGN] * comp / nrm
            if sc > FALLBACK_MIN_SCORE and (best_k < 0 or sc > best or (sc == best and sk < slab_of_m[best_k])):
                best_k, best = k, sc
        if best_k < 0:
            return False, t, si
        tried |= 1 << best_k
        sk = slab_of_m[best_k]
        hit, t2 = _lookup(p, chan, depth, bnd, btab, boxes, sk, ox, oy, oz, dx, dy, dz, mode, want, opts, out, tmp)
        if hit:
            return True, t2, sk


@njit(cache=True, inline="always")
def _march_probe(p, chan, depth, bnd, btab, si, o3, d3, sp, lam, want, out):
    """The point P = o + lam d seen from a pinhole slab's st point sp: (behind, err) with err
    the distance of the surface the pinhole sees through P minus |P - sp| (inf where it sees
    none; behind: it sees one and err <= 0); the channels `want` names there in out. The arithmetic
    of `lftools.experiments.edges.pinhole_march`'s probe, in its order."""
    a = int(p[si, P_AXIS])
    b0 = 1 if a == 0 else 0
    b1 = 1 if a == 2 else 2
    cen = (p[si, P_CX], p[si, P_CY], p[si, P_CZ])
    uh0, uh1 = p[si, P_UH0], p[si, P_UH1]
    kx = o3[0] + lam * d3[0] - sp[0]
    ky = o3[1] + lam * d3[1] - sp[1]
    kz = o3[2] + lam * d3[2] - sp[2]
    length = math.sqrt(kx * kx + ky * ky + kz * kz)
    k3 = (kx / length, ky / length, kz / length)
    lam_k = (cen[a] - sp[a]) / k3[a]
    gu = (sp[b0] + lam_k * k3[b0] - cen[b0] + uh0) / (2 * uh0) * int(p[si, P_NU]) - 0.5
    gv = (sp[b1] + lam_k * k3[b1] - cen[b1] + uh1) / (2 * uh1) * int(p[si, P_NV]) - 0.5
    h, dep, cov, part = _uv_blend(p, chan, depth, si, 0, gu, gv, False, want, out)
    if p[si, P_BND] > 0:
        h = cov > 0 and (not part or _uv_distance(p, bnd, btab, si, 0, gu, gv, False)[0] > 0)
    if not h:
        return False, np.inf
    err = lam_k + dep - length
    return err <= 0, err


@njit(cache=True)
def _march_pinhole(p, chan, depth, bnd, btab, boxes, si, o3, d3, want, opts, out):
    """Ray-march the line o + λ d through pinhole slab si's one depth image (reprojection by
    depth; `lftools.experiments.edges.pinhole_march`): march_steps + 1 points evenly over its
    part inside the model's box, the first that lies behind the surface the pinhole sees is
    refined by march_refine bisections, and the line hits where the surface there agrees with
    the point (march_tol_cells uv cells + 2 depth steps). Returns (hit, t); channels in out."""
    tmin, tmax = _box(boxes, int(p[si, P_MODEL]), o3, d3, 1e-6)
    t0 = max(tmin, 0.0)
    if not tmax >= t0:
        return False, np.inf
    a = int(p[si, P_AXIS])
    b0 = 1 if a == 0 else 0
    b1 = 1 if a == 2 else 2
    sh0, sh1 = p[si, P_SH0], p[si, P_SH1]
    # the st sample: `Slab.plane_point("st", ...)` of the slab's one st sample
    sa = p[si, P_CX + a] + p[si, P_SIGN] * p[si, P_DIST]
    sb0 = p[si, P_CX + b0] + (-sh0 + 0.5 * (2 * sh0 / p[si, P_NS]))
    sb1 = p[si, P_CX + b1] + (-sh1 + 0.5 * (2 * sh1 / p[si, P_NT]))
    sp = (sa if a == 0 else sb0, sa if a == 1 else (sb0 if a == 0 else sb1), sa if a == 2 else sb1)
    steps = int(opts[O_STEPS])
    lo = hi = t0
    found = False
    for j in range(steps + 1):
        lam = t0 + (tmax - t0) * (j / steps)
        if _march_probe(p, chan, depth, bnd, btab, si, o3, d3, sp, lam, WANT_NONE, out)[0]:
            found = True
            hi = lam
            break
        lo = lam
    if not found:
        return False, np.inf
    for _ in range(int(opts[O_REFINE])):
        mid = 0.5 * (lo + hi)
        if _march_probe(p, chan, depth, bnd, btab, si, o3, d3, sp, mid, WANT_NONE, out)[0]:
            hi = mid
        else:
            lo = mid
    b, err = _march_probe(p, chan, depth, bnd, btab, si, o3, d3, sp, hi, want, out)
    tol = opts[O_TOL] * p[si, P_CELL] + 2 * p[si, P_DSCALE]
    return b and abs(err) <= tol, hi


@njit(cache=True)
def _dc_eval(p, chan, depth, si, o3, d3, lam, z, ist4, wst4, want, cols, hk, err):
    """For the 4 st neighbours: hit, error of their depth against P's, channels (cols[k])."""
    a = int(p[si, P_AXIS])
    b0 = 1 if a == 0 else 0
    b1 = 1 if a == 2 else 2
    cen = (p[si, P_CX], p[si, P_CY], p[si, P_CZ])
    ns, nt, nu, nv = int(p[si, P_NS]), int(p[si, P_NT]), int(p[si, P_NU]), int(p[si, P_NV])
    uh0, uh1, sh0, sh1 = p[si, P_UH0], p[si, P_UH1], p[si, P_SH0], p[si, P_SH1]
    px = o3[0] + (lam + z) * d3[0]
    py = o3[1] + (lam + z) * d3[1]
    pz = o3[2] + (lam + z) * d3[2]
    pp = (px, py, pz)
    for k in range(4):
        hk[k] = False
        err[k] = 0.0
        if wst4[k] == 0.0:
            continue  # the reference ignores zero-weight neighbours in every decision
        ist = ist4[k]
        i_s, i_t = ist // nt, ist % nt
        spa = cen[a] + p[si, P_SIGN] * p[si, P_DIST]
        spb0 = cen[b0] - sh0 + (i_s + 0.5) * (2 * sh0 / ns)
        spb1 = cen[b1] - sh1 + (i_t + 0.5) * (2 * sh1 / nt)
        ra, rb0, rb1 = pp[a] - spa, pp[b0] - spb0, pp[b1] - spb1
        length = math.sqrt(ra * ra + rb0 * rb0 + rb1 * rb1)
        lam_k = (cen[a] - spa) / (ra / length)
        uk = spb0 + lam_k * rb0 / length - cen[b0]
        vk = spb1 + lam_k * rb1 / length - cen[b1]
        gu = (uk + uh0) / (2 * uh0) * nu - 0.5
        gv = (vk + uh1) / (2 * uh1) * nv - 0.5
        h, dk, _, _ = _uv_blend(p, chan, depth, si, ist, gu, gv, False, want, cols[k])
        hk[k] = h
        err[k] = dk - (length - lam_k) if h else 0.0


@njit(cache=True)
def _dc_residual(wst4, hk, err, tol):
    any_agree = False
    for k in range(4):
        if hk[k] and abs(err[k]) <= tol:
            any_agree = True
    num = 0.0
    den = 0.0
    for k in range(4):
        use = (hk[k] and abs(err[k]) <= tol) if any_agree else hk[k]
        if use:
            num += wst4[k] * err[k]
            den += wst4[k]
    if den > 0:
        return num / den, True
    return 0.0, False


@njit(cache=True)
def _slab_box_entry(p, si, o3, d3):
    """Ray parameter (>= 0) where o + t d enters the model box of slab si, inf if it misses."""
    t_in, t_out = -np.inf, np.inf
    for k in range(3):
        lo = p[si, P_CX + k] - p[si, P_HX + k]
        hi = p[si, P_CX + k] + p[si, P_HX + k]
        if d3[k] == 0.0:
            if o3[k] < lo or o3[k] > hi:
                return np.inf
            continue
        t1, t2 = (lo - o3[k]) / d3[k], (hi - o3[k]) / d3[k]
        t_in = max(t_in, min(t1, t2))
        t_out = min(t_out, max(t1, t2))
    t_in = max(t_in, 0.0)
    return t_in if t_out >= t_in else np.inf


@njit(cache=True)
def _depth_corrected(p, chan, depth, si, o3, d3, lam, ist4, wst4, z0, cov0, hit0, pinhole, want, opts, out, tmp):
    """Depth correction (the reference's `_depth_corrected`) from the plain lookup's depth z0,
    coverage cov0 and hit decision hit0 (dc_coverage 'quadrilinear' keeps hit0; pinholes and
    'agreement' decide by the agreeing st weight). Returns (hit, t); channels in out."""
    c0, c1 = _channels(want)
    tol = opts[4] * p[si, P_CELL] + 2 * p[si, P_DSCALE]
    started = cov0 > 0
    if pinhole and not started:
        # as the reference: a ray whose own uv crossing reads MISS starts where it enters the box
        t_in = _slab_box_entry(p, si, o3, d3)
        if t_in < np.inf:
            z0 = t_in - lam
            started = True
    cols = np.empty((4, 5))
    hk = np.zeros(4, np.bool_)
    err = np.zeros(4)
    z_prev = z0 if started else 0.0
    _dc_eval(p, chan, depth, si, o3, d3, lam, z_prev, ist4, wst4, WANT_NONE, cols, hk, err)
    f_prev, ok = _dc_residual(wst4, hk, err, tol)
    z = z_prev + f_prev
    for _ in range(int(opts[5])):
        _dc_eval(p, chan, depth, si, o3, d3, lam, z, ist4, wst4, WANT_NONE, cols, hk, err)
        f, ok = _dc_residual(wst4, hk, err, tol)
        if abs(f) <= DC_CONVERGED * tol:
            break
        den = f - f_prev
        step = -f * (z - z_prev) / den if abs(den) > 1e-12 else f
        step = min(max(step, -4 * tol), 4 * tol)
        z_prev, f_prev = z, f
        if ok:
            z = z + step
    _dc_eval(p, chan, depth, si, o3, d3, lam, z, ist4, wst4, want, cols, hk, err)
    cov = 0.0
    zc = 0.0
    for c in range(c0, c1):
        tmp[c] = 0.0
    for k in range(4):
        if hk[k] and abs(err[k]) <= tol:
            cov += wst4[k]
            zc += wst4[k] * err[k]
            for c in range(c0, c1):
                tmp[c] += wst4[k] * cols[k, c]
    if cov > 0:
        z = z + zc / cov
        for c in range(c0, c1):
            tmp[c] /= cov
    agreement = pinhole or opts[6] > 0
    if not agreement:
        hit = hit0
        if hit and cov <= 0:
            return True, lam + z0  # out already holds the quadrilinear channels
        if hit:
            for c in range(c0, c1):
                out[c] = tmp[c]
        return hit, lam + z
    for c in range(c0, c1):
        out[c] = tmp[c]
    return started and cov >= 0.5 - 1e-9, lam + z


# ---------------------------------------------------------------------------------------
# Kernels: frame geometry and culling


@intrinsic
def _borrow(typingctx, arr):
    """The same array (data, shape, strides) without its reference count: numba increfs and
    decrefs an array's counter atomically whenever it passes the array to a helper (measured
    with perf: a fifth of a frame's time on one thread, and threads share the counters' cache
    lines). Only for arrays that outlive the view: the renderer's and the frame's arrays,
    which `FastRenderer.render` holds for the whole call."""
    def codegen(context, builder, sig, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        dst = context.make_array(arr)(context, builder)
        context.populate_array(dst, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize,
                               meminfo=None, parent=None)
        return dst._getvalue()

    return arr(arr), codegen


@intrinsic
def _fetch_add(typingctx, counter, index, value):
    """Atomically add value to counter[index] (int64, 1-D) and return the old value;
    sequentially consistent, so that what a thread wrote before it is seen by the thread
    that reads the new value (a tile's pixels before its mark in `done`)."""
    def codegen(context, builder, sig, args):
        ary = context.make_array(sig.args[0])(context, builder, value=args[0])
        ptr = cgutils.get_item_pointer(context, builder, sig.args[0], ary, [args[1]])
        return builder.atomic_rmw("add", ptr, args[2], "seq_cst")

    return types.int64(counter, types.intp, types.int64), codegen


@njit(cache=True)
def _to_model(rot, tra, i, x, y, z):
    """R^T (p - t) for object i."""
    x -= tra[i, 0]
    y -= tra[i, 1]
    z -= tra[i, 2]
    return (rot[i, 0, 0] * x + rot[i, 1, 0] * y + rot[i, 2, 0] * z,
            rot[i, 0, 1] * x + rot[i, 1, 1] * y + rot[i, 2, 1] * z,
            rot[i, 0, 2] * x + rot[i, 1, 2] * y + rot[i, 2, 2] * z)


@njit(cache=True)
def _dir_to_model(rot, i, x, y, z):
    return (rot[i, 0, 0] * x + rot[i, 1, 0] * y + rot[i, 2, 0] * z,
            rot[i, 0, 1] * x + rot[i, 1, 1] * y + rot[i, 2, 1] * z,
            rot[i, 0, 2] * x + rot[i, 1, 2] * y + rot[i, 2, 2] * z)


@njit(cache=True, inline="always")
def _box(boxes, m, o, d, pad):
    """(t_enter, t_exit) of the line o + t d through model m's box grown by pad; (inf, -inf) if missed."""
    tmin, tmax = -np.inf, np.inf
    for ax in range(3):
        if d[ax] != 0.0:
            inv = 1.0 / d[ax]
            t0 = (boxes[m, ax] - pad - o[ax]) * inv
            t1 = (boxes[m, 3 + ax] + pad - o[ax]) * inv
            if t0 > t1:
                t0, t1 = t1, t0
            tmin = max(tmin, t0)
            tmax = min(tmax, t1)
        elif o[ax] < boxes[m, ax] - pad or o[ax] > boxes[m, 3 + ax] + pad:
            return np.inf, -np.inf
    return tmin, tmax


@njit(cache=True)
def _box_distance(boxes, m, x, y, z):
    """Distance from the model-frame point (x, y, z) to model m's box (0 inside)."""
    dx = max(boxes[m, 0] - x, 0.0, x - boxes[m, 3])
    dy = max(boxes[m, 1] - y, 0.0, y - boxes[m, 4])
    dz = max(boxes[m, 2] - z, 0.0, z - boxes[m, 5])
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True)
def _pixel_dir(view, w, h, i, j):
    """Unit direction of pixel (column i, row j from the top): `Camera.rays`' arithmetic in the
    same order, so the bits agree (view = forward, right, up, half_w, half_h)."""
    xs = ((i + 0.5) / w * 2 - 1) * view[9]
    ys = (1 - (j + 0.5) / h * 2) * view[10]
    dx = view[0] + xs * view[3] + ys * view[6]
    dy = view[1] + xs * view[4] + ys * view[7]
    dz = view[2] + xs * view[5] + ys * view[8]
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    return dx / n, dy / n, dz / n


@njit(cache=True)
def _world_corners(rot, tra, boxes, m, i, pad, out):
    """The 8 corners (world) of object i's model box (model m) grown by pad: out (8, 3)."""
    for k in range(8):
        x = boxes[m, 3] + pad if k & 1 else boxes[m, 0] - pad
        y = boxes[m, 4] + pad if k & 2 else boxes[m, 1] - pad
        z = boxes[m, 5] + pad if k & 4 else boxes[m, 2] - pad
        for c in range(3):
            out[k, c] = rot[i, c, 0] * x + rot[i, c, 1] * y + rot[i, c, 2] * z + tra[i, c]


@njit(cache=True)
def _tile_objects(view, w, h, x0, y0, x1, y1, corners_cam, view_order, cand):
    """Objects (in view order) whose box can be hit by a pixel ray of the tile of columns
    [x0, x1) and rows [y0, y1); returns their count, written to cand.

    The tile's rays all lie in the pyramid X_lo ≤ x/z ≤ X_hi, Y_lo ≤ y/z ≤ Y_hi (camera
    coordinates x = right, y = up, z = forward), whose four planes run through the tile's
    outer pixel edges: half a pixel outside every pixel centre, which no rounding reaches.
    An object whose 8 box corners (grown by CULL_PAD) lie outside one of those planes, or all
    behind the camera, is missed by every ray of the tile."""
    xlo = (x0 / w * 2 - 1) * view[9]
    xhi = (x1 / w * 2 - 1) * view[9]
    yhi = (1 - y0 / h * 2) * view[10]
    ylo = (1 - y1 / h * 2) * view[10]
    nc = 0
    for oi in range(view_order.shape[0]):
        i = view_order[oi]
        left = right = below = above = behind = True
        for k in range(8):
            x, y, z = corners_cam[i, k, 0], corners_cam[i, k, 1], corners_cam[i, k, 2]
            left = left and x < xlo * z
            right = right and x > xhi * z
            below = below and y < ylo * z
            above = above and y > yhi * z
            behind = behind and z < 0
        if not (left or right or below or above or behind):
            cand[nc] = i
            nc += 1
    return nc


@njit(cache=True)
def _tile_occluders(li, lx, ly, lz, pmin, pmax, light_order, om, rot, tra, boxes, spheres, light_m, occ, pts):
    """Objects (nearest the light first) whose box can meet a segment from the light L to a
    point of the box [pmin, pmax] (world; the tile's lit points); returns their count,
    written to occ.

    Every such segment lies in the convex hull of L and the box's 8 corners. An object is
    dropped when (a) in its model frame the hull's bounding box (of L and the 8 corners)
    misses its box grown by CULL_PAD, or (b) its bounding sphere lies beyond the farthest
    corner from L or outside the cone from L that holds the 8 corners (a cone narrower
    than a half space: then it holds the hull)."""
    for k in range(8):
        pts[k, 0] = pmax[0] if k & 1 else pmin[0]
        pts[k, 1] = pmax[1] if k & 2 else pmin[1]
        pts[k, 2] = pmax[2] if k & 4 else pmin[2]
    ax = 0.5 * (pmin[0] + pmax[0]) - lx
    ay = 0.5 * (pmin[1] + pmax[1]) - ly
    az = 0.5 * (pmin[2] + pmax[2]) - lz
    la = math.sqrt(ax * ax + ay * ay + az * az)
    cone = la > 0
    if cone:
        ax, ay, az = ax / la, ay / la, az / la
    cos_t, rmax = 1.0, 0.0
    for k in range(8):
        vx, vy, vz = pts[k, 0] - lx, pts[k, 1] - ly, pts[k, 2] - lz
        lv = math.sqrt(vx * vx + vy * vy + vz * vz)
        rmax = max(rmax, lv)
        if lv > 0:
            cos_t = min(cos_t, (ax * vx + ay * vy + az * vz) / lv)
        else:
            cone = False
    cone = cone and cos_t > 0.0
    sin_t = math.sqrt(max(1.0 - cos_t * cos_t, 0.0))
    nc = 0
    for oj in range(light_order.shape[1]):
        j = light_order[li, oj]
        r = spheres[j, 3] + CULL_PAD
        wx, wy, wz = spheres[j, 0] - lx, spheres[j, 1] - ly, spheres[j, 2] - lz
        dw = math.sqrt(wx * wx + wy * wy + wz * wz)
        if dw > r:
            if dw - r > rmax + CULL_PAD:
                continue
            if cone:
                sb = r / dw
                cb = math.sqrt(1.0 - sb * sb)
                if (ax * wx + ay * wy + az * wz) / dw < cos_t * cb - sin_t * sb - 1e-9:
                    continue
        m = om[j]
        lo0, lo1, lo2 = light_m[li, j, 0], light_m[li, j, 1], light_m[li, j, 2]
        hi0, hi1, hi2 = lo0, lo1, lo2
        for k in range(8):
            q = _to_model(rot, tra, j, pts[k, 0], pts[k, 1], pts[k, 2])
            lo0, hi0 = min(lo0, q[0]), max(hi0, q[0])
            lo1, hi1 = min(lo1, q[1]), max(hi1, q[1])
            lo2, hi2 = min(lo2, q[2]), max(hi2, q[2])
        if (hi0 < boxes[m, 0] - CULL_PAD or lo0 > boxes[m, 3] + CULL_PAD or hi1 < boxes[m, 1] - CULL_PAD
                or lo1 > boxes[m, 4] + CULL_PAD or hi2 < boxes[m, 2] - CULL_PAD or lo2 > boxes[m, 5] + CULL_PAD):
            continue
        occ[nc] = j
        nc += 1
    return nc


# ---------------------------------------------------------------------------------------
# The frame


@njit(cache=True)
def _frame_setup(origin, view, om, rot, tra, lp, boxes):
    """What is constant over a frame, per object: the bounding sphere (world; a cheap pre-test
    before the box test), the box corners grown by CULL_PAD in camera coordinates (x right,
    y up, z forward), the camera and each light in the model frame, and the distance of the
    box from the camera (row 0 of `near`) and from each light (row 1 + light).

    Returns (spheres (N, 4), corners_cam (N, 8, 3), org_m (N, 3), light_m (L, N, 3), near (1 + L, N))."""
    nobj = om.shape[0]
    nl = lp.shape[0]
    spheres = np.empty((nobj, 4))
    corners_cam = np.empty((nobj, 8, 3))
    org_m = np.empty((nobj, 3))
    light_m = np.empty((max(nl, 1), nobj, 3))
    near = np.empty((nl + 1, nobj))
    corners = np.empty((8, 3))
    for i in range(nobj):
        m = om[i]
        hx, hy, hz = (boxes[m, 3] - boxes[m, 0]) / 2, (boxes[m, 4] - boxes[m, 1]) / 2, (boxes[m, 5] - boxes[m, 2]) / 2
        cx, cy, cz = (boxes[m, 0] + boxes[m, 3]) / 2, (boxes[m, 1] + boxes[m, 4]) / 2, (boxes[m, 2] + boxes[m, 5]) / 2
        for c in range(3):
            spheres[i, c] = rot[i, c, 0] * cx + rot[i, c, 1] * cy + rot[i, c, 2] * cz + tra[i, c]
        spheres[i, 3] = math.sqrt(hx * hx + hy * hy + hz * hz) * (1 + 1e-6) + 1e-5
        _world_corners(rot, tra, boxes, m, i, CULL_PAD, corners)
        for k in range(8):
            px, py, pz = corners[k, 0] - origin[0], corners[k, 1] - origin[1], corners[k, 2] - origin[2]
            corners_cam[i, k, 0] = px * view[3] + py * view[4] + pz * view[5]
            corners_cam[i, k, 1] = px * view[6] + py * view[7] + pz * view[8]
            corners_cam[i, k, 2] = px * view[0] + py * view[1] + pz * view[2]
        org_m[i, 0], org_m[i, 1], org_m[i, 2] = _to_model(rot, tra, i, origin[0], origin[1], origin[2])
        near[0, i] = _box_distance(boxes, m, org_m[i, 0], org_m[i, 1], org_m[i, 2])
        for li in range(nl):
            light_m[li, i, 0], light_m[li, i, 1], light_m[li, i, 2] = _to_model(rot, tra, i, lp[li, 0], lp[li, 1], lp[li, 2])
            near[1 + li, i] = _box_distance(boxes, m, light_m[li, i, 0], light_m[li, i, 1], light_m[li, i, 2])
    return spheres, corners_cam, org_m, light_m, near


@njit(cache=True, inline="always")
def _next_tile(nxt, ntiles, first, j):
    """The next tile for a thread to render and its next j, or (-1, j) when none is left.
    nxt (1,): one counter that every thread takes tiles from in turn; nxt (ntiles,): a claim
    flag per tile, and the thread walks the tiles from `first` on (wrapping around; j tiles
    tried so far), claiming each tile no other thread has claimed."""
    if nxt.shape[0] == 1:
        ti = _fetch_add(nxt, 0, 1)
        return (ti if ti < ntiles else -1), j
    while j < ntiles:
        c = first + j
        if c >= ntiles:
            c -= ntiles
        j += 1
        if nxt[c] == 0 and _fetch_add(nxt, c, 1) == 0:
            return c, j
    return -1, j


@njit(cache=True, nogil=True)
def _helper_tiles(nxt, done, slot, scene, rgb, obj_id, shadow, cast, tout):
    """A helper thread: take tiles (`_next_tile`) until none is left, render each
    into this helper's own buffers (rgb ... tout, frame-sized), then mark it done[ti] =
    slot + 1 (slot: this helper's number, 1 and up)."""
    ntiles = done.shape[0]
    ws = _workspace(scene[1] * scene[1], scene[6].shape[0])
    first = slot * ntiles // scene[-1].shape[0]
    j = 0
    while True:
        ti, j = _next_tile(nxt, ntiles, first, j)
        if ti < 0:
            return
        _render_tile(ti, slot, scene, ws, rgb, obj_id, shadow, cast, tout)
        _fetch_add(done, ti, slot + 1)


@njit(cache=True, nogil=True)
def _main_tiles(nxt, done, scene, rgb, obj_id, shadow, cast, tout, h_rgb, h_id, h_shadow, h_cast, h_t):
    """The calling thread: take tiles like the helpers (band 0), rendering into the
    frame's outputs; then take each helper's finished tile from its buffers (h_*[k - 1] for
    helper k) and render any other tile itself (one a helper took but has not finished:
    both renders give the same pixels, and only this one is kept)."""
    ntiles = done.shape[0]
    ntx, tile, w, h = scene[0], scene[1], scene[4], scene[5]
    nl = shadow.shape[0]
    ws = _workspace(tile * tile, scene[6].shape[0])
    j = 0
    while True:
        ti, j = _next_tile(nxt, ntiles, 0, j)
        if ti < 0:
            break
        _render_tile(ti, 0, scene, ws, rgb, obj_id, shadow, cast, tout)
        _fetch_add(done, ti, 1)
    for ti in range(ntiles):
        mark = _fetch_add(done, ti, 0)
        if mark == 1:
            continue
        if mark == 0:
            _render_tile(ti, 0, scene, ws, rgb, obj_id, shadow, cast, tout)
            continue
        k = mark - 2
        y0 = ti // ntx * tile
        x0 = (ti - ti // ntx * ntx) * tile
        for y in range(y0, min(y0 + tile, h)):
            for x in range(x0, min(x0 + tile, w)):
                px = y * w + x
                rgb[px, 0], rgb[px, 1], rgb[px, 2] = h_rgb[k, px, 0], h_rgb[k, px, 1], h_rgb[k, px, 2]
                obj_id[px] = h_id[k, px]
                tout[px] = h_t[k, px]
                for li in range(nl):
                    shadow[li, px] = h_shadow[k, li, px]
                    cast[li, px] = h_cast[k, li, px]


@njit(cache=True)
def _workspace(npx, nobj):
    """One thread's scratch arrays for `_render_tile` (tiles of up to npx pixels, nobj objects),
    allocated once per thread and frame: pix (npx,) the tile's pixels as indices into the
    frame's arrays; cand, occ (nobj,) culled object lists; pts (8, 3), pmin, pmax (3,) the
    box of the lit points; per pixel best_o (object hit), alb, nrm, pw (world hit, m), col,
    dirs, pmod (hit in its model frame, m) (npx, 3), code (npx, 2), cosv, scl (npx,), todo."""
    return (np.empty(npx, np.int64), np.empty(nobj, np.int64), np.empty(nobj, np.int64), np.empty((8, 3)), np.empty(3),
            np.empty(3), np.empty(npx, np.int64), np.empty((npx, 3)), np.empty((npx, 3)), np.empty((npx, 2)),
            np.empty((npx, 3)), np.empty((npx, 3)), np.empty(npx), np.empty(npx), np.empty(npx, np.bool_), np.empty((npx, 3)),
            np.empty((npx, 3)))


@njit(cache=True)
def _render_tile(ti, slot, scene, ws, rgb, obj_id, shadow, cast, tout):
    """Render tile ti (row-major, tile × tile pixels) into rgb (H·W, 3) float32, obj_id (H·W,)
    int16, shadow and cast (lights, H·W) bool and tout (H·W,): every pixel of the tile is
    written. Primary visibility of its pixels, then per light the self-shadow and, for the
    points left lit, the occluders. slot: the calling thread's row of the scratch array;
    ws: the calling thread's `_workspace`.

    scene = (ntx: tiles a row, tile, origin: camera position (3,), view: `_pixel_dir`'s
    camera terms, w, h, om, rot, tra: model index and pose of each object, view_order and
    light_order: object indices nearest the camera / each light first, lp: one row per
    light (position, colour, direction, on, spot, cos inner, cos outer, inverse square),
    params, chan, depth, bnd, btab, slab_of, kinds, boxes, ambient: as `FastRenderer` stores them,
    mode, opts, then `_frame_setup`'s spheres, corners_cam, org_m, light_m, near, and the
    scratch array (threads, SCRATCH_COLS) for the lookups' outputs)."""
    (ntx, tile, origin, view, w, h, om, rot, tra, view_order, lp, light_order, params, chan, depth, bnd, btab, slab_of, kinds,
     boxes, ambient, mode, opts, spheres, corners_cam, org_m, light_m, near, scratch) = scene
    nobj = om.shape[0]
    nl = lp.shape[0]
    # the arrays that the per-pixel helpers receive, borrowed (see `_borrow`)
    params, chan, depth, slab_of, opts = _borrow(params), _borrow(chan), _borrow(depth), _borrow(slab_of), _borrow(opts)
    bnd, btab = _borrow(bnd), _borrow(btab)
    view, rot, tra, boxes = _borrow(view), _borrow(rot), _borrow(tra), _borrow(boxes)
    c0 = 0 if scratch.shape[1] < 32 else 8
    out = _borrow(scratch[slot, c0:c0 + 5])
    tmp = _borrow(scratch[slot, c0 + 5:c0 + 10])
    ty = ti // ntx
    x0 = (ti - ty * ntx) * tile
    y0 = ty * tile
    x1 = min(x0 + tile, w)
    y1 = min(y0 + tile, h)
    tw = x1 - x0
    npx = tw * (y1 - y0)
    pix, cand, occ, pts, pmin, pmax, best_o, alb, nrm, code, pw, col, cosv, scl, todo, dirs, pmod = ws
    for y in range(y0, y1):
        for x in range(x0, x1):
            pix[(y - y0) * tw + x - x0] = y * w + x
    for k in range(npx):  # what a pixel shows when nothing hits it and no light is blocked
        px = pix[k]
        best_o[k] = -1
        obj_id[px] = -1
        tout[px] = np.inf
        for li in range(nl):
            shadow[li, px] = False
            cast[li, px] = False
    for y in range(y0, y1):  # a loop of its own: the square roots and divisions overlap
        for x in range(x0, x1):
            k = (y - y0) * tw + x - x0
            dirs[k, 0], dirs[k, 1], dirs[k, 2] = _pixel_dir(view, w, h, x, y)
    nc = _tile_objects(view, w, h, x0, y0, x1, y1, corners_cam, view_order, cand)
    for k in range(npx):
        px = pix[k]
        dwx, dwy, dwz = dirs[k, 0], dirs[k, 1], dirs[k, 2]
        best_t = np.inf
        best = -1
        for oi in range(nc):
            i = cand[oi]
            if near[0, i] - CULL_PAD >= best_t:
                break  # this box and every later one (view order) lie beyond the hit: their box tests fail
            # sphere pre-test (world): skip objects the ray misses or that lie beyond best_t
            cx, cy, cz = spheres[i, 0] - origin[0], spheres[i, 1] - origin[1], spheres[i, 2] - origin[2]
            tca = cx * dwx + cy * dwy + cz * dwz
            rr = spheres[i, 3]
            if cx * cx + cy * cy + cz * cz - tca * tca > rr * rr or tca + rr < 0 or tca - rr >= best_t:
                continue
            m = om[i]
            o = (org_m[i, 0], org_m[i, 1], org_m[i, 2])
            d = _dir_to_model(rot, i, dwx, dwy, dwz)
            tmin, tmax = _box(boxes, m, o, d, 1e-6)
            t_in = max(tmin, 0.0)
            if tmax < t_in or t_in >= best_t:
                continue
            si = _choose(slab_of[m], params, d[0], d[1], d[2])
            if si < 0:
                continue
            hit, t, _ = _model_lookup(params, chan, depth, bnd, btab, boxes, slab_of[m], si, o[0], o[1], o[2], d[0], d[1],
                                      d[2], mode, WANT_ALL, opts, out, tmp)
            if hit and t > 0 and t < best_t:
                best_t = t
                best = i
                for c in range(3):
                    alb[k, c] = out[c] / 255.0
                code[k, 0], code[k, 1] = out[3], out[4]  # octahedral normal, decoded below for 'normal' models
        if best < 0:
            for c in range(3):
                rgb[px, c] = opts[7 + c]
            continue
        best_o[k] = best
        obj_id[px] = best
        tout[px] = best_t
        pw[k, 0] = origin[0] + best_t * dwx
        pw[k, 1] = origin[1] + best_t * dwy
        pw[k, 2] = origin[2] + best_t * dwz
        pmod[k, 0], pmod[k, 1], pmod[k, 2] = _to_model(rot, tra, best, pw[k, 0], pw[k, 1], pw[k, 2])
        for c in range(3):
            col[k, c] = ambient[c] * alb[k, c]
    for k in range(npx):  # a loop of its own, like the ray directions: the decodes overlap
        if best_o[k] >= 0 and kinds[om[best_o[k]]] == 1:
            nv = oct_decode(code[k, 0] / 127.5 - 1.0, code[k, 1] / 127.5 - 1.0)
            nrm[k, 0], nrm[k, 1], nrm[k, 2] = nv[0], nv[1], nv[2]
    for li in range(nl):
        if lp[li, 9] <= 0:
            continue
        lx, ly, lz = lp[li, 0], lp[li, 1], lp[li, 2]
        # Pass 1: light factor, cosine and self-shadow per pixel; the box of the points
        # that still need the occluder walk.
        for c in range(3):
            pmin[c] = np.inf
            pmax[c] = -np.inf
        nwalk = 0
        for k in range(npx):
            todo[k] = False
            best = best_o[k]
            if best < 0:
                continue
            px = pix[k]
            pwx, pwy, pwz = pw[k, 0], pw[k, 1], pw[k, 2]
            wx, wy, wz = pwx - lx, pwy - ly, pwz - lz
            scale = light_factor(wx, wy, wz, lp[li, 6], lp[li, 7], lp[li, 8], lp[li, 10] > 0, lp[li, 11], lp[li, 12],
                                 lp[li, 13] > 0)
            if scale <= 0:
                continue
            mb = om[best]
            sx, sy, sz = pmod[k, 0] - light_m[li, best, 0], pmod[k, 1] - light_m[li, best, 1], pmod[k, 2] - light_m[li, best, 2]
            dist = math.sqrt(sx * sx + sy * sy + sz * sz)
            dd = max(dist, 1e-12)
            wdx, wdy, wdz = sx / dd, sy / dd, sz / dd
            si = _choose(slab_of[mb], params, wdx, wdy, wdz)
            if si < 0:
                shadow[li, px] = True
                continue  # no slab faces the light: unlit (the numpy reference does the same)
            if kinds[mb] == 1 and params[si, P_FLAT] > 0:
                # a flat surface cannot shadow itself: cos θ from its stored normal, no lookup
                hit, tsurf, su = False, 0.0, si
            else:
                # su: the slab that answered (a pinhole's fallback), whose steps set the bias
                hit, tsurf, su = _model_lookup(params, chan, depth, bnd, btab, boxes, slab_of[mb], si, light_m[li, best, 0],
                                               light_m[li, best, 1], light_m[li, best, 2], wdx, wdy, wdz, mode,
                                               WANT_RATIO if kinds[mb] == 0 else WANT_NONE, opts, out, tmp)
            if kinds[mb] == 0:
                cos = out[3] / 255.0 if hit else 0.0
            else:
                cos = lambert(nrm[k, 0], nrm[k, 1], nrm[k, 2], wdx, wdy, wdz)
            cc = min(max(cos, 1e-3), 1.0)
            tan = min(math.sqrt(1 - cc * cc) / cc, opts[2])
            bias = opts[0] * params[su, P_DSCALE] + opts[1] * params[su, P_CELL] * tan
            if (hit and tsurf < dist - bias) or cos <= 0:
                shadow[li, px] = True  # self-shadowed or facing away: dark, not a cast shadow
                continue
            todo[k] = True
            cosv[k] = cos
            scl[k] = scale
            nwalk += 1
            pmin[0], pmin[1], pmin[2] = min(pmin[0], pwx), min(pmin[1], pwy), min(pmin[2], pwz)
            pmax[0], pmax[1], pmax[2] = max(pmax[0], pwx), max(pmax[1], pwy), max(pmax[2], pwz)
        if nwalk == 0:
            continue
        # Pass 2: the occluders that can lie between this light and the tile's points.
        no = _tile_occluders(li, lx, ly, lz, pmin, pmax, light_order, om, rot, tra, boxes, spheres, light_m, occ, pts)
        for k in range(npx):
            if not todo[k]:
                continue
            best = best_o[k]
            px = pix[k]
            pwx, pwy, pwz = pw[k, 0], pw[k, 1], pw[k, 2]
            wx, wy, wz = pwx - lx, pwy - ly, pwz - lz
            dist_w = math.sqrt(wx * wx + wy * wy + wz * wz)
            inv_w = 1.0 / max(dist_w, 1e-12)
            blocked = False
            for oj in range(no):
                j = occ[oj]
                if near[1 + li, j] - CULL_PAD >= dist_w:
                    break  # this box and every later one (light order) lie beyond P: their box tests fail
                if j == best:
                    continue
                # sphere pre-test (world) on the segment light → P (its rounding may differ from the
                # box test's: the sphere holds the padded box with 1e-5 to spare)
                cx, cy, cz = spheres[j, 0] - lx, spheres[j, 1] - ly, spheres[j, 2] - lz
                tca = min(max((cx * wx + cy * wy + cz * wz) * inv_w, 0.0), dist_w) * inv_w
                ex = cx - tca * wx
                ey = cy - tca * wy
                ez = cz - tca * wz
                if ex * ex + ey * ey + ez * ez > spheres[j, 3] * spheres[j, 3]:
                    continue
                mj = om[j]
                lj = (light_m[li, j, 0], light_m[li, j, 1], light_m[li, j, 2])
                pj = _to_model(rot, tra, j, pwx, pwy, pwz)
                qx, qy, qz = pj[0] - lj[0], pj[1] - lj[1], pj[2] - lj[2]
                dj = math.sqrt(qx * qx + qy * qy + qz * qz)
                dq = max(dj, 1e-12)
                wj = (qx / dq, qy / dq, qz / dq)
                tmin, tmax = _box(boxes, mj, lj, wj, 1e-6)
                if tmax < max(tmin, 0.0) or tmin >= dj:
                    continue
                sj = _choose(slab_of[mj], params, wj[0], wj[1], wj[2])
                if sj < 0:
                    continue
                h2, t2, su = _model_lookup(params, chan, depth, bnd, btab, boxes, slab_of[mj], sj, lj[0], lj[1], lj[2], wj[0],
                                           wj[1], wj[2], mode, WANT_NONE, opts, out, tmp)
                if h2 and t2 > 0 and t2 < dj - opts[3] * params[su, P_CELL]:
                    blocked = True
                    break
            if blocked:
                shadow[li, px] = True
                cast[li, px] = True
                continue
            cos, scale = cosv[k], scl[k]
            for c in range(3):
                col[k, c] += lp[li, 3 + c] * alb[k, c] * cos * scale
    for k in range(npx):
        if best_o[k] >= 0:
            px = pix[k]
            for c in range(3):
                rgb[px, c] = col[k, c]
