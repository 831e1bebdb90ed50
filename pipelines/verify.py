"""Stage `verify`: render the animation with the ground truth and from light fields, compare.

Writes report.json / report.md: per frame and in total, PSNR on 8-bit sRGB against the
ground truth, shadow IoU per light, silhouette (coverage) error in pixels, ms per frame of
each renderer measured in the same run; and a side-by-side sheet per frame.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HELP = "render both ways (ground truth and light field) and write a PSNR / shadow IoU / timing report"


@dataclass
class Config:
    scene: Path
    """Scene file to verify."""
    fields: Path = Path("out/fields.h5")
    """Fields container to render from."""
    compressed: Path | None = None
    """Compressed container to render from as well (skipped when it does not exist)."""
    output: Path = Path("out/verify")
    """Folder for report.json, report.md and sheets/."""
    interp: str = "quadrilinear"
    """Interpolation of the light field renderer."""
    engine: str = "numba"
    """Render engine: numba (fast) or numpy (the reference)."""
    frames: list[int] | None = None
    """Frame indices (default: all)."""
    sheets: bool = True
    """Write a side-by-side sheet (truth | light field | difference x4) per frame."""
    table: Path | None = None
    """Table 1 stem (from `lftools compress`): rewrite STEM.md/.csv with the rendered PSNR per model."""


def add_arguments(p):
    p.add_argument("scene", type=Path, help="scene file to verify")
    p.add_argument("--fields", type=Path, default=Config.fields, help="fields container")
    p.add_argument("--compressed", type=Path, default=None, help="compressed container (skipped if missing)")
    p.add_argument("-o", "--output", type=Path, default=Config.output, help="report folder")
    p.add_argument("--interp", default=Config.interp, help="nearest | bilinear-uv | quadrilinear | depth-corrected")
    p.add_argument("--engine", default=Config.engine, help="numba (fast) | numpy (the reference)")
    p.add_argument("--frames", type=int, nargs="+", default=None, help="frame indices (default: all)")
    p.add_argument("--sheets", action=__import__("argparse").BooleanOptionalAction, default=True, help="write sheets")
    p.add_argument("--table", type=Path, default=None,
                   help="Table 1 stem from `lftools compress` (e.g. out/table1): fill in its rendered PSNR per model")


def run(ns):
    return main(Config(scene=ns.scene, fields=ns.fields, compressed=ns.compressed, output=ns.output, interp=ns.interp, engine=ns.engine,
                       frames=ns.frames, sheets=ns.sheets, table=ns.table))


def compare(truth, lf, lights) -> dict:
    """Per-frame figures of a light field render against the ground truth."""
    from lftools.eval.metrics import coverage_diff, psnr_srgb8

    out = {"psnr_db": float(psnr_srgb8(truth.rgb, lf.rgb)), "coverage_diff_px": int(coverage_diff(truth.object_id, lf.object_id)),
           "ms": 1000 * lf.seconds, "shadow": {}}
    out["cast_shadow"] = {}
    for li, light in enumerate(lights):
        if not light.on:
            continue
        for key, a, b in (("shadow", truth.shadow[li], lf.shadow[li]),
                          ("cast_shadow", truth.extra["cast_shadow"][li], lf.extra["cast_shadow"][li])):
            inter, union = int((a & b).sum()), int((a | b).sum())
            # Boundary-tolerant figures: pixels within EDGE_BAND_PX of the truth's shadow edge
            # are left out of both masks (a sub-pixel edge shift is not a wrong shadow).
            keep = ~_edge_band(a, EDGE_BAND_PX)
            inter_b, union_b = int((a & b & keep).sum()), int(((a | b) & keep).sum())
            out[key][light.name] = {"inter": inter, "union": union, "iou": inter / union if union else 1.0,
                                    "inter_band": inter_b, "union_band": union_b,
                                    "truth_px": int(a.sum()), "lf_px": int(b.sum())}
    return out


EDGE_BAND_PX = 1
"""Half width of the band around the truth's shadow edge that the boundary-tolerant IoU skips."""


def _edge_band(mask: np.ndarray, px: int) -> np.ndarray:
    from scipy.ndimage import binary_dilation, binary_erosion

    return binary_dilation(mask, iterations=px) & ~binary_erosion(mask, iterations=px)


def summarize(frames: list[dict], gt_ms: list[float]) -> dict:
    psnr = [f["psnr_db"] for f in frames]
    def pooled(key, suffix=""):
        acc = {}
        for f in frames:
            for name, s in f[key].items():
                p = acc.setdefault(name, [0, 0])
                p[0] += s["inter" + suffix]
                p[1] += s["union" + suffix]
        return {k: (i / u if u else 1.0) for k, (i, u) in acc.items()}

    ious, cast, band = pooled("shadow"), pooled("cast_shadow"), pooled("shadow", "_band")
    return {"mean_psnr_db": float(np.mean(psnr)), "min_psnr_db": float(np.min(psnr)),
            "min_shadow_iou": float(min(ious.values())) if ious else 1.0, "shadow_iou": ious,
            "min_shadow_iou_per_frame": float(min((s["iou"] for f in frames for s in f["shadow"].values()), default=1.0)),
            "cast_shadow_iou": cast, "shadow_iou_outside_edge_band": band,
            "lf_ms_per_frame": float(np.median([f["ms"] for f in frames])), "gt_ms_per_frame": float(np.median(gt_ms)),
            "coverage_diff_px_mean": float(np.mean([f["coverage_diff_px"] for f in frames])), "frames": len(frames)}


def per_model_psnr(truth, lf, frame) -> dict:
    """Squared error sums per model over the pixels whose ground-truth object is an instance of it."""
    from lftools.render.frames import to_srgb8

    a, b = to_srgb8(truth.rgb).astype(np.float64), to_srgb8(lf.rgb).astype(np.float64)
    se = ((a - b) ** 2).sum(axis=-1)
    out = {}
    for i, ob in enumerate(frame.objects):
        m = truth.object_id == i
        if m.any():
            acc = out.setdefault(ob.model, [0.0, 0])
            acc[0] += float(se[m].sum())
            acc[1] += int(m.sum()) * 3
    return out


def _psnr_from(acc):
    se, n = acc
    return 100.0 if se == 0 else 10 * math.log10(255.0 ** 2 / (se / n))


def main(cfg: Config) -> int:
    from lftools.render.frames import contact_sheet
    from lftools.scene.meshes import load_mesh
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.scene.model import read_scene
    from lftools.render.truth import TruthRenderer
    from lftools.atomic import atomic_write_text

    from .common import progress, save_config
    from .render import frame_indices, load_light_fields

    scene = read_scene(cfg.scene)
    idx = frame_indices(scene, cfg.frames)
    meshes = {name: load_mesh(m) for name, m in scene.models.items()}
    truth_r = TruthRenderer(scene, meshes)
    variants = {"fields": load_light_fields(cfg.fields)}
    if cfg.compressed is not None and Path(cfg.compressed).exists():
        variants["compressed"] = load_light_fields(cfg.compressed)
    renderers = {k: make_renderer(v, scene.object_models, scene.ambient, RenderOptions(interp=cfg.interp), engine=cfg.engine)
                 for k, v in variants.items()}
    rows = {k: [] for k in renderers}
    model_acc = {k: {} for k in renderers}
    gt_ms = []
    for i in progress(idx, desc="verify frames", unit="frame"):
        fr = scene.frames[i]
        truth = truth_r.render(fr)
        gt_ms.append(1000 * truth.seconds)
        for k, r in renderers.items():
            lf = r.render(fr)
            row = {"frame": i, **compare(truth, lf, fr.lights), "gt_ms": 1000 * truth.seconds}
            rows[k].append(row)
            for m, acc in per_model_psnr(truth, lf, fr).items():
                tot = model_acc[k].setdefault(m, [0.0, 0])
                tot[0] += acc[0]
                tot[1] += acc[1]
            if cfg.sheets and k == "fields":
                from lftools.render.frames import write_png

                write_png(cfg.output / "sheets" / f"frame_{i:04d}.png", contact_sheet(truth.rgb, lf.rgb))
    report = {"scene": str(cfg.scene), "interp": cfg.interp, "psnr": "8-bit sRGB, peak 255, all pixels (capped at 100 dB)",
              "shadow_mask": "pixels inside the light's cone that it does not reach (facing away or occluded); IoU pooled "
                             "over frames (summary.min_shadow_iou), per frame in frames[].shadow. cast_shadow: the "
                             "stricter mask of points that face the light and are blocked by another object",
              "summary": summarize(rows["fields"], gt_ms), "frames": rows["fields"],
              "per_model_psnr_db": {m: _psnr_from(a) for m, a in model_acc["fields"].items()}}
    if "compressed" in rows:
        report["compressed"] = {"summary": summarize(rows["compressed"], gt_ms), "frames": rows["compressed"],
                                "per_model_psnr_db": {m: _psnr_from(a) for m, a in model_acc["compressed"].items()}}
    if cfg.table is not None and "compressed" in report:
        write_rendered_table(cfg.compressed, cfg.table, report["compressed"]["per_model_psnr_db"])
    atomic_write_text(cfg.output / "report.json", json.dumps(report, indent=2) + "\n")
    atomic_write_text(cfg.output / "report.md", markdown(report))
    save_config(cfg, cfg.output / "verify.config.json")
    print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in report["summary"].items() if k not in ("shadow_iou", "cast_shadow_iou", "shadow_iou_outside_edge_band")}))
    if "compressed" in report:
        s = report["compressed"]["summary"]
        print(json.dumps({"compressed_" + k: (round(v, 3) if isinstance(v, float) else v) for k, v in s.items() if k not in ("shadow_iou", "cast_shadow_iou", "shadow_iou_outside_edge_band")}))
    return 0


def write_rendered_table(compressed: Path, stem: Path, rendered: dict) -> None:
    """Table 1 again, with each model's rendered PSNR (its pixels, compressed render against
    the ground truth, over the animation) in the rendered_psnr column."""
    from lftools.atomic import atomic_write_text
    from lftools.codec.container import read_compressed
    from lftools.codec.table import COLUMNS, TABLE_NOTES, container_table, format_csv, format_markdown

    cf = read_compressed(compressed)
    # The container stores no wall-clock seconds (formats/compressed.md v2); the compress
    # stage wrote them into its config sidecar beside it.
    side = Path(compressed).with_suffix(".config.json")
    if side.is_file():
        for n, t in json.loads(side.read_text()).get("stats", {}).get("models", {}).items():
            if n in cf.models and isinstance(t, dict):
                cf.models[n].stats.update(t)
    rows = container_table(cf, rendered_psnr=rendered)
    stem = Path(stem)
    atomic_write_text(stem.with_suffix(".csv"), format_csv(rows, COLUMNS))
    atomic_write_text(stem.with_suffix(".md"), format_markdown(rows, COLUMNS, title=f"Table 1: {cf.scene_name or compressed.name}",
                                                              notes=TABLE_NOTES + " Rendered PSNR: the model's pixels in the "
                                                              "render from the compressed container against the ground truth, "
                                                              "all frames (lftools verify)."))


def markdown(report: dict) -> str:
    lines = [f"# Verification: {report['scene']}", "",
             f"Interpolation `{report['interp']}`. PSNR: {report['psnr']}. Shadow mask: {report['shadow_mask']}.", ""]
    for label, block in (("light fields", report), ("compressed", report.get("compressed"))):
        if block is None:
            continue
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
        lines += ["", "Per model (pixels whose ground-truth object is an instance of it):", "",
                  "| model | PSNR dB |", "|---|---:|"]
        lines += [f"| {m} | {v:.2f} |" for m, v in sorted(block["per_model_psnr_db"].items())]
        lines.append("")
    return "\n".join(lines)
