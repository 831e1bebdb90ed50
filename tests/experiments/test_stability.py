"""The failure sweeps (lftools.experiments.stability) at a few points each, on 64×48 frames: no point may
raise or give NaN/inf, and the thresholds are computed the documented way. The full sweeps
are `make stability` (out/stability/results.json); these only keep them honest and fast.

Everything is deterministic (procedural meshes, no random numbers).
"""
import json
import math

import numpy as np
import pytest

from lftools.experiments import stability as S
from lftools.scene import tiny

RES = (64, 48)

QUICK = {
    "closing_in": dict(distances=[6.0, 1.5, 0.8]),
    "slab_seam": dict(azimuths=[0.0, 45.0]),
    "one_slab_oblique": dict(angles=[0.0, 60.0, 85.0]),
    "light_grazing": dict(elevations=[45.0, 1.0]),
    "light_near_surface": dict(heights=[1.0, 0.005]),
    "light_inside_slab": dict(distances=[3.0, 0.5, 0.31]),
    "light_between": dict(gaps=[1.0, 0.01]),
    "depth_bits": dict(bits=[6, 12], biases=[0.0, 2.0], cells=[1.0]),
    "interpenetrating": dict(overlaps=[0.0, 1.0]),
    "partly_outside": dict(offsets=[0.0, 2.0, 5.0]),
    "silhouettes": dict(st_list=[4]),
}


def test_every_sweep_has_a_quick_case():
    assert set(QUICK) == set(S.SWEEPS) == set(S.SWEEP_FUNCTIONS)


@pytest.mark.parametrize("name", sorted(QUICK))
def test_no_point_raises_or_gives_nan(name):
    sw = S.run_sweep(name, resolution=RES, **QUICK[name])
    assert sw.points, name
    assert S.failures(sw) == [], S.failures(sw)
    for p in sw.points:
        for k, v in p.items():
            if isinstance(v, float):
                assert math.isfinite(v), (name, k, p)
        assert p["finite"] and p["error"] is None
        assert 0.0 <= p["coverage_error"] <= 1.0 and p["psnr"] <= 100.0
    assert sw.threshold.get("summary")
    json.dumps(sw.to_dict(), allow_nan=False)  # the stage writes strict JSON


def test_an_object_entirely_outside_the_view_is_an_empty_frame_not_an_error():
    sw = S.run_sweep("partly_outside", resolution=RES, offsets=[0.0, 50.0])
    far = sw.points[-1]
    assert far["object_pixels"] == 0 and far["visible_fraction"] == 0.0 and far["error"] is None


def test_an_exception_is_recorded_in_the_point_not_raised(monkeypatch):
    """A wrong point is reported, never hidden: the renderer's exception lands in the point."""
    doc = tiny.scene_doc({"ball": tiny.ball(uv=8, st=2)}, {"ball": {"model": "ball"}},
                         {"key": tiny.point_light([1, 2, 3])}, tiny.camera([0, 0, 3], resolution=(16, 12)))
    pair = S.Pair(*tiny.bake_doc(doc))

    def boom(frame):
        raise RuntimeError("kaputt")

    monkeypatch.setattr(pair.lf, "render", boom)
    p = S.measure(pair, 0, x=1.0)
    assert p["error"] == "RuntimeError: kaputt" and p["finite"] is False and p["x"] == 1.0
    sw = S.Sweep("t", "t", "x", "", points=[p])
    assert S.failures(sw) == [(0, p)]


def test_a_sweep_whose_setup_fails_comes_back_as_a_failed_point(monkeypatch):
    def broken(**kw):
        raise ValueError("no scene")

    monkeypatch.setitem(S.SWEEP_FUNCTIONS, "closing_in", broken)
    sw = S.run_sweep("closing_in")
    assert len(S.failures(sw)) == 1 and "no scene" in sw.threshold["summary"]
    with pytest.raises(ValueError, match="unknown sweep"):
        S.run_sweep("nope")


def test_first_crossing_and_onset():
    xs = [5, 4, 3, 2, 1]
    assert S.first_crossing(xs, [30, 29, 26, 28, 20], 27) == pytest.approx(4 - 2 / 3)  # between 4 (29 dB) and 3 (26 dB)
    assert S.first_crossing(xs, [30, 29, 28, 28, 28], 27) is None
    assert S.first_crossing(xs, [20, 29, 28, 28, 28], 27) == 5
    # onset: from where on it stays failed; here it dips at 3, recovers at 2, fails from 1.5
    assert S.onset(xs, [30, 29, 26, 28, 26], 27) == pytest.approx(1.5)
    assert S.onset(xs, [30, 29, 26, 28, 28], 27) is None
    assert S.onset(xs, [20, 20, 20, 20, 20], 27) == 5
    assert S.onset([1, 2, 3], [0.01, 0.02, 0.5], 0.05, below=False) == pytest.approx(2 + 0.03 / 0.48)


def test_compare_counts_acne_and_detached_against_the_truth():
    from lftools.render.result import RenderResult

    ids = np.zeros((4, 10), np.int16)
    gt_sh = np.zeros((1, 4, 10), bool)
    gt_sh[0, :, :5] = True  # 20 true shadow pixels, 20 lit
    lf_sh = gt_sh.copy()
    lf_sh[0, 0, :5] = False  # 5 detached
    lf_sh[0, 1, 5:7] = True  # 2 acne
    rgb = np.zeros((4, 10, 3), np.float32)
    gt = RenderResult(rgb, ids, gt_sh)
    lf = RenderResult(rgb, ids, lf_sh)
    c = S.compare(gt, lf)
    assert c["detached"] == 5 / 20 and c["acne"] == 2 / 20 and c["shadow_iou"] == 15 / 22
    assert c["psnr"] == 100.0 and c["coverage_error"] == 0.0


def test_stage_writes_results_and_one_chart_per_sweep(tmp_path, monkeypatch):
    from pipelines import stability as stage

    monkeypatch.setattr(S, "SWEEPS", ("partly_outside", "light_between"))
    real = S.run_sweep
    monkeypatch.setattr(S, "run_sweep", lambda n, **kw: real(n, **kw, **QUICK[n]))
    out = tmp_path / "stab"
    assert stage.main(stage.Config(output=out, resolution=[32, 24])) == 0
    doc = json.loads((out / "results.json").read_text())
    assert set(doc["sweeps"]) == {"partly_outside", "light_between"} and doc["failures"] == []
    for n in doc["sweeps"]:
        assert (out / f"{n}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "stability.config.json").exists()
    assert not list(out.glob(".*.tmp"))


def test_stage_rejects_an_unknown_sweep(tmp_path):
    from lftools.errors import ConfigError
    from pipelines import stability as stage

    with pytest.raises(ConfigError, match="unknown sweep 'nope'"):
        stage.main(stage.Config(output=tmp_path, sweeps=["nope"]))
