"""Slab geometry: coverage of random rays through the box, plane/grid round trips."""
import numpy as np
from hypothesis import given, settings, strategies as st

from lftools.fields.slabs import choose_slab, make_slabs, model_box, oct_decode, oct_encode

ALL = ("+x", "-x", "+y", "-y", "+z", "-z")


@settings(max_examples=60, deadline=None)
@given(hx=st.floats(0.01, 2), hy=st.floats(0.01, 2), hz=st.floats(0.01, 2), seed=st.integers(0, 2**31 - 1),
       dist=st.floats(1.05, 4))
def test_random_rays_through_box_land_inside_uv_grid(hx, hy, hz, seed, dist):
    # Results depend on the seed only through the rays drawn; every seed must pass.
    rng = np.random.default_rng(seed)
    c, h = model_box([-hx, -hy, -hz], [hx, hy, hz])
    slabs = make_slabs(c + 0.3, h, ALL, (16, 16), (8, 8), dist)
    p = c + 0.3 + rng.uniform(-1, 1, (500, 3)) * h  # points inside the box
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = p - 10 * d
    idx, names = choose_slab(d, slabs)
    assert (idx >= 0).all()
    for k, name in enumerate(names):
        sel = idx == k
        s = slabs[name]
        u, v, ss, tt, _ = s.intersect(o[sel], d[sel])
        gu, gv, gs, gt = s.to_grid(u, v, ss, tt)
        eps = 1e-9
        assert (gu >= -0.5 - eps).all() and (gu <= s.uv_res[0] - 0.5 + eps).all()
        assert (gv >= -0.5 - eps).all() and (gv <= s.uv_res[1] - 0.5 + eps).all()
        assert (gs >= -0.5 - eps).all() and (gs <= s.st_res[0] - 0.5 + eps).all()
        assert (gt >= -0.5 - eps).all() and (gt <= s.st_res[1] - 0.5 + eps).all()


def test_grid_rays_map_back_to_their_samples():
    c, h = model_box([0, 0, 0], [1, 2, 0.5])
    for name, s in make_slabs(c, h, ALL, (6, 4), (3, 5), 2.0).items():
        o, d, length = s.grid_rays()
        u, v, ss, tt, lam = s.intersect(o.reshape(-1, 3), d.reshape(-1, 3))
        gu, gv, gs, gt = s.to_grid(u, v, ss, tt)
        S, T, U, V = np.meshgrid(*[np.arange(n) for n in s.shape], indexing="ij")
        np.testing.assert_allclose(gu, U.ravel(), atol=1e-9)
        np.testing.assert_allclose(gv, V.ravel(), atol=1e-9)
        np.testing.assert_allclose(gs, S.ravel(), atol=1e-9)
        np.testing.assert_allclose(gt, T.ravel(), atol=1e-9)
        np.testing.assert_allclose(lam, length.ravel(), atol=1e-9)
        # rays travel away from the viewer's side: sign * d_a < 0
        assert (s.sign * d[..., s.axis] < 0).all()


def test_slab_choice_is_dominant_axis_with_all_slabs():
    c, h = model_box([-1, -1, -1], [1, 1, 1])
    slabs = make_slabs(c, h, ALL, (4, 4), (4, 4), 2.0)
    d = np.array([[-1, 0.2, 0.1], [0.1, 0.9, -0.3], [0, 0, 1.0]])
    idx, names = choose_slab(d, slabs)
    assert [names[i] for i in idx] == ["+x", "-y", "-z"]


def test_fewer_slabs_pick_the_most_head_on_or_none():
    c, h = model_box([-1, -1, -1], [1, 1, 1])
    slabs = make_slabs(c, h, ("+z",), (4, 4), (1, 1), 2.0)
    idx, _ = choose_slab(np.array([[-1.0, 0, -0.2], [0, 0, 1.0]]), slabs)
    assert idx.tolist() == [0, -1]


def test_octahedral_round_trip():
    rng = np.random.default_rng(1)
    n = rng.normal(size=(1000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.testing.assert_allclose(oct_decode(oct_encode(n)), n, atol=1e-12)
    # 8-bit storage: the angle error stays below ~1 degree
    q = np.rint((oct_encode(n) + 1) * 127.5) / 127.5 - 1
    assert np.degrees(np.arccos(np.clip((oct_decode(q) * n).sum(1), -1, 1))).max() < 1.0
