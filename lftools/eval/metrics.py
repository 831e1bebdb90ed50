"""Image comparison metrics for verification: PSNR on 8-bit sRGB, mask IoU, coverage.

PSNR is measured on what a person sees: both linear images are encoded to 8-bit sRGB
(`lftools.render.frames.to_srgb8`) and compared with peak 255. The result is a finite float, capped at
`PSNR_CAP_DB`, so that identical images give a number a JSON report can hold (JSON has no
Infinity).

Where the error is (issue [edges]): `error_parts` divides a frame's pixels into those whose
object differs ('silhouette'), those of the same object whose shadow mask differs for some
light ('shadow') and the rest; `error_split` sums the squared error over each part and
`error_share` turns pooled sums into shares.
"""
from __future__ import annotations

import math

import numpy as np

from lftools.render.frames import to_srgb8

PSNR_CAP_DB = 100.0
"""PSNR of identical images, and the most any comparison reports. For scale: one 8-bit step
in one channel of one pixel of a 320×240 frame is 101.8 dB, so 100 dB means 'identical to
within a few single-level differences'. The cap keeps every figure finite for JSON."""


def psnr_from_mse(mse: float, *, peak: float = 255.0) -> float:
    """PSNR in dB of a mean squared error: min(10 log10(peak² / mse), PSNR_CAP_DB); the cap
    for mse = 0. Every PSNR of 8-bit images in lftools goes through here (whole frames, masks,
    and errors pooled over frames: pass the pooled sum over the pooled sample count)."""
    if mse <= 0.0:
        return PSNR_CAP_DB
    return min(10.0 * math.log10(peak ** 2 / mse), PSNR_CAP_DB)


def squared_error_srgb8(a_linear: np.ndarray, b_linear: np.ndarray) -> np.ndarray:
    """(H, W) float64: per pixel, the sum over the 3 channels of the squared difference of
    the two (H, W, 3) linear images encoded to 8-bit sRGB.

    Every value is an integer (at most 3 × 255²), so sums of it over any set of pixels are
    exact in float64 (below 2^53) whatever the order: a PSNR pooled from these sums equals
    the one computed in a single pass."""
    a, b = to_srgb8(a_linear).astype(np.float64), to_srgb8(b_linear).astype(np.float64)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} vs {b.shape}")
    return ((a - b) ** 2).sum(axis=-1)


def psnr_srgb8(a_linear: np.ndarray, b_linear: np.ndarray, *, mask: np.ndarray | None = None) -> float:
    """PSNR in dB between two (H, W, 3) linear RGB images, on 8-bit sRGB with peak 255.

    mask: optional (H, W) bool; only those pixels count (an empty mask gives the cap).
    Returns min(10 log10(255² / MSE), PSNR_CAP_DB) (`psnr_from_mse`).
    """
    se = squared_error_srgb8(a_linear, b_linear)
    if mask is not None:
        se = se[np.asarray(mask, bool)]
    if se.size == 0:
        return PSNR_CAP_DB
    return psnr_from_mse(float(se.sum()) / (3 * se.size))


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks of one shape; 1.0 when both are empty."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"masks differ in shape: {a.shape} vs {b.shape}")
    union = int(np.count_nonzero(a | b))
    if union == 0:
        return 1.0
    return int(np.count_nonzero(a & b)) / union


def coverage_diff(obj_a: np.ndarray, obj_b: np.ndarray) -> int:
    """Pixels whose coverage differs: hit in one and miss in the other, or different objects.

    obj_a, obj_b: (H, W) integer object ids, -1 for background (RenderResult.object_id).
    """
    obj_a, obj_b = np.asarray(obj_a), np.asarray(obj_b)
    if obj_a.shape != obj_b.shape:
        raise ValueError(f"object id images differ in shape: {obj_a.shape} vs {obj_b.shape}")
    return int(np.count_nonzero(obj_a != obj_b))


ERROR_PARTS = ("silhouette", "shadow", "rest")
"""The parts of a frame `error_parts` divides it into, in report order."""


def error_parts(truth_object_id: np.ndarray, lf_object_id: np.ndarray, truth_shadow: np.ndarray,
                lf_shadow: np.ndarray) -> dict:
    """{part: (H, W) bool} over ERROR_PARTS, disjoint and covering the frame: 'silhouette'
    where the object ids (H, W) differ, 'shadow' where they agree but the shadow masks
    (L, H, W) differ for some light, 'rest' elsewhere."""
    obj = np.asarray(truth_object_id) != np.asarray(lf_object_id)
    sh = ~obj & (np.asarray(truth_shadow, bool) != np.asarray(lf_shadow, bool)).any(axis=0)
    return {"silhouette": obj, "shadow": sh, "rest": ~obj & ~sh}


def error_split(se: np.ndarray, parts: dict, within: np.ndarray | None = None) -> dict:
    """{part: [squared error, pixels]} of per-pixel squared errors se (H, W)
    (`squared_error_srgb8`) over each of `parts` (`error_parts`), optionally only within the
    (H, W) bool mask `within`. Sums are exact (integers in float64), so they pool in any order."""
    return {k: [float(se[m if within is None else m & within].sum()),
                int(np.count_nonzero(m if within is None else m & within))] for k, m in parts.items()}


def error_share(split: dict) -> dict:
    """{part: {"se": share of the squared error, "px": share of the pixels}} of summed
    `error_split`s; every share 0 when there is no error (or no pixel)."""
    se = sum(v[0] for v in split.values())
    px = sum(v[1] for v in split.values())
    return {k: {"se": v[0] / se if se else 0.0, "px": v[1] / px if px else 0.0} for k, v in split.items()}
