"""Tree-structured VQ: the estimator contract, exactness of full search, tree vs full search,
and the degenerate inputs (fewer vectors than codewords, constant data, empty input).

Data: Gaussian clusters of uint8 vectors drawn from numpy generators seeded per test; the
assertions are properties (argmin, ordering of distortions, determinism), not golden values.
"""
import numpy as np
import pytest
from sklearn.base import clone

from lftools.registry import QUANTIZERS, make_quantizer
from lftools.codec.vq import TreeVQ


def clustered(n=3000, dim=20, centres=40, spread=6.0, seed=0):
    rng = np.random.default_rng(seed)
    c = rng.uniform(30, 225, (centres, dim))
    lab = rng.integers(0, centres, n)
    return np.clip(np.rint(c[lab] + rng.normal(0, spread, (n, dim))), 0, 255).astype(np.uint8)


def brute_force(x, cb, w):
    d = ((x[:, None, :].astype(np.float64) - cb[None].astype(np.float64)) ** 2 * w).sum(axis=2)
    return d.min(axis=1), d


def test_contract_init_stores_only_and_fit_returns_self():
    vq = TreeVQ(64, branching=8, weights=None)
    assert not hasattr(vq, "codebook_")
    assert clone(vq).get_params() == vq.get_params()
    x = clustered(seed=1)
    assert vq.fit(x) is vq
    assert vq.codebook_.dtype == np.uint8 and vq.codebook_.shape == (64, 20)


@pytest.mark.parametrize("strategy", ["mary", "greedy"])
def test_decode_of_encode_returns_exactly_the_chosen_codewords(strategy):
    x = clustered(seed=2)
    vq = TreeVQ(32, strategy=strategy, branching=4, random_state=3).fit(x)
    idx = vq.transform(x)
    assert idx.min() >= 0 and idx.max() < vq.n_codewords_
    np.testing.assert_array_equal(vq.inverse_transform(idx), vq.codebook_[idx])
    # Encoding a codeword gives back that codeword (it is its own nearest, distance 0).
    back = vq.transform(vq.codebook_, search="full")
    np.testing.assert_array_equal(vq.codebook_[back], vq.codebook_)


@pytest.mark.parametrize("weights", [None, "depthy"])
def test_full_search_is_the_brute_force_argmin(weights):
    x = clustered(n=1500, seed=4)
    w = None if weights is None else np.tile([1, 1, 1, 1, 4], 4).astype(float)
    vq = TreeVQ(100, branching=10, weights=w, random_state=0).fit(x)
    assert vq._dt == np.float32  # integer weights, small sum: exact in float32
    ww = np.ones(20) if w is None else w
    best, d = brute_force(x, vq.codebook_, ww)
    full = vq.transform(x, search="full")
    np.testing.assert_array_equal(d[np.arange(len(x)), full], best)
    np.testing.assert_allclose(vq.distortion(x, full), best)


@pytest.mark.parametrize("strategy,beam", [("mary", 1), ("mary", 3), ("greedy", 1)])
def test_tree_is_never_better_than_full_search(strategy, beam):
    x = clustered(n=4000, centres=60, spread=12.0, seed=5)
    vq = TreeVQ(128 if strategy == "mary" else 48, strategy=strategy, branching=8, beam=beam, random_state=1).fit(x)
    tree = vq.distortion(x, vq.transform(x))
    full = vq.distortion(x, vq.transform(x, search="full"))
    assert (tree >= full).all()
    assert tree.mean() <= 1.5 * full.mean()  # and it is a usable approximation


def test_beam_never_hurts():
    x = clustered(n=4000, centres=60, spread=12.0, seed=6)
    vq = TreeVQ(256, branching=16, beam=1, random_state=2).fit(x)
    d1 = vq.distortion(x, vq.transform(x)).mean()
    vq.beam = 4
    d4 = vq.distortion(x, vq.transform(x)).mean()
    assert d4 <= d1


def test_well_separated_clusters_are_found_by_the_tree():
    x = clustered(n=2000, centres=16, spread=1.0, seed=7)
    vq = TreeVQ(16, branching=4, beam=1, random_state=0).fit(x)
    tree, full = vq.transform(x), vq.transform(x, search="full")
    assert (tree == full).mean() > 0.97
    assert vq.distortion(x, tree).mean() <= 1.02 * vq.distortion(x, full).mean()


def test_deterministic_for_a_seed():
    x = clustered(seed=8)
    a = TreeVQ(50, branching=7, train_size=1000, random_state=11).fit(x)
    b = TreeVQ(50, branching=7, train_size=1000, random_state=11).fit(x)
    np.testing.assert_array_equal(a.codebook_, b.codebook_)
    np.testing.assert_array_equal(a.tree_shape_, b.tree_shape_)
    np.testing.assert_array_equal(a.transform(x), b.transform(x))


def test_tree_shape_describes_the_leaves():
    x = clustered(seed=9)
    vq = TreeVQ(100, branching=8, random_state=0).fit(x)
    shape = vq.tree_shape_
    assert (shape == 0).sum() == vq.n_codewords_  # one leaf per codeword
    assert shape.sum() == len(shape) - 1  # every node but the root is somebody's child
    assert vq.depth_ >= 2


def test_fewer_vectors_than_codewords_is_lossless():
    x = clustered(n=30, seed=10)
    vq = TreeVQ(16384, branching=8).fit(x)
    assert vq.n_codewords_ == len(np.unique(x, axis=0))
    np.testing.assert_array_equal(vq.inverse_transform(vq.transform(x)), x)


@pytest.mark.parametrize("strategy", ["mary", "greedy"])
def test_constant_and_identical_vectors(strategy):
    x = np.full((500, 12), 77, np.uint8)
    vq = TreeVQ(64, strategy=strategy, branching=8).fit(x)
    assert vq.n_codewords_ == 1
    np.testing.assert_array_equal(vq.inverse_transform(vq.transform(x)), x)
    two = np.concatenate([x, np.full((300, 12), 3, np.uint8)])
    vq = TreeVQ(64, strategy=strategy, branching=8).fit(two)
    assert vq.n_codewords_ == 2
    np.testing.assert_array_equal(vq.inverse_transform(vq.transform(two)), two)


def test_many_duplicates_and_empty_clusters_still_fill_the_codebook():
    rng = np.random.default_rng(12)
    base = rng.integers(0, 256, (40, 8), dtype=np.uint8)
    x = base[rng.integers(0, 40, 5000)]  # 40 distinct vectors, heavily repeated
    vq = TreeVQ(32, branching=6, random_state=0).fit(x)
    # 40 distinct vectors can fill 32 codewords: every one distinct and nearest to some vector
    assert vq.n_codewords_ == 32
    assert len(np.unique(vq.codebook_, axis=0)) == 32
    used = np.unique(vq.transform(base, search="full"))
    assert len(used) == 32, "an empty cluster left a codeword that no vector uses"


def test_empty_input():
    vq = TreeVQ(8).fit(np.zeros((0, 5), np.uint8))
    assert vq.codebook_.shape == (0, 5)
    assert vq.transform(np.zeros((0, 5), np.uint8)).shape == (0,)
    with pytest.raises(ValueError):
        vq.transform(np.zeros((3, 5), np.uint8))


def test_weights_protect_the_weighted_component():
    rng = np.random.default_rng(13)
    x = rng.integers(0, 256, (3000, 4), dtype=np.uint8)
    w = np.array([1.0, 1.0, 1.0, 50.0])
    plain = TreeVQ(16, branching=4, random_state=0).fit(x)
    heavy = TreeVQ(16, branching=4, weights=w, random_state=0).fit(x)
    err = lambda vq: ((vq.inverse_transform(vq.transform(x)).astype(float) - x) ** 2).mean(axis=0)
    assert err(heavy)[3] < err(plain)[3] and err(heavy)[0] > err(plain)[0]


def test_registry_builds_quantizers():
    assert {"tree", "tree-greedy"} <= set(QUANTIZERS)
    vq = make_quantizer("tree", 10, weights=None, random_state=0, branching=4)
    assert isinstance(vq, TreeVQ) and vq.strategy == "mary" and vq.branching == 4
    assert make_quantizer("tree-greedy", 10).strategy == "greedy"
    with pytest.raises(ValueError):
        make_quantizer("nope", 10)


def test_bad_parameters_fail_at_fit():
    x = clustered(n=100, seed=14)
    with pytest.raises(ValueError):
        TreeVQ(10, strategy="other").fit(x)
    with pytest.raises(ValueError):
        TreeVQ(10, weights=np.ones(3)).fit(x)
    with pytest.raises(ValueError):
        TreeVQ(10).fit(x).transform(x, search="nearest")
