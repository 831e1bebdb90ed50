"""What `lftools render` and `lftools truth` write beyond RGB, end to end on a tiny scene whose
models are mesh files: the EXR data layers (read back with OpenEXR), `--half`, animated
WebP (`--animation`), and rendering from light fields after the mesh files are deleted.

Deterministic: the meshes are open3d's procedural sphere and a grid plane, written here.
"""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from lftools.cli import main

SCENE = """
format = "lftools-scene"
version = 1
name = "meshes-on-disk"
ambient = [0.2, 0.2, 0.2]

[models.ball]
mesh = "meshes/ball.ply"
color = [0.9, 0.6, 0.3]
bake = { uv = [16, 16], st = [4, 4] }

[models.ground]
mesh = "meshes/ground.ply"
bake = { slabs = ["+z"], uv = [32, 32], st = [1, 1], diffuse = "normal" }

[objects.ball]
model = "ball"
translation = [0.0, 0.5, 0.0]

[objects.floor]
model = "ground"
rotation = [-90.0, 0.0, 0.0]

[lights.lamp]
type = "point"
position = [1.0, 2.5, 1.0]
color = [1.0, 1.0, 1.0]

[lights.spot]
type = "spot"
position = [-1.0, 2.0, 0.5]
direction = [0.4, -1.0, -0.2]
color = [0.8, 0.8, 1.0]

[camera]
position = [0.0, 1.5, 3.5]
target = [0.0, 0.4, 0.0]
resolution = [40, 30]

[[frames]]

[[frames]]
objects.ball = { translation = [0.4, 0.5, 0.0] }

[[frames]]
objects.ball = { translation = [-0.3, 0.5, 0.3] }
lights.spot = { on = false }
"""
CHANNELS = ["B", "G", "R", "Z", "id", "shadow.lamp", "shadow.spot"]


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """scene.toml with its meshes/*.ply and fields.h5 baked from them by `lftools bake`."""
    import open3d as o3d

    from lftools.scene.meshes import procedural_mesh

    d = tmp_path_factory.mktemp("meshes")
    (d / "meshes").mkdir()
    o3d.io.write_triangle_mesh(str(d / "meshes" / "ball.ply"), procedural_mesh({"kind": "sphere", "radius": 0.5, "resolution": 16}))
    o3d.io.write_triangle_mesh(str(d / "meshes" / "ground.ply"), procedural_mesh({"kind": "plane", "size": [4.0, 4.0], "resolution": 2}))
    (d / "scene.toml").write_text(SCENE)
    assert main(["bake", str(d / "scene.toml"), "-o", str(d / "fields.h5")]) == 0
    return d


def channels(path):
    import OpenEXR

    f = OpenEXR.File(str(path), separate_channels=True)
    return {k: c.pixels for k, c in f.channels().items()}, f.header()


def test_both_stages_write_the_data_layers(baked, tmp_path, capsys):
    assert main(["truth", str(baked / "scene.toml"), "-o", str(tmp_path / "truth")]) == 0
    assert main(["render", str(baked / "fields.h5"), str(baked / "scene.toml"), "-o", str(tmp_path / "lf"),
                 "--engine", "numpy"]) == 0
    capsys.readouterr()
    for i in range(3):
        t, th = channels(tmp_path / "truth" / f"frame_{i:04d}.exr")
        l, lh = channels(tmp_path / "lf" / f"frame_{i:04d}.exr")
        assert sorted(t) == sorted(l) == CHANNELS
        assert th["lftools_version"] == lh["lftools_version"] == 2 and th["object_names"] == lh["object_names"] == "ball,floor"
        assert t["R"].dtype == np.float32 and t["Z"].dtype == np.float32 and t["id"].dtype == np.uint32
        # Both renderers see the same objects almost everywhere, at the same depth.
        same = (t["id"] == l["id"]) & (t["id"] > 0)
        assert same.mean() > 0.9 * (t["id"] > 0).mean()
        assert np.median(np.abs(t["Z"][same] - l["Z"][same])) < 0.01  # metres
        assert np.all(np.isinf(t["Z"][t["id"] == 0])) and np.all(np.isinf(l["Z"][l["id"] == 0]))
        assert {int(x) for x in np.unique(t["id"])} == {0, 1, 2}
        for light in ("lamp", "spot"):
            a, b = t[f"shadow.{light}"] > 0, l[f"shadow.{light}"] > 0
            if i == 2 and light == "spot":
                assert not a.any() and not b.any()  # switched off
            else:
                assert a.sum() > 5 and (a & b).sum() / (a | b).sum() > 0.5
    # The RGB of the file is what the PNG shows.
    from lftools.render.frames import read_exr, read_png, to_srgb8

    rgb, _ = read_exr(tmp_path / "lf" / "frame_0001.exr")
    np.testing.assert_array_equal(read_png(tmp_path / "lf" / "frame_0001.png"), to_srgb8(rgb))


def test_render_half(baked, tmp_path, capsys):
    full, half = tmp_path / "full", tmp_path / "half"
    for out, extra in ((full, []), (half, ["--half"])):
        assert main(["render", str(baked / "fields.h5"), str(baked / "scene.toml"), "-o", str(out), "--frames", "1",
                     "--engine", "numpy", *extra]) == 0
    f, _ = channels(full / "frame_0001.exr")
    h, _ = channels(half / "frame_0001.exr")
    assert h["R"].dtype == np.float16 and h["Z"].dtype == np.float32 and h["id"].dtype == np.uint32
    for c in "RGB":
        np.testing.assert_array_equal(h[c], f[c].astype(np.float16))
    np.testing.assert_array_equal(h["Z"], f["Z"])
    assert json.loads((half / "render.config.json").read_text())["config"]["half"] is True
    capsys.readouterr()


def test_animations_of_both_stages(baked, tmp_path, capsys):
    from PIL import Image

    from lftools.render.frames import ANIMATION_FPS, read_png

    assert main(["render", str(baked / "fields.h5"), str(baked / "scene.toml"), "-o", str(tmp_path / "lf"), "--engine", "numpy",
                 "--animation", str(tmp_path / "lf" / "animation.webp")]) == 0
    assert main(["truth", str(baked / "scene.toml"), "-o", str(tmp_path / "truth"), "--frames", "0", "2",
                 "--animation", str(tmp_path / "truth.webp"), "--animation-fps", "5", "--animation-width", "20"]) == 0
    capsys.readouterr()
    with Image.open(tmp_path / "lf" / "animation.webp") as im:
        assert im.format == "WEBP" and im.n_frames == 3 and im.size == (40, 30)
        for k in range(3):
            im.seek(k)
            im.load()
            assert im.info["duration"] == round(1000 / ANIMATION_FPS)
            got = np.asarray(im.convert("RGB")).astype(float)
            png = read_png(tmp_path / "lf" / f"frame_{k:04d}.png").astype(float)
            assert np.mean((got - png) ** 2) < 10 ** (-25 / 10) * 255 ** 2  # lossy: above 25 dB of the frame it shows
    with Image.open(tmp_path / "truth.webp") as im:
        assert im.n_frames == 2 and im.size == (20, 15)
        im.load()
        assert im.info["duration"] == 200


def test_stage_defaults_are_the_librarys():
    import dataclasses

    from lftools.render.frames import ANIMATION_FPS
    from pipelines import render, truth

    for stage in (render, truth):
        fps = {f.name: f.default for f in dataclasses.fields(stage.Config)}["animation_fps"]
        assert fps == ANIMATION_FPS


def test_bad_animation_options_are_refused_before_rendering(baked, tmp_path, capsys):
    out = tmp_path / "lf"
    assert main(["render", str(baked / "fields.h5"), str(baked / "scene.toml"), "-o", str(out), "--animation",
                 str(out / "a.webp"), "--animation-fps", "0"]) == 2
    assert "frame rate must be > 0" in capsys.readouterr().err
    assert not out.exists()


def test_render_without_mesh_files(baked, tmp_path, capsys):
    """`lftools render` reads only the light fields: the same frames with the meshes gone."""
    from lftools.render.frames import read_exr, read_exr_layers

    with_meshes = tmp_path / "with"
    assert main(["render", str(baked / "fields.h5"), str(baked / "scene.toml"), "-o", str(with_meshes)]) == 0
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(baked / "scene.toml", bare / "scene.toml")  # the scene file still names meshes/*.ply; none is there
    shutil.copy(baked / "fields.h5", bare / "fields.h5")
    assert not (bare / "meshes").exists()
    assert main(["render", str(bare / "fields.h5"), str(bare / "scene.toml"), "-o", str(bare / "frames")]) == 0
    for i in range(3):
        a, b = with_meshes / f"frame_{i:04d}.exr", bare / "frames" / f"frame_{i:04d}.exr"
        np.testing.assert_array_equal(read_exr(a)[0], read_exr(b)[0])
        la, lb = read_exr_layers(a), read_exr_layers(b)
        assert list(la) == list(lb) and all(np.array_equal(la[k], lb[k]) for k in la)
    # The stages that do read meshes still say which is missing.
    assert main(["truth", str(bare / "scene.toml"), "-o", str(tmp_path / "t")]) == 2
    assert "models.ball.mesh: file not found: meshes/ball.ply" in capsys.readouterr().err


def test_render_reports_the_first_frame_apart(baked, tmp_path, capsys):
    """The first frame (numba loading or compiling its kernels) is reported apart from the
    steady-state median, in the printed line and in render.config.json; a second run in the
    same process compiles nothing new."""
    runs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        assert main(["render", str(baked / "fields.h5"), str(baked / "scene.toml"), "-o", str(out)]) == 0
        printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        stats = json.loads((out / "render.config.json").read_text())["stats"]
        assert stats["frames"] == 3 and stats["first_frame_ms"] > 0 and stats["ms_per_frame_median"] > 0
        assert stats["renderer_seconds"] >= 0 and printed["first_frame_ms"] == round(stats["first_frame_ms"], 2)
        assert stats["warm_start_seconds"] == pytest.approx(stats["load_seconds"] + stats["renderer_seconds"]
                                                            + stats["first_frame_ms"] / 1000, rel=1e-12)
        runs.append(stats)
    assert runs[1]["kernels_compiled"] == runs[0]["kernels_compiled"]
