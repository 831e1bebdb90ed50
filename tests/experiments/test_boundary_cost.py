"""lftools.experiments.boundary_cost on a tiny scene: both bakes run, the bytes are counted."""
import json

from lftools.experiments.boundary_cost import main
from lftools.scene import tiny
from lftools.scene.model import write_scene


def test_paired_bake_times_and_bytes(tmp_path, capsys):
    doc = tiny.scene_doc({"ball": tiny.ball(0.4, uv=12, st=3, slabs=["+x", "-y"], resolution=16)}, {"ball": {"model": "ball"}},
                         {"key": tiny.point_light([1.0, 2.0, 1.0])}, tiny.camera([0.0, 1.0, 2.0]))
    write_scene(tmp_path / "scene.toml", doc)
    assert main([str(tmp_path / "scene.toml"), "--json", str(tmp_path / "cost.json")]) == 0
    d = json.loads((tmp_path / "cost.json").read_text())
    rays = 2 * 3 * 3 * 12 * 12
    (row,) = d["models"]
    assert row["rays"] == rays and row["without_s"] > 0 and row["with_s"] > 0
    assert d["boundary_bytes"] == rays and d["raw_bytes"] == 6 * rays  # 5 B/ray + 8 bits of boundary
    assert "+20.0%" in capsys.readouterr().out
