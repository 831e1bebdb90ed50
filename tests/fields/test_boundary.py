"""The baked signed distance to the silhouette (lftools.fields.boundary) against analytic answers."""
import numpy as np
import pytest

from lftools.fields.bake import cast, raycasting_scene
from lftools.fields.boundary import band_cells, bake_boundary, dequantize_boundary, quantize_boundary, requantize_boundary
from lftools.fields.slabs import make_slabs, model_box
from lftools.scene.meshes import load_mesh
from lftools.scene.model import Model

R = 0.5


def sphere_slab(st=(1, 1), uv=(32, 32)):
    model = Model(name="ball", procedural={"kind": "sphere", "radius": R, "resolution": 160})
    mesh = load_mesh(model)
    c, h = model_box(*mesh.bounds)
    slab = make_slabs(c, h, ["+z"], uv, st, 2.0)["+z"]
    scene = raycasting_scene(mesh)
    o, d, _ = slab.grid_rays()
    hit = np.isfinite(cast(scene, o.reshape(-1, 3), d.reshape(-1, 3))["t_hit"]).reshape(slab.shape)
    return scene, slab, hit


def test_sphere_silhouette_distance_matches_the_analytic_circle():
    # From an st point S on the slab axis at distance D, a sphere of radius r around the uv
    # plane's centre has a circular silhouette in the uv plane of radius rho = r D / sqrt(D² - r²).
    scene, slab, hit = sphere_slab()
    sdf = bake_boundary(scene, slab, hit, radius_cells=4.0)[0, 0]
    us, vs = slab.sample_coords("uv")
    cell = max(2 * slab.uv_half / np.asarray(slab.uv_res))
    D = slab.distance
    rho = R * D / np.sqrt(D * D - R * R)
    exact = (rho - np.hypot(us[:, None], vs[None, :])) / cell
    near, far = np.abs(exact) < 1.4, (np.abs(exact) >= 1.4) & (np.abs(exact) < 3.5)
    assert near.sum() > 100 and far.sum() > 100
    # The crossings are bisected to 1/128 cell; the polyline through them cuts the circle
    # of ~9 cells radius by its sagitta (~1/72 cell); the polygonal sphere (160 segments) is
    # within 2e-4 r of the analytic one.
    assert np.abs(sdf[near] - exact[near]).max() <= 0.03
    assert np.abs(sdf[far] - exact[far]).max() <= 0.03
    np.testing.assert_array_equal(np.abs(sdf[np.abs(exact) > 4.1]), 4.0)  # beyond the clamp


def test_a_straight_edge_is_placed_to_the_bisection_and_moves_with_the_view():
    """A box face seen from every st sample: its silhouette in the uv plane is a rectangle,
    whose edges shift with the view by parallax; the distance along the middle row of each
    view is the analytic distance to the nearer edge (straight: no chord error)."""
    model = Model(name="plate", procedural={"kind": "box", "size": [1.0, 0.6, 0.2]})
    mesh = load_mesh(model)
    c, h = model_box(*mesh.bounds)
    slab = make_slabs(c, h, ["+z"], (24, 16), (3, 3), 2.0)["+z"]
    scene = raycasting_scene(mesh)
    o, d, _ = slab.grid_rays()
    hit = np.isfinite(cast(scene, o.reshape(-1, 3), d.reshape(-1, 3))["t_hit"]).reshape(slab.shape)
    sdf = bake_boundary(scene, slab, hit)
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    cell = max(2 * slab.uv_half / np.asarray(slab.uv_res))
    D = slab.distance  # the box is centred on the origin, the uv plane is z = 0, the st plane z = D
    j = np.argmin(np.abs(vs))
    checked = 0
    for s in range(3):
        for t in range(3):
            # the box edge (x, z), z = ±0.1, seen from (ss[s], D) crosses z = 0 at ss + (x - ss) D / (D - z);
            # the silhouette is the outer of the top and bottom edges' images
            k = D / (D - np.array([0.1, -0.1]))
            left, right = (ss[s] + (-0.5 - ss[s]) * k).min(), (ss[s] + (0.5 - ss[s]) * k).max()
            # an edge beyond the outer samples has no crossing in the grid: its side is unknown
            want = np.minimum(us - left if left > us[0] else np.inf, right - us if right < us[-1] else np.inf) / cell
            sel = np.abs(want) < 1.9
            err = np.abs(sdf[s, t, sel, j] - want[sel])
            assert err.max() <= 1 / 128 + 1e-3, (s, t, err.max())
            checked += sel.sum()
    assert checked >= 30


def test_sign_is_the_baked_hit_flag_and_the_clamp_holds():
    scene, slab, hit = sphere_slab(st=(4, 4), uv=(24, 24))
    sdf = bake_boundary(scene, slab, hit, radius_cells=2.0)
    np.testing.assert_array_equal(sdf > 0, hit)
    assert np.abs(sdf).max() <= 2.0
    assert (np.abs(sdf) >= 1e-3).all()


def test_a_chunk_of_st_views_bakes_alone_as_in_the_whole_slab():
    """Streaming: st rows s0 … (and columns t0 …) baked with only their own hit flags give
    the whole slab's values for those views (every view is independent of the others)."""
    scene, slab, hit = sphere_slab(st=(5, 3), uv=(20, 20))
    whole = bake_boundary(scene, slab, hit)
    rows = [bake_boundary(scene, slab, hit[s0:s0 + 2], s0=s0) for s0 in range(0, 5, 2)]
    np.testing.assert_array_equal(np.concatenate(rows), whole)
    cols = [bake_boundary(scene, slab, hit[3:4, t0:t0 + 2], s0=3, t0=t0) for t0 in range(0, 3, 2)]
    np.testing.assert_array_equal(np.concatenate(cols, axis=1), whole[3:4])


def test_band_is_the_cells_next_to_a_change():
    hit = np.zeros((1, 1, 5, 5), bool)
    hit[0, 0, 2, 2] = True
    band = band_cells(hit)[0, 0]
    want = np.zeros((5, 5), bool)
    want[2, 2] = want[1, 2] = want[3, 2] = want[2, 1] = want[2, 3] = True
    np.testing.assert_array_equal(band, want)


def draws(radius):
    rng = np.random.default_rng(7)  # the values drawn depend on the seed; the bounds do not
    x = rng.uniform(-1.5 * radius, 1.5 * radius, 10_000).astype(np.float32)
    x[x == 0] = 1e-3
    return x


@pytest.mark.parametrize("bits,radius", [(1, 2.0), (4, 2.0), (8, 4.0)])
def test_quantisation_keeps_the_sign(bits, radius):
    x = draws(radius)
    back = dequantize_boundary(quantize_boundary(x, bits=bits, radius_cells=radius), bits=bits, radius_cells=radius)
    np.testing.assert_array_equal(back > 0, x > 0)


@pytest.mark.parametrize("bits,radius", [(4, 2.0), (8, 4.0)])
def test_quantisation_rounds_within_half_a_step_inside_the_clamp(bits, radius):
    x = draws(radius)
    back = dequantize_boundary(quantize_boundary(x, bits=bits, radius_cells=radius), bits=bits, radius_cells=radius)
    step = 2 * radius / ((1 << bits) - 1)
    inside = (np.abs(x) <= radius) & (np.abs(x) >= step / 2)  # nearer 0 the sign wins over rounding
    assert inside.sum() > 1000
    assert np.abs(back[inside] - x[inside]).max() <= step / 2 + 1e-6
    np.testing.assert_allclose(np.abs(back[np.abs(x) > radius]), radius, rtol=1e-6)  # the end codes are ±radius


@pytest.mark.parametrize("bits,to_bits,radius", [(8, 6, 2.0), (8, 1, 2.0), (6, 4, 4.0), (8, 8, 2.0)])
def test_requantised_codes_keep_the_sign_and_land_within_half_a_coarse_step(bits, to_bits, radius):
    """Every code of `bits` bits (all of them, so none is left out) as a `to_bits`-bit code:
    the hit flag (top bit) is unchanged, and its distance is the old one to within half a
    coarse step, the sign-forced codes next to 0 included (they stand for ±half a step)."""
    q = np.arange(1 << bits, dtype=np.uint8)
    r = requantize_boundary(q, bits=bits, to_bits=to_bits, radius_cells=radius)
    assert r.dtype == np.uint8 and int(r.max()) < (1 << to_bits)
    np.testing.assert_array_equal(r >= (1 << (to_bits - 1)), q >= (1 << (bits - 1)))
    step = 2 * radius / ((1 << to_bits) - 1)
    d, back = dequantize_boundary(q, bits=bits, radius_cells=radius), dequantize_boundary(r, bits=to_bits, radius_cells=radius)
    assert np.abs(back - d).max() <= step / 2 + 1e-6
    if to_bits == bits:
        np.testing.assert_array_equal(r, q)
    with pytest.raises(ValueError, match="cannot become"):
        requantize_boundary(q, bits=bits, to_bits=bits + 1, radius_cells=radius)
