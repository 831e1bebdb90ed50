"""EXR data layers (formats/frames.md, version 2) and animations (lftools.render.frames).

Z is checked against the analytic depth of a sphere along every pixel ray, for the ground
truth and both light field engines; id and the shadow masks against the RenderResult they
come from; every file is read back with OpenEXR itself, not only with our reader. The
frozen frames of versions 1 and 2 in tests/data must keep opening. Deterministic (the tiny
scene has no random numbers; the pixel test data is seeded).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lftools.render.frames import (frame_attrs, frame_layers, read_exr, read_exr_layers, write_animation, write_exr)
from lftools.scene import tiny

DATA = Path(__file__).resolve().parents[1] / "data"
RADIUS = 0.5


@pytest.fixture(scope="module")
def ball_scene():
    """A striped ball of radius 0.5 m at the origin, a lamp and a spot light (off), 64x48."""
    d = tiny.scene_doc({"ball": tiny.ball(RADIUS, uv=32, st=8)}, {"ball": {"model": "ball"}},
                       {"lamp": tiny.point_light([1.5, 2.0, 2.0]),
                        "spot": {**tiny.spot_light([0, 3, 0], [0, -1, 0]), "on": False}},
                       tiny.camera([0.0, 0.4, 2.5]))
    return tiny.bake_doc(d)


def sphere_depth(frame):
    """(H, W) distance along each pixel's unit ray to the sphere at the origin (inf: miss),
    and the cosine between the ray and the surface normal there."""
    o, d = frame.camera.rays()
    b = -(o * d).sum(-1)
    disc = b * b - ((o * o).sum(-1) - RADIUS ** 2)
    t = np.where(disc > 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
    n = (o + np.where(np.isfinite(t), t, 0)[..., None] * d) / RADIUS
    return t, -(n * d).sum(-1)


def renders(baked):
    from lftools.render.reference import make_renderer
    from lftools.render.truth import TruthRenderer

    scene, fields, meshes = baked
    fr = scene.frames[0]
    out = {"truth": TruthRenderer(scene, meshes).render(fr)}
    for engine in ("numpy", "numba"):
        out[engine] = make_renderer(fields, scene.object_models, scene.ambient, engine=engine).render(fr)
    return fr, out


def test_layers_of_every_renderer(ball_scene):
    fr, res = renders(ball_scene)
    t, cos = sphere_depth(fr)
    step = ball_scene[1].models["ball"].slabs["+z"].depth_scale  # metres per depth code
    for name, r in res.items():
        layers = frame_layers(r, fr)
        assert list(layers) == ["Z", "id", "shadow.lamp", "shadow.spot"], name
        z, ids = layers["Z"], layers["id"]
        assert z.dtype == np.float32 and ids.dtype == np.uint32 and layers["shadow.lamp"].dtype == np.float16
        np.testing.assert_array_equal(ids, (r.object_id + 1).astype(np.uint32))
        assert np.all(np.isinf(z[r.object_id < 0])) and np.all(np.isfinite(z[r.object_id >= 0]))
        np.testing.assert_array_equal(layers["shadow.lamp"], r.shadow[0].astype(np.float16))
        assert not layers["shadow.spot"].any()  # the spot light is off
        assert 0 < layers["shadow.lamp"].sum() < (r.object_id >= 0).sum()  # the ball's far side is dark
        facing = np.isfinite(t) & (cos > 0.5) & (r.object_id >= 0)  # away from the silhouette
        assert facing.sum() > 300
        err = np.abs(z[facing] - t[facing])
        if name == "truth":
            # The mesh is a tessellated sphere (open3d resolution 48): its facets lie within
            # 0.3 mm of the sphere; measured here at most 0.9 mm along the rays.
            assert err.max() < 2e-3, err.max()
        else:
            # 8-bit depth interpolated over uv and st: measured at most 2.3 steps (14 mm).
            assert err.max() < 3 * step, (name, err.max(), step)
            assert np.median(err) < step
    # The engines agree to float rounding (their arithmetic differs in order).
    np.testing.assert_allclose(frame_layers(res["numba"], fr)["Z"], frame_layers(res["numpy"], fr)["Z"], rtol=1e-6)


def test_layers_read_back_with_openexr(ball_scene, tmp_path):
    import OpenEXR

    fr, res = renders(ball_scene)
    r = res["truth"]
    layers = frame_layers(r, fr)
    write_exr(tmp_path / "f.exr", r.rgb, frame_attrs(fr, seconds=r.seconds, renderer="truth"), half=True, layers=layers)
    f = OpenEXR.File(str(tmp_path / "f.exr"), separate_channels=True)
    ch = f.channels()
    assert sorted(ch) == ["B", "G", "R", "Z", "id", "shadow.lamp", "shadow.spot"]
    assert {k: c.pixels.dtype for k, c in ch.items()} == {"R": np.float16, "G": np.float16, "B": np.float16, "Z": np.float32,
                                                          "id": np.uint32, "shadow.lamp": np.float16, "shadow.spot": np.float16}
    for k, a in layers.items():
        np.testing.assert_array_equal(ch[k].pixels, a)
    assert f.header()["lftools_version"] == 2 and f.header()["object_names"] == "ball"
    back = read_exr_layers(tmp_path / "f.exr")
    assert list(back) == sorted(layers) and all(np.array_equal(back[k], layers[k]) for k in layers)
    rgb, attrs = read_exr(tmp_path / "f.exr")
    np.testing.assert_array_equal(rgb, r.rgb.astype(np.float16).astype(np.float32))


def test_layer_errors(tmp_path):
    rgb = np.zeros((2, 3, 3), np.float32)
    for layers, msg in [({"R": np.zeros((2, 3), np.float32)}, "not allowed"), ({"Z": np.zeros((3, 2), np.float32)}, "shape"),
                        ({"Z": np.zeros((2, 3), np.float64)}, "dtype float64")]:
        with pytest.raises(ValueError, match=msg):
            write_exr(tmp_path / "x.exr", rgb, layers=layers)
    assert not (tmp_path / "x.exr").exists()


def test_frozen_frames_of_both_versions_open():
    # frame_v1.exr: RGB only (version 1). frame_v2.exr: written by write_exr from
    # arange(24).reshape(2, 4, 3) / 8 with layers Z = arange(8).reshape(2, 4) / 4 (inf at
    # [0, 0]), id = [[0, 1, 1, 2], [2, 2, 1, 0]] and shadow.lamp = id == 2 (formats/frames.md, version 2).
    assert read_exr_layers(DATA / "frame_v1.exr") == {}
    rgb, attrs = read_exr(DATA / "frame_v2.exr")
    np.testing.assert_array_equal(rgb, np.arange(24, dtype=np.float32).reshape(2, 4, 3) / 8)
    assert attrs["lftools_version"] == 2 and attrs["object_names"] == "ball,floor"
    layers = read_exr_layers(DATA / "frame_v2.exr")
    z = np.arange(8, dtype=np.float32).reshape(2, 4) / 4
    z[0, 0] = np.inf
    ids = np.array([[0, 1, 1, 2], [2, 2, 1, 0]], np.uint32)
    np.testing.assert_array_equal(layers["Z"], z)
    np.testing.assert_array_equal(layers["id"], ids)
    np.testing.assert_array_equal(layers["shadow.lamp"], (ids == 2).astype(np.float16))


def test_animation_round_trip(tmp_path):
    from PIL import Image

    from lftools.errors import ConfigError

    rng = np.random.default_rng(5)  # the frames depend on this seed only
    base = rng.random((1, 1, 3)) * 0.5
    frames = [np.clip(base + 0.4 * np.linspace(0, 1, 40)[None, :, None] * (k / 3), 0, 1).repeat(30, 0).astype(np.float32)
              for k in range(4)]
    write_animation(tmp_path / "a.webp", frames, fps=8)
    with Image.open(tmp_path / "a.webp") as im:
        assert im.format == "WEBP" and im.is_animated and im.n_frames == 4 and im.size == (40, 30)
        assert im.info["loop"] == 0
        from lftools.render.frames import to_srgb8

        for k in range(4):
            im.seek(k)
            im.load()
            assert im.info["duration"] == 125  # 1000 / 8 fps, ms
            got = np.asarray(im.convert("RGB"))
            mse = np.mean((got.astype(float) - to_srgb8(frames[k]).astype(float)) ** 2)
            assert mse < 10 ** (-35 / 10) * 255 ** 2  # lossy, but above 35 dB on smooth ramps
    write_animation(tmp_path / "small.webp", frames, fps=8, width=20)
    with Image.open(tmp_path / "small.webp") as im:
        assert im.size == (20, 15) and im.n_frames == 4
    for kw in ({"fps": 0}, {"fps": 8, "width": 0}):
        with pytest.raises(ConfigError):
            write_animation(tmp_path / "bad.webp", frames, **kw)
    assert not (tmp_path / "bad.webp").exists()
