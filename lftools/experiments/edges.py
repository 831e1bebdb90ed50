"""Silhouettes and shadow edges below one sample: a study of boundary reconstructions (issue [edges]).

Prototype, not library: the reconstructions here are switched on in `EdgeRenderer`, a
subclass of the numpy reference renderer (`lftools.render.reference.LightFieldRenderer`);
the reference itself is unchanged. Every lookup of a model's fields (the view ray, the
self-shadow ray and the cast-shadow ray of every occluder) goes through one method,
`EdgeRenderer._slab_lookup`, so shadows use the same coverage decision as the silhouettes.

Coverage reconstructions (`EdgeOptions.coverage`):

- ``classic``: the paper's, as the reference renders it: quadrilinear weights of the samples
  that hit, hit when they reach 1/2.
- ``sdf``: a baked per-ray signed distance to the silhouette in the uv plane of its own st
  view (`lftools.fields.boundary`), interpolated quadrilinearly and thresholded at 0; the
  values (colour, ratio, depth) are still blended over the samples that hit.
- ``coarse-sdf``: the same, with the distance computed from the baked hit flags alone (no
  new data; isolates interpolating a distance from knowing where the edge is).

`EdgeOptions.pinhole` = 'march': a 1x1 st slab (not flat) is ray-marched through its one
depth image (`pinhole_march`), reading that image's silhouette from its boundary data when
there is some, instead of the reference's depth correction.

`EdgeOptions.pinhole_fallback`: a 1x1 st slab is one perspective image; a ray that misses
in the slab chosen for its direction is looked up in the model's other slabs, best facing
first (reprojection by depth into the other pinholes: the surface the chosen one never sees).

`main()` (``python -m lftools.experiments.edges``) bakes the boundary data of the benchmark
into /tmp/edges/ (once), renders every variant against cached ground-truth frames and
prints the table of docs/edges-study.md.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lftools.fields.boundary import (BOUNDARY_BITS, BOUNDARY_RADIUS_CELLS, band_cells, dequantize_boundary,
                                     quantize_boundary)
from lftools.fields.slabs import choose_slab
from lftools.render.reference import (LightFieldRenderer, RenderOptions, _axis_corners, _blend, _box_hits, _combine,
                                      check_render_inputs,
                                      _uv_corners, lookup, view_order)

COVERAGES = ("classic", "sdf", "coarse-sdf")
FALLBACK_MIN_SCORE = 0.05
"""A fallback slab must face the ray by at least this cosine (its uv crossing is finite)."""


@dataclass(frozen=True)
class EdgeOptions:
    coverage: str = "classic"
    """classic | sdf | coarse-sdf (see the module docstring)."""
    bits: int = BOUNDARY_BITS
    """Bits per ray of the quantised signed distance."""
    radius_cells: float = BOUNDARY_RADIUS_CELLS
    """Clamp of the signed distance, uv cells."""
    pinhole: str = "classic"
    """Lookup in 1x1 st slabs: 'classic' (the reference: depth-corrected from the plain
    lookup's depth, only where the plain lookup has coverage) or 'march' (`pinhole_march`)."""
    pinhole_fallback: bool = False
    """Look rays that miss in a 1x1 st slab up in the model's other slabs."""
    grazing_cells: float = 0.0
    """Self-shadow lookups of 'ratio' models: where the line from the light misses the model
    by less than this many uv cells (interpolated distance; classic: 2 × (coverage - 1/2)),
    P is taken as lit at grazing incidence, cos θ = `grazing_cos`, instead of unlit (the
    classic reading, cos θ = 0). P lies on the model, so a near miss is the light's
    silhouette (the terminator) placed a little off. 0: off."""
    grazing_cos: float = 1e-3
    """cos θ of a grazing point (see grazing_cells): lit for the shadow mask, dark in colour.
    Not the samples' ratio: near a curved silhouette cos θ rises like the square root of the
    distance from it, so the samples inside read far more than P gets (a light leak)."""
    march_steps: int = 24
    """pinhole 'march': samples along the ray's part inside the model box."""
    march_tol_cells: float = 1.5
    """pinhole 'march': agreement tolerance, uv cells (plus two depth steps)."""
    march_refine: int = 6
    """pinhole 'march': bisection steps on the first crossing."""


def coarse_boundary(hit: np.ndarray, *, radius_cells: float = BOUNDARY_RADIUS_CELLS, cell_uv=(1.0, 1.0)) -> np.ndarray:
    """Signed distance from the baked hit flags alone: (Ns, Nt, Nu, Nv) float32 cells, the
    boundary half-way between a hit and a miss sample."""
    from scipy.ndimage import distance_transform_edt

    out = np.where(hit, radius_cells, -radius_cells).astype(np.float32)
    band = band_cells(hit)
    samp = (cell_uv[0] / max(cell_uv), cell_uv[1] / max(cell_uv))
    for s, t in zip(*np.nonzero(band.any(axis=(2, 3)))):
        h = hit[s, t]
        val = np.where(h, distance_transform_edt(h, sampling=samp), -distance_transform_edt(~h, sampling=samp))
        val = val - np.sign(val) * 0.5 * min(samp)
        out[s, t] = np.clip(val, -radius_cells, radius_cells)
    return out


def sdf_lookup(lut, table: np.ndarray, codes: np.ndarray, origins, dirs, *, mode: str, want_chan: bool):
    """`reference.lookup` with the hit decided by the interpolated signed distance.

    codes: (R,) uint8 boundary codes of the slab (flat, the _Lut order); table: (2**bits,)
    float32 their distances in cells. Returns hit, t, chan (or None), sdf (N,) in cells.
    """
    s = lut.slab
    u, v, ss, tt, lam = s.intersect(origins, dirs)
    gu, gv, gs, gt = s.to_grid(u, v, ss, tt)
    ns, nt = s.st_res
    nuv = s.uv_res[0] * s.uv_res[1]
    st_mode = "nearest" if mode in ("nearest", "bilinear-uv") else "linear"
    i_s, w_s = _axis_corners(gs, ns, st_mode)
    i_t, w_t = _axis_corners(gt, nt, st_mode)
    st_idx, st_w = _combine(i_s, w_s, i_t, w_t, nt)
    uv_idx, uv_w, inside = _uv_corners(lut, gu, gv, mode)
    idx = (st_idx[:, :, None] * nuv + uv_idx[:, None, :]).reshape(len(u), -1)
    w = (st_w[:, :, None] * uv_w[:, None, :]).reshape(len(u), -1)
    valid = np.broadcast_to(inside[:, None], idx.shape)
    _, depth, chan, cov = _blend(lut, idx, w, valid, want_chan)
    # Off the grid the ray misses: the distance there is the clamp's (outside).
    dist = np.where(valid, table[codes[idx]], table[0])
    sdf = (w * dist).sum(axis=1)
    hit = (sdf > 0) & (cov > 0)
    return hit, lam + depth, chan, sdf


def pinhole_march(lut, o, d, t0, t1, *, steps: int, refine: int, tol: float, want_chan: bool, table=None, codes=None):
    """Ray-march a line through a 1x1 st slab's depth image (reprojection by depth).

    Points P(λ) = o + λ d, λ from t0 to t1 (N,) (the line's part inside the model box), are
    projected into the slab's single perspective image from its st point S; the image's
    depth (bilinear, coverage-aware) puts the surface seen through P at distance z from S.
    P is *behind* that surface when it hits there and z <= |P - S|. The first step that goes
    behind is refined by bisection; the line hits when the surface there agrees with P
    (|z - |P - S|| <= tol). A line that goes behind a surface S sees in front of P (a part
    of the model S never sees, or the space behind it) does not agree: it misses in this
    slab, and `EdgeRenderer` asks the model's other slabs. With the slab's boundary codes
    (and their table), the image's own silhouette is the interpolated distance's zero.

    Returns hit (N,), t (N,) ray parameter of the surface, chan (N, C) or None.
    """
    s = lut.slab
    a = s.axis
    b0, b1 = s.in_plane
    c = np.asarray(s.center)
    ss, ts = s.sample_coords("st")
    S = s.plane_point("st", ss[0], ts[0])
    nu, nv = s.uv_res

    def probe(lam, want):
        p = o + lam[:, None] * d
        k = p - S
        length = np.linalg.norm(k, axis=1)
        k = k / length[:, None]
        lam_k = (c[a] - S[a]) / k[:, a]
        gu = (S[b0] + lam_k * k[:, b0] - c[b0] + s.uv_half[0]) / (2 * s.uv_half[0]) * nu - 0.5
        gv = (S[b1] + lam_k * k[:, b1] - c[b1] + s.uv_half[1]) / (2 * s.uv_half[1]) * nv - 0.5
        idx, w, inside = _uv_corners(lut, gu, gv, "linear")
        valid = np.broadcast_to(inside[:, None], idx.shape)
        hk, dep, chan, cov = _blend(lut, idx, w, valid, want)
        if codes is not None:
            hk = ((w * np.where(valid, table[codes[idx]], table[0])).sum(axis=1) > 0) & (cov > 0)
        err = np.where(hk, lam_k + dep - length, np.inf)  # > 0: P in front of the surface S sees
        return hk & (err <= 0), err, chan

    n = len(o)
    frac = np.arange(steps + 1) / steps
    lams = t0[:, None] + (t1 - t0)[:, None] * frac[None, :]
    behind = np.zeros((n, steps + 1), bool)
    for j in range(steps + 1):
        behind[:, j] = probe(lams[:, j], False)[0]
    first = np.argmax(behind, axis=1)
    found = behind[np.arange(n), first]
    lo = np.where(first > 0, lams[np.arange(n), np.maximum(first - 1, 0)], t0)
    hi = lams[np.arange(n), first]
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        b, _, _ = probe(mid, False)
        lo, hi = np.where(b, lo, mid), np.where(b, mid, hi)
    b, err, chan = probe(hi, want_chan)
    hit = found & b & (np.abs(err) <= tol)
    return hit, hi, chan


class EdgeRenderer(LightFieldRenderer):
    """The reference renderer with a switchable coverage reconstruction (EdgeOptions).

    boundary: {model: {slab: (Ns, Nt, Nu, Nv) float32 signed distance, cells}} for
    coverage 'sdf', quantised here by `edge.bits` / `edge.radius_cells` (slabs without one
    use the classic lookup; a pinhole's is read by its ray-march, pinhole='march').
    coverage 'coarse-sdf' derives the distance of every slab but the 1x1 ones from the hit flags.
    share: another LightFieldRenderer of the same fields whose prepared models are reused
    (the prepared arrays are ~25 B/ray; one copy serves every variant).
    """

    def __init__(self, fields, object_models, ambient, options: RenderOptions | None = None, *,
                 edge: EdgeOptions = EdgeOptions(), boundary: dict | None = None, share: LightFieldRenderer | None = None):
        if share is None:
            super().__init__(fields, object_models, ambient, options)
        else:
            self.options = options or share.options
            check_render_inputs(fields, object_models, self.options)
            self.models, self.object_models, self.ambient = share.models, share.object_models, share.ambient
        if edge.coverage not in COVERAGES:
            raise ValueError(f"unknown coverage {edge.coverage!r}; choose from {', '.join(COVERAGES)}")
        self.edge = edge
        self.codes = {}
        levels = 1 << edge.bits
        self.table = dequantize_boundary(np.arange(levels), bits=edge.bits, radius_cells=edge.radius_cells)
        if edge.coverage == "sdf":
            for mname, slabs in (boundary or {}).items():
                if mname not in self.models:
                    continue
                for sname, sdf in slabs.items():
                    self.codes[(mname, sname)] = quantize_boundary(sdf, bits=edge.bits, radius_cells=edge.radius_cells).reshape(-1)
        elif edge.coverage == "coarse-sdf":
            for mname, m in self.models.items():
                for sname, lut in m.luts.items():
                    if lut.pinhole or lut.flat:
                        continue
                    s = lut.slab
                    cu, cv = 2 * s.uv_half[0] / s.uv_res[0], 2 * s.uv_half[1] / s.uv_res[1]
                    sdf = coarse_boundary(lut.hit.reshape(s.shape), radius_cells=edge.radius_cells, cell_uv=(cu, cv))
                    self.codes[(mname, sname)] = quantize_boundary(sdf, bits=edge.bits, radius_cells=edge.radius_cells).reshape(-1)

    # -- the one lookup every ray goes through ------------------------------------------------

    def _lookup_one(self, m, name, o, d, want_chan):
        lut = m.luts[name]
        if lut.pinhole and self.edge.pinhole == "march":
            t0, t1 = _box_hits(o, d, m.bmin, m.bmax, pad=1e-6)
            t0 = np.maximum(t0, 0.0)
            ok = t1 >= t0
            hit = np.zeros(len(o), bool)
            t = np.full(len(o), np.inf)
            chan = np.zeros((len(o), lut.chan.shape[1])) if want_chan else None
            sel = np.flatnonzero(ok)
            if sel.size:
                tol = self.edge.march_tol_cells * lut.cell + 2 * lut.step
                h_, t_, c_ = pinhole_march(lut, o[sel], d[sel], t0[sel], t1[sel], steps=self.edge.march_steps,
                                           refine=self.edge.march_refine, tol=tol, want_chan=want_chan, table=self.table,
                                           codes=self.codes.get((m.name, name)))
                hit[sel], t[sel] = h_, t_
                if want_chan:
                    chan[sel] = c_
            return hit, t, chan, np.where(hit, 1.0, -np.inf)
        codes = self.codes.get((m.name, name))
        if codes is not None and not lut.pinhole:
            return sdf_lookup(lut, self.table, codes, o, d, mode=self.options.interp, want_chan=want_chan)
        hit, t, chan, cov = lookup(lut, o, d, mode=self.options.interp, want_chan=want_chan, options=self.options)
        return hit, t, chan, 2 * (cov - 0.5)

    def _slab_lookup(self, m, o, d, *, want_chan: bool, skip=None):
        """Lookup of model-frame lines (unit d) in the slab chosen per ray, then, for rays that
        miss in a pinhole slab, in the other slabs best facing first (`pinhole_fallback`).

        skip: optional (n_slabs,) bool, slabs whose rays are not looked up (their caller
        handles them). Returns hit, t, chan (N, C) or None, used (N,) slab index (-1: none), names,
        margin (N,): how far inside the silhouette, uv cells (see EdgeOptions.grazing_cells).
        """
        n = len(o)
        idx, names = choose_slab(d, m.slabs)
        hit = np.zeros(n, bool)
        margin = np.full(n, -np.inf)
        t = np.full(n, np.inf)
        nc = 5 if m.kind == "normal" else 4
        chan = np.zeros((n, nc)) if want_chan else None
        used = idx.copy()
        for k, name in enumerate(names):
            sel = np.flatnonzero(idx == k)
            if sel.size == 0 or (skip is not None and skip[k]):
                continue
            h_, t_, c_, g_ = self._lookup_one(m, name, o[sel], d[sel], want_chan)
            hit[sel], t[sel], margin[sel] = h_, t_, g_
            if want_chan:
                chan[sel] = c_
        pin = np.array([m.luts[nm].pinhole for nm in names])
        if self.edge.pinhole_fallback and pin.any() and len(names) > 1:
            dn = d / np.linalg.norm(d, axis=1, keepdims=True)
            scores = np.stack([-m.slabs[nm].sign * dn[:, m.slabs[nm].axis] for nm in names], axis=1)
            order = np.argsort(-scores, axis=1, kind="stable")
            todo = (~hit) & (idx >= 0) & pin[np.maximum(idx, 0)]
            for rank in range(1, len(names)):
                alt = order[:, rank]
                ok = todo & (scores[np.arange(n), alt] > FALLBACK_MIN_SCORE) & pin[alt]
                for k in np.unique(alt[ok]):
                    sel = np.flatnonzero(ok & (alt == k))
                    h_, t_, c_, g_ = self._lookup_one(m, names[k], o[sel], d[sel], want_chan)
                    got = sel[h_]
                    hit[got], t[got], used[got], margin[got] = True, t_[h_], k, g_[h_]
                    if want_chan:
                        chan[got] = c_[h_]
                    todo[got] = False
        return hit, t, chan, used, names, margin

    # -- the reference's three callers, through _slab_lookup --------------------------------

    def _view_lookup(self, m, o, d):
        hit, t, chan, _, _, _ = self._slab_lookup(m, o, d, want_chan=True)
        return hit, t, chan

    def _light_lookup(self, m, lm, pm, normals):
        wv = pm - lm[None]
        dist = np.linalg.norm(wv, axis=1)
        wd = wv / np.maximum(dist, 1e-12)[:, None]
        names = list(m.slabs)
        # A flat surface cannot shadow itself: cos θ from its stored normal, no lookup.
        skip = np.array([normals is not None and m.luts[nm].flat for nm in names])
        org = np.broadcast_to(lm, pm.shape)
        hit, t_surf, chan, used, names, margin = self._slab_lookup(m, org, wd, want_chan=normals is None, skip=skip)
        if normals is None:
            graze = ~hit & (used >= 0) & (margin > -self.edge.grazing_cells)
            cos = np.where(hit, chan[:, 3], np.where(graze, self.edge.grazing_cos, 0.0))
        else:
            cos = np.where(used >= 0, np.clip(-(normals * wd).sum(axis=1), 0, None), 0.0)
        step = np.array([m.luts[nm].step for nm in names])[np.maximum(used, 0)]
        cell = np.array([m.luts[nm].cell for nm in names])[np.maximum(used, 0)]
        c = np.clip(cos, 1e-3, 1.0)
        tan = np.minimum(np.sqrt(1 - c * c) / c, self.options.shadow_slope_max)
        bias = self.options.shadow_bias_steps * step + self.options.shadow_bias_cells * cell * tan
        vis = ~(hit & (used >= 0) & (t_surf < dist - bias))
        return cos, vis

    def _occluders(self, frame, light, px, o, d, best_t, best_obj, vis):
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
            hit, t_surf, _, used, names, _ = self._slab_lookup(m, np.broadcast_to(lm, (cand.size, 3)), wd[cand], want_chan=False)
            gap = self.options.occluder_bias_cells * np.array([m.luts[nm].cell for nm in names])[np.maximum(used, 0)]
            blocked = hit & (used >= 0) & (t_surf > 0) & (t_surf < dist[cand] - gap)
            vis[px[todo[cand[blocked]]]] = False


# ---------------------------------------------------------------------------------------
# Metrics (the split of the squared error; every other figure is lftools.eval's)


def error_split(truth, lf) -> dict:
    """Squared error (8-bit sRGB) of a frame split by where it is: pixels whose object
    differs ('silhouette'), pixels of the same object whose shadow mask differs for some
    light ('shadow'), and the rest. Returns {part: [squared error, pixels]}."""
    from lftools.render.frames import to_srgb8

    a, b = to_srgb8(truth.rgb).astype(np.float64), to_srgb8(lf.rgb).astype(np.float64)
    se = ((a - b) ** 2).sum(axis=-1)
    obj = truth.object_id != lf.object_id
    sh = ~obj & (truth.shadow != lf.shadow).any(axis=0)
    rest = ~obj & ~sh
    return {k: [float(se[m].sum()), int(m.sum())] for k, m in (("silhouette", obj), ("shadow", sh), ("rest", rest))}


def share_of(split_acc: dict) -> dict:
    """{part: share of the squared error, share of the pixels} from summed error_split()s."""
    se = sum(v[0] for v in split_acc.values()) or 1.0
    px = sum(v[1] for v in split_acc.values()) or 1
    return {k: {"se": v[0] / se, "px": v[1] / px} for k, v in split_acc.items()}


# ---------------------------------------------------------------------------------------
# Boundary data of a whole fields container (prototype storage: one HDF5 file beside it)


def bake_fields_boundary(scene, fields, *, radius_cells: float = 8.0, progress=None, models=None) -> dict:
    """{model: {slab: sdf}} for every slab of `fields` (of `models`, default all), re-casting
    (radius_cells: the clamp of what is kept, wider than any the study quantises with, so
    that one bake serves the sweep over clamps)
    the models' meshes from `scene`. A flat 1x1 slab's silhouette is the same from every
    viewpoint, so its one view's distance serves every lookup; a pinhole's (1x1, not flat)
    is its single viewpoint's only, which is what its ray-march reads (`pinhole_march`)."""
    from lftools.fields.bake import raycasting_scene
    from lftools.fields.boundary import bake_boundary
    from lftools.scene.meshes import load_mesh

    out = {}
    for mname, mf in fields.models.items():
        if models is not None and mname not in models:
            continue
        rscene = None
        for sname, sf in mf.slabs.items():
            s = sf.slab
            if rscene is None:
                rscene = raycasting_scene(load_mesh(scene.models[mname]))
            t0 = time.perf_counter()
            out.setdefault(mname, {})[sname] = bake_boundary(rscene, s, sf.hit, radius_cells=radius_cells)
            if progress is not None:
                progress(f"{mname} {sname}: {s.rays} rays, {time.perf_counter() - t0:.1f} s")
    return out


def write_boundary(path, boundary: dict, attrs: dict) -> None:
    import h5py

    from lftools.atomic import atomic_path

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for k, v in attrs.items():
                f.attrs[k] = v
            for mname, slabs in boundary.items():
                for sname, sdf in slabs.items():
                    ds = f.create_dataset(f"models/{mname}/slabs/{sname}/sdf", data=sdf.astype(np.float16), track_times=False)
                    ds.attrs["axes"] = "s,t,u,v"
                    ds.attrs["units"] = "uv cells, > 0 where the ray hits"


def read_boundary(path) -> dict:
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        for mname, g in f["models"].items():
            for sname, h in g["slabs"].items():
                out.setdefault(mname, {})[sname] = h["sdf"][()].astype(np.float32)
    return out


# ---------------------------------------------------------------------------------------
# The study: every variant against the ground truth, paired timings, one table

SCENE = Path("out/scenes/benchmark/scene.toml")
FIELDS = Path("out/fields.h5")
COMPRESSED = Path("out/compressed.h5")
WORK = Path("/tmp/edges")
MARCH = dict(pinhole="march", pinhole_fallback=True)

VARIANTS = {
    # name: (EdgeOptions, interp, needs baked boundary data)
    "classic": (EdgeOptions(), "quadrilinear", False),
    "depth-corrected": (EdgeOptions(), "depth-corrected", False),
    "pinhole march": (EdgeOptions(**MARCH), "quadrilinear", False),
    "coarse sdf + march": (EdgeOptions(coverage="coarse-sdf", **MARCH), "quadrilinear", False),
    "sdf 4 bit + march": (EdgeOptions(coverage="sdf", bits=4, radius_cells=2.0, **MARCH), "quadrilinear", True),
    "sdf 6 bit + march": (EdgeOptions(coverage="sdf", bits=6, radius_cells=2.0, **MARCH), "quadrilinear", True),
    "sdf 8 bit + march": (EdgeOptions(coverage="sdf", bits=8, radius_cells=2.0, **MARCH), "quadrilinear", True),
    "sdf 8 bit + march + grazing": (EdgeOptions(coverage="sdf", bits=8, radius_cells=2.0, grazing_cells=np.inf, **MARCH),
                                    "quadrilinear", True),
}


@dataclass
class StudyConfig:
    frames: list = field(default_factory=lambda: list(range(24)))
    """Frame indices of the benchmark animation."""
    variants: list = field(default_factory=lambda: list(VARIANTS))
    """Names from VARIANTS; the first is the timing reference."""
    compressed: bool = False
    """Also render the compressed container (classic and the last variant), boundary data lossless."""
    scene: Path = SCENE
    """The benchmark's scene file (`lftools scene benchmark`)."""
    fields: Path = FIELDS
    """Its fields container (`lftools bake`)."""
    compressed_file: Path = COMPRESSED
    """Its compressed container (`lftools compress`)."""
    work: Path = WORK
    """Scratch folder: cached ground truth, boundary data, results.json."""


def truth_frames(scene, frame_ids, work: Path) -> dict:
    """Ground-truth RenderResults of `frame_ids`, rendered once and cached in `work`."""
    from lftools.render.result import RenderResult
    from lftools.render.truth import TruthRenderer
    from lftools.scene.meshes import load_mesh

    out, tr = {}, None
    for i in frame_ids:
        p = work / f"truth_{i:04d}.npz"
        if not p.exists():
            if tr is None:
                tr = TruthRenderer(scene, {n: load_mesh(m) for n, m in scene.models.items()})
            r = tr.render(scene.frames[i])
            np.savez_compressed(p, rgb=r.rgb, object_id=r.object_id, shadow=r.shadow, cast_shadow=r.extra["cast_shadow"],
                                seconds=r.seconds)
        z = np.load(p)
        out[i] = RenderResult(rgb=z["rgb"], object_id=z["object_id"], shadow=z["shadow"], seconds=float(z["seconds"]),
                              extra={"cast_shadow": z["cast_shadow"]})
    return out


def boundary_bytes(fields, variant: EdgeOptions) -> int:
    """Bytes of the new per-ray data: bits/8 per ray of every slab that carries it."""
    if variant.coverage != "sdf":
        return 0
    return int(np.ceil(sum(mf.rays for mf in fields.models.values()) * variant.bits / 8))


def boundary_stream_bytes(boundary: dict, variant: EdgeOptions, level: int = 9) -> dict:
    """Lossless size of the quantised boundary codes: zstd at `level` per slab, and their
    order-0 entropy; {"zstd": bytes, "entropy": bytes, "rays": n}."""
    import zstandard

    z = e = n = 0
    cctx = zstandard.ZstdCompressor(level=level)
    for slabs in boundary.values():
        for sdf in slabs.values():
            q = quantize_boundary(sdf, bits=variant.bits, radius_cells=variant.radius_cells)
            z += len(cctx.compress(np.ascontiguousarray(q).tobytes()))
            p = np.bincount(q.ravel(), minlength=1 << variant.bits) / q.size
            p = p[p > 0]
            e += float(-(p * np.log2(p)).sum()) * q.size / 8
            n += q.size
    return {"zstd": z, "entropy": e, "rays": n}


def evaluate(renderers: dict, scene, truths: dict, frame_ids) -> dict:
    """Render every frame with every renderer, the order rotating per frame (a change of the
    machine's load hits all alike); the figures of `lftools verify` (lftools.eval.compare and
    lftools.eval.verify.summary) plus error_split."""
    from lftools.eval.compare import compare_frame, pool_frames
    from lftools.eval.verify import frame_row, summary

    names = list(renderers)
    comps = {n: [] for n in names}
    split = {n: {} for n in names}
    for j, i in enumerate(frame_ids):
        fr, truth = scene.frames[i], truths[i]
        for n in names[j % len(names):] + names[:j % len(names)]:
            lf = renderers[n].render(fr)
            comps[n].append(compare_frame(truth, lf, fr))
            for k, v in error_split(truth, lf).items():
                acc = split[n].setdefault(k, [0.0, 0])
                acc[0] += v[0]
                acc[1] += v[1]
    ref = [c.lf_ms for c in comps[names[0]]]
    out = {}
    for n in names:
        pooled = pool_frames(comps[n])
        s = summary(pooled)
        s["ms_ratio"] = float(np.median([c.lf_ms / b for c, b in zip(comps[n], ref)]))
        out[n] = {"summary": s, "frames": [frame_row(c) for c in comps[n]], "per_model_psnr_db": pooled.model_psnr_db,
                  "error_share": share_of(split[n])}
    return out


def markdown_table(results: dict, raw_mb: dict) -> str:
    lines = ["| variant | mean dB | worst dB | IoU lamp | IoU spot | silhouette px | raw MB | ms ratio |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for n, r in results.items():
        s = r["summary"]
        lines.append(f"| {n} | {s['mean_psnr_db']:.2f} | {s['min_psnr_db']:.2f} | {s['shadow_iou'].get('lamp', 1):.3f} | "
                     f"{s['shadow_iou'].get('spot', 1):.3f} | {s['coverage_diff_px_mean']:.0f} | {raw_mb[n]:.1f} | {s['ms_ratio']:.2f} |")
    lines += ["", "| variant | silhouette: px / SE | shadow: px / SE | rest: px / SE |", "|---|---:|---:|---:|"]
    for n, r in results.items():
        e = r["error_share"]
        lines.append(f"| {n} | " + " | ".join(f"{100 * e[k]['px']:.2f}% / {100 * e[k]['se']:.1f}%"
                                              for k in ("silhouette", "shadow", "rest")) + " |")
    models = sorted(next(iter(results.values()))["per_model_psnr_db"])
    lines += ["", "| model | " + " | ".join(results) + " |", "|---|" + "---:|" * len(results)]
    for m in models:
        lines.append(f"| {m} | " + " | ".join(f"{r['per_model_psnr_db'].get(m, float('nan')):.1f}" for r in results.values()) + " |")
    return "\n".join(lines)


def run_study(cfg: StudyConfig, progress=print) -> dict:
    from lftools.fields.container import read_fields
    from lftools.scene.model import read_scene

    cfg.work.mkdir(parents=True, exist_ok=True)
    scene = read_scene(cfg.scene)
    fields = read_fields(cfg.fields)
    truths = truth_frames(scene, cfg.frames, cfg.work)
    bpath = cfg.work / "boundary.h5"  # the product's bake (the prototype's, 5 x 5 sub-rays, was boundary_f5.h5)
    boundary = None
    if any(VARIANTS[n][2] for n in cfg.variants):
        if not bpath.exists():
            t0 = time.perf_counter()
            b = bake_fields_boundary(scene, fields, radius_cells=8.0)
            write_boundary(bpath, b, {"radius_cells": 8.0})
            progress(f"boundary bake: {time.perf_counter() - t0:.1f} s")
        boundary = read_boundary(bpath)
    base = None
    renderers, raw_mb = {}, {}
    base_bytes = 5 * sum(mf.rays for mf in fields.models.values())
    for n in cfg.variants:
        eo, interp, _ = VARIANTS[n]
        opts = RenderOptions(interp=interp)
        if base is None:
            base = EdgeRenderer(fields, scene.object_models, scene.ambient, opts, edge=eo, boundary=boundary)
            renderers[n] = base
        else:
            renderers[n] = EdgeRenderer(fields, scene.object_models, scene.ambient, opts, edge=eo, boundary=boundary, share=base)
        raw_mb[n] = (base_bytes + boundary_bytes(fields, eo)) / 1e6
    for r in renderers.values():  # untimed warm-up
        r.render(scene.frames[cfg.frames[0]])
    results = evaluate(renderers, scene, truths, cfg.frames)
    out = {"frames": cfg.frames, "raw_mb": raw_mb, "fields": results}
    if boundary is not None:
        last = VARIANTS[cfg.variants[-1]][0]
        out["boundary_stream"] = boundary_stream_bytes(boundary, last) if last.coverage == "sdf" else None
    if cfg.compressed and cfg.compressed_file.exists():
        from lftools.codec.container import decode_compressed

        dec = decode_compressed(cfg.compressed_file)
        pick = [cfg.variants[0], cfg.variants[-1]]
        cr, cbase = {}, None
        for n in pick:
            eo, interp, _ = VARIANTS[n]
            kw = dict(edge=eo, boundary=boundary)
            cr[n] = cbase = EdgeRenderer(dec, scene.object_models, scene.ambient, RenderOptions(interp=interp),
                                         **kw, share=cbase) if cbase else \
                EdgeRenderer(dec, scene.object_models, scene.ambient, RenderOptions(interp=interp), **kw)
        out["compressed"] = evaluate(cr, scene, truths, cfg.frames)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m lftools.experiments.edges", description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, nargs="+", default=StudyConfig().frames)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--compressed", action="store_true", help="also render the compressed container")
    p.add_argument("--scene", type=Path, default=SCENE)
    p.add_argument("--fields", type=Path, default=FIELDS)
    p.add_argument("--compressed-file", type=Path, default=COMPRESSED)
    p.add_argument("--work", type=Path, default=WORK, help="cache of ground truth and boundary data, results.json")
    ns = p.parse_args(argv)
    cfg = StudyConfig(frames=ns.frames, variants=ns.variants, compressed=ns.compressed, scene=ns.scene,
                      fields=ns.fields, compressed_file=ns.compressed_file, work=ns.work)
    np.random.seed(0)  # nothing here draws random numbers; seeded so that it stays so
    t0 = time.perf_counter()
    out = run_study(cfg)
    (cfg.work / "results.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    print(f"frames {cfg.frames} ({time.perf_counter() - t0:.0f} s)\n")
    print(markdown_table(out["fields"], out["raw_mb"]))
    if out.get("boundary_stream"):
        b = out["boundary_stream"]
        print(f"\nboundary codes of '{cfg.variants[-1]}': {b['rays']} rays, zstd-9 {b['zstd'] / 1e6:.2f} MB "
              f"({8 * b['zstd'] / b['rays']:.3f} bits/ray), order-0 entropy {b['entropy'] / 1e6:.2f} MB")
    if "compressed" in out:
        print("\nFrom the compressed container (boundary data lossless):\n")
        print(markdown_table(out["compressed"], {n: float("nan") for n in out["compressed"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
