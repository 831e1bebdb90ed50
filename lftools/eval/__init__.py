"""Measuring frames against the ground truth: PSNR on 8-bit sRGB, mask IoU, coverage."""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, dict.fromkeys(["psnr_srgb8", "mask_iou", "coverage_diff"], "metrics"))
