"""Context-coded streams (lftools.codec.context): exact round trips of coverage and index
streams for arbitrary grids (hypothesis), also for parts of a grid coded on their own;
wavefront order against the definition; the groups of a tree; predictable data costs
almost nothing; a cut, padded or foreign stream is an error, never a different result."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from lftools.codec.context import (CLASS_NEIGHBOURS, INDEX_NEIGHBOURS, RAY_NEIGHBOURS, WAVE_WEIGHTS, ContextModel,
                                   block_classes, coverage_counts, decode_coverage_stream, decode_index_stream,
                                   encode_coverage_stream, encode_index_stream, index_counts, tree_groups, wavefronts)


def fitted(bounds, idx_parts=(), hit_parts=(), block=(2, 2, 2, 2)) -> ContextModel:
    m = ContextModel.empty(np.asarray(bounds))
    for idx, empty in idx_parts:
        index_counts(idx, empty, m)
    for hit in hit_parts:
        coverage_counts(hit, block, m)
    return m


@st.composite
def index_grids(draw):
    shape = tuple(draw(st.integers(1, 4)) for _ in range(4))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 6, draw(st.integers(1, 5)))
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    empty = rng.random(shape) < draw(st.floats(0, 1))
    # Mostly copies of a few values (what the coder is for) and some arbitrary ones.
    pool = rng.integers(0, bounds[-1], 3)
    n = int((~empty).sum())
    idx = np.where(rng.random(n) < 0.6, pool[rng.integers(0, 3, n)], rng.integers(0, bounds[-1], n))
    return idx, empty, bounds


@settings(max_examples=60, deadline=None)
@given(case=index_grids())
def test_index_stream_round_trip(case):
    idx, empty, bounds = case
    m = fitted(bounds, [(idx, empty)])
    data = encode_index_stream(idx, empty, m)
    np.testing.assert_array_equal(decode_index_stream(data, empty, m), idx)
    packed = ContextModel.unpack(m.pack(("mode_counts", "group_mode_counts", "group_counts", "place_counts")), bounds,
                                 ("mode_counts", "group_mode_counts", "group_counts", "place_counts"))
    np.testing.assert_array_equal(decode_index_stream(data, empty, packed), idx)


@settings(max_examples=25, deadline=None)
@given(case=index_grids(), cut=st.integers(1, 3))
def test_parts_of_a_grid_decode_on_their_own(case, cut):
    """A range of s blocks is coded and decoded without the rest (random access by chunks)."""
    idx, empty, bounds = case
    full = np.full(empty.shape, -1, np.int64)
    full[~empty] = idx
    parts = [(full[a:b][~empty[a:b]], empty[a:b]) for a, b in ((0, cut), (cut, empty.shape[0]))]
    m = fitted(bounds, parts)
    for p_idx, p_empty in parts:
        np.testing.assert_array_equal(decode_index_stream(encode_index_stream(p_idx, p_empty, m), p_empty, m), p_idx)


@st.composite
def hit_masks(draw):
    shape = tuple(draw(st.integers(1, 6)) for _ in range(4))
    block = tuple(draw(st.integers(1, 3)) for _ in range(4))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    kind = draw(st.sampled_from(["random", "disc", "all", "none"]))
    if kind == "random":
        hit = rng.random(shape) < 0.5
    elif kind == "disc":
        s, t, u, v = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
        hit = (u - shape[2] / 2 + 0.3 * s) ** 2 + (v - shape[3] / 2 - 0.2 * t) ** 2 < rng.uniform(0, 9)
    else:
        hit = np.full(shape, kind == "all")
    return hit, block


@settings(max_examples=60, deadline=None)
@given(case=hit_masks())
def test_coverage_stream_round_trip(case):
    hit, block = case
    m = fitted([0, 1], hit_parts=[hit], block=block)
    data = encode_coverage_stream(hit, block, m)
    np.testing.assert_array_equal(decode_coverage_stream(data, hit.shape, block, m), hit)


def test_block_classes_by_hand():
    hit = np.zeros((1, 1, 4, 3), bool)
    hit[0, 0, :2, :2] = True  # block (0, 0) all hit; (0, 1) spans v 2 (padded by repetition): miss
    hit[0, 0, 2, 0] = True  # block (1, 0) mixed
    c = block_classes(hit, (1, 1, 2, 2))
    np.testing.assert_array_equal(c[0, 0], [[2, 0], [1, 0]])


def test_wavefronts_follow_the_weighted_sum_and_every_neighbour_comes_first():
    shape = (2, 3, 4, 5)
    parts = wavefronts(shape, np.arange(np.prod(shape)), INDEX_NEIGHBOURS)
    key = np.concatenate([np.full(len(p), i) for i, (p, _) in enumerate(parts)])
    flat = np.concatenate([p for p, _ in parts])
    assert sorted(flat.tolist()) == list(range(np.prod(shape)))
    wsum = np.dot(np.array(np.unravel_index(flat, shape)).T, WAVE_WEIGHTS)
    assert (np.diff(wsum) >= 0).all() and len(set(wsum[key == 3])) == 1
    rank = np.empty(np.prod(shape), np.int64)
    rank[flat] = key
    for p, nb in parts:
        assert (rank[nb[nb >= 0]] < rank[p[0]]).all()
    for offsets in (INDEX_NEIGHBOURS, CLASS_NEIGHBOURS, RAY_NEIGHBOURS):
        assert all(np.dot(o, WAVE_WEIGHTS) >= 1 for o in offsets)


def test_tree_groups():
    # root with 3 children: a leaf, a node of 2 leaves, a node with a node of 3 leaves and a leaf
    tree = [3, 0, 2, 0, 0, 2, 3, 0, 0, 0, 0]
    np.testing.assert_array_equal(tree_groups(np.array(tree), 7), [0, 1, 3, 7])
    np.testing.assert_array_equal(tree_groups(np.array(tree), 9), [0, 1, 3, 7, 9])  # codewords past the tree
    np.testing.assert_array_equal(tree_groups(np.array([0]), 1), [0, 1])
    for bad in ([3, 0, 2, 0], [1, 0, 0]):
        with pytest.raises(ValueError, match="tree shape"):
            tree_groups(np.array(bad), 7)


def test_predictable_streams_cost_almost_nothing():
    """A constant index grid: every block copies its neighbour (first one new); a hit mask
    with one straight edge: only its mixed blocks' rays are coded."""
    empty = np.zeros((4, 4, 8, 8), bool)
    idx = np.full(empty.size, 5)
    m = fitted([0, 4, 8], [(idx, empty)])
    assert len(encode_index_stream(idx, empty, m)) <= 8
    hit = np.zeros((4, 4, 16, 16), bool)
    hit[:, :, :, :7] = True
    m = fitted([0, 1], hit_parts=[hit])
    assert len(encode_coverage_stream(hit, (2, 2, 2, 2), m)) <= 16


def test_cut_padded_or_foreign_streams_are_errors():
    rng = np.random.default_rng(3)
    empty = rng.random((2, 2, 4, 4)) < 0.2
    idx = rng.integers(0, 12, int((~empty).sum()))
    m = fitted([0, 6, 12], [(idx, empty)])
    data = encode_index_stream(idx, empty, m)
    for bad in (data[:-4], data + b"\0\0\0\1", data[:-1]):
        with pytest.raises(ValueError, match="index stream"):
            decode_index_stream(bad, empty, m)
    hit = rng.random((2, 2, 4, 4)) < 0.5
    mc = fitted([0, 1], hit_parts=[hit])
    cov = encode_coverage_stream(hit, (2, 2, 2, 2), mc)
    for bad in (cov[:-4], cov + b"\0\0\0\1"):
        with pytest.raises(ValueError, match="coverage stream"):
            decode_coverage_stream(bad, hit.shape, (2, 2, 2, 2), mc)
