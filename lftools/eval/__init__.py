"""Measuring frames against the ground truth.

`metrics`: PSNR on 8-bit sRGB (and from a squared error), mask IoU, coverage; `compare`: one
light field frame against its ground truth, every figure the reports use, and their pooling
over frames; `verify`: render a scene both ways, compare, and build the verification report;
`report_html`: that report as one self-contained HTML page with a frame scrubber.
"""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["psnr_srgb8", "psnr_from_mse", "squared_error_srgb8", "mask_iou", "coverage_diff", "PSNR_CAP_DB"],
                    "metrics"),
    **dict.fromkeys(["compare_frame", "pool_frames", "FrameComparison", "ShadowComparison", "PooledComparison",
                     "EDGE_BAND_PX"], "compare"),
    **dict.fromkeys(["verify_scene", "verification_report", "report_markdown"], "verify"),
    **dict.fromkeys(["report_page", "frame_panels", "encode_image"], "report_html"),
})
