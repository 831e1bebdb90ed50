"""Quantiser and coder edge cases, end to end through the public API (TreeVQ, the entropy
coders, compress_model → write_compressed → read_compressed / decode_compressed):
fewer vectors than codewords, constant data, all-identical vectors, clusters that empty
during training, a slab that is all MISS, an index stream of one symbol.

Each case must decode to something valid (right shapes and dtypes, coverage kept, finite),
and where the data allow it exactly. Data come from numpy generators seeded per test and
from tiny procedural bakes; results depend on those seeds only.
"""
from dataclasses import replace

import numpy as np
import pytest

from lftools.fields.bake import bake_model
from lftools.codec.container import Codec, CompressedFields, compress_model, decode_compressed, decode_model, read_compressed, write_compressed
from lftools.codec.entropy import CODERS, decode_indices, encode_indices, entropy_bits, stream_stats
from lftools.fields.container import Fields
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, Model
from lftools.codec.vq import TreeVQ


def baked(kind="sphere", slabs=("+x", "-z"), uv=(8, 8), st=(4, 4), color=(0.8, 0.8, 0.8)):
    proc = {"kind": "sphere", "radius": 0.2} if kind == "sphere" else {"kind": "plane", "size": [1.0, 1.0]}
    m = Model(name="m", procedural=proc, color=color,
              bake=BakeSettings(slabs=slabs, uv=uv, st=st, diffuse="ratio" if kind == "sphere" else "normal"))
    return bake_model(m, load_mesh(m))


def all_miss(sf):
    """The slab with every ray a MISS (the bake's convention: colour and diffuse 0; boundary
    codes, where the slab has them, 0: every ray at the clamp outside the silhouette, so that
    their sign agrees with the depth, as the readers require of raw storage)."""
    boundary = None if sf.boundary is None else np.zeros_like(sf.boundary)
    return replace(sf, ambient=np.zeros_like(sf.ambient), diffuse=np.zeros_like(sf.diffuse),
                   depth=np.full_like(sf.depth, sf.depth_miss), boundary=boundary)


def round_trip(mf, codec, tmp_path):
    cm = compress_model(mf, codec)
    path = tmp_path / "c.h5"
    write_compressed(path, CompressedFields({mf.name: cm}, "edge", {}))
    read_compressed(path)
    return cm, decode_compressed(path).models[mf.name]


def assert_valid(ref, dec, *, exact=False):
    for n, a in ref.slabs.items():
        b = dec.slabs[n]
        for k in ("ambient", "diffuse", "depth"):
            x, y = getattr(a, k), getattr(b, k)
            assert x.shape == y.shape and x.dtype == y.dtype, (n, k)
            if exact:
                np.testing.assert_array_equal(x, y, err_msg=f"{n}/{k}")
        np.testing.assert_array_equal(a.hit, b.hit, err_msg=f"{n}: coverage changed")
        assert np.isfinite(b.depth_m()[b.hit]).all()


# ---------------------------------------------------------------------------------------
# The quantiser


@pytest.mark.parametrize("strategy", ["mary", "greedy"])
def test_fewer_vectors_than_codewords(strategy):
    x = np.random.default_rng(0).integers(0, 256, (7, 20), dtype=np.uint8)
    vq = TreeVQ(16384, strategy=strategy, branching=8).fit(x)
    assert vq.n_codewords_ == 7 and vq.codebook_.shape == (7, 20)
    np.testing.assert_array_equal(vq.inverse_transform(vq.transform(x)), x)
    np.testing.assert_array_equal(vq.inverse_transform(vq.transform(x, search="full")), x)


@pytest.mark.parametrize("strategy", ["mary", "greedy"])
@pytest.mark.parametrize("value", [0, 128, 255])
def test_constant_data(strategy, value):
    x = np.full((300, 80), value, np.uint8)
    vq = TreeVQ(256, strategy=strategy, branching=16).fit(x)
    assert vq.n_codewords_ == 1
    idx = vq.transform(x)
    assert (idx == 0).all() and vq.distortion(x, idx).max() == 0


def test_all_identical_vectors_among_a_few_distinct_ones():
    rng = np.random.default_rng(1)
    same = np.tile(rng.integers(0, 256, 20, dtype=np.uint8), (5000, 1))
    x = np.concatenate([same, rng.integers(0, 256, (3, 20), dtype=np.uint8)])
    vq = TreeVQ(64, branching=4).fit(x)
    assert vq.n_codewords_ == 4  # never more codewords than distinct vectors
    np.testing.assert_array_equal(vq.inverse_transform(vq.transform(x)), x)


@pytest.mark.parametrize("strategy", ["mary", "greedy"])
def test_clusters_that_empty_during_training(strategy):
    """Two heavy points and a few light outliers, more clusters asked than k-means can keep
    populated at the first split (its empty clusters are relocated or dropped): the codebook
    must come out without duplicates, every codeword reachable, and the distortion finite."""
    rng = np.random.default_rng(2)
    heavy = np.concatenate([np.full((4000, 8), 10, np.uint8), np.full((4000, 8), 240, np.uint8)])
    light = rng.integers(100, 140, (9, 8), dtype=np.uint8)
    x = np.concatenate([heavy, light])
    vq = TreeVQ(12, strategy=strategy, branching=6, random_state=3).fit(x)
    cb = vq.codebook_
    assert 1 <= len(cb) <= 12
    assert len(np.unique(cb, axis=0)) == len(cb), "duplicate codewords"
    idx = vq.transform(x)
    d = vq.distortion(x, idx)
    assert np.isfinite(d).all() and (d >= 0).all()
    assert vq.distortion(x[:8000], idx[:8000]).max() == 0  # the heavy points are codewords themselves
    assert (vq.distortion(x, idx) >= vq.distortion(x, vq.transform(x, search="full"))).all()


# ---------------------------------------------------------------------------------------
# The coders


@pytest.mark.parametrize("coder", sorted(CODERS))
@pytest.mark.parametrize("alphabet", [1, 2, 300])
@pytest.mark.parametrize("n", [1, 2, 5000])
def test_an_index_stream_of_one_symbol(coder, alphabet, n):
    s = np.full(n, alphabet - 1, np.int64)
    c = encode_indices(s, alphabet, coder=coder)
    np.testing.assert_array_equal(decode_indices(c), s)
    st = stream_stats(c)
    assert st.entropy_bits == 0.0 and np.isfinite(st.payload_bits) and len(c.payload) <= 8


# ---------------------------------------------------------------------------------------
# End to end through the compressed container


def test_a_model_with_fewer_blocks_than_codewords_is_lossless(tmp_path):
    mf = baked(uv=(4, 4), st=(2, 2), slabs=("+x",))  # 2×2×1×1 = 4 blocks
    cm, dec = round_trip(mf, Codec("80", 16384), tmp_path)
    assert cm.codewords <= 4
    assert_valid(mf, dec)


def test_constant_model_one_codeword(tmp_path):
    """A plane seen head-on with plain colour: few distinct vectors; K far above them."""
    mf = baked(kind="plane", slabs=("+z",), uv=(8, 8), st=(1, 1))
    cm, dec = round_trip(mf, Codec("20", 256), tmp_path)
    assert cm.codewords <= 256 and cm.stats["entropy_bits"] >= 0.0
    assert_valid(mf, dec)


def block_coverage_patterns(mf) -> int:
    """Distinct hit/MISS patterns of the 2×2×2×2 (s, t, u, v) blocks that are not all MISS,
    over every slab: counted straight from the hit masks, not through lftools.codec.blocks."""
    rows = []
    for sf in mf.slabs.values():
        ns, nt, nu, nv = sf.hit.shape
        b = sf.hit.reshape(ns // 2, 2, nt // 2, 2, nu // 2, 2, nv // 2, 2).transpose(0, 2, 4, 6, 1, 3, 5, 7)
        rows.append(b.reshape(-1, 16))
    rows = np.concatenate(rows)
    return len(np.unique(rows[rows.any(axis=1)], axis=0))


def test_one_codeword_grows_to_one_per_coverage_pattern(tmp_path):
    """K = 1 cannot keep coverage where blocks differ in coverage: the repair gives each
    coverage pattern of the data exactly one codeword, no more (a pattern never moves)."""
    mf = baked()
    patterns = block_coverage_patterns(mf)
    assert patterns > 1
    cm, dec = round_trip(mf, Codec("80", 1), tmp_path)
    assert cm.codewords == patterns
    assert_valid(mf, dec)


def test_one_pattern_gives_a_one_symbol_index_stream(tmp_path):
    """A plane seen head-on through 2×2 st covers every block fully: one pattern, so K = 1
    holds, and its index stream carries no information (0 bits of entropy)."""
    mf = baked(kind="plane", slabs=("+z",), uv=(8, 8), st=(2, 2))
    assert block_coverage_patterns(mf) == 1
    cm, dec = round_trip(mf, Codec("80", 1), tmp_path)
    assert cm.codewords == 1 and cm.stats["entropy_bits"] == 0.0
    assert_valid(mf, dec)


def test_a_slab_that_is_all_miss(tmp_path):
    mf = baked()
    mf.slabs["-z"] = all_miss(mf.slabs["-z"])
    cm, dec = round_trip(mf, Codec("80", 32), tmp_path)
    cs = cm.slabs["-z"]
    assert cs.empty == cs.blocks and cs.coded == 0  # every block skipped, no index symbols
    assert not dec.slabs["-z"].hit.any()
    assert_valid(mf, dec)


def test_a_model_whose_every_slab_is_all_miss(tmp_path):
    mf = baked()
    for n in list(mf.slabs):
        mf.slabs[n] = all_miss(mf.slabs[n])
    cm, dec = round_trip(mf, Codec("80", 32), tmp_path)
    assert all(cs.coded == 0 for cs in cm.slabs.values())
    assert_valid(mf, dec, exact=True)


def test_all_miss_slab_stored_raw(tmp_path):
    mf = baked()
    mf.slabs["+x"] = all_miss(mf.slabs["+x"])
    _, dec = round_trip(mf, Codec("80", 0), tmp_path)
    assert_valid(mf, dec, exact=True)


def test_decoded_edge_cases_render_without_nan():
    """The decoded fields of the all-MISS and one-codeword cases go through the renderer."""
    from lftools.render.reference import LightFieldRenderer
    from lftools.scene.model import scene_from_dict

    mf = baked()
    mf.slabs["-z"] = all_miss(mf.slabs["-z"])
    dec = decode_model(compress_model(mf, Codec("80", 1)))
    doc = {"format": "lftools-scene", "version": 1, "camera": {"position": [0.6, 0.2, -0.8], "target": [0, 0, 0],
                                                               "resolution": [32, 24]},
           "models": {"m": {"procedural": {"kind": "sphere", "radius": 0.2}}}, "objects": {"m": {"model": "m"}},
           "lights": {"l": {"type": "point", "position": [1, 1, -1], "color": [1, 1, 1]}}}
    scene = scene_from_dict(doc)
    res = LightFieldRenderer(Fields({"m": dec}), scene.object_models, scene.ambient).render(scene.frames[0])
    assert np.isfinite(res.rgb).all()
