"""Compressing every model of a fields container (lftools.codec.compress): codecs from scene
settings and MODEL=VALUE overrides, and the forked-worker run, which gives what the
in-process run gives.

Fields are baked here from procedural meshes at tiny resolutions; k-means is seeded by
Codec.seed (0), so the results depend on nothing else.
"""
import numpy as np
import pytest

from lftools.codec.blocks import block_spec
from lftools.codec.compress import compress_models, only_models, resolve_codecs, scene_codec_settings
from lftools.codec.container import Codec, compress_model
from lftools.errors import ConfigError
from lftools.fields.bake import bake_model
from lftools.fields.container import Fields
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, CodecSettings, Model


@pytest.fixture(scope="module")
def fields():
    models = {}
    for name, proc, slabs in (("Cube", {"kind": "box", "size": [0.1, 0.2, 0.1]}, ("+z",)),
                              ("Ball", {"kind": "sphere", "radius": 0.1}, ("+x", "-x"))):
        m = Model(name=name, procedural=proc, bake=BakeSettings(slabs=slabs, uv=(8, 8), st=(4, 4)))
        models[name] = bake_model(m, load_mesh(m))
    return Fields(models=models, scene_name="tiny", attrs={"ambient": np.zeros(3), "format": "lftools-fields", "version": 1})


def test_overrides_apply_per_model_and_to_all(fields):
    settings = {"Cube": CodecSettings(block=(2, 2, 1, 1), codewords=64)}
    c = resolve_codecs(fields, settings, codewords=["32", "Cube=0"], block=["Ball=20"], train_size=1000, beam=3, seed=4)
    assert c["Cube"].codewords == 0 and c["Ball"].codewords == 32  # the bare K for all, then Cube=0
    assert c["Ball"].block == block_spec("20") and c["Cube"].block == block_spec((2, 2, 1, 1))  # scene setting kept
    assert c["Ball"].params == {"train_size": 1000, "beam": 3} and c["Ball"].seed == 4
    assert c["Ball"].weights == {"depth": 4.0}
    assert resolve_codecs(fields, {})["Ball"] == Codec(block=CodecSettings().block, codewords=CodecSettings().codewords,
                                                       weights={"depth": 4.0}, params={"train_size": 524288, "beam": 2})


@pytest.mark.parametrize("kw,message", [({"codewords": ["Nope=3"]}, "no model named 'Nope'"),
                                         ({"codewords": ["many"]}, "not an integer"),
                                         ({"block": ["Ball=7,7"]}, "--block 7,7")])
def test_bad_overrides_are_config_errors(fields, kw, message):
    with pytest.raises(ConfigError, match=message):
        resolve_codecs(fields, {}, **kw)


def test_only_models_keeps_the_order_asked_and_leaves_the_input(fields):
    sub = only_models(fields, ["Ball"], "f.h5")
    assert list(sub.models) == ["Ball"] and list(fields.models) == ["Cube", "Ball"]
    assert only_models(fields, None) is fields
    with pytest.raises(ConfigError, match="no model named 'X' in f.h5"):
        only_models(fields, ["X"], "f.h5")


def test_scene_settings_from_a_missing_scene_file_are_defaults_with_a_note(fields, tmp_path):
    gone = Fields(fields.models, "tiny", {"scene_file": str(tmp_path / "gone.toml")})
    settings, source, note = scene_codec_settings(gone)
    assert settings == {} and "defaults" in source and "gone.toml" in note
    assert scene_codec_settings(Fields(fields.models, "tiny", {}))[2] is None


def test_workers_give_what_the_in_process_run_gives(fields):
    codecs = {"Cube": Codec("80", 16), "Ball": Codec("20", 24)}
    seen = []
    forked = compress_models(fields, codecs, workers=2, progress=lambda n, s: seen.append((n, s)))
    assert list(forked.models) == ["Cube", "Ball"]  # the fields' order, whichever finished first
    assert sorted(n for n, s in seen if s is None) == ["Ball", "Cube"]
    assert "format" not in forked.attrs and "ambient" in forked.attrs
    for name, codec in codecs.items():
        alone = compress_model(fields.models[name], codec)
        got = forked.models[name]
        np.testing.assert_array_equal(got.codebook, alone.codebook)
        assert {s: x.index for s, x in got.slabs.items()} == {s: x.index for s, x in alone.slabs.items()}
    serial = compress_models(fields, codecs, workers=1)
    for name in codecs:
        np.testing.assert_array_equal(serial.models[name].codebook, forked.models[name].codebook)


@pytest.mark.parametrize("workers", [1, 2])
def test_models_read_one_at_a_time_from_the_file_give_the_same_container(fields, tmp_path, workers):
    """source=: only the layout in memory (read_fields(arrays=False)), each model read when
    its turn comes; the container's bytes are those of the in-memory fields."""
    from lftools.codec.container import write_compressed
    from lftools.fields.container import read_fields, write_fields

    write_fields(tmp_path / "f.h5", fields)
    codecs = {"Cube": Codec("80", 16), "Ball": Codec("20", 24)}
    layout = read_fields(tmp_path / "f.h5", arrays=False)
    assert all(sf.ambient is None for mf in layout.models.values() for sf in mf.slabs.values())
    write_compressed(tmp_path / "a.h5", compress_models(read_fields(tmp_path / "f.h5"), codecs, workers=workers))
    write_compressed(tmp_path / "b.h5", compress_models(layout, codecs, workers=workers, source=tmp_path / "f.h5"))
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()
    assert list(read_fields(tmp_path / "f.h5", models=["Ball"]).models) == ["Ball"]
