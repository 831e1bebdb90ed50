"""EXR and PNG round trips, the sRGB transfer function, contact sheets."""
from __future__ import annotations

import numpy as np
import pytest

from lftools.render.frames import (contact_sheet, frame_attrs, read_exr, read_png, to_srgb8, write_exr, write_png,
                             write_png_u8)
from lftools.scene.model import Camera, Frame


def _frame():
    cam = Camera(position=np.array([0.1, 1.7, 4.25]), target=np.array([0.0, 0.9, 0.0]), fov_deg=42.5, resolution=(8, 6))
    return Frame(7, (), (), cam)


def test_exr_round_trip_pixels_and_attrs(tmp_path):
    rng = np.random.default_rng(3)  # the pixel values depend on this seed only
    rgb = (rng.random((6, 8, 3)) * 4).astype(np.float32)  # HDR values above 1 survive
    attrs = frame_attrs(_frame(), seconds=0.125, renderer="truth", scene_name="room")
    path = tmp_path / "frame_0007.exr"
    write_exr(path, rgb, attrs)
    back, got = read_exr(path)
    np.testing.assert_array_equal(back, rgb)
    assert back.dtype == np.float32 and back.shape == (6, 8, 3)
    assert got["frame"] == 7 and got["renderer"] == "truth" and got["scene"] == "room"
    np.testing.assert_array_equal(got["camera_position"], [0.1, 1.7, 4.25])  # V3d: 64-bit, exact
    np.testing.assert_array_equal(got["camera_up"], [0.0, 1.0, 0.0])
    assert got["camera_fov_deg"] == pytest.approx(42.5) and got["render_seconds"] == pytest.approx(0.125, rel=1e-7)
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*"))


def test_exr_half_and_errors(tmp_path):
    rgb = np.array([[[0.5, 1.0, 2.0]]], np.float32)
    write_exr(tmp_path / "h.exr", rgb, {}, half=True)
    back, attrs = read_exr(tmp_path / "h.exr")
    np.testing.assert_array_equal(back, rgb)
    assert attrs == {"lftools_format": "lftools-frame", "lftools_version": 2}
    with pytest.raises(ValueError, match="32 bits"):
        write_exr(tmp_path / "x.exr", rgb, {"big": 2 ** 40})
    with pytest.raises(ValueError, match="reserved"):
        write_exr(tmp_path / "x.exr", rgb, {"channels": 1})
    with pytest.raises(ValueError, match="H, W, 3"):
        write_exr(tmp_path / "x.exr", rgb[..., :2], {})
    assert not (tmp_path / "x.exr").exists()
    with pytest.raises(FileNotFoundError):
        read_exr(tmp_path / "missing.exr")


def test_srgb_known_values():
    # IEC 61966-2-1: 0.5 linear → 1.055·0.5^(1/2.4) - 0.055 = 0.7354 → 187.5 → 188;
    # 0.0031308 is the knee: 12.92 · 0.0031308 · 255 = 10.3 → 10.
    x = np.array([0.0, 1.0, 0.5, 0.0031308, -1.0, 7.0, np.nan])
    np.testing.assert_array_equal(to_srgb8(x), [0, 255, 188, 10, 0, 255, 0])
    assert to_srgb8(x).dtype == np.uint8
    ramp = to_srgb8(np.linspace(0, 1, 1001))
    assert np.all(np.diff(ramp.astype(int)) >= 0)


def test_png_round_trip(tmp_path):
    rng = np.random.default_rng(5)  # pixel values depend on this seed only
    rgb = rng.random((5, 7, 3))
    write_png(tmp_path / "a.png", rgb)
    np.testing.assert_array_equal(read_png(tmp_path / "a.png"), to_srgb8(rgb))
    u8 = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    write_png(tmp_path / "b.png", u8)  # uint8 is already sRGB: written unchanged
    np.testing.assert_array_equal(read_png(tmp_path / "b.png"), u8)
    write_png_u8(tmp_path / "c.png", u8)
    np.testing.assert_array_equal(read_png(tmp_path / "c.png"), u8)
    with pytest.raises(ValueError, match="uint8"):
        write_png_u8(tmp_path / "d.png", rgb)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png", "c.png"]


def test_contact_sheet_layout():
    truth = np.full((10, 12, 3), 0.5)
    lf = truth.copy()
    lf[2, 3] = 0.6  # sRGB 188 → 203: 15 levels, ×4 = 60
    sheet = contact_sheet(truth, lf, amplify=4, labels=False)
    assert sheet.dtype == np.uint8 and sheet.shape == (10, 3 * 12 + 8, 3)
    np.testing.assert_array_equal(sheet[:, :12], to_srgb8(truth))
    np.testing.assert_array_equal(sheet[:, 16:28], to_srgb8(lf))
    diff = sheet[:, 32:44]
    assert diff[2, 3].tolist() == [60, 60, 60] and diff.sum() == 180
    labelled = contact_sheet(truth, lf)
    assert labelled.shape[0] > 10 and labelled.shape[1] == sheet.shape[1]
    np.testing.assert_array_equal(labelled[-10:], sheet)


def test_frozen_v1_frame_opens():
    from pathlib import Path

    rgb, attrs = read_exr(Path(__file__).resolve().parents[1] / "data" / "frame_v1.exr")
    # Written by write_exr from arange(36).reshape(3, 4, 3) / 8 (formats/frames.md, version 1).
    np.testing.assert_array_equal(rgb, np.arange(36, dtype=np.float32).reshape(3, 4, 3) / 8)
    assert attrs["lftools_format"] == "lftools-frame" and attrs["lftools_version"] == 1
    assert attrs["frame"] == 7 and attrs["renderer"] == "truth" and attrs["scene"] == "golden"
    np.testing.assert_array_equal(attrs["camera_position"], [0.0, 1.5, 4.0])


def test_foreign_or_newer_frames_are_refused(tmp_path):
    import OpenEXR

    rgb = np.zeros((2, 2, 3), np.float32)
    for fmt, ver, msg in [("other-format", 1, "not an lftools frame"), ("lftools-frame", 99, "version 99")]:
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                      "lftools_format": fmt, "lftools_version": ver}, {"RGB": rgb}).write(str(tmp_path / "x.exr"))
        with pytest.raises(ValueError, match=msg):
            read_exr(tmp_path / "x.exr")
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"RGB": rgb}).write(str(tmp_path / "plain.exr"))
    assert read_exr(tmp_path / "plain.exr")[1] == {}
