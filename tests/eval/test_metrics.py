"""Metrics against analytic values."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lftools.render.frames import to_srgb8
from lftools.eval.metrics import PSNR_CAP_DB, coverage_diff, mask_iou, psnr_srgb8


def test_psnr_analytic():
    a = np.full((4, 5, 3), 0.5)  # sRGB 188
    b = a.copy()
    b[0, 0, 0] = 0.6  # sRGB 203: one value of 60 off by 15 → MSE = 225 / 60
    assert to_srgb8(0.6) == 203
    assert psnr_srgb8(a, b) == pytest.approx(10 * math.log10(255 ** 2 / (225 / 60)))
    assert psnr_srgb8(a, b) == psnr_srgb8(b, a)
    # Black vs white everywhere: MSE = 255², PSNR 0 dB.
    assert psnr_srgb8(np.zeros((2, 2, 3)), np.ones((2, 2, 3))) == pytest.approx(0.0)


def test_psnr_identical_is_finite_cap():
    a = np.random.default_rng(1).random((6, 6, 3))  # values depend on the seed; the answer does not
    assert psnr_srgb8(a, a) == PSNR_CAP_DB
    json.dumps({"psnr": psnr_srgb8(a, a)}, allow_nan=False)  # JSON-safe
    # Differences that do not cross an 8-bit step vanish in the encoding (0.5 → 187.52 → 188).
    half = np.full((3, 3, 3), 0.5)
    assert psnr_srgb8(half, half + 1e-6) == PSNR_CAP_DB


def test_psnr_mask():
    a, b = np.zeros((2, 2, 3)), np.zeros((2, 2, 3))
    b[0, 0] = 1.0
    m = np.array([[False, True], [True, True]])
    assert psnr_srgb8(a, b, mask=m) == PSNR_CAP_DB
    assert psnr_srgb8(a, b, mask=~m) == pytest.approx(0.0)
    assert psnr_srgb8(a, b, mask=np.zeros((2, 2), bool)) == PSNR_CAP_DB


def test_mask_iou():
    a = np.zeros((4, 4), bool); a[:2] = True  # 8 px
    b = np.zeros((4, 4), bool); b[1:3] = True  # 8 px, 4 shared
    assert mask_iou(a, b) == pytest.approx(4 / 12)
    assert mask_iou(a, a) == 1.0 and mask_iou(a, ~a) == 0.0
    assert mask_iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 1.0
    with pytest.raises(ValueError):
        mask_iou(a, b[:3])


def test_coverage_diff():
    a = np.array([[-1, 0, 1], [2, 2, -1]], np.int16)
    b = np.array([[-1, 1, 1], [-1, 2, 0]], np.int16)  # object change, hit→miss, miss→hit
    assert coverage_diff(a, b) == 3 and coverage_diff(a, a) == 0
    assert isinstance(coverage_diff(a, b), int)


def test_psnr_from_mse_analytic_and_capped():
    from lftools.eval.metrics import psnr_from_mse

    assert psnr_from_mse(255.0 ** 2) == pytest.approx(0.0)
    assert psnr_from_mse(225 / 60) == pytest.approx(10 * math.log10(255 ** 2 / (225 / 60)))
    assert psnr_from_mse(1.0, peak=10.0) == pytest.approx(20.0)
    assert psnr_from_mse(0.0) == PSNR_CAP_DB
    # an error small enough for 110 dB is reported as the cap, never above it
    assert psnr_from_mse(255.0 ** 2 * 1e-11) == PSNR_CAP_DB


def test_squared_error_srgb8_is_per_pixel_sum_over_channels():
    from lftools.eval.metrics import squared_error_srgb8

    a = np.zeros((2, 3, 3))
    b = a.copy()
    b[0, 1] = [1.0, 0.0, 0.5]  # 255 and 188 levels off
    se = squared_error_srgb8(a, b)
    assert se.shape == (2, 3) and se.dtype == np.float64
    assert se[0, 1] == 255 ** 2 + 188 ** 2 and se.sum() == se[0, 1]
    with pytest.raises(ValueError):
        squared_error_srgb8(a, b[:1])


def test_error_split_divides_the_frame_and_its_squared_error():
    from lftools.eval.metrics import error_parts, error_share, error_split, squared_error_srgb8

    rng = np.random.default_rng(0)
    a, b = rng.random((6, 8, 3)), rng.random((6, 8, 3))
    oa, ob = rng.integers(-1, 2, (6, 8)), rng.integers(-1, 2, (6, 8))
    sa, sb = rng.random((2, 6, 8)) < 0.5, rng.random((2, 6, 8)) < 0.5
    se = squared_error_srgb8(a, b)
    parts = error_parts(oa, ob, sa, sb)
    assert sum(m.astype(int) for m in parts.values()).tolist() == np.ones((6, 8), int).tolist()  # a partition
    np.testing.assert_array_equal(parts["silhouette"], oa != ob)
    np.testing.assert_array_equal(parts["shadow"], (oa == ob) & (sa != sb).any(axis=0))
    split = error_split(se, parts)
    assert sum(v[0] for v in split.values()) == se.sum() and sum(v[1] for v in split.values()) == se.size
    share = error_share(split)
    assert abs(sum(v["se"] for v in share.values()) - 1) < 1e-12
    assert share["silhouette"]["px"] == (oa != ob).mean()
    within = rng.random((6, 8)) < 0.5
    assert error_split(se, parts, within)["rest"] == [float(se[parts["rest"] & within].sum()), int((parts["rest"] & within).sum())]
    assert error_share({"rest": [0.0, 0]}) == {"rest": {"se": 0.0, "px": 0.0}}
