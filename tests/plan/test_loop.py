"""The planner's closed loop and its budgets (lftools/plan/loop.py; issue 14 [scenes]).

A tiny scene built here (a striped ball on a floor, 96×72 frames, 3 frames) is planned,
baked, rendered and measured in a few seconds. The loop's answer is checked independently:
its settings are baked again with bake_model and every frame is rendered with the light
field renderer and the ground truth and compared with psnr_srgb8, outside the loop's code.
"""
from __future__ import annotations

import numpy as np
import pytest

from lftools.plan.loop import refine_plan, sample_frames
from lftools.plan.planner import BudgetError, PlanOptions, check_budget, mesh_shape, plan_scene, survey
from lftools.scene.meshes import load_mesh
from lftools.scene.model import scene_from_dict

TOL = 1.0
"""The issue's tolerance on the mean PSNR over every frame, dB."""


def tiny_doc():
    ball = {"procedural": {"kind": "sphere", "radius": 0.5, "resolution": 40}, "color": [1, 1, 1],
            "texture": {"kind": "stripes", "scale": 0.25, "axis": 1, "colors": [[0.9, 0.7, 0.2], [0.2, 0.4, 0.9]]}}
    floor = {"procedural": {"kind": "box", "size": [3.0, 0.04, 3.0]}, "color": [0.7, 0.7, 0.7],
             "texture": {"kind": "stripes", "scale": 0.5, "axis": 0, "colors": [[1, 1, 1], [0.5, 0.5, 0.5]]}}
    return {"format": "lftools-scene", "version": 1, "ambient": [0.2, 0.2, 0.2],
            "models": {"ball": ball, "floor": floor},
            "objects": {"ball": {"model": "ball", "translation": [0.0, 0.5, 0.0]},
                        "floor": {"model": "floor", "translation": [0.0, -0.02, 0.0]}},
            "lights": {"key": {"type": "point", "position": [1.5, 2.5, 1.5], "color": [0.9, 0.9, 0.9]}},
            "camera": {"position": [0.0, 1.2, 3.0], "target": [0.0, 0.4, 0.0], "fov_deg": 45, "resolution": [96, 72]},
            "frames": [{}, {"camera": {"position": [1.2, 1.2, 2.7]}}, {"camera": {"position": [2.0, 1.0, 2.0]}}]}


@pytest.fixture(scope="module")
def tiny():
    scene = scene_from_dict(tiny_doc())
    return scene, {n: load_mesh(m) for n, m in scene.models.items()}


def independent_mean_psnr(scene, meshes, plan) -> float:
    """Bake the plan's settings and compare every frame, with the library's lowest-level calls."""
    from dataclasses import replace

    from lftools.eval.metrics import psnr_srgb8
    from lftools.fields.bake import bake_model
    from lftools.fields.container import Fields
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.render.truth import TruthRenderer
    from lftools.scene.model import BakeSettings

    models = {}
    for n, m in plan["models"].items():
        b = m["bake"]
        bs = BakeSettings(slabs=tuple(b["slabs"]), uv=tuple(b["uv"]), st=tuple(b["st"]), diffuse=b["diffuse"],
                          depth_bits=b["depth_bits"], st_distance=b["st_distance"])
        models[n] = bake_model(replace(scene.models[n], bake=bs), meshes[n])
    # the renderer the planner plans for: the paper's coverage and pinhole lookups (lftools.plan.measure)
    lf = make_renderer(Fields(models), scene.object_models, scene.ambient, RenderOptions(coverage="classic", pinhole="classic"),
                       engine="numba")
    truth = TruthRenderer(scene, meshes)
    return float(np.mean([psnr_srgb8(truth.render(f).rgb, lf.render(f).rgb) for f in scene.frames]))


@pytest.mark.parametrize("target", [27.0, 31.0])
def test_the_loop_holds_its_target_on_a_tiny_scene(tiny, target):
    scene, meshes = tiny
    opts = PlanOptions(target_psnr_db=target, loop_rounds=4, loop_frames=3)
    plan = refine_plan(scene, meshes, options=opts)
    steps = plan["steps"]
    assert plan["loop"]["converged"], [s["measured"]["mean_psnr_db"] for s in steps]
    assert abs(steps[plan["loop"]["chosen_round"]]["measured"]["mean_psnr_db"] - target) <= opts.loop_tolerance_db
    assert abs(independent_mean_psnr(scene, meshes, plan) - target) <= TOL
    # every step is recorded, and a round re-bakes only the models whose settings changed
    assert steps[0]["rebaked"] == sorted(plan["models"])
    for a, b in zip(steps, steps[1:]):
        changed = sorted(n for n in plan["models"] if a["settings"][n] != b["settings"][n])
        assert b["rebaked"] == changed
    assert len(steps) <= opts.loop_rounds + 1


def test_sample_frames_spread_over_the_animation_and_show_every_model(tiny):
    scene, meshes = tiny
    bounds = {n: m.bounds for n, m in meshes.items()}
    seen = survey(scene, bounds, PlanOptions(), meshes)
    frames = sample_frames(seen, len(scene.frames), 2)
    assert frames[0] == 0 and frames[-1] == len(scene.frames) - 1
    for m, rec in seen["cams"].items():
        per = rec["per_frame"]
        assert max(per.get(f, 0) for f in frames) >= 0.5 * max(per.values()), m


def two_balls():
    doc = tiny_doc()
    doc["models"]["small"] = {"procedural": {"kind": "sphere", "radius": 0.1, "resolution": 12}}
    doc["objects"]["small"] = {"model": "small", "translation": [0.8, 0.1, 0.6]}
    return scene_from_dict(doc)


def test_a_rule_plan_over_budget_is_one_line_naming_the_biggest_models(tiny):
    scene = two_balls()
    meshes = {n: load_mesh(m) for n, m in scene.models.items()}
    bounds = {n: m.bounds for n, m in meshes.items()}
    shapes = {n: mesh_shape(m) for n, m in meshes.items()}
    opts = PlanOptions(target_psnr_db=36.0)
    plan = plan_scene(scene, bounds, options=opts, shapes=shapes)
    mb = {n: m["estimate"]["raw_mb"] for n, m in plan["models"].items()}
    cap = 0.25 * plan["totals"]["raw_mb"]
    with pytest.raises(BudgetError) as e:
        check_budget(plan, lambda d: plan_scene(scene, bounds, options=opts, shapes=shapes, offsets={n: d for n in bounds}), cap)
    msg = str(e.value)
    assert "\n" not in msg and f"> --max-mb {cap:g}" in msg
    order = sorted(mb, key=mb.get, reverse=True)
    positions = [msg.index(f"{n} uv") for n in order]  # every model named, the biggest first
    assert positions == sorted(positions)
    assert msg.count("->") == len(order)  # each with what it would get at the cap
    assert plan["totals"]["raw_mb"] > cap  # the error is about this plan, not a smaller one
    check_budget(plan, None, plan["totals"]["raw_mb"])  # at the plan's own size: no error


def test_the_stage_reports_the_budget_error_in_one_line_and_exit_2(tmp_path, capsys):
    from lftools.cli import main
    from lftools.scene.model import write_scene

    doc = tiny_doc()
    write_scene(tmp_path / "scene.toml", doc)
    rc = main(["plan", str(tmp_path / "scene.toml"), "-o", str(tmp_path / "plan.json"), "--max-mb", "0.05", "--rounds", "0"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "--max-mb 0.05" in err and ("ball uv" in err or "floor uv" in err)
    assert not (tmp_path / "plan.json").exists()


def test_a_loop_that_cannot_reach_its_target_under_the_cap_is_a_budget_error(tiny):
    scene, meshes = tiny
    opts = PlanOptions(target_psnr_db=45.0, max_mb=0.5, loop_rounds=2, loop_frames=1)
    with pytest.raises(BudgetError, match="measured"):
        refine_plan(scene, meshes, options=opts)


def test_the_plan_carries_bytes_bake_time_and_peak_memory(tiny):
    scene, meshes = tiny
    bounds = {n: m.bounds for n, m in meshes.items()}
    opts = PlanOptions()
    plan = plan_scene(scene, bounds, options=opts, shapes={n: mesh_shape(m) for n, m in meshes.items()})
    t = plan["totals"]
    rays = sum(m["estimate"]["rays"] for m in plan["models"].values())
    assert t["raw_mb"] == pytest.approx(rays * 5 / 1e6)
    assert t["bake_s"] == pytest.approx(rays / (opts.bake_mrays_per_s * 1e6))  # no texture images here
    kept = sum(m["estimate"]["rays"] * m["estimate"]["bytes_per_ray"] for m in plan["models"].values()) / 1e6
    assert t["bake_peak_mb"] > opts.bake_base_mb + kept  # plus the largest slab's transient arrays
    assert plan["given_totals"]["bake_peak_mb"] > opts.bake_base_mb
