"""The image-based renderer of dynamic scenes (the paper's §3.3 and Figure 6, as array code).

It reads only light fields (a `Fields`: ambient, diffuse, depth per slab, object bounds and
slab geometry) and the frame's poses, lights and camera; it never reads a mesh.

Per frame:

1. Primary rays. For each object, in order of distance from the viewer (the paper's sorted
   list), move the pixel rays into the model frame by the inverse pose, cull by the model's
   bounding box, keep only pixels whose current nearest hit is farther than the box
   (early termination), choose the slab per ray, compute (u, v, s, t), interpolate ambient
   and depth with explicit coverage, reconstruct P and keep the nearest hit.
2. Lights. For each light and each object hit, the line from the light to P in the model
   frame gives (u2, v2, s2, t2) in the slab chosen for the light's direction; its ratio is
   cos θ (or the normal from the view lookup gives it, for 'normal' models); P is
   self-shadowed when the depth field along that line puts the first hit more than `bias`
   before P. P is shadowed by another object when that object's depth field along the same
   line (in its frame) puts a hit strictly between light and P; occluders are visited in
   order of distance from the light and a shadowed pixel is not tested again.

The paper's pseudocode reads ``d1 = DepthField(object, u1, v1, s2, t2)``, mixing view and
light coordinates; here d1 is P's own signed distance along the light ray (docs/design.md §5).

Interpolation never blends a MISS sample into a hit (that would draw a halo): each method
returns a coverage in [0, 1] from the weights of the samples that hit; the ray hits when the
coverage reaches 1/2 (the paper's), and values are averaged over hit samples only.

Silhouettes below one sample (issue [edges], docs/edges-study.md §5): under
``RenderOptions.coverage = "auto"`` a slab with boundary data (SlabFields.boundary: the
per-ray signed distance to the silhouette, lftools.fields.boundary) decides the hit by the
distance interpolated with the same weights, > 0, instead of the coverage; under
``pinhole = "march"`` a 1x1 st slab is ray-marched through its one depth image
(`pinhole_march`) and lines it misses go to the model's other pinhole slabs. The view ray,
the self-shadow line and every occluder's line go through the one model-level lookup
(`LightFieldRenderer._slab_lookup`), so shadow edges move with the silhouettes. "classic"
for both renders the paper's modes, pixel for pixel as before.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from lftools.fields.boundary import dequantize_boundary
from lftools.fields.container import Fields, ModelFields
from lftools.render.result import RenderResult
from lftools.scene.model import Frame
from lftools.render.shading import light_scale
from lftools.fields.slabs import Slab, choose_slab, oct_decode
from lftools.shading import lambert_array

INTERPOLATORS = ("nearest", "bilinear-uv", "quadrilinear", "depth-corrected")
COVERAGES = ("auto", "classic")
"""RenderOptions.coverage: the hit decision of a lookup."""
PINHOLES = ("march", "classic")
"""RenderOptions.pinhole: the lookup in 1x1 st slabs."""
TERMINATORS = ("sqrt", "blend")
"""RenderOptions.terminator: the ratio read where the light's line straddles the silhouette."""
FALLBACK_MIN_SCORE = 0.05
"""pinhole 'march': a fallback slab must face the line by at least this cosine (its uv
crossing is finite)."""
DC_CONVERGED = 1e-3
"""depth-corrected: a ray whose residual is below this × the agreement tolerance has converged."""


@dataclass(frozen=True)
class RenderOptions:
    interp: str = "quadrilinear"
    """Interpolation of the fields: nearest, bilinear-uv, quadrilinear or depth-corrected."""
    shadow_bias_steps: float = 2.0
    """Self-shadow bias in depth quantisation steps (the 8-bit depth step of the light's slab)."""
    shadow_bias_cells: float = 1.0
    """Self-shadow bias in uv cells, times tan of the incidence angle (slope of the surface
    seen from the light: a sample one cell away sits that much deeper)."""
    shadow_slope_max: float = 2.0
    """Cap on tan θ in the slope-scaled bias: near the terminator the first hit seen from the
    light is a grazing point whose slope would excuse points on the far side (light leaks)."""
    occluder_bias_cells: float = 1.0
    """A hit of another object closer than this many of its uv cells to P does not shadow P."""
    consistency_cells: float = 1.5
    """depth-corrected: a sample belongs to the view ray's surface point when its depth is
    within this many uv cells (plus two depth steps) of the point's."""
    dc_coverage: str = "quadrilinear"
    """depth-corrected: decide hit/miss by 'quadrilinear' coverage or by 'agreement' of the
    depth-corrected samples (sharper in theory, measured worse at curved silhouettes)."""
    dc_iterations: int = 4
    """depth-corrected: secant steps that move P along the view ray onto the surface."""
    background: tuple = (0.0, 0.0, 0.0)
    """Linear RGB of pixels that hit nothing."""
    coverage: str = "auto"
    """Hit decision of a lookup: 'auto': the interpolated baked signed distance to the
    silhouette > 0 (and some sample hits) where the slab has boundary data
    (SlabFields.boundary), the paper's coverage >= 1/2 where it has none; 'classic': always
    the paper's (docs/edges-study.md §5)."""
    pinhole: str = "march"
    """Lookup in 1x1 st slabs that are not flat: 'march' (`pinhole_march` through the one
    depth image, then the model's other pinhole slabs best facing first for lines that miss) or
    'classic' (depth correction of the plain lookup, agreement coverage)."""
    march_steps: int = 24
    """pinhole 'march': samples along the line's part inside the model box."""
    march_tol_cells: float = 1.5
    """pinhole 'march': agreement tolerance, uv cells (plus two depth steps)."""
    march_refine: int = 6
    """pinhole 'march': bisection steps on the first crossing."""
    terminator: str = "sqrt"
    """cos θ of 'ratio' models where the light's line straddles the model's silhouette seen
    from the light (the terminator) in a slab with boundary codes: 'sqrt' scales the ratio
    blended over the hit samples by sqrt(x / x̄), x the line's interpolated distance to the
    silhouette and x̄ the hit samples' (`terminator_factor`); 'blend' keeps the blend
    (docs/design.md §5.4). Without boundary codes the blend either way."""


@dataclass
class _Lut:
    """One slab prepared for lookups: flat arrays indexed by ((s*Nt + t)*Nu + u)*Nv + v."""

    slab: Slab
    chan: np.ndarray  # (R, C) float32: R, G, B in [0,1], then ratio (1) or octahedral (2) in [-1,1]
    depth: np.ndarray  # (R,) float32 metres along the unit ray from its uv crossing; NaN = MISS
    hit: np.ndarray  # (R,) bool
    step: float  # depth quantisation step, metres
    cell: float  # uv cell size, metres (the larger of the two axes)
    pinhole: bool = False  # st is 1x1: a single perspective image
    flat: bool = False  # every hit on the uv plane
    bnd: np.ndarray | None = None  # (R,) uint8 boundary codes (coverage 'auto' and the slab has them), else None
    table: np.ndarray | None = None  # (2**bits,) float32: boundary code → signed distance, uv cells


@dataclass
class _Model:
    name: str
    kind: str
    bmin: np.ndarray
    bmax: np.ndarray
    luts: dict  # slab name -> _Lut
    slabs: dict  # slab name -> Slab


def is_flat(sf, cell: float, options: RenderOptions) -> bool:
    """Every hit of the slab lies on its uv plane, within two depth steps (a wall, a floor
    modelled as a plane): lookups there need no depth correction and the surface cannot
    shadow itself."""
    # The distance from the uv plane counts, not the spread, and not in uv cells: a thin box's
    # top face lies flat 2.5 cm above its uv plane, and a plain lookup reads the point beside
    # the hit by that depth over tan(elevation): 14 cm for a ray 10° above the floor. The
    # distance is linear in the code, so its largest value is at the lowest or highest hit
    # code (sf.hit_codes(), which a slab not decoded yet states: lftools.codec.access).
    codes = np.asarray(sf.hit_codes(), np.float64)
    far = float(np.abs(sf.depth_offset + sf.depth_scale * codes).max()) if codes.size else 0.0
    return far <= 2 * sf.depth_scale


def is_pinhole(sf, cell: float, options: RenderOptions) -> bool:
    """A 1x1 st slab needs depth correction unless it is flat (then the plain lookup is exact)."""
    return tuple(sf.slab.st_res) == (1, 1) and not is_flat(sf, cell, options)


def boundary_table(bits: int, radius_cells: float) -> np.ndarray:
    """(2**bits,) float32: every boundary code's signed distance to the silhouette, uv cells."""
    return dequantize_boundary(np.arange(1 << bits), bits=bits, radius_cells=radius_cells)


def with_boundary(lut: _Lut, sf, options: RenderOptions) -> _Lut:
    """lut with the boundary codes of its SlabFields sf under coverage 'auto' (where sf has
    them), without any under 'classic'; the other arrays are shared, not copied."""
    if options.coverage == "auto" and sf.boundary is not None:
        return replace(lut, bnd=sf.boundary.reshape(-1), table=boundary_table(sf.boundary_bits, sf.boundary_radius_cells))
    return replace(lut, bnd=None, table=None)


def prepare_model(mf: ModelFields, options: RenderOptions) -> _Model:
    """A model's slabs as flat lookup arrays (_Lut); boundary codes only under coverage 'auto'."""
    luts, slabs = {}, {}
    for name, sf in mf.slabs.items():
        amb = sf.ambient.reshape(-1, 3).astype(np.float32) / 255.0
        if mf.diffuse_kind == "ratio":
            dif = sf.diffuse.reshape(-1, 1).astype(np.float32) / 255.0
        else:
            dif = sf.diffuse.reshape(-1, 2).astype(np.float32) / 127.5 - 1.0
        depth = sf.depth_m().reshape(-1).astype(np.float32)
        s = sf.slab
        cell = float(max(2 * s.uv_half[0] / s.uv_res[0], 2 * s.uv_half[1] / s.uv_res[1]))
        lut = _Lut(s, np.concatenate([amb, dif], axis=1), depth, np.isfinite(depth), float(sf.depth_scale), cell,
                   pinhole=is_pinhole(sf, cell, options), flat=is_flat(sf, cell, options))
        luts[name] = with_boundary(lut, sf, options)
        slabs[name] = s
    return _Model(mf.name, mf.diffuse_kind, np.asarray(mf.bounds_min, float), np.asarray(mf.bounds_max, float), luts, slabs)


# ---------------------------------------------------------------------------------------
# Lookups


def _axis_corners(g: np.ndarray, n: int, mode: str):
    """Integer sample indices and weights along one axis: (N, k) each, k = 1 or 2."""
    if mode == "nearest":
        i = np.clip(np.rint(g), 0, n - 1).astype(np.int64)
        return i[:, None], np.ones((len(g), 1))
    i0 = np.floor(g)
    f = g - i0
    i0 = i0.astype(np.int64)
    i = np.stack([np.clip(i0, 0, n - 1), np.clip(i0 + 1, 0, n - 1)], axis=1)
    f = np.where(i[:, 0] == i[:, 1], 0.0, f)  # clamped to one sample: all weight on it
    w = np.stack([1 - f, f], axis=1)
    return i, w


def _combine(ia, wa, ib, wb, nb):
    """Outer product of two axes' corners: flat index ia*nb + ib and weight wa*wb, (N, ka*kb)."""
    idx = (ia[:, :, None] * nb + ib[:, None, :]).reshape(len(ia), -1)
    w = (wa[:, :, None] * wb[:, None, :]).reshape(len(ia), -1)
    return idx, w


def _uv_corners(lut: _Lut, gu, gv, mode):
    """uv corner indices and weights; corners outside the grid are flagged (they are MISS)."""
    nu, nv = lut.slab.uv_res
    iu, wu = _axis_corners(gu, nu, "nearest" if mode == "nearest" else "linear")
    iv, wv = _axis_corners(gv, nv, "nearest" if mode == "nearest" else "linear")
    idx, w = _combine(iu, wu, iv, wv, nv)
    inside = ((gu >= -0.5) & (gu <= nu - 0.5) & (gv >= -0.5) & (gv <= nv - 0.5))
    return idx, w, inside


def _blend(lut: _Lut, idx, w, valid, want_chan: bool):
    """Coverage-aware blend of samples idx (N, K) with weights w (N, K); valid (N, K) masks
    samples allowed to count as hits. Returns hit (N,), depth (N,), chan (N, C) or None, coverage."""
    h = lut.hit[idx] & valid
    wh = np.where(h, w, 0.0)
    cov = wh.sum(axis=1)
    hit = cov >= 0.5 - 1e-9
    norm = np.where(cov > 0, cov, 1.0)
    dep = lut.depth[idx]
    depth = np.where(h, dep, 0.0)
    depth = (wh * depth).sum(axis=1) / norm
    chan = None
    if want_chan:
        chan = np.einsum("nk,nkc->nc", wh, lut.chan[idx]) / norm[:, None]
    return hit, depth, chan, cov


def _sdf(lut: _Lut, idx, w, valid):
    """Interpolated signed distance to the silhouette (N,), uv cells, > 0 inside, of samples
    idx (N, K) with weights w (N, K); samples off the grid read the clamp's outside value."""
    return (w * np.where(valid, lut.table[lut.bnd[idx]], lut.table[0])).sum(axis=1)


def terminator_factor(lut: _Lut, idx, w, valid, margin, cov) -> np.ndarray:
    """(N,) factor on the ratio blended over the hit samples of lookups idx (N, K) with
    weights w (N, K) (`_sdf`'s arguments; margin (N,) its result, cov (N,) the hit samples'
    weight): sqrt(x / x̄) where the lookup hits and some sample of positive weight misses, x =
    margin the line's distance to the silhouette and x̄ = Σ w·x_k / cov over the hit samples
    (uv cells, all > 0); 1 elsewhere.

    Near a smooth silhouette seen along d, n·(−d) rises like the square root of the distance
    from it, so the blend of the hit samples, which lie x̄ inside, reads cos θ at x̄, not at
    the line's x < x̄ (the light leak of docs/design.md §5.4)."""
    h = lut.hit[idx] & valid
    straddle = ((~h) & (w > 0)).any(axis=1) & (margin > 0) & (cov > 0)
    xbar = (np.where(h, w, 0.0) * lut.table[lut.bnd[idx]]).sum(axis=1) / np.where(cov > 0, cov, 1.0)
    return np.where(straddle, np.sqrt(np.clip(margin, 0.0, None) / np.where(straddle, xbar, 1.0)), 1.0)


def lookup(lut: _Lut, origins: np.ndarray, dirs: np.ndarray, *, mode: str = "quadrilinear", want_chan: bool = True,
           options: RenderOptions | None = None, terminator: bool = False):
    """Interpolate a slab along lines (model frame). dirs must be unit, facing the slab.

    The hit: with boundary codes (lut.bnd) the interpolated signed distance is > 0 and some
    sample hits; without, the coverage reaches 1/2 (the paper's). Values are blended over
    the samples that hit either way. A pinhole slab (1x1 st, not flat) is depth-corrected
    here (pinhole 'classic'; 'march' goes through `pinhole_march`, LightFieldRenderer._lookup_one).
    terminator: the diffuse column is a ratio read along a light's line: with boundary codes
    and RenderOptions.terminator 'sqrt' it is scaled by `terminator_factor`.
    Returns hit (N,) bool, t (N,) ray parameter of the surface point (metres from origin along
    dirs), chan (N, C) float (ambient RGB then diffuse), margin (N,): how far inside the
    silhouette the line passes, > 0 for a hit (the signed distance in uv cells with boundary
    codes, else 2 × (coverage - 1/2)).
    """
    options = options or RenderOptions()
    s = lut.slab
    u, v, ss, tt, lam = s.intersect(origins, dirs)
    gu, gv, gs, gt = s.to_grid(u, v, ss, tt)
    ns, nt = s.st_res
    nuv = s.uv_res[0] * s.uv_res[1]
    st_mode = "nearest" if mode in ("nearest", "bilinear-uv") else "linear"
    i_s, w_s = _axis_corners(gs, ns, st_mode)
    i_t, w_t = _axis_corners(gt, nt, st_mode)
    st_idx, st_w = _combine(i_s, w_s, i_t, w_t, nt)  # (N, kst)
    uv_idx, uv_w, inside = _uv_corners(lut, gu, gv, mode)  # (N, kuv)
    idx = (st_idx[:, :, None] * nuv + uv_idx[:, None, :]).reshape(len(u), -1)
    w = (st_w[:, :, None] * uv_w[:, None, :]).reshape(len(u), -1)
    valid = np.broadcast_to(inside[:, None], idx.shape)
    hit, depth, chan, cov = _blend(lut, idx, w, valid, want_chan or lut.pinhole)
    if lut.pinhole:
        # A 1x1 st slab is one perspective depth image: without reprojection through the
        # depth every lookup off the uv plane reads another surface point, and coverage
        # read at the ray's own uv crossing is not the silhouette.
        hit, depth, chan, cov = _depth_corrected(lut, origins, dirs, lam, st_idx, st_w, depth, cov, hit, chan, options,
                                                 coverage="agreement")
        return hit, lam + depth, (chan if want_chan else None), 2 * (cov - 0.5)
    margin = 2 * (cov - 0.5)
    if lut.bnd is not None:
        margin = _sdf(lut, idx, w, valid)
        hit = (margin > 0) & (cov > 0)
    factor = None
    if terminator and want_chan and lut.bnd is not None and options.terminator == "sqrt":
        factor = terminator_factor(lut, idx, w, valid, margin, cov)
    if mode == "depth-corrected":
        hit, depth, chan, cov = _depth_corrected(lut, origins, dirs, lam, st_idx, st_w, depth, cov, hit, chan, options,
                                                 coverage=options.dc_coverage)
        if lut.bnd is None or options.dc_coverage == "agreement":
            margin = 2 * (cov - 0.5)
    if factor is not None:
        chan[:, 3] *= factor
    return hit, lam + depth, (chan if want_chan else None), margin


def _depth_corrected(lut: _Lut, o, d, lam, st_idx, st_w, z0, cov0, hit0, chan0, options: RenderOptions, coverage: str):
    """Lumigraph-style depth correction.

    For each of the 4 neighbouring st samples k, find the uv where the ray from st sample k
    through the view ray's surface point P crosses the uv plane, and interpolate that st
    view bilinearly there (coverage-aware). Sample k *agrees* when its interpolated depth
    along its own ray equals P's, within `consistency_cells` uv cells + 2 depth steps; a
    sample that sees another surface is occluded there and is not blended. P starts at the
    quadrilinear depth and moves along the view ray by secant steps (`dc_iterations`).
    With coverage 'agreement' the ray hits when the agreeing st weight reaches 1/2, so silhouettes come from the
    depth field itself rather than from coverage blended across the coarse st grid; with
    'quadrilinear' the plain lookup's hit0 (N,) decides (its coverage, or its signed distance).
    """
    s = lut.slab
    a = s.axis
    b0, b1 = s.in_plane
    c = np.asarray(s.center)
    n = len(o)
    nt = s.st_res[1]
    nu, nv = s.uv_res
    nuv = nu * nv
    ss_all, ts_all = s.sample_coords("st")
    kst = st_idx.shape[1]
    sp = np.empty((n, kst, 3))
    sp[..., a] = c[a] + s.sign * s.distance
    sp[..., b0] = c[b0] + ss_all[st_idx // nt]
    sp[..., b1] = c[b1] + ts_all[st_idx % nt]
    tol = options.consistency_cells * lut.cell + 2 * lut.step
    started = cov0 > 0
    if lut.pinhole:
        # A ray whose own uv crossing reads MISS may still hit what the pinhole saw: a grazing
        # ray on a thin model (a box floor) or a ray from a camera close to the model crosses
        # the uv plane beyond the surface it hits. It starts where it enters the model's box.
        t_in, t_out = _box_hits(o, d, c - np.asarray(s.half), c + np.asarray(s.half), pad=0.0)
        late = ~started & (t_out >= np.maximum(t_in, 0.0))
        z0 = np.where(late, np.maximum(t_in, 0.0) - lam, z0)
        started = started | late

    def evaluate(z, want):
        """Per st neighbour: hit, error (its depth minus P's along its ray), values."""
        p = o + (lam + z)[:, None] * d
        ray = p[:, None, :] - sp
        length = np.linalg.norm(ray, axis=-1)
        dk = ray / length[..., None]
        lam_k = (c[a] - sp[..., a]) / dk[..., a]
        uk = sp[..., b0] + lam_k * dk[..., b0] - c[b0]
        vk = sp[..., b1] + lam_k * dk[..., b1] - c[b1]
        gu = (uk + s.uv_half[0]) / (2 * s.uv_half[0]) * nu - 0.5
        gv = (vk + s.uv_half[1]) / (2 * s.uv_half[1]) * nv - 0.5
        uv_idx, uv_w, inside = _uv_corners(lut, gu.reshape(-1), gv.reshape(-1), "linear")
        flat = (st_idx.reshape(-1, 1) * nuv + uv_idx)
        valid = np.broadcast_to(inside[:, None], flat.shape)
        hk, dkk, ck, _ = _blend(lut, flat, uv_w, valid, want)
        hk = hk.reshape(n, kst)
        err = np.where(hk, dkk.reshape(n, kst) - (length - lam_k), 0.0)
        return hk, err, ck

    def residual(hk, err):
        # Mean error over the neighbours that agree, else over all that see a surface.
        agree = hk & (np.abs(err) <= tol) & (st_w > 0)
        wm = np.where(agree.any(axis=1, keepdims=True), np.where(agree, st_w, 0.0), np.where(hk, st_w, 0.0))
        norm = wm.sum(axis=1)
        return np.where(norm > 0, (wm * err).sum(axis=1) / np.where(norm > 0, norm, 1), 0.0), norm > 0

    # Secant iteration on f(z) = (depth seen by the neighbours) - (P's depth along their rays):
    # the plain fixed-point step z += f converges slowly when the view ray and the st rays
    # meet at a large angle (a 1x1 st slab seen from elsewhere).
    z_prev = np.where(started, z0, 0.0)
    hk, err, _ = evaluate(z_prev, False)
    f_prev, ok = residual(hk, err)
    z = z_prev + f_prev
    for _ in range(options.dc_iterations):
        hk, err, _ = evaluate(z, False)
        f, ok = residual(hk, err)
        ok &= np.abs(f) > DC_CONVERGED * tol  # converged rays stay put (the fast path stops)
        denom = f - f_prev
        step = np.where(np.abs(denom) > 1e-12, -f * (z - z_prev) / np.where(np.abs(denom) > 1e-12, denom, 1.0), f)
        step = np.clip(step, -4 * tol, 4 * tol)  # a secant through a silhouette jump can shoot off
        z_prev, f_prev = z, f
        z = z + np.where(ok, step, 0.0)
    hk, err, ck = evaluate(z, True)
    agree = hk & (np.abs(err) <= tol)
    wa = np.where(agree, st_w, 0.0)
    cov = wa.sum(axis=1)
    norm = np.where(cov > 0, cov, 1.0)
    chan = np.einsum("nk,nkc->nc", wa, ck.reshape(n, kst, -1)) / norm[:, None]
    z = z + (wa * err).sum(axis=1) / norm
    if coverage == "quadrilinear":
        # The plain lookup's hit decision; corrected values where samples agree.
        hit = hit0
        fall = hit & (cov <= 0)
        z = np.where(fall, z0, z)
        chan = np.where(fall[:, None], chan0, chan)
        return hit, z, chan, cov0
    hit = started & (cov >= 0.5 - 1e-9)
    return hit, z, chan, cov


def pinhole_march(lut: _Lut, o, d, t0, t1, *, steps: int, refine: int, tol: float, want_chan: bool):
    """Ray-march lines through a 1x1 st slab's depth image (reprojection by depth).

    Points P(λ) = o + λ d (o, d (N, 3), d unit), λ from t0 to t1 (N,) (the line's part inside
    the model box), are projected into the slab's single perspective image from its st point
    S; the image's depth (bilinear, coverage-aware) puts the surface seen through P at
    distance z from S. P is *behind* that surface when it hits there and z <= |P - S|. The
    first of `steps` + 1 samples that goes behind is refined by `refine` bisection steps; the
    line hits when the surface there agrees with P (|z - |P - S|| <= tol, metres). A line
    that goes behind a surface S sees in front of P (a part of the model S never sees, or the
    space behind it) does not agree: it misses in this slab, and
    LightFieldRenderer._slab_lookup asks the model's other slabs. With boundary codes
    (lut.bnd) the image's own silhouette is the interpolated distance's zero.

    Returns hit (N,), t (N,) ray parameter of the surface (where hit), chan (N, C) (where
    hit; 0 elsewhere) or None.
    """
    s = lut.slab
    a = s.axis
    b0, b1 = s.in_plane
    c = np.asarray(s.center)
    ss, ts = s.sample_coords("st")
    S = s.plane_point("st", ss[0], ts[0])
    nu, nv = s.uv_res

    def probe(lam, want, sel):
        p = o[sel] + lam[:, None] * d[sel]
        k = p - S
        length = np.linalg.norm(k, axis=1)
        k = k / length[:, None]
        lam_k = (c[a] - S[a]) / k[:, a]
        gu = (S[b0] + lam_k * k[:, b0] - c[b0] + s.uv_half[0]) / (2 * s.uv_half[0]) * nu - 0.5
        gv = (S[b1] + lam_k * k[:, b1] - c[b1] + s.uv_half[1]) / (2 * s.uv_half[1]) * nv - 0.5
        idx, w, inside = _uv_corners(lut, gu, gv, "linear")
        valid = np.broadcast_to(inside[:, None], idx.shape)
        hk, dep, chan, cov = _blend(lut, idx, w, valid, want)
        if lut.bnd is not None:
            hk = (_sdf(lut, idx, w, valid) > 0) & (cov > 0)
        err = np.where(hk, lam_k + dep - length, np.inf)  # > 0: P in front of the surface S sees
        return hk & (err <= 0), err, chan

    n = len(o)
    frac = np.arange(steps + 1) / steps
    lams = t0[:, None] + (t1 - t0)[:, None] * frac[None, :]
    # The first sample behind a surface; a line is not probed further once it has one.
    first = np.zeros(n, np.int64)
    todo = np.arange(n)
    for j in range(steps + 1):
        if todo.size == 0:
            break
        b = probe(lams[todo, j], False, todo)[0]
        first[todo[b]] = j
        todo = todo[~b]
    found = np.ones(n, bool)
    found[todo] = False
    f = np.flatnonzero(found)  # only these can hit: refined by bisection
    hit = np.zeros(n, bool)
    hi = lams[:, 0].copy()
    chan = np.zeros((n, lut.chan.shape[1])) if want_chan else None
    if f.size:
        fj = first[f]
        lo = np.where(fj > 0, lams[f, np.maximum(fj - 1, 0)], t0[f])
        top = lams[f, fj]
        for _ in range(refine):
            mid = 0.5 * (lo + top)
            b, _, _ = probe(mid, False, f)
            lo, top = np.where(b, lo, mid), np.where(b, mid, top)
        b, err, ch = probe(top, want_chan, f)
        hit[f] = b & (np.abs(err) <= tol)
        hi[f] = top
        if want_chan:
            chan[f] = ch
    return hit, hi, chan


# ---------------------------------------------------------------------------------------
# Geometry helpers


def _box_hits(o: np.ndarray, d: np.ndarray, bmin, bmax, pad: float):
    """Slab-method ray/box intersection. Returns t_enter, t_exit (N,), inf/-inf when missed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t0 = (bmin - pad - o) * inv
        t1 = (bmax + pad - o) * inv
    tmin = np.nanmax(np.minimum(t0, t1), axis=1)
    tmax = np.nanmin(np.maximum(t0, t1), axis=1)
    return tmin, tmax


def view_order(objects, boxes: dict, point) -> np.ndarray:
    """Object indices by distance from `point` (world) to each posed bounding box, nearest
    first: the paper's sorted lists (listObjectsFromView, listObjectsFromLight)."""
    dist = []
    for ob in objects:
        bmin, bmax = boxes[ob.model]
        p = ob.pose.inverse_apply(np.asarray(point, np.float64)[None])[0]
        dist.append(float(np.linalg.norm(p - np.clip(p, bmin, bmax))))
    return np.argsort(dist, kind="stable")


def check_render_inputs(fields: Fields, object_models: dict, options: RenderOptions) -> None:
    """What every light field renderer checks before it builds anything: a known
    interpolation (ConfigError) and light fields for every model the objects use
    (ContainerError)."""
    from lftools.errors import ConfigError
    from lftools.fields.container import ContainerError

    if options.interp not in INTERPOLATORS:
        raise ConfigError(f"unknown interpolation {options.interp!r}; choose from {', '.join(INTERPOLATORS)}")
    if options.coverage not in COVERAGES:
        raise ConfigError(f"unknown coverage {options.coverage!r}; choose from {', '.join(COVERAGES)}")
    if options.pinhole not in PINHOLES:
        raise ConfigError(f"unknown pinhole lookup {options.pinhole!r}; choose from {', '.join(PINHOLES)}")
    if options.terminator not in TERMINATORS:
        raise ConfigError(f"unknown terminator {options.terminator!r}; choose from {', '.join(TERMINATORS)}")
    missing = sorted({m for m in object_models.values() if m not in fields.models})
    if missing:
        raise ContainerError(f"the container has no light fields for model(s) {', '.join(missing)}")


class LightFieldRenderer:
    """Render frames of a dynamic scene from light fields alone.

    EDGE_MODES: it renders every RenderOptions.coverage and .pinhole (make_renderer).

    fields: the baked (or decoded) light fields; object_models: object name → model name
    (from the scene); ambient: (3,) ambient colour.
    """

    EDGE_MODES = True

    def __init__(self, fields: Fields, object_models: dict, ambient, options: RenderOptions | None = None):
        self.options = options or RenderOptions()
        check_render_inputs(fields, object_models, self.options)
        self.models = {name: prepare_model(fields.models[name], self.options) for name in set(object_models.values())}
        self.object_models = dict(object_models)
        self.ambient = np.asarray(ambient, np.float64)

    # -- public ----------------------------------------------------------------------------

    def render(self, frame: Frame) -> RenderResult:
        t0 = time.perf_counter()
        w, h = frame.camera.resolution
        o, d = frame.camera.rays()
        o, d = o.reshape(-1, 3), d.reshape(-1, 3)
        n = len(o)
        objs = frame.objects
        best_t = np.full(n, np.inf)
        best_obj = np.full(n, -1, np.int16)
        albedo = np.zeros((n, 3))
        normal = np.zeros((n, 3))  # model-frame normals, for 'normal' models
        # Visit objects nearest first (the paper's listObjectsFromView).
        for i in view_order(objs, {n: (m.bmin, m.bmax) for n, m in self.models.items()}, frame.camera.position):
            ob = objs[i]
            m = self.models[ob.model]
            om, dm = ob.pose.inverse_apply(o[:1]), ob.pose.inverse_apply_dir(d)
            om = np.broadcast_to(om, dm.shape)
            tmin, tmax = _box_hits(om, dm, m.bmin, m.bmax, pad=1e-6)
            cand = np.flatnonzero((tmax >= np.maximum(tmin, 0)) & (np.maximum(tmin, 0) < best_t))
            if cand.size == 0:
                continue
            hit, t, chan = self._view_lookup(m, om[cand], dm[cand])
            better = hit & (t > 0) & (t < best_t[cand])
            sel = cand[better]
            best_t[sel] = t[better]
            best_obj[sel] = i
            albedo[sel] = chan[better, :3]
            if m.kind == "normal":
                normal[sel] = oct_decode(chan[better, 3:5])
        rgb = np.zeros((n, 3))
        lights = frame.lights
        shadow = np.zeros((len(lights), n), bool)
        cast = np.zeros((len(lights), n), bool)
        hit_px = np.flatnonzero(best_obj >= 0)
        rgb[hit_px] = self.ambient * albedo[hit_px]
        p_world = o[hit_px] + best_t[hit_px, None] * d[hit_px]
        for li, light in enumerate(lights):
            if not light.on:
                continue
            scale = light_scale(light, p_world)
            lit_px = hit_px[scale > 0]
            if lit_px.size == 0:
                continue
            cos = np.zeros(n)
            vis = np.ones(n, bool)
            for i in np.unique(best_obj[lit_px]):
                sel = lit_px[best_obj[lit_px] == i]
                ob = objs[i]
                m = self.models[ob.model]
                pm = ob.pose.inverse_apply(o[sel] + best_t[sel, None] * d[sel])
                lm = ob.pose.inverse_apply(light.position[None])[0]
                c, v = self._light_lookup(m, lm, pm, normal[sel] if m.kind == "normal" else None)
                cos[sel] = c
                vis[sel] = v
            facing = lit_px[(cos[lit_px] > 0) & vis[lit_px]]
            # Shadows cast by the other objects, nearest to the light first, early termination.
            self._occluders(frame, light, facing, o, d, best_t, best_obj, vis)
            cast[li, facing] = ~vis[facing]
            shadow[li, lit_px] = ~((cos[lit_px] > 0) & vis[lit_px])
            term = cos[lit_px] * vis[lit_px] * scale[scale > 0]
            rgb[lit_px] += term[:, None] * light.color[None, :] * albedo[lit_px]
        bg = best_obj < 0
        rgb[bg] = self.options.background
        dt = time.perf_counter() - t0
        return RenderResult(rgb=rgb.reshape(h, w, 3).astype(np.float32), object_id=best_obj.reshape(h, w),
                            shadow=shadow.reshape(len(lights), h, w), seconds=dt,
                            extra={"t": np.where(bg, np.inf, best_t).reshape(h, w),
                                   "cast_shadow": cast.reshape(len(lights), h, w)})

    # -- internals ---------------------------------------------------------------------------

    def _lookup_one(self, m: _Model, name: str, o: np.ndarray, d: np.ndarray, want_chan: bool, terminator: bool = False):
        """Lookup of model-frame lines (unit d) in slab `name` of model m: `pinhole_march` for
        a pinhole slab under pinhole 'march', else `lookup` (terminator: as there). Returns
        hit, t, chan or None, margin (N,)."""
        lut = m.luts[name]
        if not (lut.pinhole and self.options.pinhole == "march"):
            return lookup(lut, o, d, mode=self.options.interp, want_chan=want_chan, options=self.options,
                          terminator=terminator)
        t0, t1 = _box_hits(o, d, m.bmin, m.bmax, pad=1e-6)
        t0 = np.maximum(t0, 0.0)
        hit = np.zeros(len(o), bool)
        t = np.full(len(o), np.inf)
        chan = np.zeros((len(o), lut.chan.shape[1])) if want_chan else None
        sel = np.flatnonzero(t1 >= t0)
        if sel.size:
            tol = self.options.march_tol_cells * lut.cell + 2 * lut.step
            h_, t_, c_ = pinhole_march(lut, o[sel], d[sel], t0[sel], t1[sel], steps=self.options.march_steps,
                                       refine=self.options.march_refine, tol=tol, want_chan=want_chan)
            hit[sel], t[sel] = h_, t_
            if want_chan:
                chan[sel] = c_
        return hit, t, chan, np.where(hit, 1.0, -np.inf)

    def _slab_lookup(self, m: _Model, o: np.ndarray, d: np.ndarray, *, want_chan: bool, skip=None, terminator=False):
        """The one lookup of a model's fields that the view, self-shadow and occluder lookups
        share (so shadow edges move with the silhouettes): model-frame lines (unit d) in the
        slab chosen per line (`choose_slab`); under pinhole 'march', lines that miss in a
        pinhole slab are looked up in the model's other pinhole slabs, best facing first.

        skip: optional (n_slabs,) bool, slabs whose lines are not looked up (their caller
        handles them). terminator: the lines come from a light (`lookup`). Returns hit (N,), t (N,), chan (N, C) or None, used (N,) index into names
        of the slab that answered (-1: none faces the line), names, margin (N,) (`lookup`).
        """
        n = len(o)
        idx, names = choose_slab(d, m.slabs)
        hit = np.zeros(n, bool)
        margin = np.full(n, -np.inf)
        t = np.full(n, np.inf)
        chan = np.zeros((n, 5 if m.kind == "normal" else 4)) if want_chan else None
        used = idx.copy()
        for k, name in enumerate(names):
            sel = np.flatnonzero(idx == k)
            if sel.size == 0 or (skip is not None and skip[k]):
                continue
            h_, t_, c_, g_ = self._lookup_one(m, name, o[sel], d[sel], want_chan, terminator)
            hit[sel], t[sel], margin[sel] = h_, t_, g_
            if want_chan:
                chan[sel] = c_
        pin = np.array([m.luts[nm].pinhole for nm in names])
        if self.options.pinhole == "march" and pin.any() and len(names) > 1:
            dn = d / np.linalg.norm(d, axis=1, keepdims=True)
            scores = np.stack([-m.slabs[nm].sign * dn[:, m.slabs[nm].axis] for nm in names], axis=1)
            order = np.argsort(-scores, axis=1, kind="stable")
            todo = (~hit) & (idx >= 0) & pin[np.maximum(idx, 0)]
            for rank in range(1, len(names)):
                alt = order[:, rank]
                ok = todo & (scores[np.arange(n), alt] > FALLBACK_MIN_SCORE) & pin[alt]
                for k in np.unique(alt[ok]):
                    sel = np.flatnonzero(ok & (alt == k))
                    h_, t_, c_, g_ = self._lookup_one(m, names[k], o[sel], d[sel], want_chan, terminator)
                    got = sel[h_]
                    hit[got], t[got], used[got], margin[got] = True, t_[h_], k, g_[h_]
                    if want_chan:
                        chan[got] = c_[h_]
                    todo[got] = False
        return hit, t, chan, used, names, margin

    def _view_lookup(self, m: _Model, o: np.ndarray, d: np.ndarray):
        """Nearest surface along model-frame rays (unit d). Returns hit, t, chan (N, C)."""
        hit, t, chan, _, _, _ = self._slab_lookup(m, o, d, want_chan=True)
        return hit, t, chan

    def _light_lookup(self, m: _Model, lm: np.ndarray, pm: np.ndarray, normals: np.ndarray | None):
        """cos θ and self-visibility of model-frame points pm from a light at lm."""
        wv = pm - lm[None]
        dist = np.linalg.norm(wv, axis=1)
        wd = wv / np.maximum(dist, 1e-12)[:, None]
        names = list(m.slabs)
        # A flat surface cannot shadow itself: cos θ from its stored normal, no lookup.
        skip = np.array([normals is not None and m.luts[nm].flat for nm in names])
        # The ratio channel is cos θ for a light anywhere on this line (no falloff baked).
        hit, t_surf, chan, used, _, margin = self._slab_lookup(m, np.broadcast_to(lm, pm.shape), wd,
                                                               want_chan=normals is None, skip=skip,
                                                               terminator=normals is None)
        faced = used >= 0
        cos = np.zeros(len(pm))
        if normals is None:
            cos = self._ratio_cos(hit, chan, used, margin)
        else:
            cos[faced] = lambert_array(normals[faced], wd[faced])
        # d1 = P's own distance from the light along the line; t_surf the first hit's.
        # The bias grows with the slope of the surface seen from the light: a neighbouring
        # sample one uv cell away sits cell·tan(θ) deeper (or shallower).
        k = np.maximum(used, 0)
        step = np.array([m.luts[nm].step for nm in names])[k]
        cell = np.array([m.luts[nm].cell for nm in names])[k]
        c = np.clip(cos, 1e-3, 1.0)
        tan = np.minimum(np.sqrt(1 - c * c) / c, self.options.shadow_slope_max)
        bias = self.options.shadow_bias_steps * step + self.options.shadow_bias_cells * cell * tan
        vis = ~(hit & faced & (t_surf < dist - bias))
        return cos, vis

    def _ratio_cos(self, hit, chan, used, margin):
        """cos θ of 'ratio' model points from their self-shadow lookup (`_slab_lookup`'s
        hit, chan, used, margin): the ratio channel where the line hits the model, else 0."""
        return np.where(hit, chan[:, 3], 0.0)

    def _occluders(self, frame: Frame, light, px, o, d, best_t, best_obj, vis):
        """Clear vis[px] where another object's depth field has a hit between light and P."""
        if px.size == 0:
            return
        objs = frame.objects
        pw = o[px] + best_t[px, None] * d[px]
        lw = light.position
        for j in view_order(objs, {n: (m.bmin, m.bmax) for n, m in self.models.items()}, lw):
            ob = objs[j]
            m = self.models[ob.model]
            todo = np.flatnonzero(vis[px] & (best_obj[px] != j))
            if todo.size == 0:
                break
            lm = ob.pose.inverse_apply(lw[None])[0]
            pm = ob.pose.inverse_apply(pw[todo])
            seg = pm - lm[None]
            dist = np.linalg.norm(seg, axis=1)
            wd = seg / np.maximum(dist, 1e-12)[:, None]
            tmin, tmax = _box_hits(np.broadcast_to(lm, seg.shape), wd, m.bmin, m.bmax, pad=1e-6)
            cand = np.flatnonzero((tmax >= np.maximum(tmin, 0)) & (tmin < dist))
            if cand.size == 0:
                continue
            hit, t_surf, _, used, names, _ = self._slab_lookup(m, np.broadcast_to(lm, (cand.size, 3)), wd[cand],
                                                               want_chan=False)
            gap = self.options.occluder_bias_cells * np.array([m.luts[nm].cell for nm in names])[np.maximum(used, 0)]
            blocked = hit & (used >= 0) & (t_surf > 0) & (t_surf < dist[cand] - gap)
            vis[px[todo[cand[blocked]]]] = False


def edge_modes_used(fields: Fields, object_models: dict, options: RenderOptions) -> list[str]:
    """The [edges] modes that `options` switch on for the models the objects use: 'coverage
    auto' where a slab has boundary data, 'pinhole march' where a slab is a pinhole. Empty
    when the options render these fields as the classic modes do."""
    out = []
    slabs = [sf for m in sorted(set(object_models.values())) for sf in fields.models[m].slabs.values()]
    if options.coverage == "auto" and any(sf.has_boundary() for sf in slabs):
        out.append("coverage 'auto'")
    if options.pinhole == "march" and any(is_pinhole(sf, 0.0, options) for sf in slabs):
        out.append("pinhole 'march'")
    return out


def make_renderer(fields: Fields, object_models: dict, ambient, options: RenderOptions | None = None, *,
                  engine: str = "numba"):
    """The light field renderer by engine name: 'numba' (fast, lftools.render.numba_engine) or
    'numpy' (this module, the reference the fast one is tested against).

    An engine class without a true `EDGE_MODES` attribute renders the classic modes only:
    where `edge_modes_used` names a mode for these fields, the numpy reference renders them
    instead, with a one-line note on stderr (not under LFTOOLS_QUIET)."""
    import os
    import sys

    from lftools.errors import ConfigError
    from lftools.registry import renderer_class

    options = options or RenderOptions()
    try:
        cls = renderer_class(engine)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if not getattr(cls, "EDGE_MODES", False):
        check_render_inputs(fields, object_models, options)
        modes = edge_modes_used(fields, object_models, options)
        if modes:
            if not os.environ.get("LFTOOLS_QUIET"):
                print(f"lftools: note: engine {engine!r} has no {' or '.join(modes)}: rendering with the numpy reference",
                      file=sys.stderr)
            cls = LightFieldRenderer
    return cls(fields, object_models, ambient, options)
