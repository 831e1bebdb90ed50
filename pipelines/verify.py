"""Stage `verify`: render the animation with the ground truth and from light fields, compare.

Writes report.json / report.md: per frame and in total, PSNR on 8-bit sRGB against the
ground truth, shadow IoU per light, silhouette (coverage) error in pixels, ms per frame of
each renderer measured in the same run; a side-by-side sheet per frame; and index.html, the
report as one self-contained page with a frame scrubber (lftools.eval.report_html).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

HELP = "render both ways (ground truth and light field) and write a PSNR / shadow IoU / timing report"


@dataclass
class Config:
    POSITIONAL = ("scene",)
    OUTPUTS = {"output": "folder", "table": "stem"}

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
    page: bool = True
    """Write index.html: the report as one self-contained page (frame scrubber, every image embedded)."""
    charts: Path | None = Path("bench")
    """Folder whose *.png charts the page embeds (from `lftools bench`; skipped when it does not exist)."""
    coverage: str = "auto"
    """Hit decision at silhouettes: auto (the baked signed distance where the fields have
    boundary data, the paper's coverage where not) or classic (always the paper's)."""
    pinhole: str = "march"
    """Lookup in 1x1 st slabs: march (ray-march the depth image, other slabs as fallback) or classic."""


def main(cfg: Config) -> int:
    from functools import partial

    from lftools.atomic import atomic_write_text
    from lftools.eval.report_html import encode_image, frame_panels, report_page
    from lftools.eval.verify import report_markdown, verify_scene
    from lftools.fields.load import load_light_fields
    from lftools.render.frames import contact_sheet, write_png
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import read_scene
    from lftools.scene.selection import frame_indices

    from .common import progress, save_config

    scene = read_scene(cfg.scene)
    idx = frame_indices(scene, cfg.frames)
    meshes = {name: load_mesh(m) for name, m in scene.models.items()}
    variants = {"fields": load_light_fields(cfg.fields)}
    if cfg.compressed is not None and Path(cfg.compressed).exists():
        # version 4 with the numba engine: chunks decoded as frames read them (lftools.codec.access)
        variants["compressed"] = load_light_fields(cfg.compressed, chunked=cfg.engine == "numba")

    page_images = []  # per frame: panel → PNG bytes (a few hundred kB a frame at 320×240)

    def on_frame(i, truth, renders):
        if cfg.sheets:
            write_png(cfg.output / "sheets" / f"frame_{i:04d}.png", contact_sheet(truth.rgb, renders["fields"].rgb))
        if cfg.page:
            page_images.append({k: encode_image(v) for k, v in frame_panels(truth, renders, scene.frames[i]).items()})

    report = verify_scene(scene, meshes, variants, frame_ids=idx, interp=cfg.interp, engine=cfg.engine,
                          scene_label=str(cfg.scene), progress=partial(progress, desc="verify frames", unit="frame"),
                          on_frame=on_frame, coverage=cfg.coverage, pinhole=cfg.pinhole)
    if cfg.table is not None and "compressed" in report:
        write_rendered_table(cfg.compressed, cfg.table, report["compressed"]["per_model_psnr_db"])
    atomic_write_text(cfg.output / "report.json", json.dumps(report, indent=2) + "\n")
    atomic_write_text(cfg.output / "report.md", report_markdown(report))
    if cfg.page:
        charts = {}
        if cfg.charts is not None and Path(cfg.charts).is_dir():
            charts = {p.name: p.read_bytes() for p in sorted(Path(cfg.charts).glob("*.png"))}
        atomic_write_text(cfg.output / "index.html", report_page(report, page_images, charts=charts))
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
    from lftools.codec.container import read_compressed, stage_seconds
    from lftools.codec.table import COLUMNS, TABLE_NOTES, container_table, format_csv, format_markdown

    cf = read_compressed(compressed)
    # The container stores no wall-clock seconds (formats/compressed.md v2); the compress
    # stage wrote them into its config sidecar beside it.
    for n, t in stage_seconds(compressed).items():
        if n in cf.models:
            cf.models[n].stats.update(t)
    rows = container_table(cf, rendered_psnr=rendered)
    stem = Path(stem)
    atomic_write_text(stem.with_suffix(".csv"), format_csv(rows, COLUMNS))
    atomic_write_text(stem.with_suffix(".md"), format_markdown(rows, COLUMNS, title=f"Table 1: {cf.scene_name or compressed.name}",
                                                              notes=TABLE_NOTES + " Rendered PSNR: the model's pixels in the "
                                                              "render from the compressed container against the ground truth, "
                                                              "all frames (lftools verify)."))
