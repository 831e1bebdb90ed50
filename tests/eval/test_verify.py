"""Verification (lftools.eval.verify and the `verify` stage) on a tiny scene: a ball over a
floor (lftools.scene.tiny), two frames, the spot light switched off in the second. The
report's figures are checked against psnr_srgb8 and mask counts of renders made here, and the
stage's report.json against the library's. Deterministic (no random numbers)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lftools.eval.metrics import psnr_srgb8
from lftools.render.frames import to_srgb8
from lftools.scene import tiny

TIMINGS = ("ms", "gt_ms", "lf_ms_per_frame", "gt_ms_per_frame")


def doc():
    return tiny.scene_doc({"floor": tiny.floor(uv=32), "ball": tiny.ball(0.3, uv=16, st=4)},
                          {"floor": {"model": "floor", **tiny.FLOOR_POSE}, "ball": {"model": "ball", "translation": [0, 0.3, 0]}},
                          {"lamp": tiny.point_light([0.6, 2.0, 0.8]),
                           "spot": tiny.spot_light([-1.0, 1.5, 1.0], [1.0, -1.2, -1.0], inner_deg=20, outer_deg=35)},
                          tiny.camera([0.0, 1.6, 2.4], target=(0.0, 0.2, 0.0), resolution=(48, 36)),
                          frames=[{}, {"objects": {"ball": {"translation": [0.3, 0.3, 0]}}, "lights": {"spot": {"on": False}}}])


@pytest.fixture(scope="module")
def baked():
    return tiny.bake_doc(doc())


def without_timings(o):
    if isinstance(o, dict):
        return {k: without_timings(v) for k, v in o.items() if k not in TIMINGS}
    if isinstance(o, list):
        return [without_timings(v) for v in o]
    return o


def test_report_figures_are_those_of_the_renders(baked):
    from lftools.eval.verify import report_markdown, verify_scene
    from lftools.render.reference import LightFieldRenderer
    from lftools.render.truth import TruthRenderer

    scene, fields, meshes = baked
    seen = []
    report = verify_scene(scene, meshes, {"fields": fields, "again": fields}, interp="quadrilinear", engine="numpy",
                          scene_label="tiny.toml", on_frame=lambda i, truth, renders: seen.append((i, sorted(renders))))
    assert seen == [(0, ["again", "fields"]), (1, ["again", "fields"])]
    assert list(report) == ["format", "version", "scene", "interp", "psnr", "shadow_mask", "summary", "frames", "per_model_psnr_db",
                            "per_model_error_share", "again"]
    json.dumps(report, allow_nan=False)  # strict JSON

    tr = TruthRenderer(scene, meshes)
    lfr = LightFieldRenderer(fields, scene.object_models, scene.ambient)
    psnr, inter, union = [], 0, 0
    sil_se = total_se = ball_sil_px = ball_px = 0
    for fr, row in zip(scene.frames, report["frames"]):
        gt, lf = tr.render(fr), lfr.render(fr)
        se = ((to_srgb8(gt.rgb).astype(float) - to_srgb8(lf.rgb).astype(float)) ** 2).sum(axis=-1)
        sil = gt.object_id != lf.object_id
        ball = gt.object_id == [o.model for o in fr.objects].index("ball")
        sil_se, total_se = sil_se + se[sil].sum(), total_se + se.sum()
        ball_sil_px, ball_px = ball_sil_px + (sil & ball).sum(), ball_px + ball.sum()
        psnr.append(psnr_srgb8(gt.rgb, lf.rgb))
        assert row["frame"] == fr.index and row["psnr_db"] == psnr[-1]
        assert row["coverage_diff_px"] == int((gt.object_id != lf.object_id).sum())
        a, b = gt.shadow[0], lf.shadow[0]
        lamp = row["shadow"]["lamp"]
        assert (lamp["inter"], lamp["union"], lamp["truth_px"]) == (int((a & b).sum()), int((a | b).sum()), int(a.sum()))
        assert lamp["truth_px"] > 20
        inter, union = inter + lamp["inter"], union + lamp["union"]
    assert set(report["frames"][0]["shadow"]) == {"lamp", "spot"} and report["frames"][0]["shadow"]["spot"]["truth_px"] > 20
    assert set(report["frames"][1]["shadow"]) == {"lamp"} == set(report["frames"][1]["cast_shadow"])  # spot off
    s = report["summary"]
    assert s["frames"] == 2 and s["mean_psnr_db"] == pytest.approx(np.mean(psnr)) and s["min_psnr_db"] == min(psnr)
    assert s["shadow_iou"]["lamp"] == inter / union
    assert s["shadow_iou"]["spot"] == report["frames"][0]["shadow"]["spot"]["iou"]  # pooled over the frame it is on
    assert set(report["per_model_psnr_db"]) == {"floor", "ball"} == set(report["per_model_error_share"])
    assert s["error_share"]["silhouette"]["se"] == pytest.approx(sil_se / total_se) and 0 < sil_se < total_se
    assert report["per_model_error_share"]["ball"]["silhouette"]["px"] == pytest.approx(ball_sil_px / ball_px)
    assert sum(v["px"] for v in s["error_share"].values()) == pytest.approx(1)
    # The same fields rendered again give the same figures.
    assert without_timings(report["again"]) == without_timings({k: report[k] for k in ("summary", "frames", "per_model_psnr_db",
                                                                                      "per_model_error_share")})
    md = report_markdown(report)
    assert "## Rendered from light fields" in md and "## Rendered from again" in md
    assert f"{s['mean_psnr_db']:.2f} dB" in md
    assert f"| all | {100 * s['error_share']['silhouette']['se']:.1f}% / " in md


def test_stage_writes_the_librarys_report(baked, tmp_path):
    from lftools.cli import main
    from lftools.eval.verify import verify_scene
    from lftools.fields.container import write_fields
    from lftools.scene.model import write_scene

    scene, fields, meshes = baked
    write_scene(tmp_path / "scene.toml", doc())
    write_fields(tmp_path / "fields.h5", fields)
    out = tmp_path / "verify"
    assert main(["verify", str(tmp_path / "scene.toml"), "--fields", str(tmp_path / "fields.h5"), "-o", str(out),
                 "--engine", "numpy", "--frames", "1", "0"]) == 0
    written = json.loads((out / "report.json").read_text())
    expected = verify_scene(scene, meshes, {"fields": fields}, frame_ids=[1, 0], engine="numpy",
                            scene_label=str(tmp_path / "scene.toml"))
    assert without_timings(written) == without_timings(json.loads(json.dumps(expected)))
    assert [f["frame"] for f in written["frames"]] == [1, 0]
    assert (out / "report.md").read_text().startswith("# Verification: ")
    for i in (0, 1):
        assert (out / "sheets" / f"frame_{i:04d}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "verify.config.json").exists()
