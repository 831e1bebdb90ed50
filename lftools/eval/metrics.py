"""Image comparison metrics for verification: PSNR on 8-bit sRGB, mask IoU, coverage.

PSNR is measured on what a person sees: both linear images are encoded to 8-bit sRGB
(`lftools.render.frames.to_srgb8`) and compared with peak 255. The result is a finite float, capped at
`PSNR_CAP_DB`, so that identical images give a number a JSON report can hold (JSON has no
Infinity).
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
