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


@pytest.fixture(scope="module")
def with_floor(fields):
    """The tiny fields and a floor: a thin box seen from +y through one st 1×1 slab."""
    m = Model(name="Floor", procedural={"kind": "box", "size": [0.4, 0.02, 0.4]}, bake=BakeSettings(slabs=("+y",), uv=(16, 16), st=(1, 1)))
    return Fields(models={**fields.models, "Floor": bake_model(m, load_mesh(m))}, scene_name="tiny", attrs=dict(fields.attrs))


def test_stage_defaults_cap_st_blocks_and_code_depth_near(with_floor):
    from lftools.codec.blocks import BlockSpec
    from lftools.cli import parse_args

    cfg = parse_args(["compress", "f.h5"])[2]
    assert (cfg.depth, cfg.st_block, cfg.min_codewords, cfg.pinhole_exact) == ("near1", 1, 16384, True)
    new = dict(depth=cfg.depth, st_block=cfg.st_block, min_codewords=cfg.min_codewords, pinhole_exact=cfg.pinhole_exact,
               coverage=cfg.coverage, boundary_bits=cfg.boundary_bits)
    settings = {"Cube": CodecSettings(block=(2, 2, 1, 1), codewords=64), "Floor": CodecSettings(block=(2, 2, 2, 2), codewords=0),
                "Ball": CodecSettings(codewords=32768)}
    c = resolve_codecs(with_floor, settings, **new)
    # The scene's (2, 2, 2, 2) loses its st extent; depth within 1 code, except the st 1×1
    # floor's: exact, and its boundary codes as baked; K at least 16384 (raw stays raw).
    assert c["Ball"].block == BlockSpec((2, 2, 1, 1), "near", 1) and c["Cube"].block == BlockSpec((2, 2, 1, 1), "near", 1)
    assert c["Floor"].block == BlockSpec((2, 2, 1, 1), "near", 0)
    assert (c["Ball"].codewords, c["Cube"].codewords, c["Floor"].codewords) == (32768, 16384, 0)
    assert (c["Ball"].boundary_bits, c["Cube"].boundary_bits, c["Floor"].boundary_bits) == (6, 6, 0)
    assert all(x.coverage == "stream" for x in c.values())
    # An override item is taken as given: a shape without depth gets the stage's depth, a
    # preset and a named depth keep theirs, the st cap does not apply, nor the K floor.
    c = resolve_codecs(with_floor, settings, **new, block=["Ball=2,2,2,2", "Cube=16", "Floor=2,2,1,1:vector"],
                       codewords=["Cube=64"])
    assert c["Ball"].block == BlockSpec((2, 2, 2, 2), "near", 1) and c["Cube"].block == block_spec("16")
    assert c["Floor"].block == BlockSpec((2, 2, 1, 1), "vector") and c["Cube"].codewords == 64


def test_old_defaults_are_the_scene_codecs_with_depth_in_the_vector(with_floor):
    from lftools.cli import parse_args

    cfg = parse_args(["compress", "f.h5", "--depth", "vector", "--st-block", "0", "--min-codewords", "0",
                      "--no-pinhole-exact"])[2]
    settings = {"Cube": CodecSettings(block=(2, 2, 1, 1), codewords=64)}
    old = resolve_codecs(with_floor, settings, depth=cfg.depth, st_block=cfg.st_block, min_codewords=cfg.min_codewords,
                         pinhole_exact=cfg.pinhole_exact, coverage="stream", boundary_bits=6)
    assert old == resolve_codecs(with_floor, settings, coverage="stream", boundary_bits=6)
    assert old["Cube"].codewords == 64 and old["Floor"].boundary_bits == 6
    assert old["Ball"].block == block_spec((2, 2, 2, 2)) and old["Cube"].block == block_spec((2, 2, 1, 1))
    assert old["Floor"].block == block_spec((2, 2, 2, 2))


@pytest.mark.parametrize("kw,message", [({"depth": "near"}, "--depth near: "), ({"depth": "exact"}, "--depth exact"),
                                         ({"st_block": -1}, "--st-block -1"), ({"min_codewords": -2}, "--min-codewords -2")])
def test_bad_stage_depth_options_are_config_errors(fields, kw, message):
    with pytest.raises(ConfigError, match=message):
        resolve_codecs(fields, {}, **kw)


def test_the_default_depth_decodes_within_its_bound(with_floor):
    """Decoded against the baked codes: every hit within 1 code, the floor's exact, the
    coverage exact (an independent check of what the stage's defaults promise)."""
    from lftools.codec.container import decode_model

    c = resolve_codecs(with_floor, {}, depth="near1", st_block=1, pinhole_exact=True, coverage="stream", codewords=["16"],
                       train_size=4096)
    for name, bound in (("Ball", 1), ("Floor", 0)):
        dec = decode_model(compress_model(with_floor.models[name], c[name]))
        for s, sf in with_floor.models[name].slabs.items():
            d = dec.slabs[s]
            hit = sf.depth != sf.depth_miss
            assert np.array_equal(d.depth != d.depth_miss, hit)
            err = np.abs(d.depth.astype(np.int64) - sf.depth.astype(np.int64))[hit]
            assert err.size and err.max() <= bound


def test_a_block_clamped_to_a_1x1_st_grid_keeps_its_depth_bound(with_floor):
    from lftools.codec.blocks import BlockSpec
    from lftools.codec.container import clamp_block

    c = clamp_block(Codec(block=BlockSpec((2, 2, 2, 2), "near", 2), coverage="stream"), with_floor.models["Floor"])
    assert c.block == BlockSpec((2, 2, 1, 1), "near", 2)
