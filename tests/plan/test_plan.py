"""The planner's choices respond to the scene (lftools/plan/planner.py, formats/plan.md).

Tiny scenes built here; nothing is baked: the planner reads poses, cameras, lights and the
models' bounds only. Bounds are those of the procedural shapes (a sphere of radius r spans
±r), so no mesh is built either, except in the round trip through files.
"""
import json

import numpy as np
import pytest

from lftools.plan.planner import (PLAN_FORMAT, PLAN_VERSION, PlanOptions, plan_scene, planned_document, slab_counts,
                          static_far_variant)
from lftools.scene.model import read_scene, scene_from_dict

CAM = {"position": [0.0, 0.5, 4.0], "target": [0.0, 0.0, 0.0], "fov_deg": 45, "resolution": [160, 120]}


def doc_with(models, objects, lights=None, frames=None, camera=CAM):
    d = {"format": "lftools-scene", "version": 1, "camera": camera, "models": models, "objects": objects,
         "lights": lights or {}}
    if frames is not None:
        d["frames"] = frames
    return d


def ball(r=0.5):
    return {"procedural": {"kind": "sphere", "radius": r}}


def sphere_bounds(r=0.5):
    return (np.full(3, -r), np.full(3, r))


def plan_of(doc, bounds, **opts):
    return plan_scene(scene_from_dict(doc), bounds, options=PlanOptions(**opts))


def test_object_never_seen_from_behind_gets_no_back_slab():
    # The camera sweeps in front of the ball (+z side), the light stays in front and above.
    frames = [{"camera": {"position": [x, 0.5, 4.0]}} for x in (-1.0, 0.0, 1.0)]
    doc = doc_with({"ball": ball()}, {"ball": {"model": "ball"}},
                   lights={"key": {"type": "point", "position": [0.5, 1.0, 3.0], "color": [1, 1, 1]}}, frames=frames)
    p = plan_of(doc, {"ball": sphere_bounds()})["models"]["ball"]
    assert "+z" in p["bake"]["slabs"]
    assert "-z" not in p["bake"]["slabs"]  # slab '-z' records the rays seen from behind
    assert "-z" in p["reasons"]["slabs"]  # ... and the reason says it was dropped


def test_light_from_above_keeps_the_top_slab_the_camera_never_uses():
    cam = {**CAM, "position": [0.0, 0.0, 4.0]}
    doc = doc_with({"ball": ball()}, {"ball": {"model": "ball"}}, camera=cam,
                   lights={"top": {"type": "point", "position": [0.0, 5.0, 0.0], "color": [1, 1, 1]}})
    p = plan_of(doc, {"ball": sphere_bounds()})["models"]["ball"]
    assert p["measures"]["camera_rays"]["+y"] == 0 and p["measures"]["light_rays"]["+y"] > 0
    assert "+y" in p["bake"]["slabs"]


def test_an_object_ten_times_farther_away_gets_lower_uv_resolution():
    cam = {"position": [0.0, 0.0, 0.0], "target": [0.0, 0.0, -1.0], "fov_deg": 45, "resolution": [640, 480]}
    doc = doc_with({"near": ball(), "far": ball()},
                   {"near": {"model": "near", "translation": [0.0, 0.0, -2.0]},
                    "far": {"model": "far", "translation": [3.0, 0.0, -20.0]}}, camera=cam)
    p = plan_of(doc, {"near": sphere_bounds(), "far": sphere_bounds()})["models"]
    near, far = p["near"], p["far"]
    # nearest box points at 1.5 m and about 19.7 m: 13 times fewer pixels per metre
    assert near["measures"]["px_per_m"] / far["measures"]["px_per_m"] == pytest.approx(13.1, rel=0.05)
    for j in range(2):
        assert far["bake"]["uv"][j] * 8 <= near["bake"]["uv"][j]
    assert far["estimate"]["raw_mb"] < near["estimate"]["raw_mb"] / 20


def test_a_flat_wall_gets_st_1x1_stored_normals_and_one_slab():
    wall = {"procedural": {"kind": "plane", "size": [4.0, 2.0]}}  # in z = 0, facing +z
    frames = [{"lights": {"lamp": {"position": [x, 1.0, 2.0]}}} for x in (-1.5, 0.0, 1.5)]  # the light moves
    doc = doc_with({"wall": wall}, {"wall": {"model": "wall", "translation": [0.0, 0.0, -1.0]}},
                   lights={"lamp": {"type": "point", "position": [-1.5, 1.0, 2.0], "color": [1, 1, 1]}}, frames=frames)
    p = plan_of(doc, {"wall": (np.array([-2.0, -1.0, 0.0]), np.array([2.0, 1.0, 0.0]))})["models"]["wall"]
    assert p["bake"]["st"] == [1, 1]
    assert p["bake"]["diffuse"] == "normal"
    assert p["bake"]["slabs"] == ["+z"]
    assert p["measures"]["lights_move"] is True
    assert "flat" in p["reasons"]["st"] and "docs/design.md §3" in p["reasons"]["diffuse"]


def test_a_deep_object_gets_more_st_than_a_shallow_one_of_the_same_size_on_screen():
    # Same front face (0.5 m square), seen the same way; one is 0.05 m deep, one 1 m deep.
    frames = [{"camera": {"position": [x, 0.5, 4.0]}} for x in (-1.5, 0.0, 1.5)]
    doc = doc_with({"thin": {"procedural": {"kind": "box", "size": [0.5, 0.5, 0.05]}},
                    "deep": {"procedural": {"kind": "box", "size": [0.5, 0.5, 1.0]}}},
                   {"thin": {"model": "thin", "translation": [-0.6, 0, 0]}, "deep": {"model": "deep", "translation": [0.6, 0, -0.5]}},
                   frames=frames)
    p = plan_of(doc, {"thin": (np.array([-0.25, -0.25, -0.025]), np.array([0.25, 0.25, 0.025])),
                      "deep": (np.array([-0.25, -0.25, -0.5]), np.array([0.25, 0.25, 0.5]))})["models"]
    assert np.prod(p["deep"]["bake"]["st"]) > np.prod(p["thin"]["bake"]["st"])


def test_a_small_model_gets_raw_storage_or_a_small_codebook():
    cam = {"position": [0.0, 0.0, 0.0], "target": [0.0, 0.0, -1.0], "fov_deg": 45, "resolution": [320, 240]}
    doc = doc_with({"big": ball(1.0), "small": ball(0.05)},
                   {"big": {"model": "big", "translation": [0.0, 0.0, -3.0]},
                    "small": {"model": "small", "translation": [1.0, 0.0, -6.0]}}, camera=cam,
                   lights={"key": {"type": "point", "position": [0.0, 3.0, 0.0], "color": [1, 1, 1]}})
    p = plan_of(doc, {"big": sphere_bounds(1.0), "small": sphere_bounds(0.05)})["models"]
    small, big = p["small"]["codec"]["codewords"], p["big"]["codec"]["codewords"]
    assert small == 0 or small <= 1024
    assert big > max(small, 1024)
    if small == 0:
        assert "raw" in p["small"]["reasons"]["codewords"]


def test_a_higher_target_asks_for_more_samples():
    frames = [{"camera": {"position": [x, 0.5, 4.0]}} for x in (-1.0, 1.0)]
    doc = doc_with({"ball": ball()}, {"ball": {"model": "ball"}}, frames=frames,
                   lights={"key": {"type": "point", "position": [0.5, 1.0, 3.0], "color": [1, 1, 1]}})
    lo = plan_of(doc, {"ball": sphere_bounds()}, target_psnr_db=28.0)["models"]["ball"]
    hi = plan_of(doc, {"ball": sphere_bounds()}, target_psnr_db=34.0)["models"]["ball"]
    assert all(h >= l for h, l in zip(hi["bake"]["uv"] + hi["bake"]["st"], lo["bake"]["uv"] + lo["bake"]["st"]))
    assert hi["estimate"]["rays"] > 2 * lo["estimate"]["rays"]


def test_slab_counts_margin_keeps_both_sides_of_a_45_degree_edge():
    d = np.array([[-1.0, -1.0, 0.0], [-1.0, -0.5, 0.0]])  # travelling towards -x (and -y)
    assert slab_counts(d) == {"+x": 2, "-x": 0, "+y": 1, "-y": 0, "+z": 0, "-z": 0}  # argmax ties go to x ...
    assert slab_counts(d[:1], margin=0.0)["+y"] == 1  # ... but a tie counts for both
    assert slab_counts(d[1:], margin=0.05)["+y"] == 0
    assert slab_counts(np.array([[-1.0, -0.97, 0.0]]), margin=0.05)["+y"] == 1


def test_plan_document_lists_every_setting_with_a_reason():
    doc = doc_with({"ball": ball()}, {"ball": {"model": "ball"}},
                   lights={"key": {"type": "point", "position": [0.5, 1.0, 3.0], "color": [1, 1, 1]}})
    plan = plan_of(doc, {"ball": sphere_bounds()})
    assert plan["format"] == PLAN_FORMAT and plan["version"] == PLAN_VERSION
    m = plan["models"]["ball"]
    assert set(m["reasons"]) == {"slabs", "uv", "st", "diffuse", "depth", "block", "codewords"}
    assert set(m["bake"]) == {"slabs", "uv", "st", "diffuse", "depth_bits", "st_distance"}
    assert m["instances"] == ["ball"]
    json.dumps(plan)  # plain JSON types only
    # The derived document is a valid scene with the planned settings.
    new = planned_document(doc, plan, scene_dir=".", out_dir=".")
    sc = scene_from_dict(new)
    assert list(sc.models["ball"].bake.slabs) == m["bake"]["slabs"]
    assert list(sc.models["ball"].codec.block) == m["codec"]["block"]


def test_plan_stage_writes_a_scene_whose_mesh_paths_resolve_from_its_new_folder(tmp_path):
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import Model, write_scene
    from pipelines.plan import Config, main
    from pipelines.scene import write_ply

    src = tmp_path / "src"
    write_ply(src / "meshes" / "ball.ply", load_mesh(Model("ball", procedural={"kind": "sphere", "radius": 0.5, "resolution": 12})))
    doc = doc_with({"ball": {"mesh": "meshes/ball.ply"}}, {"ball": {"model": "ball"}},
                   lights={"key": {"type": "point", "position": [0.5, 1.0, 3.0], "color": [1, 1, 1]}})
    write_scene(src / "scene.toml", doc)
    out_scene = tmp_path / "planned" / "deeper" / "scene.toml"
    assert main(Config(scene=src / "scene.toml", output=tmp_path / "plan.json", scene_out=out_scene, target_psnr=30.0)) == 0
    plan = json.loads((tmp_path / "plan.json").read_text())
    sc = read_scene(out_scene)
    assert sc.models["ball"].mesh.resolve() == (src / "meshes" / "ball.ply").resolve()
    assert list(sc.models["ball"].bake.uv) == plan["models"]["ball"]["bake"]["uv"]
    assert (tmp_path / "plan.config.json").is_file()


def test_second_scene_small_on_screen_with_static_lights_plans_less():
    """The benchmark against its static-camera, half-resolution, static-light variant."""
    from lftools.scene.builtin import build_benchmark

    doc, meshes = build_benchmark(frames=6)
    bounds = {n: m.bounds for n, m in meshes.items()}
    a = plan_scene(scene_from_dict(doc), bounds)
    b = plan_scene(scene_from_dict(static_far_variant(doc)), bounds)
    for name, pa in a["models"].items():
        pb = b["models"][name]
        # half the pixels per metre: at most the uv (and no more st) of the benchmark
        assert all(x <= y for x, y in zip(pb["bake"]["uv"], pa["bake"]["uv"])), name
        assert pb["measures"]["px_per_m"] == pytest.approx(pa["measures"]["px_per_m"] / 2, rel=0.35) or not pb["measures"]["frames_seen"]
        assert not pb["measures"]["lights_move"] or name not in ("wall", "ceiling_floor", "lower_column", "upper_column")
    assert b["totals"]["raw_mb"] < a["totals"]["raw_mb"] / 2


def test_the_frozen_example_plan_still_reads_and_has_todays_fields(tmp_path):
    from pathlib import Path

    from lftools.plan.planner import PlanError, read_plan

    path = Path(__file__).resolve().parents[2] / "formats" / "examples" / "plan.json"
    old = read_plan(path)  # written by lftools 0.1.0 for the ball scene of the first test
    assert old["models"]["ball"]["bake"]["slabs"] == ["+z"]
    doc = doc_with({"ball": ball()}, {"ball": {"model": "ball"}},
                   lights={"key": {"type": "point", "position": [0.5, 1.0, 3.0], "color": [1, 1, 1]}},
                   frames=[{"camera": {"position": [x, 0.5, 4.0]}} for x in (-1.0, 0.0, 1.0)])
    new = plan_of(doc, {"ball": sphere_bounds()})
    # version 2 added each model's offset_db (the closed loop's refinement, formats/plan.md)
    assert set(new["models"]["ball"]) <= set(old["models"]["ball"]) | {"given", "offset_db"}
    bad = dict(old, version=PLAN_VERSION + 1)
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(PlanError, match=f"version {PLAN_VERSION + 1}"):
        read_plan(p)


def test_the_version_2_example_plan_reads_with_its_steps():
    from pathlib import Path

    from lftools.plan.planner import read_plan

    path = Path(__file__).resolve().parents[2] / "formats" / "examples" / "plan_v2.json"
    p = read_plan(path)  # a ball on a floor (tests/plan/test_loop.py tiny_doc), lftools plan --target-psnr 30
    assert p["version"] == 2 and p["steps"] and p["loop"]["chosen_round"] < len(p["steps"])
    chosen = p["steps"][p["loop"]["chosen_round"]]
    for m, entry in p["models"].items():  # the plan carries the chosen step's settings
        b = entry["bake"]
        assert chosen["settings"][m].startswith(f"{','.join(b['slabs'])} uv {b['uv'][0]}x{b['uv'][1]} st {b['st'][0]}x{b['st'][1]}")
    assert p["totals"]["bake_peak_mb"] > 0 and all("offset_db" in m for m in p["models"].values())


def test_given_diffuse_stores_normals_where_the_ratio_errs():
    """The rule for a scene's own resolutions (`given_diffuse`): the ratio's error
    (`ratio_cos_errors`) grows with the st cell's angle and the depth over the smallest radius,
    so a thin rod at the paper's coarse st gets stored normals, a ball of the same st does not,
    doubling st halves the parallax term, and a 1x1 st grid always stores normals."""
    from lftools.fields.slabs import make_slabs, model_box
    from lftools.plan.planner import GIVEN_RATIO_COS_ERROR, given_diffuse, ratio_cos_errors

    six = ["+x", "-x", "+y", "-y", "+z", "-z"]
    rod = (np.array([0.0, -0.04, -0.04]), np.array([0.4, 0.04, 0.04]))  # 40 cm along x, radius 4 cm
    sphere = (np.full(3, -0.2), np.full(3, 0.2))
    assert given_diffuse(*rod, {"slabs": six, "st": [16, 8]})[0] == "normal"
    assert given_diffuse(*sphere, {"slabs": six, "st": [32, 32]})[0] == "ratio"
    kind, why = given_diffuse(*sphere, {"slabs": ["+z"], "st": [1, 1]})
    assert kind == "normal" and "docs/design.md §3.3" in why
    center, half = model_box(*rod)
    e16, e32 = (ratio_cos_errors((rod[1] - rod[0]) / 2, make_slabs(center, half, ["-x"], (1, 1), (n, n), 2.0), (n, n))["-x"]
                for n in (16, 32))
    # the -x slab looks along the rod: z = 0.2 m over radius 0.04 m dominates, halved by twice the st
    assert e32 == pytest.approx(e16 / 2, rel=0.05) and e16 > GIVEN_RATIO_COS_ERROR
