"""The light field renderer against the geometric ground truth on tiny scenes (lftools.scene.tiny)."""
import copy

import numpy as np
import pytest

from lftools.eval.metrics import psnr_srgb8
from lftools.render.reference import INTERPOLATORS, LightFieldRenderer, RenderOptions
from lftools.render.truth import TruthRenderer
from lftools.scene import tiny
from lftools.scene.tiny import bake_doc

FLOOR = tiny.floor(4.0, uv=256, texture=None)
CAM_RES = (128, 96)
CAM_FOV_DEG = 50
CAM = tiny.camera([0.0, 3.0, 3.0], fov_deg=CAM_FOV_DEG, resolution=CAM_RES)


def scene_doc(models, objects, lights, cam=CAM, frames=None):
    return tiny.scene_doc(models, objects, lights, cam, frames)


def render_both(scene, fields, meshes, frame=0, **opts):
    fr = scene.frames[frame]
    lf = LightFieldRenderer(fields, scene.object_models, scene.ambient, RenderOptions(**opts)).render(fr)
    gt = TruthRenderer(scene, meshes).render(fr)
    return lf, gt


def textured_ball(color_light):
    stripes = {**tiny.STRIPES, "scale": 0.4}
    return scene_doc({"ball": tiny.ball(0.8, uv=48, st=16, resolution=80, texture=stripes)}, {"ball": {"model": "ball"}},
                     {"key": tiny.point_light([2.0, 3.0, 2.5], color_light)})


def test_coloured_light_gives_the_ground_truths_hue():
    scene, fields, meshes = bake_doc(textured_ball([1.6, 0.5, 0.1]))
    lf, gt = render_both(scene, fields, meshes)
    both = (lf.object_id >= 0) & (gt.object_id >= 0)
    assert psnr_srgb8(gt.rgb, lf.rgb) > 28
    # The diffuse term is the light colour times the surface colour, per channel. A grey
    # diffuse term (formula (3) as printed drops the surface colour) changes the hue.
    sums_lf, sums_gt = lf.rgb[both].sum(0), gt.rgb[both].sum(0)
    hue_lf, hue_gt = sums_lf / sums_lf.sum(), sums_gt / sums_gt.sum()
    np.testing.assert_allclose(hue_lf, hue_gt, atol=0.005)


def occluder_doc(xs):
    return scene_doc({"floor": FLOOR, "block": tiny.box((0.5, 0.3, 0.5), uv=32, st=8, color=(0.6, 0.3, 0.3))},
                     {"floor": {"model": "floor", **tiny.FLOOR_POSE}, "block": {"model": "block", "translation": [0, 0.8, 0]}},
                     {"lamp": tiny.point_light([0.3, 3.0, 0.2])},
                     frames=[{"objects": {"block": {"translation": [x, 0.8, 0.0]}}} for x in xs])


def test_moving_occluder_moves_the_shadow_as_in_the_ground_truth():
    scene, fields, meshes = bake_doc(occluder_doc([-0.6, 0.0, 0.5]))
    cents = []
    for i in range(3):
        lf, gt = render_both(scene, fields, meshes, frame=i)
        a, b = gt.extra["cast_shadow"][0], lf.extra["cast_shadow"][0]
        assert a.sum() > 200
        iou = (a & b).sum() / (a | b).sum()
        assert iou > 0.9, (i, iou)
        cents.append((np.argwhere(a).mean(0), np.argwhere(b).mean(0)))
    for (ga, la), (gb, lb) in zip(cents, cents[1:]):
        np.testing.assert_allclose(lb - la, gb - ga, atol=0.5)  # the shadow moves as the truth's does


def rotated_mesh_doc(rotation):
    """A cube with per-vertex colours (so that colour travels with the mesh)."""
    return scene_doc({"cube": tiny.box((1.0, 1.0, 1.0), uv=24, st=8, color=(0.8, 0.8, 0.8))},
                     {"cube": {"model": "cube", "rotation": rotation}}, {"key": tiny.point_light([1.5, 2.5, 2.0])},
                     cam=tiny.camera([1.8, 1.5, 2.6], fov_deg=CAM_FOV_DEG, resolution=CAM_RES))


@pytest.mark.parametrize("rotation", [[90, 0, 0], [0, 90, 0], [0, 0, 90]])
def test_rotating_by_90_degrees_renders_like_rebaking_rotated(rotation):
    from lftools.fields.bake import bake_model
    from lftools.fields.container import Fields
    from lftools.scene.meshes import MeshData
    from lftools.scene.model import rotation_matrix, scene_from_dict

    doc = rotated_mesh_doc(rotation)
    scene = scene_from_dict(doc)
    model = scene.models["cube"]
    from lftools.scene.meshes import load_mesh

    rest = load_mesh(model)
    v = rest.vertices
    colors = np.clip(0.5 + 0.45 * np.stack([np.sign(v[:, 0]), np.sign(v[:, 1]) * 0.5, np.sign(v[:, 2]) * 0.8], 1), 0, 1)
    # Colour each face by its normal so the cube's orientation is visible in the ambient field.
    n = rest.normals
    colors = np.clip(0.5 + 0.4 * n * np.array([1.0, 0.6, -0.8]), 0, 1)
    rest = MeshData(rest.vertices, rest.triangles, rest.normals, colors)
    r = rotation_matrix(rotation)
    turned = MeshData(rest.vertices @ r.T, rest.triangles, rest.normals @ r.T, colors)
    posed = Fields({"cube": bake_model(model, rest)})
    rebaked = Fields({"cube": bake_model(model, turned)})
    fr = scene.frames[0]
    a = LightFieldRenderer(posed, scene.object_models, scene.ambient).render(fr)
    doc2 = copy.deepcopy(doc)
    doc2["objects"]["cube"]["rotation"] = [0, 0, 0]
    scene2 = scene_from_dict(doc2)
    b = LightFieldRenderer(rebaked, scene2.object_models, scene2.ambient).render(scene2.frames[0])
    assert (a.object_id >= 0).sum() > 1000
    assert (a.object_id != b.object_id).sum() <= 2
    assert psnr_srgb8(a.rgb, b.rgb) > 45


def test_a_light_switched_off_removes_exactly_its_term():
    doc = textured_ball([1.0, 1.0, 1.0])
    doc["lights"]["fill"] = tiny.spot_light([-2.0, 1.0, 2.0], [1, -0.5, -1], [0.2, 0.4, 1.5], inner_deg=10, outer_deg=25)
    doc["frames"] = [{}, {"lights": {"fill": {"on": False}}}, {"lights": {"fill": {"on": True}, "key": {"on": False}}},
                     {"lights": {"fill": {"on": False}, "key": {"on": False}}}]
    scene, fields, meshes = bake_doc(doc)
    r = LightFieldRenderer(fields, scene.object_models, scene.ambient)
    both, key_only, fill_only, dark = (r.render(f) for f in scene.frames)
    hit = both.object_id >= 0
    # The fill term measured twice, from frames that share no render: with the key on and off.
    fill_with_key = (both.rgb - key_only.rgb)[hit]
    fill_alone = (fill_only.rgb - dark.rgb)[hit]
    np.testing.assert_allclose(fill_with_key, fill_alone, atol=1e-5)
    assert fill_alone.max() > 0.05  # the fill light did contribute
    # With every light off only the ambient term is left: ambient ⊙ albedo, as the ground truth draws it.
    truth_dark = TruthRenderer(scene, meshes).render(scene.frames[3])
    assert np.array_equal(dark.object_id >= 0, key_only.object_id >= 0)
    assert psnr_srgb8(truth_dark.rgb, dark.rgb) > 30
    assert np.array_equal(both.object_id, key_only.object_id)


@pytest.mark.parametrize("interp", INTERPOLATORS)
def test_every_interpolator_renders_without_nan_and_close_to_truth(interp):
    scene, fields, meshes = bake_doc(occluder_doc([0.0]))
    lf, gt = render_both(scene, fields, meshes, interp=interp)
    assert np.isfinite(lf.rgb).all()
    assert psnr_srgb8(gt.rgb, lf.rgb) > {"nearest": 22, "bilinear-uv": 24}.get(interp, 28)


@pytest.mark.parametrize("interp", INTERPOLATORS)
def test_numba_engine_matches_the_numpy_reference(interp):
    """The fast path (lftools.render.numba_engine) renders what the numpy reference renders."""
    from lftools.render.numba_engine import FastRenderer

    doc = occluder_doc([-0.3, 0.4])
    doc["lights"]["spot"] = tiny.spot_light([-1.0, 2.0, 1.0], [0.4, -1, -0.3], [0.3, 0.5, 1.4], inner_deg=15, outer_deg=30,
                                            falloff="inverse-square")
    doc["models"]["ball"] = textured_ball([1, 1, 1])["models"]["ball"]
    doc["objects"]["ball"] = {"model": "ball", "translation": [0.8, 0.9, -0.5], "rotation": [20, 30, 40]}
    scene, fields, _ = bake_doc(doc)
    for fr in scene.frames:
        a = LightFieldRenderer(fields, scene.object_models, scene.ambient, RenderOptions(interp=interp)).render(fr)
        b = FastRenderer(fields, scene.object_models, scene.ambient, RenderOptions(interp=interp)).render(fr)
        assert np.array_equal(a.object_id, b.object_id)
        assert np.array_equal(a.shadow, b.shadow) and np.array_equal(a.extra["cast_shadow"], b.extra["cast_shadow"])
        diff = np.abs(a.rgb - b.rgb).max(axis=-1)
        if interp == "depth-corrected":
            # The secant iteration near a silhouette amplifies last-bit differences between
            # numpy's vector norms and numba's scalar sqrt: allow a handful of pixels to
            # differ by up to 1% (measured: 1 pixel in 12288 by 5.6e-4).
            assert (diff > 1e-4).sum() <= 5 and diff.max() < 1e-2
        else:
            assert diff.max() < 1e-4
        assert (a.object_id >= 0).sum() > 1000 and a.shadow.any()
