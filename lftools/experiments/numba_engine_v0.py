"""FROZEN: lftools/render/numba_engine.py as it was before the [speed] work (issue 13), kept only
so that the bench can pair the old kernel with the new one in the same loop (pipelines/bench.py,
`lftools.experiments.bench.old_engine`). Do not edit; the library never imports it.

Its docstring then: the light field renderer's hot loop in numba: one pass per pixel, no temporaries.

Same algorithm, options and results as the numpy reference `lftools.render.reference` (it is tested
against it pixel by pixel); only the order of work differs: per pixel, objects nearest the
viewer first with early termination, then per light the self-shadow lookup and the other
objects nearest the light first, stopping at the first occluder. Fields stay uint8 (5 bytes
per ray) and are decoded on the fly, so the working set is the container itself.

The kernel does not re-derive the shading: it calls the scalar functions of `lftools.shading`
(spot factor and falloff, cosine, octahedral decode) that the reference runs over its arrays.
"""
from __future__ import annotations

import math
import time

import numpy as np
import numba
from numba import njit, prange

# TBB on these machines is older than numba wants; the portable work-queue layer avoids a
# warning at every start and behaves the same for this one parallel loop.
numba.config.THREADING_LAYER = "workqueue"

from lftools.fields.container import Fields, ModelFields
from lftools.render.reference import (DC_CONVERGED, INTERPOLATORS, RenderOptions, check_render_inputs, is_flat, is_pinhole,
                                      view_order)
from lftools.render.result import RenderResult
from lftools.render.shading import light_terms
from lftools.scene.model import SLAB_NAMES, Frame
from lftools.shading import lambert, light_factor, oct_decode

MODES = {name: i for i, name in enumerate(INTERPOLATORS)}
NEAREST, BILINEAR_UV, QUADRILINEAR, DEPTH_CORRECTED = range(4)
# slab parameter columns
(P_CX, P_CY, P_CZ, P_AXIS, P_SIGN, P_DIST, P_UH0, P_UH1, P_SH0, P_SH1, P_NS, P_NT, P_NU, P_NV,
 P_OFF, P_DOFF, P_DSCALE, P_MISS, P_CELL, P_PIN, P_FLAT, P_NCOL) = range(22)
P_SHAPE = (P_NS, P_NT, P_NU, P_NV)


class FastRenderer:
    """Drop-in for `LightFieldRenderer` (same constructor and `render`)."""

    def __init__(self, fields: Fields, object_models: dict, ambient, options: RenderOptions | None = None):
        self.options = options or RenderOptions()
        check_render_inputs(fields, object_models, self.options)
        names = sorted(set(object_models.values()))
        self.model_index = {n: i for i, n in enumerate(names)}
        self.object_models = dict(object_models)
        self.ambient = np.asarray(ambient, np.float64)
        params, chans, depths, slab_of = [], [], [], np.full((len(names), 6), -1, np.int64)
        kinds = np.zeros(len(names), np.int64)
        boxes = np.zeros((len(names), 6))
        off = 0
        for mi, name in enumerate(names):
            mf = fields.models[name]
            kinds[mi] = 1 if mf.diffuse_kind == "normal" else 0
            boxes[mi, :3], boxes[mi, 3:] = mf.bounds_min, mf.bounds_max
            for sname, sf in mf.slabs.items():
                s = sf.slab
                ns, nt, nu, nv = s.shape
                cell = max(2 * s.uv_half[0] / nu, 2 * s.uv_half[1] / nv)
                slab_of[mi, SLAB_NAMES.index(sname)] = len(params)
                params.append([*s.center, s.axis, s.sign, s.distance, *s.uv_half, *s.st_half, ns, nt, nu, nv, off,
                               sf.depth_offset, sf.depth_scale, sf.depth_miss, cell, float(is_pinhole(sf, cell, self.options)),
                               float(is_flat(sf, cell, self.options))])
                c = np.zeros((s.rays, 5), np.uint8)
                c[:, :3] = sf.ambient.reshape(-1, 3)
                c[:, 3:3 + (1 if kinds[mi] == 0 else 2)] = sf.diffuse.reshape(s.rays, -1)
                chans.append(c)
                depths.append(sf.depth.reshape(-1).astype(np.uint16))
                off += s.rays
        self.params = np.asarray(params, np.float64)
        self.chan = np.concatenate(chans)
        self.depth = np.concatenate(depths)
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
        if mi is None:
            return False
        small = FastRenderer(Fields(models={mf.name: mf}), {"_": mf.name}, self.ambient, self.options)
        if small.params.shape[1] != self.params.shape[1] or \
                set(np.flatnonzero(small.slab_of[0] >= 0)) != set(np.flatnonzero(self.slab_of[mi] >= 0)):
            return False
        shape_cols = list(P_SHAPE)
        pairs = []
        for k in np.flatnonzero(small.slab_of[0] >= 0):
            src, dst = int(small.slab_of[0, k]), int(self.slab_of[mi, k])
            if not np.array_equal(small.params[src, shape_cols], self.params[dst, shape_cols]):
                return False
            pairs.append((src, dst))
        for src, dst in pairs:
            s_off, d_off = int(small.params[src, P_OFF]), int(self.params[dst, P_OFF])
            n = int(np.prod(small.params[src, shape_cols]))
            self.chan[d_off:d_off + n] = small.chan[s_off:s_off + n]
            self.depth[d_off:d_off + n] = small.depth[s_off:s_off + n]
            row = small.params[src].copy()
            row[P_OFF] = d_off
            self.params[dst] = row
        return True

    def render(self, frame: Frame) -> RenderResult:
        t0 = time.perf_counter()
        w, h = frame.camera.resolution
        o, d = frame.camera.rays()
        d = np.ascontiguousarray(d.reshape(-1, 3))
        origin = o.reshape(-1, 3)[0].copy()
        objs = frame.objects
        nobj = len(objs)
        om = np.array([self.model_index[ob.model] for ob in objs], np.int64)
        rot = np.stack([ob.pose.rotation for ob in objs]).astype(np.float64)
        tra = np.stack([ob.pose.translation for ob in objs]).astype(np.float64)
        boxes = {n: (self.boxes[i, :3], self.boxes[i, 3:]) for n, i in self.model_index.items()}
        order = view_order(objs, boxes, frame.camera.position).astype(np.int64)
        lights = frame.lights
        nl = len(lights)
        lp = np.zeros((max(nl, 1), 16))
        light_order = np.zeros((max(nl, 1), nobj), np.int64)
        for li, l in enumerate(lights):
            spot, ci, co, inverse_square = light_terms(l)
            lp[li] = [*l.position, *l.color, *l.direction, float(l.on), float(spot), ci, co, float(inverse_square), 0.0, 0.0]
            light_order[li] = view_order(objs, boxes, l.position)
        # World bounding spheres: a cheap, conservative pre-test before the box test.
        cen_m = (self.boxes[om, :3] + self.boxes[om, 3:]) / 2
        spheres = np.empty((nobj, 4))
        spheres[:, :3] = np.einsum("nij,nj->ni", rot, cen_m) + tra
        spheres[:, 3] = np.linalg.norm((self.boxes[om, 3:] - self.boxes[om, :3]) / 2, axis=1) * (1 + 1e-6) + 1e-5
        opt = self.options
        opts = np.array([opt.shadow_bias_steps, opt.shadow_bias_cells, opt.shadow_slope_max, opt.occluder_bias_cells,
                         opt.consistency_cells, float(opt.dc_iterations), 1.0 if opt.dc_coverage == "agreement" else 0.0,
                         *opt.background])
        rgb = np.zeros((len(d), 3))
        obj_id = np.full(len(d), -1, np.int16)
        shadow = np.zeros((max(nl, 1), len(d)), np.bool_)
        cast = np.zeros((max(nl, 1), len(d)), np.bool_)
        tout = np.full(len(d), np.inf)
        _render_kernel(origin, d, om, rot, tra, order, lp[:nl] if nl else lp[:0], light_order[:nl] if nl else light_order[:0],
                       self.params, self.chan, self.depth, self.slab_of, self.kinds, self.boxes, self.ambient,
                       self.mode, opts, spheres, rgb, obj_id, shadow, cast, tout)
        dt = time.perf_counter() - t0
        return RenderResult(rgb=rgb.reshape(h, w, 3).astype(np.float32), object_id=obj_id.reshape(h, w),
                            shadow=shadow[:nl].reshape(nl, h, w), seconds=dt,
                            extra={"t": tout.reshape(h, w), "cast_shadow": cast[:nl].reshape(nl, h, w)})


# ---------------------------------------------------------------------------------------
# Kernels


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


@njit(cache=True)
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


@njit(cache=True)
def _uv_blend(p, chan, depth, si, ist, gu, gv, nearest, want, out):
    """Coverage-aware blend of the (1 or 4) uv samples around (gu, gv) in st sample ist.
    out[0..4] = channels (if want); returns (hit, depth, coverage)."""
    nu, nv = int(p[si, P_NU]), int(p[si, P_NV])
    inside = gu >= -0.5 and gu <= nu - 0.5 and gv >= -0.5 and gv <= nv - 0.5
    u0, u1, fu = _corner(gu, nu, nearest)
    v0, v1, fv = _corner(gv, nv, nearest)
    base = int(p[si, P_OFF]) + ist * nu * nv
    miss = int(p[si, P_MISS])
    doff, dsc = p[si, P_DOFF], p[si, P_DSCALE]
    cov = 0.0
    dsum = 0.0
    for c in range(5):
        out[c] = 0.0
    if not inside:
        return False, 0.0, 0.0
    for k in range(4):
        iu = u0 if k < 2 else u1
        iv = v0 if (k % 2) == 0 else v1
        w = (1.0 - fu if k < 2 else fu) * (1.0 - fv if (k % 2) == 0 else fv)
        if nearest and k > 0:
            break
        idx = base + iu * nv + iv
        q = depth[idx]
        if q == miss or w == 0.0:
            continue
        cov += w
        dsum += w * (doff + dsc * q)
        if want:
            for c in range(5):
                out[c] += w * chan[idx, c]
    if cov > 0:
        dsum /= cov
        if want:
            for c in range(5):
                out[c] /= cov
    return cov >= 0.5 - 1e-9, dsum, cov


@njit(cache=True)
def _lookup(p, chan, depth, si, ox, oy, oz, dx, dy, dz, mode, want, opts, out, tmp):
    """Interpolate slab si along the line o + λ d (model frame, d unit).
    Returns (hit, t) with t the ray parameter of the surface point; channels in out[0..4]
    scaled to the numpy reference's units (RGB in [0,1], diffuse raw/255)."""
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
    pinhole = p[si, P_PIN] > 0
    dc = pinhole or mode == DEPTH_CORRECTED
    # quadrilinear (or fewer) blend: coverage over all corners at once
    cov = 0.0
    dsum = 0.0
    for c in range(5):
        out[c] = 0.0
    ist4 = (s0 * nt + t0, s0 * nt + t1, s1 * nt + t0, s1 * nt + t1)
    wst4 = ((1 - fs) * (1 - ft), (1 - fs) * ft, fs * (1 - ft), fs * ft)
    nk = 1 if st_nearest else 4
    for k in range(nk):
        wk = 1.0 if st_nearest else wst4[k]
        if wk == 0.0:
            continue
        h, dk, ck = _uv_blend(p, chan, depth, si, ist4[k], gu, gv, nearest_uv, want or dc, tmp)
        if ck <= 0:
            continue
        cov += wk * ck
        dsum += wk * ck * dk
        if want or dc:
            for c in range(5):
                out[c] += wk * ck * tmp[c]
    if cov > 0:
        dsum /= cov
        for c in range(5):
            out[c] /= cov
    hit = cov >= 0.5 - 1e-9
    if not dc:
        return hit, lam + dsum
    return _depth_corrected(p, chan, depth, si, o3, d3, lam, ist4, wst4, dsum, cov, pinhole, opts, out, tmp)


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
        h, dk, _ = _uv_blend(p, chan, depth, si, ist, gu, gv, False, want, cols[k])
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
def _depth_corrected(p, chan, depth, si, o3, d3, lam, ist4, wst4, z0, cov0, pinhole, opts, out, tmp):
    tol = opts[4] * p[si, P_CELL] + 2 * p[si, P_DSCALE]
    started = cov0 > 0
    cols = np.empty((4, 5))
    hk = np.zeros(4, np.bool_)
    err = np.zeros(4)
    z_prev = z0 if started else 0.0
    _dc_eval(p, chan, depth, si, o3, d3, lam, z_prev, ist4, wst4, False, cols, hk, err)
    f_prev, ok = _dc_residual(wst4, hk, err, tol)
    z = z_prev + f_prev
    for _ in range(int(opts[5])):
        _dc_eval(p, chan, depth, si, o3, d3, lam, z, ist4, wst4, False, cols, hk, err)
        f, ok = _dc_residual(wst4, hk, err, tol)
        if abs(f) <= DC_CONVERGED * tol:
            break
        den = f - f_prev
        step = -f * (z - z_prev) / den if abs(den) > 1e-12 else f
        step = min(max(step, -4 * tol), 4 * tol)
        z_prev, f_prev = z, f
        if ok:
            z = z + step
    _dc_eval(p, chan, depth, si, o3, d3, lam, z, ist4, wst4, True, cols, hk, err)
    cov = 0.0
    zc = 0.0
    for c in range(5):
        tmp[c] = 0.0
    for k in range(4):
        if hk[k] and abs(err[k]) <= tol:
            cov += wst4[k]
            zc += wst4[k] * err[k]
            for c in range(5):
                tmp[c] += wst4[k] * cols[k, c]
    if cov > 0:
        z = z + zc / cov
        for c in range(5):
            tmp[c] /= cov
    agreement = pinhole or opts[6] > 0
    if not agreement:
        hit = cov0 >= 0.5 - 1e-9
        if hit and cov <= 0:
            return True, lam + z0  # out already holds the quadrilinear channels
        if hit:
            for c in range(5):
                out[c] = tmp[c]
        return hit, lam + z
    for c in range(5):
        out[c] = tmp[c]
    return started and cov >= 0.5 - 1e-9, lam + z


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


@njit(cache=True)
def _box(boxes, m, o, d, pad):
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


@njit(parallel=True, cache=True)
def _render_kernel(origin, dirs, om, rot, tra, view_order, lp, light_order, params, chan, depth, slab_of, kinds, boxes,
                   ambient, mode, opts, spheres, rgb, obj_id, shadow, cast, tout):
    npx = dirs.shape[0]
    nl = lp.shape[0]
    for px in prange(npx):
        out = np.zeros(5)
        tmp = np.zeros(5)
        best_t = np.inf
        best = -1
        alb = np.zeros(3)
        nrm = np.zeros(3)
        dwx, dwy, dwz = dirs[px, 0], dirs[px, 1], dirs[px, 2]
        for oi in range(view_order.shape[0]):
            i = view_order[oi]
            # sphere pre-test (world): skip objects the ray misses or that lie beyond best_t
            cx, cy, cz = spheres[i, 0] - origin[0], spheres[i, 1] - origin[1], spheres[i, 2] - origin[2]
            tca = cx * dwx + cy * dwy + cz * dwz
            rr = spheres[i, 3]
            if cx * cx + cy * cy + cz * cz - tca * tca > rr * rr or tca + rr < 0 or tca - rr >= best_t:
                continue
            m = om[i]
            o = _to_model(rot, tra, i, origin[0], origin[1], origin[2])
            d = _dir_to_model(rot, i, dwx, dwy, dwz)
            tmin, tmax = _box(boxes, m, o, d, 1e-6)
            t_in = max(tmin, 0.0)
            if tmax < t_in or t_in >= best_t:
                continue
            si = _choose(slab_of[m], params, d[0], d[1], d[2])
            if si < 0:
                continue
            hit, t = _lookup(params, chan, depth, si, o[0], o[1], o[2], d[0], d[1], d[2], mode, True, opts, out, tmp)
            if hit and t > 0 and t < best_t:
                best_t = t
                best = i
                for c in range(3):
                    alb[c] = out[c] / 255.0
                if kinds[m] == 1:
                    n = oct_decode(out[3] / 127.5 - 1.0, out[4] / 127.5 - 1.0)
                    nrm[0], nrm[1], nrm[2] = n[0], n[1], n[2]
        if best < 0:
            for c in range(3):
                rgb[px, c] = opts[7 + c]
            continue
        obj_id[px] = best
        tout[px] = best_t
        pwx = origin[0] + best_t * dwx
        pwy = origin[1] + best_t * dwy
        pwz = origin[2] + best_t * dwz
        for c in range(3):
            rgb[px, c] = ambient[c] * alb[c]
        mb = om[best]
        for li in range(nl):
            if lp[li, 9] <= 0:
                continue
            lx, ly, lz = lp[li, 0], lp[li, 1], lp[li, 2]
            wx, wy, wz = pwx - lx, pwy - ly, pwz - lz
            dist_w = math.sqrt(wx * wx + wy * wy + wz * wz)
            scale = light_factor(wx, wy, wz, lp[li, 6], lp[li, 7], lp[li, 8], lp[li, 10] > 0, lp[li, 11], lp[li, 12],
                                 lp[li, 13] > 0)
            if scale <= 0:
                continue
            lm = _to_model(rot, tra, best, lx, ly, lz)
            pm = _to_model(rot, tra, best, pwx, pwy, pwz)
            sx, sy, sz = pm[0] - lm[0], pm[1] - lm[1], pm[2] - lm[2]
            dist = math.sqrt(sx * sx + sy * sy + sz * sz)
            dd = max(dist, 1e-12)
            wdx, wdy, wdz = sx / dd, sy / dd, sz / dd
            si = _choose(slab_of[mb], params, wdx, wdy, wdz)
            if si < 0:
                shadow[li, px] = True
                continue  # no slab faces the light: unlit (the numpy reference does the same)
            if kinds[mb] == 1 and params[si, P_FLAT] > 0:
                # a flat surface cannot shadow itself: cos θ from its stored normal, no lookup
                hit, tsurf = False, 0.0
            else:
                hit, tsurf = _lookup(params, chan, depth, si, lm[0], lm[1], lm[2], wdx, wdy, wdz, mode, kinds[mb] == 0,
                                     opts, out, tmp)
            if kinds[mb] == 0:
                cos = out[3] / 255.0 if hit else 0.0
            else:
                cos = lambert(nrm[0], nrm[1], nrm[2], wdx, wdy, wdz)
            cc = min(max(cos, 1e-3), 1.0)
            tan = min(math.sqrt(1 - cc * cc) / cc, opts[2])
            bias = opts[0] * params[si, P_DSCALE] + opts[1] * params[si, P_CELL] * tan
            if (hit and tsurf < dist - bias) or cos <= 0:
                shadow[li, px] = True  # self-shadowed or facing away: dark, not a cast shadow
                continue
            blocked = False
            for oj in range(light_order.shape[1]):
                j = light_order[li, oj]
                if j == best:
                    continue
                # sphere pre-test (world) on the segment light → P
                cx, cy, cz = spheres[j, 0] - lx, spheres[j, 1] - ly, spheres[j, 2] - lz
                tca = min(max((cx * wx + cy * wy + cz * wz) / max(dist_w, 1e-12), 0.0), dist_w)
                ex = cx - tca * wx / max(dist_w, 1e-12)
                ey = cy - tca * wy / max(dist_w, 1e-12)
                ez = cz - tca * wz / max(dist_w, 1e-12)
                if ex * ex + ey * ey + ez * ez > spheres[j, 3] * spheres[j, 3]:
                    continue
                mj = om[j]
                lj = _to_model(rot, tra, j, lx, ly, lz)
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
                h2, t2 = _lookup(params, chan, depth, sj, lj[0], lj[1], lj[2], wj[0], wj[1], wj[2], mode, False, opts, out, tmp)
                if h2 and t2 > 0 and t2 < dj - opts[3] * params[sj, P_CELL]:
                    blocked = True
                    break
            if blocked:
                shadow[li, px] = True
                cast[li, px] = True
                continue
            for c in range(3):
                rgb[px, c] += lp[li, 3 + c] * alb[c] * cos * scale
