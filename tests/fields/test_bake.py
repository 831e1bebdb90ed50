"""Bake against analytic answers, and the fields container's round trip and errors."""
import h5py
import numpy as np
import pytest

from lftools.fields.bake import bake_model
from lftools.containers import seal
from lftools.fields.container import ContainerError, Fields, read_fields, write_fields
from lftools.scene.meshes import load_mesh, texture_factor
from lftools.scene.model import BakeSettings, Model, Texture


@pytest.fixture(scope="module")
def sphere():
    # A finely tessellated unit sphere: tessellation error ~ 1 - cos(pi/400) ~ 3e-5 m.
    m = Model("ball", procedural={"kind": "sphere", "radius": 1.0, "resolution": 400},
              bake=BakeSettings(uv=(24, 24), st=(8, 8)))
    return m, bake_model(m, load_mesh(m))


def analytic_sphere(slab):
    o, d, length = slab.grid_rays()
    b = (o * d).sum(-1)
    disc = b * b - ((o * o).sum(-1) - 1)
    th = -b - np.sqrt(np.maximum(disc, 0))
    p = o + th[..., None] * d
    return disc > 0, th - length, np.clip(-(p * d).sum(-1), 0, 1), d


def test_sphere_depth_and_ratio_within_one_quantisation_step(sphere):
    _, mf = sphere
    assert set(mf.slabs) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    for name, sf in mf.slabs.items():
        hit, depth, cos, d = analytic_sphere(sf.slab)
        a = sf.slab.axis
        reach = np.sqrt(1 - d[..., a] ** 2) / np.abs(d[..., a]) <= 1.25  # rays a lookup can reach
        # Away from grazing incidence (where the tessellated silhouette departs from the
        # analytic sphere) the hit/miss pattern is exact.
        clear = reach & ((cos > 0.05) | ~hit)
        assert np.array_equal(sf.hit[clear], hit[clear]), name
        both = clear & hit & sf.hit
        err_depth = np.abs(sf.depth_m()[both] - depth[both]) / sf.depth_scale
        err_ratio = np.abs(sf.diffuse[both] / 255.0 - cos[both]) * 255
        assert err_depth.max() <= 1.0, (name, err_depth.max())
        assert err_ratio.max() <= 1.0, (name, err_ratio.max())
        assert (sf.ambient[~sf.hit] == 0).all() and (sf.diffuse[~sf.hit] == 0).all()


def test_textured_plane_reproduces_its_texture():
    tex = Texture(kind="checker", scale=0.25, colors=((0.9, 0.1, 0.1), (0.1, 0.2, 0.9)))
    m = Model("tile", procedural={"kind": "plane", "size": [2.0, 1.0], "resolution": 1}, color=(1, 1, 1), texture=tex,
              bake=BakeSettings(slabs=("+z",), uv=(64, 32), st=(1, 1), diffuse="normal"))
    mf = bake_model(m, load_mesh(m))
    sf = mf.slabs["+z"]
    us, vs = sf.slab.sample_coords("uv")
    pts = np.stack(list(np.meshgrid(us, vs, indexing="ij")) + [np.zeros((64, 32))], axis=-1).reshape(-1, 3)
    pts[:, :2] += sf.slab.center[:2]
    want = np.rint(texture_factor(tex, pts) * 255).reshape(64, 32, 3)
    inside = (np.abs(pts[:, 0]) < 1).reshape(64, 32) & (np.abs(pts[:, 1]) < 0.5).reshape(64, 32)
    got = sf.ambient[0, 0]
    assert sf.hit[0, 0][inside].all()
    np.testing.assert_array_equal(got[inside], want[inside])
    # stored normal is +z everywhere on the plane
    from lftools.fields.slabs import oct_decode

    n = oct_decode(sf.diffuse[0, 0][inside].reshape(-1, 2) / 127.5 - 1)
    assert np.allclose(n, [0, 0, 1], atol=0.01)


def _tiny_fields():
    m = Model("cube", procedural={"kind": "box", "size": [1.0, 0.5, 0.25]}, bake=BakeSettings(uv=(4, 4), st=(2, 2)))
    return Fields({"cube": bake_model(m, load_mesh(m))}, scene_name="tiny", attrs={"ambient": np.array([0.1, 0.2, 0.3])})


def test_container_round_trip(tmp_path):
    f = _tiny_fields()
    write_fields(tmp_path / "f.h5", f)
    g = read_fields(tmp_path / "f.h5")
    assert g.scene_name == "tiny" and list(g.models) == ["cube"]
    np.testing.assert_array_equal(g.attrs["ambient"], [0.1, 0.2, 0.3])
    a, b = f.models["cube"], g.models["cube"]
    assert a.diffuse_kind == b.diffuse_kind and a.bake == b.bake
    for k in ("bounds_min", "bounds_max", "center", "half"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    for name in a.slabs:
        sa, sb = a.slabs[name], b.slabs[name]
        assert sa.slab == sb.slab
        for k in ("ambient", "diffuse", "depth"):
            np.testing.assert_array_equal(getattr(sa, k), getattr(sb, k))
            assert getattr(sa, k).dtype == getattr(sb, k).dtype
        assert (sa.depth_offset, sa.depth_scale, sa.depth_bits) == (sb.depth_offset, sb.depth_scale, sb.depth_bits)


FROZEN_FIELDS = {
    1: "730657fa2f0e8a9e4109c700788af5b907ecb6bb7b6dbcdbb54f1968e21f231b",
    2: "a96080ec92cdc9b16ea6c863b544365098fe61e590c324d5a45ae882fbe14422",
}
"""sha256 of the decoded arrays of tests/data/fields_vN.h5 (tests/data/make_golden.py's
`digest`): version 2 printed by make_golden.py when the file was made; version 1 as the
reader of lftools at commit 42c0cee (before the shared reader) read it."""


@pytest.mark.parametrize("version", sorted(FROZEN_FIELDS))
def test_frozen_file_of_every_version_still_opens(version):
    import hashlib
    from pathlib import Path

    from lftools.fields.container import FIELDS_VERSION

    assert sorted(FROZEN_FIELDS) == list(range(1, FIELDS_VERSION + 1))  # one frozen file per version
    g = read_fields(Path(__file__).resolve().parents[1] / "data" / f"fields_v{version}.h5")
    assert g.attrs["version"] == version and g.models["cube"].slabs["+x"].ambient.shape == (2, 2, 4, 4, 3)
    h = hashlib.sha256()
    for s in sorted(g.models["cube"].slabs):
        for k in ("ambient", "diffuse", "depth"):
            h.update(getattr(g.models["cube"].slabs[s], k).tobytes())
    assert h.hexdigest() == FROZEN_FIELDS[version]


def test_wrong_version_other_kind_truncated_fail_with_one_line(tmp_path):
    write_fields(tmp_path / "f.h5", _tiny_fields())
    with h5py.File(tmp_path / "f.h5", "r+") as f:
        f.attrs["version"] = 99
    seal(tmp_path / "f.h5")  # a well-formed newer file, not a damaged one
    with pytest.raises(ContainerError, match=r"f\.h5: lftools-fields version 99 is not supported") as e:
        read_fields(tmp_path / "f.h5")
    assert "\n" not in str(e.value)
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(ContainerError, match="not an lftools-fields container"):
        read_fields(tmp_path / "other.h5")
    write_fields(tmp_path / "g.h5", _tiny_fields())
    data = (tmp_path / "g.h5").read_bytes()
    (tmp_path / "t.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(ContainerError, match="t.h5") as e:
        read_fields(tmp_path / "t.h5")
    assert "\n" not in str(e.value)
    with pytest.raises(ContainerError, match="no such file"):
        read_fields(tmp_path / "missing.h5")


def test_write_is_atomic_when_interrupted(tmp_path, monkeypatch):
    path = tmp_path / "f.h5"
    write_fields(path, _tiny_fields())
    before = path.read_bytes()
    import lftools.fields.container as lf

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(lf, "write_slab_meta", boom)
    with pytest.raises(KeyboardInterrupt):
        write_fields(path, _tiny_fields())
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["f.h5"]


@pytest.mark.parametrize("diffuse", ["ratio", "normal"])
def test_numba_bake_matches_the_numpy_reference(diffuse):
    """lftools.fields.bake_kernels (ray generation + hit shading in numba) against the numpy path."""
    from lftools.fields.bake import bake_slab, raycasting_scene
    from lftools.fields.slabs import make_slabs, model_box

    m = Model("ball", procedural={"kind": "sphere", "radius": 0.5, "resolution": 40},
              texture=Texture(kind="checker", scale=0.13, colors=((0.9, 0.2, 0.1), (0.1, 0.4, 0.8))),
              bake=BakeSettings(uv=(16, 16), st=(6, 6), diffuse=diffuse))
    mesh = load_mesh(m)
    c, h = model_box(*mesh.bounds)
    rs = raycasting_scene(mesh)
    for name, slab in make_slabs(c, h, ("+x", "-y", "+z"), (16, 12), (6, 4), 2.0).items():
        a = bake_slab(rs, mesh, m, slab, diffuse=diffuse)
        b = bake_slab(rs, mesh, m, slab, diffuse=diffuse, engine="numpy")
        assert a.hit.sum() > 1000
        np.testing.assert_array_equal(a.depth == a.depth_miss, b.depth == b.depth_miss)
        assert (a.depth_offset, a.depth_scale) == pytest.approx((b.depth_offset, b.depth_scale), rel=1e-6)
        for k in ("ambient", "diffuse", "depth"):
            x, y = getattr(a, k).astype(int), getattr(b, k).astype(int)
            # float32 rays vs float64 rays: a code may differ by one at a rounding tie
            assert np.abs(x - y).max() <= 1 and (x != y).mean() < 1e-3, (name, k)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
@pytest.mark.parametrize("kind", ["stripes", "checker"])
def test_both_bake_engines_shade_a_plane_as_the_closed_form(engine, kind):
    """Albedo × solid texture, the ratio cos θ and the octahedral normal of a flat tile, from
    each bake engine, against closed forms written out here (not lftools.shading's)."""
    from lftools.fields.bake import bake_slab, raycasting_scene
    from lftools.fields.slabs import make_slabs, model_box

    c0, c1 = np.array([0.9, 0.8, 0.2]), np.array([0.2, 0.5, 0.9])
    tex = Texture(kind=kind, scale=0.25, axis=0, colors=(tuple(c0), tuple(c1)))
    m = Model("tile", procedural={"kind": "plane", "size": [2.0, 1.0], "resolution": 1}, color=(1, 1, 1), texture=tex)
    mesh = load_mesh(m)
    c, h = model_box(*mesh.bounds)
    slab = make_slabs(c, h, ("+z",), (64, 32), (1, 1), 2.0)["+z"]
    rs = raycasting_scene(mesh)
    us, vs = slab.sample_coords("uv")
    x, y = np.meshgrid(us + slab.center[0], vs + slab.center[1], indexing="ij")  # (64, 32): the hits on z = 0
    inside = (np.abs(x) < 1) & (np.abs(y) < 0.5)
    if kind == "stripes":
        w = 0.5 + 0.5 * np.sin(2 * np.pi * x / 0.25)
    else:  # uv samples sit at odd multiples of 1/64 m, never on a cell boundary
        w = ((np.floor(x / 0.25) + np.floor(y / 0.25)) % 2)
    want_albedo = np.rint((c0 * (1 - w[..., None]) + c1 * w[..., None]) * 255)
    st = slab.plane_point("st", *[a[0] for a in slab.sample_coords("st")])  # the one st sample
    dist = np.sqrt((x - st[0]) ** 2 + (y - st[1]) ** 2 + st[2] ** 2)
    want_ratio = np.rint(st[2] / dist * 255)  # cos θ between the +z normal and the ray from st
    ratio = bake_slab(rs, mesh, m, slab, diffuse="ratio", engine=engine)
    normal = bake_slab(rs, mesh, m, slab, diffuse="normal", engine=engine)
    assert ratio.hit[0, 0][inside].all() and inside.sum() > 1500
    for got, want in ((ratio.ambient[0, 0], want_albedo), (ratio.diffuse[0, 0], want_ratio)):
        err = np.abs(got[inside].astype(int) - want[inside])
        # ±1 only at a rounding tie of the float32 hit point (measured: none, every sample exact)
        assert err.max() <= 1 and (err > 0).mean() < 1e-2
    # +z is octahedral (0, 0), stored as rint(127.5) = 128 in both bytes
    assert (normal.diffuse[0, 0][inside] == 128).all()
    np.testing.assert_array_equal(normal.ambient, ratio.ambient)
