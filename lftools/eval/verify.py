"""Verification: render frames with the ground truth and from light fields, compare, report.

`verify_scene` renders every requested frame once with the ground truth
(lftools.render.truth) and once from each set of light fields (the fields as baked, the
decoded compressed container, ...), compares each render with the truth
(`lftools.eval.compare.compare_frame`) and returns the report (`verification_report`): per
frame and pooled over the frames, PSNR on 8-bit sRGB, shadow IoU per light (strict, cast
shadow, outside the edge band), coverage error, ms per frame of each renderer measured in
the same run, per-model PSNR over each model's own pixels, and where the squared error is
(summary.error_share and per_model_error_share: silhouette, shadow, rest; lftools.eval.metrics). `report_markdown` writes it
as text and `lftools.eval.report_html.report_page` as a page. The `verify` stage
(pipelines/verify.py) loads the inputs, calls these and writes report.json, report.md,
index.html and the sheets.

Nothing here reads or writes a file.
"""
from __future__ import annotations

from lftools.eval.compare import EDGE_BAND_PX, compare_frame, pool_frames
from lftools.eval.metrics import ERROR_PARTS, PSNR_CAP_DB

REPORT_FORMAT, REPORT_VERSION = "lftools-verify", 1
"""report.json's `format` and `version` (formats/reports.md)."""
PSNR_NOTE = f"8-bit sRGB, peak 255, all pixels (capped at {PSNR_CAP_DB:g} dB)"
"""What the report's PSNR figures are (report["psnr"])."""
SHADOW_NOTE = ("pixels inside the light's cone that it does not reach (facing away or occluded); IoU pooled "
               "over frames (summary.min_shadow_iou), per frame in frames[].shadow. cast_shadow: the "
               "stricter mask of points that face the light and are blocked by another object")
"""What the report's shadow masks are (report["shadow_mask"])."""


def verify_scene(scene, meshes: dict, variants: dict, *, frame_ids=None, interp: str = "quadrilinear",
                 engine: str = "numba", scene_label: str | None = None, progress=None, on_frame=None,
                 coverage: str = "auto", pinhole: str = "march") -> dict:
    """Render `frame_ids` (default: all) both ways and return the report (`verification_report`).

    scene: lftools.scene.model.Scene; meshes: model name → MeshData (for the ground truth);
    variants: label → Fields to render from, e.g. {"fields": ..., "compressed": ...}; the
    first is the report's main block, the others go under report[label]. progress: wraps the
    iterable of frame ids (e.g. a progress bar). on_frame(i, truth, renders): called after
    frame i with the truth's RenderResult and {label: RenderResult} (e.g. to write a sheet).
    coverage, pinhole: RenderOptions.coverage and .pinhole of the light field renders.
    """
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.render.truth import TruthRenderer

    ids = list(range(len(scene.frames))) if frame_ids is None else list(frame_ids)
    truth_r = TruthRenderer(scene, meshes)
    options = RenderOptions(interp=interp, coverage=coverage, pinhole=pinhole)
    renderers = {k: make_renderer(v, scene.object_models, scene.ambient, options, engine=engine) for k, v in variants.items()}
    comparisons = {k: [] for k in renderers}
    for i in (progress(ids) if progress is not None else ids):
        fr = scene.frames[i]
        truth = truth_r.render(fr)
        renders = {}
        for k, r in renderers.items():
            renders[k] = r.render(fr)
            comparisons[k].append(compare_frame(truth, renders[k], fr))
        if on_frame is not None:
            on_frame(i, truth, renders)
    return verification_report(comparisons, scene_label=str(scene.path) if scene_label is None else scene_label,
                               interp=interp)


def verification_report(comparisons: dict, *, scene_label: str, interp: str) -> dict:
    """The report dict (JSON-ready) of {label: [FrameComparison, ...]}: the first label's
    summary, frames and per_model_psnr_db at the top level, every other label's under its
    name. Keys and their meaning: formats of `frame_row`, `summary`."""
    labels = list(comparisons)
    report = {"format": REPORT_FORMAT, "version": REPORT_VERSION, "scene": scene_label, "interp": interp, "psnr": PSNR_NOTE, "shadow_mask": SHADOW_NOTE}
    for n, label in enumerate(labels):
        pooled = pool_frames(comparisons[label])
        block = {"summary": summary(pooled), "frames": [frame_row(c) for c in comparisons[label]],
                 "per_model_psnr_db": pooled.model_psnr_db, "per_model_error_share": pooled.model_error_share}
        if n == 0:
            report.update(block)
        else:
            report[label] = block
    return report


def frame_row(c) -> dict:
    """One frame of the report: its PSNR, coverage difference, light field ms, the shadow and
    cast-shadow counts per light that is on, ground-truth ms."""
    return {"frame": c.frame, "psnr_db": c.psnr_db, "coverage_diff_px": c.coverage_diff_px, "ms": c.lf_ms,
            "shadow": {s.name: _shadow_row(s) for s in c.shadows if s.on},
            "cast_shadow": {s.name: _shadow_row(s) for s in c.cast_shadows if s.on},
            "gt_ms": c.truth_ms}


def _shadow_row(s) -> dict:
    return {"inter": s.inter, "union": s.union, "iou": s.iou, "inter_band": s.inter_band, "union_band": s.union_band,
            "truth_px": s.truth_px, "lf_px": s.lf_px}


def summary(p) -> dict:
    """The report's summary of a PooledComparison."""
    return {"mean_psnr_db": p.mean_psnr_db, "min_psnr_db": p.min_psnr_db, "min_shadow_iou": p.min_shadow_iou,
            "shadow_iou": p.shadow_iou, "min_shadow_iou_per_frame": p.min_shadow_iou_per_frame,
            "cast_shadow_iou": p.cast_shadow_iou, "shadow_iou_outside_edge_band": p.shadow_iou_band,
            "lf_ms_per_frame": p.lf_ms_median, "gt_ms_per_frame": p.truth_ms_median,
            "coverage_diff_px_mean": p.coverage_diff_px_mean, "frames": p.frames, "error_share": p.error_share}


def _share_row(label: str, share: dict, *cells: str) -> str:
    """A Markdown row: label, cells, then 'se% / px%' of each of ERROR_PARTS in `share`."""
    parts = [f"{100 * share[k]['se']:.1f}% / {100 * share[k]['px']:.2f}%" if k in share else "" for k in ERROR_PARTS]
    return "| " + " | ".join([label, *cells, *parts]) + " |"


def report_markdown(report: dict) -> str:
    """report.md: the report as Markdown (a section per rendered variant)."""
    lines = [f"# Verification: {report['scene']}", "",
             f"Interpolation `{report['interp']}`. PSNR: {report['psnr']}. Shadow mask: {report['shadow_mask']}.", ""]
    blocks = [("light fields", report)] + [(k, v) for k, v in report.items()
                                           if isinstance(v, dict) and isinstance(v.get("summary"), dict)]
    for label, block in blocks:
        s = block["summary"]
        lines += [f"## Rendered from {label}", "",
                  f"- mean PSNR **{s['mean_psnr_db']:.2f} dB**, worst frame {s['min_psnr_db']:.2f} dB",
                  "- shadow IoU per light (pooled): " + ", ".join(f"{k} {v:.3f}" for k, v in s["shadow_iou"].items())
                  + f"; worst single frame {s['min_shadow_iou_per_frame']:.3f}",
                  "- cast-shadow IoU per light (pooled): " + ", ".join(f"{k} {v:.3f}" for k, v in s["cast_shadow_iou"].items()),
                  f"- shadow IoU outside a {EDGE_BAND_PX}-px band around the truth's shadow edge: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in s["shadow_iou_outside_edge_band"].items()),
                  f"- silhouette error: {s['coverage_diff_px_mean']:.0f} px per frame (mean)",
                  f"- ms per frame (median): light field {s['lf_ms_per_frame']:.0f}, ground truth {s['gt_ms_per_frame']:.0f}", "",
                  "| frame | PSNR dB | coverage diff px | LF ms | GT ms | shadow IoU |", "|---:|---:|---:|---:|---:|---|"]
        for f in block["frames"]:
            sh = ", ".join(f"{k} {v['iou']:.2f}" for k, v in f["shadow"].items())
            lines.append(f"| {f['frame']} | {f['psnr_db']:.2f} | {f['coverage_diff_px']} | {f['ms']:.0f} | {f['gt_ms']:.0f} | {sh} |")
        lines += ["", "Where the squared error is (share of the squared error / share of the pixels): pixels whose "
                  "object differs (silhouette), whose shadow differs (shadow), the rest:", "",
                  "| pixels | " + " | ".join(ERROR_PARTS) + " |", "|---|" + "---:|" * len(ERROR_PARTS),
                  _share_row("all", s["error_share"])]
        lines += ["", "Per model (pixels whose ground-truth object is an instance of it):", "",
                  "| model | PSNR dB | " + " | ".join(ERROR_PARTS) + " |", "|---|---:|" + "---:|" * len(ERROR_PARTS)]
        lines += [_share_row(m, block["per_model_error_share"][m], f"{v:.2f}")
                  for m, v in sorted(block["per_model_psnr_db"].items())]
        lines.append("")
    return "\n".join(lines)
