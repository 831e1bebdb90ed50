"""A frame rendered from light fields against the same frame from the ground truth.

`compare_frame(truth, lf, frame)` takes two RenderResults (lftools/render/result.py) and
returns every per-frame figure that verification (lftools.eval.verify), the failure sweeps
(lftools.experiments.stability) and the benchmarks (lftools.experiments.bench) report;
`pool_frames` pools a set of them. Each caller picks and names the figures it reports.

Definitions (H × W frames; "hit" = object_id >= 0):

- PSNR: on 8-bit sRGB, peak 255, capped at `metrics.PSNR_CAP_DB` (`metrics.psnr_from_mse`);
  over the whole frame (``psnr_db``) and over the pixels that either renderer hits
  (``psnr_objects_db``: the figure that does not improve just because more background is
  in view).
- Coverage: ``coverage_diff_px`` counts the pixels whose object differs (hit/miss, or which
  object; `metrics.coverage_diff`), ``hit_diff_px`` those that one renderer hits and the
  other misses.
- Shadows, per light (`ShadowComparison`): the shadow mask (RenderResult.shadow) and the cast
  shadow mask (extra["cast_shadow"]) as pixel counts: the strict IoU; the boundary-tolerant
  IoU, which leaves out the pixels within `EDGE_BAND_PX` of the truth's shadow edge (a
  sub-pixel edge shift is not a wrong shadow); and, on the pixels where both renderers hit
  the same object, the IoU, *acne* (truly lit, rendered in shadow) and *detached* (true
  shadow, rendered lit).
- Per model: the squared error summed over the pixels whose ground-truth object is an
  instance of the model, and their number, so that a model's PSNR over its own pixels can
  be pooled over frames (a model's share of a frame is small; its own pixels are what its
  fields change).
- Where the error is (`metrics.error_parts`): the squared error and the pixels whose object
  differs ('silhouette'), whose shadow differs ('shadow'), and the rest; over the frame and
  per model (its instances' truth pixels), pooled into shares (`metrics.error_share`).

Every count is a Python int and every squared-error sum is exact (integers in float64,
`metrics.squared_error_srgb8`), so pooling in any order gives the same numbers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lftools.eval.metrics import (PSNR_CAP_DB, coverage_diff, error_parts, error_share, error_split, psnr_from_mse,
                                  squared_error_srgb8)

EDGE_BAND_PX = 1
"""Half width, pixels, of the band around the truth's shadow edge that the boundary-tolerant
IoU leaves out. On the benchmark about 75–80% of the mismatched shadow pixels lie within one
pixel of the truth's edge (README, Results), so 1 px separates edge shifts from wrong shadows."""


@dataclass(frozen=True)
class ShadowComparison:
    """One light's shadow mask in the truth and in the light field render, as pixel counts."""

    name: str
    """The light's name (its index as a string when no frame was given)."""
    on: bool
    """Whether the light is on in the frame (an off light's masks are empty in both)."""
    inter: int
    """Pixels in both masks."""
    union: int
    """Pixels in either mask."""
    inter_band: int
    """`inter` without the pixels within the edge band of the truth's mask."""
    union_band: int
    """`union` without the pixels within the edge band of the truth's mask."""
    truth_px: int
    """Pixels in the truth's mask."""
    lf_px: int
    """Pixels in the light field's mask."""
    same_inter: int
    """`inter` on the pixels where both renderers hit the same object."""
    same_union: int
    """`union` on the pixels where both renderers hit the same object."""
    same_shadow_px: int
    """The truth's shadow pixels where both renderers hit the same object."""
    same_lit_px: int
    """Pixels where both renderers hit the same object that are not in the truth's mask."""
    acne_px: int
    """Of `same_lit_px`, those in the light field's mask (false shadow)."""
    detached_px: int
    """Of `same_shadow_px`, those not in the light field's mask (missing shadow)."""

    @property
    def iou(self) -> float:
        """Strict IoU; 1.0 when both masks are empty."""
        return self.inter / self.union if self.union else 1.0

    @property
    def iou_band(self) -> float:
        """Boundary-tolerant IoU (the edge band left out); 1.0 when nothing is left."""
        return self.inter_band / self.union_band if self.union_band else 1.0

    @property
    def iou_same_object(self) -> float:
        """IoU on the pixels where both renderers hit the same object; 1.0 when empty there."""
        return self.same_inter / self.same_union if self.same_union else 1.0

    @property
    def acne(self) -> float:
        """Fraction of the truly lit same-object pixels that the light field puts in shadow."""
        return self.acne_px / max(1, self.same_lit_px)

    @property
    def detached(self) -> float | None:
        """Fraction of the true same-object shadow that the light field lights; None without
        a true shadow there."""
        return self.detached_px / self.same_shadow_px if self.same_shadow_px else None


@dataclass(frozen=True)
class FrameComparison:
    """Every figure of one frame, the light field render against the ground truth (module
    docstring). Counts are pixels; times are the RenderResults' own, in ms."""

    frame: int | None
    """Frame index (`Frame.index`), None when no frame was given."""
    psnr_db: float
    psnr_objects_db: float
    coverage_diff_px: int
    hit_diff_px: int
    truth_hit_px: int
    """Pixels the truth hits."""
    either_hit_px: int
    """Pixels that either renderer hits."""
    shadows: tuple
    """ShadowComparison of RenderResult.shadow per light, in the frame's light order."""
    cast_shadows: tuple
    """ShadowComparison of extra["cast_shadow"] per light; empty when a render has none."""
    model_se: dict
    """Model name → sum of squared 8-bit errors (all 3 channels) over its instances' truth
    pixels; only models with pixels in the frame, in the order of their first object."""
    model_px: dict
    """Model name → number of those pixels."""
    lf_ms: float
    truth_ms: float
    error_split: dict
    """Part ('silhouette', 'shadow', 'rest': `metrics.error_parts`) → [squared error, pixels]."""
    model_error_split: dict
    """Model name → the same over its instances' truth pixels (the models of `model_se`)."""

    @property
    def coverage_error(self) -> float:
        """`coverage_diff_px` as a fraction of the pixels that either renderer hits."""
        return self.coverage_diff_px / max(1, self.either_hit_px)

    @property
    def model_psnr_db(self) -> dict:
        """Model name → PSNR over that model's pixels in this frame."""
        return {m: psnr_from_mse(se / (3 * self.model_px[m])) for m, se in self.model_se.items()}


def compare_frame(truth, lf, frame=None, *, edge_band_px: int = EDGE_BAND_PX) -> FrameComparison:
    """Compare the light field render `lf` with the ground truth `truth` of the same frame.

    truth, lf: RenderResult of one (H, W) frame, `shadow` (L, H, W) with one layer per
    `frame.lights`. frame: the lftools.scene.model.Frame both rendered; it names the lights
    (and says which are on) and the objects' models. Without it, lights are named by index
    and counted as on, and there are no per-model figures.
    """
    if truth.rgb.shape != lf.rgb.shape or truth.shadow.shape != lf.shadow.shape:
        raise ValueError(f"renders differ in shape: rgb {truth.rgb.shape} vs {lf.rgb.shape}, "
                         f"shadow {truth.shadow.shape} vs {lf.shadow.shape}")
    se = squared_error_srgb8(truth.rgb, lf.rgb)
    hit_t, hit_l = truth.object_id >= 0, lf.object_id >= 0
    either = hit_t | hit_l
    same = hit_t & (truth.object_id == lf.object_id)
    n_either = int(np.count_nonzero(either))
    psnr_objects = psnr_from_mse(float(se[either].sum()) / (3 * n_either)) if n_either else PSNR_CAP_DB

    lights = frame.lights if frame is not None else ()
    names = [lights[i].name if i < len(lights) else str(i) for i in range(truth.shadow.shape[0])]
    on = [lights[i].on if i < len(lights) else True for i in range(truth.shadow.shape[0])]

    def masks(a_stack, b_stack):
        return tuple(_shadow(names[i], on[i], a_stack[i], b_stack[i], same, edge_band_px) for i in range(len(names)))

    cast_t, cast_l = truth.extra.get("cast_shadow"), lf.extra.get("cast_shadow")
    model_se, model_px = _per_model(se, truth.object_id, frame)
    parts = error_parts(truth.object_id, lf.object_id, truth.shadow, lf.shadow)
    return FrameComparison(
        frame=frame.index if frame is not None else None,
        psnr_db=psnr_from_mse(float(se.sum()) / (3 * se.size)) if se.size else PSNR_CAP_DB,
        psnr_objects_db=psnr_objects,
        coverage_diff_px=coverage_diff(truth.object_id, lf.object_id),
        hit_diff_px=int(np.count_nonzero(hit_t != hit_l)),
        truth_hit_px=int(np.count_nonzero(hit_t)), either_hit_px=n_either,
        shadows=masks(truth.shadow, lf.shadow),
        cast_shadows=masks(cast_t, cast_l) if cast_t is not None and cast_l is not None else (),
        model_se=model_se, model_px=model_px, lf_ms=1000 * lf.seconds, truth_ms=1000 * truth.seconds,
        error_split=error_split(se, parts), model_error_split={m: error_split(se, parts, _instances(truth.object_id, frame, m))
                                                              for m in model_se})


def _shadow(name, on, a, b, same, edge_band_px) -> ShadowComparison:
    """Counts of truth mask `a` against light field mask `b` ((H, W) bool)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    both, any_ = a & b, a | b
    keep = ~edge_band(a, edge_band_px)
    lit, shad = same & ~a, same & a

    def n(m):
        return int(np.count_nonzero(m))

    return ShadowComparison(
        name=name, on=bool(on), inter=n(both), union=n(any_), inter_band=n(both & keep), union_band=n(any_ & keep),
        truth_px=n(a), lf_px=n(b), same_inter=n(both & same), same_union=n(any_ & same), same_shadow_px=n(shad),
        same_lit_px=n(lit), acne_px=n(lit & b), detached_px=n(shad & ~b))


def edge_band(mask: np.ndarray, px: int) -> np.ndarray:
    """(H, W) bool: the pixels within `px` pixels (4-connected steps) of the edge of `mask`,
    on either side; empty for px <= 0."""
    from scipy.ndimage import binary_dilation, binary_erosion

    mask = np.asarray(mask, bool)
    if px <= 0:  # scipy's iterations=0 means "until nothing changes", not "no band"
        return np.zeros_like(mask)
    return binary_dilation(mask, iterations=px) & ~binary_erosion(mask, iterations=px)


def _instances(object_id: np.ndarray, frame, model: str) -> np.ndarray:
    """(H, W) bool: the pixels whose object is an instance of `model` in `frame`."""
    return np.isin(object_id, [i for i, ob in enumerate(frame.objects) if ob.model == model])
def model_errors(truth, lf, frame) -> tuple[dict, dict]:
    """FrameComparison's `model_se` and `model_px` alone (model name → sum of squared 8-bit
    sRGB errors over its instances' truth pixels, model name → their number), for a caller
    that needs nothing else of the comparison (lftools.codec.rate)."""
    return _per_model(squared_error_srgb8(truth.rgb, lf.rgb), truth.object_id, frame)


def _per_model(se: np.ndarray, object_id: np.ndarray, frame) -> tuple[dict, dict]:
    """Squared-error sums and pixel counts per model over the truth's object ids."""
    if frame is None:
        return {}, {}
    n_obj = len(frame.objects)
    ids = object_id.ravel().astype(np.int64) + 1  # 0: background
    se_obj = np.bincount(ids, weights=se.ravel(), minlength=n_obj + 1)
    px_obj = np.bincount(ids, minlength=n_obj + 1)
    model_se, model_px = {}, {}
    for i, ob in enumerate(frame.objects):
        if px_obj[i + 1]:
            model_se[ob.model] = model_se.get(ob.model, 0.0) + float(se_obj[i + 1])
            model_px[ob.model] = model_px.get(ob.model, 0) + int(px_obj[i + 1])
    return model_se, model_px


@dataclass(frozen=True)
class PooledComparison:
    """Figures of a set of frames (`pool_frames`). Shadow IoUs are pooled: intersections and
    unions summed over the frames where the light is on, then divided; per-model PSNR pools
    the squared error and the pixels of every frame. Means and minima are over frames."""

    frames: int
    mean_psnr_db: float | None
    min_psnr_db: float | None
    psnr_frames: list
    """Per-frame whole-frame PSNR, in the order given."""
    shadow_iou: dict
    """Light name → pooled strict IoU of the shadow mask."""
    shadow_iou_band: dict
    """Light name → pooled boundary-tolerant IoU of the shadow mask."""
    cast_shadow_iou: dict
    """Light name → pooled strict IoU of the cast shadow mask."""
    min_shadow_iou_per_frame: float
    """The worst strict shadow IoU of any light on in any single frame (1.0 with none)."""
    coverage_diff_px_mean: float | None
    hit_diff_px_mean: float | None
    model_psnr_db: dict
    """Model name → PSNR over that model's pixels in all frames (models with pixels only)."""
    lf_ms_median: float | None
    truth_ms_median: float | None
    error_share: dict
    """Part → {"se": share of the squared error, "px": share of the pixels}, all frames."""
    model_error_share: dict
    """Model name → the same over that model's pixels in all frames."""

    @property
    def min_shadow_iou(self) -> float:
        """The worst light's pooled strict shadow IoU (1.0 without a light)."""
        return float(min(self.shadow_iou.values())) if self.shadow_iou else 1.0


def pool_frames(frames) -> PooledComparison:
    """Pool a sequence of FrameComparison (module docstring; `PooledComparison`)."""
    frames = list(frames)

    def iou(key, suffix=""):
        acc = {}
        for f in frames:
            for s in getattr(f, key):
                if s.on:
                    p = acc.setdefault(s.name, [0, 0])
                    p[0] += getattr(s, "inter" + suffix)
                    p[1] += getattr(s, "union" + suffix)
        return {k: (i / u if u else 1.0) for k, (i, u) in acc.items()}

    def mean(xs):
        return float(np.mean(xs)) if xs else None

    def median(xs):
        return float(np.median(xs)) if xs else None

    se, px = {}, {}
    for f in frames:
        for m, e in f.model_se.items():
            se[m] = se.get(m, 0.0) + e
            px[m] = px.get(m, 0) + f.model_px[m]
    psnr = [f.psnr_db for f in frames]
    split = _sum_splits([f.error_split for f in frames])
    model_split = {m: _sum_splits([f.model_error_split[m] for f in frames if m in f.model_error_split]) for m in se}
    return PooledComparison(
        frames=len(frames), mean_psnr_db=mean(psnr), min_psnr_db=float(np.min(psnr)) if psnr else None,
        psnr_frames=psnr, shadow_iou=iou("shadows"), shadow_iou_band=iou("shadows", "_band"),
        cast_shadow_iou=iou("cast_shadows"),
        min_shadow_iou_per_frame=float(min((s.iou for f in frames for s in f.shadows if s.on), default=1.0)),
        coverage_diff_px_mean=mean([f.coverage_diff_px for f in frames]),
        hit_diff_px_mean=mean([f.hit_diff_px for f in frames]),
        model_psnr_db={m: psnr_from_mse(e / (3 * px[m])) for m, e in se.items()},
        lf_ms_median=median([f.lf_ms for f in frames]), truth_ms_median=median([f.truth_ms for f in frames]),
        error_share=error_share(split), model_error_share={m: error_share(v) for m, v in model_split.items()})


def _sum_splits(splits) -> dict:
    """Element-wise sum of `metrics.error_split` dicts."""
    out = {}
    for sp in splits:
        for k, (e, n) in sp.items():
            acc = out.setdefault(k, [0.0, 0])
            acc[0] += e
            acc[1] += n
    return out
