"""The frame comparison (lftools.eval.compare) against hand-counted masks and analytic PSNRs,
and against the plain metrics on a rendered tiny scene. No random numbers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lftools.eval.compare import compare_frame, edge_band, pool_frames
from lftools.eval.metrics import PSNR_CAP_DB, psnr_srgb8
from lftools.render.result import RenderResult
from lftools.scene.model import Camera, Frame, Light, ObjectState


def frame(lights=("lamp",), off=(), objects=(("a", "ball"), ("b", "ball"), ("c", "box")), index=0):
    cam = Camera(np.zeros(3), np.array([0.0, 0.0, -1.0]))
    return Frame(index, tuple(ObjectState(n, m, None) for n, m in objects),
                 tuple(Light(n, on=n not in off) for n in lights), cam)


def result(ids, shadow, rgb=None, cast=None):
    ids = np.asarray(ids, np.int16)
    rgb = np.zeros(ids.shape + (3,), np.float32) if rgb is None else rgb
    return RenderResult(rgb, ids, np.asarray(shadow, bool), extra={} if cast is None else {"cast_shadow": np.asarray(cast, bool)})


def square(shape, r0, r1, c0, c1):
    m = np.zeros(shape, bool)
    m[r0:r1, c0:c1] = True
    return m


def test_edge_band_of_a_square():
    """A 6×6 square, band half width 1 (4-connected): dilation grows it to 8×8 less the 4
    corners, erosion leaves the inner 4×4: 64 - 4 - 16 = 44 pixels."""
    sq = square((12, 12), 2, 8, 2, 8)
    band = edge_band(sq, 1)
    assert band.sum() == 44
    assert not band[3:7, 3:7].any() and band[2, 2:8].all() and band[1, 2:8].all() and not band[1, 1]
    assert not edge_band(sq, 0).any()  # no band, not scipy's "iterate until nothing changes"


def test_a_one_pixel_shadow_shift_fails_the_strict_iou_only():
    shape = (12, 12)
    ids = np.zeros(shape)
    truth = result(ids, [square(shape, 2, 8, 2, 8)])
    lf = result(ids, [square(shape, 2, 8, 3, 9)])  # the same shadow one pixel to the right
    s, = compare_frame(truth, lf, frame(objects=(("a", "ball"),))).shadows
    assert (s.inter, s.union, s.truth_px, s.lf_px) == (30, 42, 36, 36)
    assert s.iou == 30 / 42
    # Outside the 1-px band of the truth's edge only its inner 4×4 is left, in both masks.
    assert (s.inter_band, s.union_band) == (16, 16) and s.iou_band == 1.0


def test_acne_and_detached_count_on_pixels_of_the_same_object():
    ids = np.zeros((4, 10))
    lf_ids = ids.copy()
    lf_ids[3, :] = 1  # the last row shows another object in the light field: left out of the same-object figures
    gt_sh = np.zeros((1, 4, 10), bool)
    gt_sh[0, :, :5] = True  # 20 shadow pixels (15 on the same object), 20 lit (15)
    lf_sh = gt_sh.copy()
    lf_sh[0, 0, :5] = False  # 5 detached
    lf_sh[0, 1, 5:7] = True  # 2 acne
    c = compare_frame(result(ids, gt_sh), result(lf_ids, lf_sh))
    s = c.shadows[0]
    assert s.name == "0" and s.on  # without a frame: named by index, counted as on
    assert (s.same_shadow_px, s.same_lit_px, s.detached_px, s.acne_px) == (15, 15, 5, 2)
    assert s.detached == 5 / 15 and s.acne == 2 / 15
    assert s.iou_same_object == 10 / 17 and s.iou == 15 / 22
    assert c.coverage_diff_px == 10 and c.hit_diff_px == 0 and c.coverage_error == 10 / 40
    assert c.model_se == {} and c.frame is None


def test_coverage_psnr_and_per_model_error():
    """Three objects, two of model 'ball'. The light field is white (255 levels off in every
    channel) on k of a model's n truth pixels, so that model's PSNR is 10 log10(n / k)."""
    shape = (6, 8)
    ids = np.full(shape, -1)
    ids[0:2, :] = 0  # object a (ball): 16 px
    ids[2:3, :] = 1  # object b (ball): 8 px
    ids[3:5, :4] = 2  # object c (box): 8 px
    lf_ids = ids.copy()
    lf_ids[2, :2] = 0  # b → a: object changes, still a hit
    lf_ids[5, :3] = 2  # background → c: miss → hit
    truth_rgb = np.zeros(shape + (3,), np.float32)
    lf_rgb = truth_rgb.copy()
    lf_rgb[0, :3] = 1.0  # 3 px of a
    lf_rgb[2, 0] = 1.0  # 1 px of b
    lf_rgb[5, 0] = 1.0  # 1 background px
    fr = frame()
    c = compare_frame(result(ids, np.zeros((1,) + shape), truth_rgb), result(lf_ids, np.zeros((1,) + shape), lf_rgb), fr)
    assert c.coverage_diff_px == 5 and c.hit_diff_px == 3
    assert c.truth_hit_px == 32 and c.either_hit_px == 35
    assert c.psnr_db == pytest.approx(10 * math.log10(48 / 5))
    assert c.psnr_objects_db == pytest.approx(10 * math.log10(35 / 5))
    assert c.model_px == {"ball": 24, "box": 8}
    assert c.model_se == {"ball": 4 * 3 * 255 ** 2, "box": 0.0}
    assert c.model_psnr_db["ball"] == pytest.approx(10 * math.log10(24 / 4)) and c.model_psnr_db["box"] == PSNR_CAP_DB
    assert c.psnr_db == psnr_srgb8(truth_rgb, lf_rgb)


def test_pooling_sums_counts_and_errors_over_frames():
    shape = (12, 12)
    ids = np.full(shape, -1)
    ids[:6] = 0
    black = np.zeros(shape + (3,), np.float32)
    white_row = black.copy()
    white_row[0, :4] = 1.0  # 4 of the ball's 72 px, 4 of 144 in the frame
    sq = square(shape, 2, 8, 2, 8)
    lamp_t = [sq, sq]
    f0 = compare_frame(result(ids, lamp_t), result(ids, [square(shape, 2, 8, 3, 9), sq]), frame(("lamp", "spot"), off=("spot",)))
    f1 = compare_frame(result(ids, lamp_t, cast=lamp_t), result(ids, [sq, sq], white_row, cast=[sq, sq[::-1]]),
                       frame(("lamp", "spot"), objects=(("a", "ball"),), index=1))
    p = pool_frames([f0, f1])
    assert p.frames == 2 and p.psnr_frames == [PSNR_CAP_DB, pytest.approx(10 * math.log10(144 / 4))]
    assert p.min_psnr_db == p.psnr_frames[1] and p.mean_psnr_db == pytest.approx((PSNR_CAP_DB + p.psnr_frames[1]) / 2)
    # Pooled IoU = summed intersections over summed unions (30 + 36) / (42 + 36), not a mean of ratios.
    assert p.shadow_iou == {"lamp": 66 / 78, "spot": 1.0}  # the spot is off in frame 0: only frame 1 counts
    assert p.min_shadow_iou == 66 / 78 and p.min_shadow_iou_per_frame == 30 / 42
    assert p.shadow_iou_band == {"lamp": 1.0, "spot": 1.0}
    # Cast shadows only where both renders carry them (frame 1): the spot's flipped square
    # rows 4..9 against rows 2..7 share 4 of 8 rows.
    assert p.cast_shadow_iou == {"lamp": 1.0, "spot": 24 / 48}
    assert f0.cast_shadows == () and [s.on for s in f0.shadows] == [True, False]
    assert p.model_psnr_db == {"ball": pytest.approx(10 * math.log10(2 * 72 / 4))}
    assert p.coverage_diff_px_mean == 0.0 and p.truth_ms_median == 0.0


def test_pooling_nothing():
    p = pool_frames([])
    assert p.frames == 0 and p.mean_psnr_db is None and p.shadow_iou == {} and p.min_shadow_iou == 1.0


def test_rendered_tiny_scene_agrees_with_the_plain_metrics():
    """On a real render the comparison's PSNRs equal psnr_srgb8 over the same pixels,
    computed from the images directly, and its counts equal the masks'."""
    from lftools.eval.metrics import coverage_diff, mask_iou
    from lftools.render.reference import LightFieldRenderer
    from lftools.render.truth import TruthRenderer
    from lftools.scene import tiny

    doc = tiny.scene_doc({"floor": tiny.floor(uv=32), "ball": tiny.ball(0.3, uv=16, st=4)},
                         {"floor": {"model": "floor", **tiny.FLOOR_POSE}, "l": {"model": "ball", "translation": [-0.4, 0.3, 0]},
                          "r": {"model": "ball", "translation": [0.4, 0.3, 0]}},
                         {"key": tiny.point_light([0.5, 2.0, 1.0])}, tiny.camera([0.0, 2.0, 2.5], resolution=(48, 36)))
    scene, fields, meshes = tiny.bake_doc(doc)
    fr = scene.frames[0]
    gt = TruthRenderer(scene, meshes).render(fr)
    lf = LightFieldRenderer(fields, scene.object_models, scene.ambient).render(fr)
    c = compare_frame(gt, lf, fr)
    assert c.psnr_db == psnr_srgb8(gt.rgb, lf.rgb) < PSNR_CAP_DB
    assert c.psnr_objects_db == psnr_srgb8(gt.rgb, lf.rgb, mask=(gt.object_id >= 0) | (lf.object_id >= 0))
    balls = np.isin(gt.object_id, [1, 2])
    assert c.model_px == {"floor": int((gt.object_id == 0).sum()), "ball": int(balls.sum())}
    assert c.model_psnr_db["ball"] == pytest.approx(psnr_srgb8(gt.rgb, lf.rgb, mask=balls), abs=1e-12)
    assert c.coverage_diff_px == coverage_diff(gt.object_id, lf.object_id)
    s = c.shadows[0]
    assert s.name == "key" and s.truth_px > 50 and s.iou == mask_iou(gt.shadow[0], lf.shadow[0])
