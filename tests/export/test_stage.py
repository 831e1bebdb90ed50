"""`lftools export` end to end: from a fields container and from a compressed one (whose views
are the decoded fields' views), the exported tree, provenance, and one-line errors.

Fields are baked here from procedural meshes at tiny resolutions; the k-means seed is fixed by
Codec.seed, so the results depend on nothing else.
"""
import json

import numpy as np
import pytest

from lftools.cli import main as cli
from lftools.codec.container import Codec, compress_fields, decode_compressed, write_compressed
from lftools.export.files import read_slab_export, verify_slab_export
from lftools.export.views import slab_views
from lftools.fields.bake import bake_model
from lftools.fields.container import Fields, write_fields
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, Model


@pytest.fixture(scope="module")
def containers(tmp_path_factory):
    ball = Model("ball", procedural={"kind": "sphere", "radius": 0.3, "resolution": 24},
                 bake=BakeSettings(slabs=("+z", "-x"), uv=(8, 8), st=(3, 3)))
    tile = Model("tile", procedural={"kind": "plane", "size": [1.0, 0.5]},
                 bake=BakeSettings(slabs=("+z",), uv=(16, 8), st=(1, 1), diffuse="normal"))
    fields = Fields({m.name: bake_model(m, load_mesh(m)) for m in (ball, tile)}, scene_name="tiny",
                    attrs={"ambient": np.array([0.1, 0.1, 0.1]), "scene_file": "tiny.toml"})
    d = tmp_path_factory.mktemp("containers")
    write_fields(d / "fields.h5", fields)
    write_compressed(d / "compressed.h5", compress_fields(fields, {"ball": Codec("80", 16, seed=1), "tile": Codec("20", 8, seed=1)}))
    return d


def test_export_of_a_fields_container_writes_every_slab(containers, tmp_path, capsys):
    assert cli(["export", str(containers / "fields.h5"), "--output", str(tmp_path)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["slabs"] == 3 and line["views"] == 9 + 9 + 1
    for folder in ("ball/pz", "ball/nx", "tile/pz"):
        assert verify_slab_export(tmp_path / folder) == []
        assert (tmp_path / folder / "parameters.cfg").is_file()
    m, _ = read_slab_export(tmp_path / "ball/nx")
    assert (m["model"], m["slab"]["name"], m["layout"], m["source"]["format"]) == ("ball", "-x", "hci", "lftools-fields")
    cfg = json.loads((tmp_path / "export.config.json").read_text())
    assert cfg["stage"] == "export" and set(cfg["stats"]["slabs"]) == {"ball/+z", "ball/-x", "tile/+z"}


def test_export_of_a_compressed_container_shows_the_decoded_fields(containers, tmp_path):
    assert cli(["export", str(containers / "compressed.h5"), "-o", str(tmp_path), "--models", "ball",
                "--slabs", "nx", "--format", "views"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ball", "export.config.json"]
    assert sorted(p.name for p in (tmp_path / "ball").iterdir()) == ["nx"]
    m, a = read_slab_export(tmp_path / "ball/nx")
    assert m["source"]["format"] == "lftools-compressed" and m["layout"] == "views"
    want = slab_views(decode_compressed(containers / "compressed.h5").models["ball"].slabs["-x"])
    np.testing.assert_array_equal(a["exr_rgb"], want.rgb)
    np.testing.assert_array_equal(a["disparity"], want.disparity)
    np.testing.assert_array_equal(a["coverage"], want.coverage)


@pytest.mark.parametrize("args, message", [
    (["--models", "nobody"], "no model named 'nobody'"),
    (["--slabs", "+w"], "--slabs '+w'"),
    (["--models", "tile", "--slabs", "nx"], "has a slab among"),
])
def test_bad_options_are_one_line_errors(containers, tmp_path, capsys, args, message):
    assert cli(["export", str(containers / "fields.h5"), "--output", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lftools export: error:") and message in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_an_unknown_layout_is_refused_by_the_command_line(containers, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli(["export", str(containers / "fields.h5"), "-o", str(tmp_path), "--format", "tiff"])
    assert e.value.code == 2 and "invalid choice: 'tiff'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_missing_or_foreign_input_is_a_one_line_error(tmp_path, capsys):
    assert cli(["export", str(tmp_path / "none.h5"), "--output", str(tmp_path / "o")]) == 2
    assert "no such file" in capsys.readouterr().err
    import h5py

    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["format"] = "something-else"
    assert cli(["export", str(tmp_path / "other.h5"), "--output", str(tmp_path / "o")]) == 2
    assert "neither a fields nor a compressed container" in capsys.readouterr().err
