"""read_fields(packed=True) and load_light_fields' single checksum pass (lftools.fields.container,
lftools.fields.load, lftools.containers).

The packed read gives every slab's arrays as views of three shared arrays in the numba
renderer's layout; its values are checked here against the datasets as h5py reads them (the
independent answer), for the frozen fixtures of every version (tests/data/fields_v1.h5 ..
fields_v3.h5) and for a file of the current version written here with both diffuse kinds,
16-bit depth and boundary codes. Every bad fields file of the corpus (tests/data/bad) is
refused with the message the plain read gives, and the corrupt ones never kill the process.
No randomness except the seeded bytes of the CRC test (numpy default_rng(5)).
"""
import json
import os
import zlib
from pathlib import Path

import h5py
import numpy as np
import pytest

from lftools.errors import ContainerError
from lftools.fields.container import FIELDS_VERSION, Fields, read_fields, write_fields
from lftools.fields.load import load_light_fields

DATA = Path(__file__).resolve().parents[1] / "data"
BAD = DATA / "bad"
MANIFEST = json.loads((BAD / "MANIFEST.json").read_text())
KEYS = ("ambient", "diffuse", "depth", "boundary")


@pytest.fixture(scope="module")
def current(tmp_path_factory):
    """A current-version file: a ratio ball, a normal floor with 12-bit depth, boundary codes."""
    from lftools.scene import tiny
    from lftools.scene.tiny import bake_doc

    models = {"ball": tiny.ball(0.5, uv=12, st=4, texture=None), "floor": tiny.floor(3.0, uv=16, depth_bits=12, texture=None)}
    objects = {"ball": {"model": "ball", "translation": [0.0, 0.5, 0.0]}, "floor": {"model": "floor", **tiny.FLOOR_POSE}}
    doc = tiny.scene_doc(models, objects, {"lamp": tiny.point_light([1.0, 2.0, 1.0])},
                         tiny.camera([0.0, 1.0, 3.0], [0.0, 0.4, 0.0], resolution=(32, 24)), [{}])
    _, fields, _ = bake_doc(doc)
    path = tmp_path_factory.mktemp("packed") / "fields.h5"
    write_fields(path, fields)
    return path


def files(current):
    return [DATA / f"fields_v{v}.h5" for v in (1, 2, 3)] + [current]


def test_the_current_file_has_what_the_packed_read_must_handle(current):
    f = read_fields(current)
    assert f.attrs["version"] == FIELDS_VERSION
    kinds = {mf.diffuse_kind for mf in f.models.values()}
    assert kinds == {"ratio", "normal"}
    assert {sf.depth.dtype for mf in f.models.values() for sf in mf.slabs.values()} == {np.dtype(np.uint8), np.dtype(np.uint16)}
    assert any(sf.boundary is not None for mf in f.models.values() for sf in mf.slabs.values())


@pytest.mark.parametrize("which", range(4), ids=["v1", "v2", "v3", "current"])
def test_packed_arrays_are_the_datasets_as_h5py_reads_them(current, which):
    path = files(current)[which]
    got = read_fields(path, packed=True)
    plain = read_fields(path)
    assert list(got.models) == list(plain.models)
    with h5py.File(path, "r") as f:
        for m, mf in got.models.items():
            assert list(mf.slabs) == list(plain.models[m].slabs)
            for s, sf in mf.slabs.items():
                h = f["models"][m]["slabs"][s]
                for k in KEYS:
                    a = getattr(sf, k)
                    if k not in h:
                        assert a is None and getattr(plain.models[m].slabs[s], k) is None
                        continue
                    want = h[k][()]
                    assert a.dtype == want.dtype and a.shape == want.shape, (m, s, k)
                    np.testing.assert_array_equal(a, want)
                    np.testing.assert_array_equal(a, getattr(plain.models[m].slabs[s], k))
                assert (sf.depth_offset, sf.depth_scale, sf.depth_bits) == (plain.models[m].slabs[s].depth_offset,
                                                                            plain.models[m].slabs[s].depth_scale,
                                                                            plain.models[m].slabs[s].depth_bits)
                assert got.packed.holds(m, s, sf)
    assert plain.packed is None


def test_the_shared_arrays_are_the_renderer_layout(current):
    """chan = R, G, B, diffuse (a ratio's second byte 0), depth 16-bit codes, bnd the codes,
    each slab at its offsets; every ray of the file is in them once."""
    f = read_fields(current, packed=True)
    p = f.packed
    rays = sum(sf.slab.rays for mf in f.models.values() for sf in mf.slabs.values())
    assert p.chan.shape == (rays, 5) and p.depth.shape == (rays,) and p.depth.dtype == np.uint16
    for m, mf in f.models.items():
        for s, sf in mf.slabs.items():
            off, boff = p.offsets[m, s]
            n = sf.slab.rays
            np.testing.assert_array_equal(p.chan[off:off + n, :3], sf.ambient.reshape(n, 3))
            dif = sf.diffuse.reshape(n, -1)
            np.testing.assert_array_equal(p.chan[off:off + n, 3:3 + dif.shape[1]], dif)
            if mf.diffuse_kind == "ratio":
                assert not p.chan[off:off + n, 4].any()
            np.testing.assert_array_equal(p.depth[off:off + n], sf.depth.reshape(-1).astype(np.uint16))
            if sf.boundary is not None:
                np.testing.assert_array_equal(p.bnd[boff:boff + n], sf.boundary.reshape(-1))


def test_a_replaced_array_is_no_longer_held(current):
    f = read_fields(current, packed=True)
    sf = f.models["ball"].slabs["+x"]
    assert f.packed.holds("ball", "+x", sf)
    sf.ambient = sf.ambient.copy()
    assert not f.packed.holds("ball", "+x", sf)


def test_load_packed_is_the_packed_read_and_verifies_the_checksum_once(current, monkeypatch):
    import lftools.containers as C

    calls = []
    real = C._crc_after_userblock

    def counting(fh):
        calls.append(1)
        return real(fh)

    monkeypatch.setattr(C, "_crc_after_userblock", counting)
    for packed in (False, True):
        calls.clear()
        got = load_light_fields(current, packed=packed)
        assert len(calls) == 1, packed
        assert (got.packed is not None) == packed
    want = read_fields(current)
    for m, mf in got.models.items():
        for s, sf in mf.slabs.items():
            for k in KEYS:
                a, b = getattr(sf, k), getattr(want.models[m].slabs[s], k)
                assert (a is None) == (b is None)
                if a is not None:
                    np.testing.assert_array_equal(a, b)


def test_the_checksum_is_zlib_crc32():
    from lftools.containers import crc32

    data = np.random.default_rng(5).integers(0, 256, 3 << 20, dtype=np.uint8).tobytes()
    assert crc32(data) == zlib.crc32(data)
    crc = 0
    for i in range(0, len(data), 1 << 18):
        crc = crc32(data[i:i + (1 << 18)], crc)
    assert crc == zlib.crc32(data)
    assert crc32(b"") == zlib.crc32(b"") == 0


FIELDS_BAD = [c for c in MANIFEST["bad"] if c["reader"] == "fields"]


@pytest.mark.parametrize("case", FIELDS_BAD, ids=lambda c: c["file"])
def test_every_bad_fields_file_is_refused_as_the_plain_read_refuses_it(case):
    path = BAD / case["file"]
    with pytest.raises(ContainerError) as plain:
        read_fields(path)
    with pytest.raises(ContainerError) as packed:
        read_fields(path, packed=True)
    assert str(packed.value) == str(plain.value)
    try:
        load_light_fields(path)
    except ContainerError as e:
        with pytest.raises(ContainerError) as loaded_packed:
            load_light_fields(path, packed=True)
        assert str(loaded_packed.value) == str(e)
    else:  # a valid container of the other kind (`lftools render` reads both)
        assert case["file"] == "fields_is_compressed.h5"
        load_light_fields(path, packed=True)


@pytest.mark.parametrize("case", [c for c in MANIFEST["crash"] if c["reader"] == "fields"], ids=lambda c: c["file"])
def test_a_corrupt_fields_file_never_kills_a_packed_read(case):
    pid = os.fork()
    if pid == 0:  # child
        import faulthandler

        faulthandler.disable()
        try:
            load_light_fields(BAD / case["file"], packed=True)
        except BaseException:
            pass
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    assert not os.WIFSIGNALED(status)
    with pytest.raises(ContainerError, match="checksum mismatch"):
        load_light_fields(BAD / case["file"], packed=True)


def test_a_huge_declared_grid_allocates_nothing_and_is_refused_as_the_plain_read_refuses_it(tmp_path, current, monkeypatch):
    """uv_res of 2**20 × 2**20 with matching datasets declared but not stored: the slabs
    declare more rays than the file holds, so the packed read allocates no shared arrays and
    refuses the file with the plain read's message."""
    import lftools.fields.container as FC
    from lftools.containers import seal

    p = tmp_path / "huge.h5"
    p.write_bytes(current.read_bytes())
    with h5py.File(p, "r+") as f:
        h = f["models/ball/slabs/+x"]
        n = 1 << 20
        h.attrs["uv_res"] = np.array([n, n])
        ns, nt = (int(x) for x in h.attrs["st_res"])
        for key, tail in (("ambient", (3,)), ("diffuse", ()), ("depth", ()), ("boundary", ())):
            del h[key]
            h.create_dataset(key, shape=(ns, nt, n, n) + tail, dtype=np.uint8, chunks=(1, 1, 64, 64) + tail)
    seal(p)
    made = []
    monkeypatch.setattr(FC, "PackedRays", lambda *a: made.append(a))
    with pytest.raises(ContainerError) as plain:
        read_fields(p)
    with pytest.raises(ContainerError) as packed:
        read_fields(p, packed=True)
    assert str(packed.value) == str(plain.value) and "the file stores 0 of them" in str(plain.value)
    assert made == []
