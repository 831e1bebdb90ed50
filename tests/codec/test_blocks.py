"""Block vectors: exact round trips, padding, the depth coverage gap, skipping and coverage repair.

Synthetic slabs are built here: a 4×4×8×8 grid (Ns, Nt, Nu, Nv) with a disc of hits whose
centre moves with (s, t), like a small object seen from the st samples. Random values come
from numpy generators seeded per test; the results depend on those seeds only.
"""
import numpy as np
import pytest

from lftools.codec.blocks import (BLOCK_PRESETS, DEPTH_TOP, MISS_CODE, MISS_THRESHOLD, BlockSpec, block_spec,
                            channel_weights, coverage_of, depth_from_vector, depth_to_vector, empty_vector,
                            enforce_coverage, from_blocks, to_blocks)


def synth_slab(shape=(4, 4, 8, 8), kind="ratio", bits=8, seed=0, radius=2.5):
    rng = np.random.default_rng(seed)
    ns, nt, nu, nv = shape
    miss = (1 << bits) - 1
    s, t, u, v = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    hit = (u - nu / 2 - 0.5 * (s - ns / 2)) ** 2 + (v - nv / 2 - 0.5 * (t - nt / 2)) ** 2 < radius ** 2
    ambient = rng.integers(0, 256, shape + (3,), dtype=np.uint8)
    diffuse = rng.integers(0, 256, shape if kind == "ratio" else shape + (2,), dtype=np.uint8)
    dt = np.uint8 if bits <= 8 else np.uint16
    depth = rng.integers(0, miss, shape).astype(dt)
    depth[~hit] = miss
    ambient[~hit] = 0
    diffuse[~hit] = 0
    return ambient, diffuse, depth, miss


def test_presets_have_the_papers_dimensions():
    assert BLOCK_PRESETS["80"].dim("ratio") == 80
    assert BLOCK_PRESETS["20"].dim("ratio") == 20
    assert BLOCK_PRESETS["16"].dim("ratio") == 16  # 2x2 uv x (R, G, B, ratio): depth beside
    assert BLOCK_PRESETS["80"].dim("normal") == 96
    assert block_spec("20") is BLOCK_PRESETS["20"]
    assert block_spec((2, 2, 1, 1)) == BlockSpec((2, 2, 1, 1))
    with pytest.raises(ValueError):
        block_spec("17")
    with pytest.raises(ValueError):
        BlockSpec((2, 2, 0, 1))


@pytest.mark.parametrize("shape", [(2, 2, 2, 2), (2, 2, 1, 1), (3, 2, 2, 3), (1, 1, 1, 1), (8, 8, 4, 4)])
@pytest.mark.parametrize("kind", ["ratio", "normal"])
def test_round_trip_is_exact_with_padding_and_crop(shape, kind):
    a, d, z, miss = synth_slab(kind=kind, seed=1)
    b = to_blocks(a, d, z, miss, BlockSpec(shape))
    assert b.vectors.dtype == np.uint8 and b.vectors.shape[1] == BlockSpec(shape).dim(kind)
    a2, d2, z2 = from_blocks(b.vectors, b.grid, b.shape, b.spec, kind, miss)
    # Depth goes through the vector-space map: hits to 192 levels, MISS exact.
    assert (z2 == miss).tolist() == (z == miss).tolist()
    np.testing.assert_array_equal(a2, a)
    np.testing.assert_array_equal(d2, d)
    hit = z != miss
    assert np.abs(z2[hit].astype(int) - z[hit].astype(int)).max() <= 1  # step 254/191 = 1.33 codes


def test_vector_layout_is_channel_fastest_st_first():
    a, d, z, miss = synth_slab(seed=2)
    b = to_blocks(a, d, z, miss, BlockSpec((2, 2, 2, 2)), fill=False)
    v = b.vectors.reshape(b.grid + (2, 2, 2, 2, 5))  # (gs, gt, gu, gv, bs, bt, bu, bv, c)
    gs, gt, gu, gv, i_s, i_t, i_u, i_v = 1, 0, 3, 2, 1, 0, 1, 1
    ray = v[gs, gt, gu, gv, i_s, i_t, i_u, i_v]
    s, t, u, vv = 2 * gs + i_s, 2 * gt + i_t, 2 * gu + i_u, 2 * gv + i_v
    assert ray[:3].tolist() == a[s, t, u, vv].tolist() and ray[3] == d[s, t, u, vv]


def test_depth_map_keeps_a_coverage_gap():
    for bits in (8, 10, 16):
        miss = (1 << bits) - 1
        q = np.arange(miss + 1)
        x = depth_to_vector(q, miss)
        assert x[:-1].max() == DEPTH_TOP and x[-1] == MISS_CODE
        back = depth_from_vector(x, miss)
        assert back.dtype == (np.uint8 if bits <= 8 else np.uint16)
        assert back[-1] == miss and (back[:-1] != miss).all()
        assert np.abs(back[:-1].astype(np.int64) - q[:-1]).max() <= (miss - 1) / DEPTH_TOP / 2 + 0.5
    # Any codeword value below the threshold is a hit, at or above it a MISS.
    assert (depth_from_vector(np.arange(256), 255) == 255).tolist() == (np.arange(256) >= MISS_THRESHOLD).tolist()


def test_uint16_depth_round_trip():
    a, d, z, miss = synth_slab(bits=12, seed=3)
    b = to_blocks(a, d, z, miss, "80")
    a2, d2, z2 = from_blocks(b.vectors, b.grid, b.shape, "80", "ratio", miss)
    assert z2.dtype == np.uint16 and ((z2 == miss) == (z == miss)).all()


def test_all_miss_blocks_are_flagged_and_counted():
    a, d, z, miss = synth_slab(seed=4, radius=1.2)
    b = to_blocks(a, d, z, miss, "80")
    per_block = (z.reshape(2, 2, 2, 2, 4, 2, 4, 2) == miss).all(axis=(1, 3, 5, 7)).reshape(-1)
    assert b.empty.tolist() == per_block.tolist()
    assert 0 < b.empty.sum() < len(b.empty)
    # The empty vector is what an all-MISS block decodes from.
    assert (b.vectors[b.empty] == empty_vector("80", "ratio")[None]).all()
    e = empty_vector("80", "ratio").reshape(16, 5)
    assert (e[:, 4] == MISS_CODE).all() and (e[:, :4] == 0).all()


def test_fill_replaces_only_dont_care_bytes():
    a, d, z, miss = synth_slab(seed=5)
    raw = to_blocks(a, d, z, miss, "80", fill=False)
    filled = to_blocks(a, d, z, miss, "80", fill=True)
    hit = coverage_of(raw.vectors, 16, 5)
    r, f = raw.vectors.reshape(-1, 16, 5), filled.vectors.reshape(-1, 16, 5)
    assert (r[hit] == f[hit]).all() and (r[:, :, 4] == f[:, :, 4]).all()
    part = hit.any(axis=1) & ~hit.all(axis=1)
    k = np.flatnonzero(part)[0]
    mean = np.rint(r[k][hit[k], :4].mean(axis=0))
    assert (f[k][~hit[k], :4] == mean).all()
    # Decoding writes zeros back where the bake has them.
    a2, d2, _ = from_blocks(filled.vectors, filled.grid, filled.shape, "80", "ratio", miss)
    np.testing.assert_array_equal(a2, a)
    np.testing.assert_array_equal(d2, d)


def test_side_depth_preset_is_lossless_in_depth():
    a, d, z, miss = synth_slab(shape=(1, 1, 8, 8), seed=6)
    b = to_blocks(a, d, z, miss, "16")
    assert b.vectors.shape[1] == 16 and b.side_depth is not None
    a2, d2, z2 = from_blocks(b.vectors, b.grid, b.shape, "16", "ratio", miss, side_depth=b.side_depth)
    np.testing.assert_array_equal(z2, z)
    np.testing.assert_array_equal(a2, a)


def test_channel_weights_tile_per_ray():
    w = channel_weights(BLOCK_PRESETS["20"], "ratio", {"depth": 3.0, "rgb": 2.0})
    assert w.tolist() == [2.0, 2.0, 2.0, 1.0, 3.0] * 4
    assert len(channel_weights(BLOCK_PRESETS["16"], "normal")) == 4 * 5


def _random_codebook_case(seed, k):
    a, d, z, miss = synth_slab(seed=seed)
    b = to_blocks(a, d, z, miss, "20")
    x = b.vectors[~b.empty]
    rng = np.random.default_rng(seed)
    cb = x[rng.choice(len(x), size=k, replace=False)].copy()
    cb[:, 4::5] = np.where(rng.random((k, 4)) < 0.5, 250, 10)  # scramble coverage
    idx = rng.integers(0, k, len(x))
    return x, cb, idx


@pytest.mark.parametrize("k", [40, 3])
def test_enforce_coverage_makes_decoded_coverage_exact(k):
    x, cb, idx = _random_codebook_case(7, k)
    w = channel_weights(BLOCK_PRESETS["20"], "ratio")
    cb2, idx2, rep = enforce_coverage(x, idx, cb, 4, 5, w)
    assert (coverage_of(cb2[idx2], 4, 5) == coverage_of(x, 4, 5)).all()
    n_patterns = len(np.unique(coverage_of(x, 4, 5), axis=0))
    assert rep.patterns_added > 0 and rep.rechosen > 0
    assert len(cb2) == max(k, len(np.unique(coverage_of(cb2, 4, 5), axis=0)))
    if k < n_patterns:  # more patterns than codewords: the codebook must grow
        assert rep.appended > 0 and len(cb2) >= n_patterns
    # Re-chosen vectors take the nearest codeword of their own pattern.
    cov = coverage_of(cb2, 4, 5)
    for i in range(0, len(x), 7):
        same = np.flatnonzero((cov == coverage_of(x[i:i + 1], 4, 5)).all(axis=1))
        dist = ((cb2[same].astype(float) - x[i]) ** 2 * w).sum(axis=1)
        assert ((cb2[idx2[i]].astype(float) - x[i]) ** 2 * w).sum() <= dist.min() + 1e-9 or idx2[i] == idx[i]


def test_enforce_coverage_leaves_correct_choices_alone():
    x, cb, idx = _random_codebook_case(8, 40)
    w = channel_weights(BLOCK_PRESETS["20"], "ratio")
    cb2, idx2, _ = enforce_coverage(x, idx, cb, 4, 5, w)
    cb3, idx3, rep = enforce_coverage(x, idx2, cb2, 4, 5, w)
    assert rep.rechosen == 0 and rep.patterns_added == 0
    np.testing.assert_array_equal(idx3, idx2)
    np.testing.assert_array_equal(cb3, cb2)
