"""Flat and thin models are recognised whatever their thickness and orientation
(lftools.plan.planner.shape_of, the plane-like rule of plan_model; issue 14 [scenes]).

Boxes are built here (lftools.scene.corpus.box_mesh) with a known thickness ratio, turned
inside their model frame; the expectation is the geometric ratio thickness / largest extent
of the box as built, never a number the planner computes.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from lftools.plan.planner import PlanOptions, mesh_shape, plan_scene, shape_of
from lftools.scene.builtin import rot
from lftools.scene.corpus import box_mesh, moved
from lftools.scene.model import scene_from_dict

SIZE = 4.0
THICKNESSES = (0.0, 0.004, 0.05, 0.15, 0.4, 1.2)
"""Box thicknesses, metres, for a 4 × t × 4 m box: ratios 0, 0.001, 0.0125 (the issue's floor), 0.0375, 0.1, 0.3."""
TURNS = {"level": np.eye(3), "on edge": rot("z", 90.0), "tilted": rot("y", 20.0) @ rot("x", 33.0),
         "diagonal": rot("z", 45.0) @ rot("x", 45.0)}
"""Orientations of the box inside its own model frame (the mesh is turned, not the object)."""


def thin_box(t: float, turn: np.ndarray):
    if t == 0.0:  # a plane: the box's top face alone
        from lftools.scene.builtin import grid_plane, vertex_normals
        from lftools.scene.meshes import MeshData

        v, f = grid_plane(SIZE, SIZE, 4, 4)
        v = v @ rot("x", -90.0).T  # z-facing → y-facing, as the boxes' thin axis
        mesh = MeshData(v, f, vertex_normals(v, f), np.full((len(v), 3), 0.8))
    else:
        mesh = box_mesh((SIZE, t, SIZE), 4)
    return moved(mesh, (0.0, 0.0, 0.0), turn)


@pytest.mark.parametrize("turn", list(TURNS))
@pytest.mark.parametrize("t", THICKNESSES)
def test_thickness_ratio_and_normal_whatever_the_orientation(t, turn):
    r = TURNS[turn]
    s = shape_of(thin_box(t, r).vertices, thin_box(t, r).triangles)
    assert s["ratio"] == pytest.approx(t / SIZE, rel=1e-6, abs=1e-12)
    if t / SIZE < 0.5:  # the thin axis is the box's y axis, turned
        assert abs(float(np.dot(s["normal"], r @ [0.0, 1.0, 0.0]))) == pytest.approx(1.0, abs=1e-6)


def floor_scene(mesh_bounds, camera_y=1.6):
    doc = {"format": "lftools-scene", "version": 1, "models": {"floor": {"procedural": {"kind": "sphere", "radius": 1.0}}},
           "objects": {"floor": {"model": "floor"}},
           "lights": {"lamp": {"type": "point", "position": [1.0, 2.5, 1.0], "color": [1, 1, 1]}},
           "camera": {"position": [0.0, camera_y, 3.5], "target": [0.0, 0.0, 0.0], "resolution": [96, 72]},
           "frames": [{}, {"camera": {"position": [2.5, camera_y, 2.5]}}, {"lights": {"lamp": {"position": [-1.0, 2.0, 0.5]}}}]}
    return scene_from_dict(doc)


@pytest.mark.parametrize("turn", ["level", "tilted"])
@pytest.mark.parametrize("t", THICKNESSES)
def test_plane_like_models_get_one_slab_st_1x1_and_stored_normals(t, turn):
    """A floor seen from above only: one slab when plane-like (ratio <= thin_fraction), on the
    model axis nearest its normal; thicker boxes are planned as solids."""
    mesh = thin_box(t, TURNS[turn])
    o = PlanOptions(target_psnr_db=30.0)
    plan = plan_scene(floor_scene(mesh.bounds), {"floor": mesh.bounds}, options=o, shapes={"floor": mesh_shape(mesh)})
    m = plan["models"]["floor"]
    plane_like = t / SIZE <= o.thin_fraction  # the geometric expectation
    assert (m["measures"]["flat_axis"] is not None) == plane_like
    if plane_like:
        n = TURNS[turn] @ [0.0, 1.0, 0.0]
        axis = "xyz"[int(np.argmax(np.abs(n)))]
        assert m["bake"]["slabs"] == ["+" + axis]  # seen from above only: one side
        assert m["bake"]["st"] == [1, 1] and m["bake"]["diffuse"] == "normal"
    else:
        assert len(m["bake"]["slabs"]) > 1  # a solid seen from above at an angle shows its sides


def test_the_issues_floor_is_one_slab_not_the_22_gb_plan():
    """The issue's measurement: a 4 × 0.05 × 4 m box floor got 5 slabs, uv 1248×640, st 32×32."""
    mesh = box_mesh((4.0, 0.05, 4.0), 8)
    plan = plan_scene(floor_scene(mesh.bounds, camera_y=0.9), {"floor": mesh.bounds},
                      shapes={"floor": mesh_shape(mesh)})  # the default target, 33.9 dB
    m = plan["models"]["floor"]
    assert m["bake"]["slabs"] == ["+y"] and m["bake"]["st"] == [1, 1]
    assert "side faces are not recorded" in m["reasons"]["slabs"]
    assert m["estimate"]["raw_mb"] < 50


def test_grazing_rays_of_a_one_slab_thin_floor_are_drawn_from_that_slab():
    """The renderer side of the rule: a 4 × 0.05 × 4 m box floor baked as one +y slab, st 1×1,
    seen from 0.5 m above its far half (rays 7–20° above the surface), renders what the
    ground truth renders, its far edge included (a ray that crosses the uv plane beyond the
    floor starts at the box; a thin box is not 'flat' on its uv plane)."""
    from lftools.eval.metrics import coverage_diff, psnr_srgb8
    from lftools.fields.bake import bake_model
    from lftools.fields.container import Fields
    from lftools.render.reference import make_renderer
    from lftools.render.truth import TruthRenderer
    from lftools.scene.corpus import soft_checker
    from lftools.scene.meshes import MeshData

    mesh = box_mesh((4.0, 0.05, 4.0), 32, lambda v: soft_checker(v[:, 0], v[:, 2], 0.5, (0.9, 0.9, 0.85), (0.3, 0.3, 0.3)))
    doc = {"format": "lftools-scene", "version": 1, "ambient": [0.2, 0.2, 0.2],
           "models": {"floor": {"procedural": {"kind": "box", "size": [4.0, 0.05, 4.0]},
                                "bake": {"slabs": ["+y"], "uv": [320, 320], "st": [1, 1], "diffuse": "normal",
                                         "st_distance": 16.0}}},
           "objects": {"floor": {"model": "floor"}},
           "lights": {"lamp": {"type": "point", "position": [0.5, 2.0, 0.5], "color": [1, 1, 1]}},
           "camera": {"position": [0.0, 0.5, 1.5], "target": [0.0, 0.05, -2.0], "fov_deg": 40, "resolution": [128, 96]}}
    scene = scene_from_dict(doc)
    meshes = {"floor": MeshData(mesh.vertices, mesh.triangles, mesh.normals, mesh.colors)}
    fields = Fields({"floor": bake_model(scene.models["floor"], meshes["floor"])})
    for engine in ("numpy", "numba"):
        lf = make_renderer(fields, scene.object_models, scene.ambient, engine=engine).render(scene.frames[0])
        gt = TruthRenderer(scene, meshes).render(scene.frames[0])
        hit = gt.object_id >= 0
        assert hit.mean() > 0.4
        # the floor's far edge is in view: misses there would be whole rows of pixels
        assert coverage_diff(gt.object_id, lf.object_id) <= 0.01 * hit.sum(), engine
        assert psnr_srgb8(gt.rgb, lf.rgb) > 30.0, engine


def test_shape_of_agrees_with_the_bounds_for_an_axis_aligned_box():
    mesh = box_mesh((0.3, 2.0, 1.0), 3)
    s = shape_of(mesh.vertices, mesh.triangles)
    assert s["ratio"] == pytest.approx(0.15, abs=1e-9) and abs(s["normal"][0]) == pytest.approx(1.0)
    assert s["extent_m"] == pytest.approx(2.0) and s["thickness_m"] == pytest.approx(0.3)
    assert math.isclose(float(np.linalg.norm(s["normal"])), 1.0)
