"""The checks of lftools.containers, through read_fields, on files crafted here: every size
the file states is checked against what the file stores before anything is allocated, and
nothing outside the file is ever read. Each file is a valid fields container of a tiny
procedural box (4×4 uv, 2×2 st, baked here) edited with h5py; no randomness.
"""
import h5py
import numpy as np
import pytest

from lftools.containers import seal
from lftools.errors import ContainerError
from lftools.fields.bake import bake_model
from lftools.fields.container import Fields, read_fields, write_fields
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, Model

SLAB = "models/cube/slabs/+x"


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    m = Model("cube", procedural={"kind": "box", "size": [1.0, 0.5, 0.25]},
              bake=BakeSettings(slabs=("+x", "-z"), uv=(4, 4), st=(2, 2)))
    path = tmp_path_factory.mktemp("f") / "f.h5"
    write_fields(path, Fields({"cube": bake_model(m, load_mesh(m))}, scene_name="tiny"))
    return path.read_bytes()


def crafted(tmp_path, valid, edit, name="f.h5"):
    """The file edited with h5py, then sealed again (a correct whole-file checksum): only
    the checks under test can refuse it."""
    p = tmp_path / name
    p.write_bytes(valid)
    with h5py.File(p, "r+") as f:
        edit(f)
    seal(p)
    return p


def refused(path, match):
    with pytest.raises(ContainerError, match=match) as e:
        read_fields(path)
    msg = str(e.value)
    assert msg.startswith(f"{path.name}: ") and "\n" not in msg, msg
    return msg


def test_the_valid_file_reads(tmp_path, valid):
    f = read_fields(crafted(tmp_path, valid, lambda f: None))
    assert f.models["cube"].slabs["+x"].ambient.shape == (2, 2, 4, 4, 3)


def test_a_huge_declared_grid_without_its_bytes_is_refused_before_allocating(tmp_path, valid):
    """uv_res of 2**20 × 2**20 with a matching dataset that HDF5 can declare without storing
    (chunked, no chunk written): 12.6 TB of ambient that the 100 kB file cannot hold."""
    def edit(f):
        h = f[SLAB]
        n = 1 << 20
        h.attrs["uv_res"] = np.array([n, n])
        for key, tail in (("ambient", (3,)), ("diffuse", ()), ("depth", ())):
            del h[key]
            h.create_dataset(key, shape=(2, 2, n, n) + tail, dtype=np.uint8, chunks=(1, 1, 64, 64) + tail)
    msg = refused(crafted(tmp_path, valid, edit), r"ambient: declares 13194139533312 bytes, the file stores 0 of them")
    assert msg.startswith("f.h5: models/cube/slabs/+x/ambient:")


def test_a_dataset_missing_a_chunk_is_refused(tmp_path, valid):
    def edit(f):
        h = f[SLAB]
        a = h["depth"][()]
        del h["depth"]
        ds = h.create_dataset("depth", shape=a.shape, dtype=a.dtype, chunks=(1, 1, 4, 4))
        ds[0] = a[0]  # the chunks of s = 1 are never written (HDF5 would hand back fill values)
    refused(crafted(tmp_path, valid, edit), r"depth: declares 64 bytes, the file stores 32 of them")


def test_filtered_external_and_linked_data_are_refused(tmp_path, valid):
    def gzip(f):
        a = f[SLAB]["ambient"][()]
        del f[SLAB]["ambient"]
        f[SLAB].create_dataset("ambient", data=a, compression="gzip")
    refused(crafted(tmp_path, valid, gzip, "gz.h5"), r"ambient: stored through HDF5 filters")

    (tmp_path / "outside.bin").write_bytes(bytes(64))
    def external(f):
        del f[SLAB]["depth"]
        f[SLAB].create_dataset("depth", shape=(2, 2, 4, 4), dtype=np.uint8, external=[(str(tmp_path / "outside.bin"), 0, 64)])
    refused(crafted(tmp_path, valid, external, "ext.h5"), r"\+x/depth: stored in external files")

    other = tmp_path / "other.h5"
    other.write_bytes(valid)
    def link(f):
        del f["models"]
        f["models"] = h5py.ExternalLink(str(other), "/models")
    refused(crafted(tmp_path, valid, link, "link.h5"), r"link.h5: models: a ExternalLink \(only members stored in this file")

    def soft(f):
        del f[SLAB]["depth"]
        f[SLAB]["depth"] = h5py.SoftLink(f"/{SLAB}/diffuse")
    refused(crafted(tmp_path, valid, soft, "soft.h5"), r"\+x/depth: a SoftLink")


def test_attributes_are_typed_and_sized_before_they_are_read(tmp_path, valid):
    cases = [
        (lambda f: f[SLAB].attrs.__setitem__("uv_res", np.zeros(5000, np.int64)), r"\+x: attribute uv_res: 5000 elements stored, at most 2"),
        (lambda f: f[SLAB].attrs.__setitem__("uv_res", np.array([4, 0])), r"attribute uv_res: 0 must be >= 1"),
        (lambda f: f[SLAB].attrs.__setitem__("st_res", np.array([2.0, 2.0])), r"attribute st_res: expected an integer, got dtype float64"),
        (lambda f: f[SLAB].attrs.__setitem__("distance", np.nan), r"attribute distance: \[nan\] is not finite"),
        (lambda f: f[SLAB].attrs.__setitem__("depth_miss", 254), r"attribute depth_miss: 254, but depth_bits 8 make it 255"),
        (lambda f: f["models/cube"].attrs.__setitem__("diffuse_kind", "shiny"), r"attribute diffuse_kind: 'shiny' is not one of 'ratio', 'normal'"),
        (lambda f: f["models/cube"].attrs.__setitem__("bake", "[1, 2]"), r"attribute bake: expected a JSON dict, got list"),
        (lambda f: f["models/cube"].attrs.__setitem__("center", np.array([0.0, 0.0])), r"attribute center: shape \(2,\), expected \(3,\)"),
        (lambda f: f.attrs.__setitem__("version", "1"), r"f.h5: attribute version: expected an integer, got '1'"),
        (lambda f: f.attrs.__setitem__("version", 0), r"lftools-fields version 0 does not exist"),
        (lambda f: f.move("models/cube/slabs/+x", "models/cube/slabs/+w"), r"models/cube/slabs/\+w: slab name '\+w' is not one of"),
    ]
    for edit, match in cases:
        refused(crafted(tmp_path, valid, edit), match)


def test_an_older_version_is_read_and_a_newer_one_refused(tmp_path, valid):
    from lftools.fields.container import FIELDS_VERSION

    def newer(f):
        f.attrs["version"] = FIELDS_VERSION + 1
    refused(crafted(tmp_path, valid, newer), rf"version {FIELDS_VERSION + 1} is not supported \(this lftools reads versions 1 to {FIELDS_VERSION}\)")


def test_a_version_1_file_rewritten_is_a_sealed_file_of_the_newest_version_with_the_same_fields(tmp_path):
    """formats/fields.md: rewrite a version-1 file to get its checksum."""
    from pathlib import Path

    from lftools.containers import CHECKSUM_MAGIC
    from lftools.fields.container import FIELDS_VERSION

    old = read_fields(Path(__file__).resolve().parents[1] / "data" / "fields_v1.h5")
    write_fields(tmp_path / "new.h5", old)
    assert (tmp_path / "new.h5").read_bytes().startswith(CHECKSUM_MAGIC)
    new = read_fields(tmp_path / "new.h5")
    assert new.attrs["version"] == FIELDS_VERSION and old.attrs["version"] == 1
    for s, a in old.models["cube"].slabs.items():
        for k in ("ambient", "diffuse", "depth"):
            np.testing.assert_array_equal(getattr(new.models["cube"].slabs[s], k), getattr(a, k))


def test_the_checksum_header_is_verified_before_hdf5_sees_the_file(tmp_path, valid, monkeypatch):
    """A damaged file never reaches h5py: h5py.File is replaced by a trap here."""
    import lftools.containers as C

    assert valid.startswith(C.CHECKSUM_MAGIC) and valid[C.USERBLOCK:C.USERBLOCK + 8] == C.HDF5_SIGNATURE
    cases = {
        "flip.h5": (lambda b: b[:-1] + bytes([b[-1] ^ 1]), r"checksum mismatch: the file is damaged"),
        "cut.h5": (lambda b: b[: len(b) - 1000], rf"not a readable HDF5 file \(truncated: {len(valid) - 1000} of {len(valid)} bytes\)"),
        "long.h5": (lambda b: b + b"\0", r"not a readable HDF5 file \(1 bytes after its end\)"),
        "header.h5": (lambda b: b[:30] + b"X" + b[31:], r"damaged checksum header"),
        "padding.h5": (lambda b: b[:300] + b"\1" + b[301:], r"damaged checksum header"),
        "zeroed.h5": (lambda b: bytes(C.USERBLOCK) + b[C.USERBLOCK:], r"damaged checksum header"),
        "head.h5": (lambda b: b[:200], rf"not a readable HDF5 file \(truncated: 200 of {len(valid)} bytes\)"),
        "stub.h5": (lambda b: b[:40], r"not a readable HDF5 file \(truncated: 40 bytes, within its checksum header\)"),
        "tiny.h5": (lambda b: b[:10], r"not a readable HDF5 file \(neither an HDF5 signature nor an lftools checksum header"),
    }

    def trap(*a, **k):
        raise AssertionError("h5py.File called on an unverified file")

    monkeypatch.setattr(h5py, "File", trap)
    for name, (damage, match) in cases.items():
        p = tmp_path / name
        p.write_bytes(damage(valid))
        refused(p, match)


def test_a_sealed_version_file_without_its_header_is_refused(tmp_path, valid):
    """The HDF5 part of a version-2-or-later file moved to byte 0 (as if the header were cut
    off by hand): readable HDF5, but not what version 2 and later write."""
    from lftools.fields.container import FIELDS_VERSION

    import lftools.containers as C

    p = tmp_path / "bare.h5"
    with h5py.File(p, "w") as f:  # the same content, written without a user block
        with h5py.File(crafted(tmp_path, valid, lambda f: None, "src.h5"), "r") as g:
            for k, v in g.attrs.items():
                f.attrs[k] = v
            g.copy("models", f)
    assert p.read_bytes().startswith(C.HDF5_SIGNATURE)
    refused(p, rf"bare.h5: lftools-fields version {FIELDS_VERSION} without its checksum header \(damaged\)")


def test_boundary_codes_are_checked_against_the_depth(tmp_path, valid):
    """formats/fields.md, version 3: the boundary's top bit is the hit flag; a file where one
    ray's code says hit and its depth says MISS (or the other way) is refused in one line."""
    f = read_fields(crafted(tmp_path, valid, lambda f: None))
    sf = f.models["cube"].slabs["+x"]
    assert sf.boundary_bits == 8 and sf.boundary.dtype == np.uint8
    np.testing.assert_array_equal(sf.boundary >= 128, sf.hit)
    miss = np.argwhere(~sf.hit)[0]

    def flip(f):
        b = f[SLAB]["boundary"][()]
        b[tuple(miss)] = 200
        f[SLAB]["boundary"][...] = b
    msg = refused(crafted(tmp_path, valid, flip, "flip.h5"), r"flip\.h5: models/cube/slabs/\+x/boundary: 1 of 64 samples disagree, "
                  rf"first at \[{', '.join(map(str, miss))}\]: the boundary code says hit, the depth says MISS$")
    assert "Traceback" not in msg


@pytest.mark.parametrize("edit,match", [
    (lambda h: h.attrs.__setitem__("boundary_bits", 9), r"attribute boundary_bits: 9 outside 1\.\.8"),
    (lambda h: h.attrs.__setitem__("boundary_radius_cells", 0.0), r"attribute boundary_radius_cells: 0\.0 must be positive"),
    (lambda h: h.attrs.__setitem__("boundary_factor", 4), r"attribute boundary_factor: 4 must be odd"),
    (lambda h: h.attrs.__delitem__("boundary_refine_steps"), r"attribute boundary_refine_steps: missing"),
    (lambda h: h.attrs.__setitem__("boundary_bits", 4), r"boundary: boundary code \d+ beyond the 15 of 4-bit codes"),
])
def test_boundary_attributes_are_checked(tmp_path, valid, edit, match):
    refused(crafted(tmp_path, valid, lambda f: edit(f[SLAB])), match)


@pytest.mark.parametrize("dtype,shape,match", [
    (np.uint16, (2, 2, 4, 4), r"boundary: dtype uint16, expected uint8"),
    (np.uint8, (2, 2, 4, 3), r"boundary: shape \(2, 2, 4, 3\), expected \(2, 2, 4, 4\)"),
])
def test_boundary_dtype_and_shape_are_checked(tmp_path, valid, dtype, shape, match):
    def edit(f):
        del f[SLAB]["boundary"]
        f[SLAB]["boundary"] = np.zeros(shape, dtype)
    refused(crafted(tmp_path, valid, edit), match)


def test_a_boundary_in_a_version_2_file_is_refused(tmp_path, valid):
    refused(crafted(tmp_path, valid, lambda f: f.attrs.__setitem__("version", 2)),
            r"models/cube/slabs/\+x/boundary: a boundary dataset in a version-2 file \(boundary data exists since version 3\)")


def test_raw_bytes_count_the_boundary_bits(tmp_path, valid):
    """ModelFields.raw_bytes: 5 B per ray (ratio, 8-bit depth) + boundary_bits / 8 per ray of
    each slab that has boundary data; `lftools info --json` reports the boundary MB."""
    import json
    import subprocess
    import sys
    from dataclasses import replace
    from pathlib import Path

    p = crafted(tmp_path, valid, lambda f: None)
    mf = read_fields(p).models["cube"]
    rays = {s: sf.slab.rays for s, sf in mf.slabs.items()}
    assert mf.raw_bytes == 6 * sum(rays.values()) and mf.bytes_per_ray == 6
    mf.slabs["-z"] = replace(mf.slabs["-z"], boundary=None, boundary_bits=0)
    mf.slabs["+x"] = replace(mf.slabs["+x"], boundary_bits=4)
    assert mf.boundary_bytes == rays["+x"] / 2 and mf.raw_bytes == 5 * sum(rays.values()) + rays["+x"] / 2
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-m", "lftools.cli", "info", str(p), "--json"], capture_output=True, text=True,
                         env={"PYTHONPATH": str(root), "PATH": ""}, check=True).stdout
    m = json.loads(out)["models"][0]
    assert m["boundary_mb"] == pytest.approx(sum(rays.values()) / 1e6) and m["stored_mb"] == pytest.approx(6 * sum(rays.values()) / 1e6)
