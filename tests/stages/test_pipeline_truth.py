"""The `truth` stage end to end on a tiny scene: files, header attributes, config, errors."""
from __future__ import annotations

import json

import numpy as np

from lftools.cli import main
from lftools.render.frames import read_exr, read_png, to_srgb8

SCENE = """
format = "lftools-scene"
version = 1
name = "tiny"
ambient = [0.2, 0.2, 0.2]

[models.ball]
procedural = { kind = "sphere", radius = 0.5, resolution = 12 }

[models.ground]
procedural = { kind = "plane", size = [4.0, 4.0], resolution = 3 }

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

[camera]
position = [0.0, 1.5, 4.0]
target = [0.0, 0.5, 0.0]
resolution = [32, 24]

[[frames]]

[[frames]]
objects.ball = { translation = [0.5, 0.5, 0.0] }

[[frames]]
lights.lamp = { on = false }
"""


def test_truth_stage(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LFTOOLS_QUIET", "1")
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    out = tmp_path / "truth"
    assert main(["truth", str(scene), "-o", str(out), "--frames", "0", "2"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 2 and summary["ms_per_frame"] > 0
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "frame_0000.exr", "frame_0000.png",
                                                     "frame_0002.exr", "frame_0002.png"]
    rgb, attrs = read_exr(out / "frame_0002.exr")
    assert rgb.shape == (24, 32, 3) and attrs["frame"] == 2 and attrs["renderer"] == "truth"
    np.testing.assert_array_equal(attrs["camera_position"], [0.0, 1.5, 4.0])
    assert attrs["render_seconds"] > 0
    np.testing.assert_array_equal(read_png(out / "frame_0002.png"), to_srgb8(rgb))
    lit, _ = read_exr(out / "frame_0000.exr")
    assert lit.max() > rgb.max() + 0.3  # frame 2 has its only light off: ambient only
    np.testing.assert_allclose(rgb.max(), 0.2 * 0.8, atol=1e-6)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["stage"] == "truth" and cfg["config"]["frames"] == [0, 2] and len(cfg["stats"]["per_frame"]) == 2


def test_truth_stage_bad_frame(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LFTOOLS_QUIET", "1")
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    assert main(["truth", str(scene), "-o", str(tmp_path / "t"), "--frames", "3"]) == 2
    assert "frame 3 does not exist" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()
