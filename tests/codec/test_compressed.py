"""The compressed container: write → read → decode gives the quantised fields (raw models
exactly), with the metadata of the fields container; coverage survives; sizes are the bytes
stored; wrong format, version or a truncated file are one-line ContainerErrors.

Fields are baked here from procedural meshes (a sphere, a plane) at tiny resolutions with
lftools.fields.bake; k-means seeds are fixed by Codec.seed, so the results depend on nothing else.
"""
import h5py
import numpy as np
import pytest

from lftools.fields.bake import bake_model
from lftools.codec.blocks import BlockSpec, channel_weights, slab_to_blocks
from lftools.codec.container import (COMPRESSED_FORMAT, COMPRESSED_VERSION, Codec, compress_fields, compress_model, decode_compressed,
                                decode_model, read_compressed, write_compressed)
from lftools.codec.entropy import get_coder, unpack_counts
from lftools.containers import seal
from lftools.fields.container import ContainerError, Fields, read_fields, write_fields
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, Model


def baked(name="Ball", kind="sphere", slabs=("+x", "-z"), uv=(8, 8), st=(4, 4), diffuse="ratio", depth_bits=8):
    proc = {"kind": "sphere", "radius": 0.1} if kind == "sphere" else {"kind": "plane", "size": [1.0, 0.5]}
    m = Model(name=name, procedural=proc, bake=BakeSettings(slabs=slabs, uv=uv, st=st, diffuse=diffuse, depth_bits=depth_bits))
    return bake_model(m, load_mesh(m))


@pytest.fixture(scope="module")
def scene_fields():
    models = {"Ball": baked(), "Flat": baked("Flat", kind="plane", slabs=("+z",), uv=(16, 8), st=(1, 1)),
              "Raw": baked("Raw", slabs=("+y",), uv=(4, 4), st=(2, 2))}
    return Fields(models=models, scene_name="tiny", attrs={"ambient": np.array([0.1, 0.2, 0.3]), "scene_file": "x.toml"})


CODECS = {"Ball": Codec("80", 64), "Flat": Codec("20", 16), "Raw": Codec("80", 0)}


@pytest.fixture(scope="module")
def container(tmp_path_factory, scene_fields):
    cf = compress_fields(scene_fields, CODECS)
    path = tmp_path_factory.mktemp("c") / "compressed.h5"
    write_compressed(path, cf)
    return path, cf


def assert_same_structure(a: Fields, b: Fields):
    assert set(a.models) == set(b.models) and a.scene_name == b.scene_name
    for n, ma in a.models.items():
        mb = b.models[n]
        for k in ("bounds_min", "bounds_max", "center", "half"):
            np.testing.assert_array_equal(getattr(ma, k), getattr(mb, k))
        assert ma.diffuse_kind == mb.diffuse_kind and ma.bake == mb.bake and list(ma.slabs) == list(mb.slabs)
        for s, sa in ma.slabs.items():
            sb = mb.slabs[s]
            assert sa.slab == sb.slab
            assert (sa.depth_offset, sa.depth_scale, sa.depth_bits) == (sb.depth_offset, sb.depth_scale, sb.depth_bits)
            for key in ("ambient", "diffuse", "depth"):
                x, y = getattr(sa, key), getattr(sb, key)
                assert x.shape == y.shape and x.dtype == y.dtype, (n, s, key)


def test_round_trip_gives_the_quantised_fields(container, scene_fields, tmp_path):
    path, cf = container
    fields_path = tmp_path / "fields.h5"
    write_fields(fields_path, scene_fields)
    ref = read_fields(fields_path)
    dec = decode_compressed(path)
    assert_same_structure(dec, ref)
    assert dec.attrs["format"] == COMPRESSED_FORMAT
    np.testing.assert_array_equal(dec.attrs["ambient"], ref.attrs["ambient"])
    assert dec.attrs["scene_file"] == "x.toml"
    for n, cm in cf.models.items():
        mem = decode_model(cm)  # what compress measured
        for s, sf in dec.models[n].slabs.items():
            for key in ("ambient", "diffuse", "depth"):
                np.testing.assert_array_equal(getattr(sf, key), getattr(mem.slabs[s], key))
    for s, sf in dec.models["Raw"].slabs.items():  # raw: exact
        for key in ("ambient", "diffuse", "depth"):
            np.testing.assert_array_equal(getattr(sf, key), getattr(ref.models["Raw"].slabs[s], key))


def test_coverage_survives_quantisation(container, scene_fields):
    _, cf = container
    for n, cm in cf.models.items():
        dec = decode_model(cm)
        for s, sf in scene_fields.models[n].slabs.items():
            np.testing.assert_array_equal(dec.slabs[s].hit, sf.hit)
            assert (dec.slabs[s].ambient[~sf.hit] == 0).all()


def test_decoded_blocks_are_the_chosen_codewords(scene_fields):
    from lftools.codec.blocks import slab_to_blocks
    from lftools.codec.container import chunk_decoders, decode_chunk_codes, slab_skip

    cm = compress_model(scene_fields.models["Ball"], Codec("80", 32))
    decoders = chunk_decoders(cm)
    for s, cs in cm.slabs.items():
        idx = np.concatenate([decode_chunk_codes(cm, s, c, decoders, slab_skip(cm, s)).idx for c in range(len(cs.chunks))])
        b = slab_to_blocks(decode_model(cm).slabs[s], "80", fill=False)
        # Re-blocking the decoded slab gives back the stored codewords (MISS colour is 0 in both).
        np.testing.assert_array_equal(b.vectors[~b.empty], cm.codebook[idx])


def test_enough_codewords_is_lossless_up_to_the_depth_map(scene_fields):
    mf = scene_fields.models["Ball"]
    cm = compress_model(mf, Codec("80", 100000))
    dec = decode_model(cm)
    for s, sf in mf.slabs.items():
        np.testing.assert_array_equal(dec.slabs[s].ambient, sf.ambient)
        np.testing.assert_array_equal(dec.slabs[s].diffuse, sf.diffuse)
        assert np.abs(dec.slabs[s].depth.astype(int) - sf.depth.astype(int)).max() <= 1
    assert cm.stats["psnr_rgb"] == float("inf")


def test_stored_sizes_are_the_bytes_in_the_file(container):
    from lftools.codec.table import container_table

    path, _ = container
    cf = read_compressed(path)
    rows = {r["object"]: r for r in container_table(cf)}
    with h5py.File(path, "r") as f:
        for n, g in f["models"].items():
            stored = 0
            def add(_, obj):
                nonlocal stored
                if isinstance(obj, h5py.Dataset):
                    stored += obj.size * obj.dtype.itemsize
            g.visititems(add)
            assert stored == round(rows[n]["total_coded_mb"] * 1e6), n


def test_side_depth_preset_and_normals_and_16_bit_depth():
    mf = baked("Flat", kind="plane", slabs=("+z",), uv=(16, 8), st=(1, 1))
    cm = compress_model(mf, Codec("16", 8))
    dec = decode_model(cm)
    for s, sf in mf.slabs.items():
        np.testing.assert_array_equal(dec.slabs[s].depth, sf.depth)  # depth beside the vector: lossless
    mf = baked(diffuse="normal", depth_bits=12)
    cm = compress_model(mf, Codec("20", 16))
    dec = decode_model(cm)
    for s, sf in mf.slabs.items():
        d = dec.slabs[s]
        assert d.diffuse.shape == sf.diffuse.shape and d.depth.dtype == np.uint16
        np.testing.assert_array_equal(d.hit, sf.hit)


def test_block_is_clamped_to_a_one_by_one_st_grid(container):
    _, cf = container
    assert cf.models["Flat"].codec.block == BlockSpec((2, 2, 1, 1))
    cm = compress_model(baked("Flat", kind="plane", slabs=("+z",), uv=(16, 8), st=(1, 1)), Codec("80", 8))
    assert cm.codec.block.shape == (2, 2, 1, 1) and cm.dim == 20


def test_seeded_compression_is_deterministic(scene_fields):
    a = compress_model(scene_fields.models["Ball"], Codec("80", 32, seed=5))
    b = compress_model(scene_fields.models["Ball"], Codec("80", 32, seed=5))
    assert a.codebook_blob == b.codebook_blob and [c.index for c in a.slabs.values()] == [c.index for c in b.slabs.values()]


def _stored_indices(cm) -> np.ndarray:
    """The codeword index of every coded vector, decoded from the model's index streams
    (each slab's chunk by chunk, with the model's static frequency table)."""
    coder, counts = get_coder(cm.codec.coder), unpack_counts(cm.counts_blob, len(cm.codebook))
    return np.concatenate([coder.decode(cs.part(c, "index"), int(cs.chunks[c, 0]), counts)
                           for cs in cm.slabs.values() for c in range(len(cs.chunks))])


def test_full_search_codec(scene_fields):
    """search='full' stores every training vector's nearest codeword: the training set's
    distortion (weighted squared error, brute force over the codebook here, in float64) is
    the minimum for every vector, and no more than the tree's greedy descent (beam 1) on the
    same codebook. Block '16' (side depth) has no coverage repair and no canonical zeroing:
    the stored codebook is the trained one. (The field PSNR is no such measure: on this
    ball at K = 8 full search has 4% less distortion and 0.9 dB less field PSNR.)"""
    mf = scene_fields.models["Ball"]
    tree, full = (compress_model(mf, Codec("16", 8, params={"beam": 1}, search=s)) for s in ("tree", "full"))
    np.testing.assert_array_equal(tree.codebook, full.codebook)  # one training (same seed), two searches
    spec = full.codec.block
    X = np.concatenate([b.vectors[~b.empty] for b in (slab_to_blocks(sf, spec) for sf in mf.slabs.values())])
    X = X.astype(np.float64)
    assert len(X) > 4 * len(full.codebook)  # the whole training set (below train_size: no sample)
    w = channel_weights(spec, mf.diffuse_kind, full.codec.weights)
    every = (((X[:, None, :] - full.codebook[None].astype(np.float64)) ** 2) * w).sum(axis=2)  # (N, K)
    d_full = every[np.arange(len(X)), _stored_indices(full)]
    d_tree = every[np.arange(len(X)), _stored_indices(tree)]
    np.testing.assert_array_equal(d_full, every.min(axis=1))
    assert d_full.sum() <= d_tree.sum()
    assert (d_tree > d_full).any()  # the descent is not exhaustive: the comparison can fail


def test_wrong_kind_version_and_truncation_are_one_line_errors(container, scene_fields, tmp_path):
    path, _ = container
    fields_path = tmp_path / "fields.h5"
    write_fields(fields_path, scene_fields)
    with pytest.raises(ContainerError, match="not an lftools-compressed container"):
        read_compressed(fields_path)
    bumped = tmp_path / "newer.h5"
    bumped.write_bytes(path.read_bytes())
    with h5py.File(bumped, "r+") as f:
        f.attrs["version"] = COMPRESSED_VERSION + 1
    seal(bumped)  # a well-formed newer file, not a damaged one
    with pytest.raises(ContainerError, match=f"version {COMPRESSED_VERSION + 1} is not supported"):
        decode_compressed(bumped)
    data = path.read_bytes()
    for cut in (len(data) // 2, len(data) - 100, 64):
        bad = tmp_path / f"cut{cut}.h5"
        bad.write_bytes(data[:cut])
        with pytest.raises(ContainerError) as e:
            decode_compressed(bad)
        assert "\n" not in str(e.value)
    with pytest.raises(ContainerError, match="no such file"):
        read_compressed(tmp_path / "absent.h5")


def test_a_damaged_stream_is_detected(container, tmp_path):
    path, _ = container
    bad = tmp_path / "flip.h5"
    bad.write_bytes(path.read_bytes())
    with h5py.File(bad, "r+") as f:
        ds = f["models/Ball/slabs/+x/index"]
        a = ds[()]
        a[len(a) // 2] ^= 0xFF
        ds[...] = a
    with pytest.raises(ContainerError, match=r"flip.h5: checksum mismatch: the file is damaged"):
        read_compressed(bad)  # the whole-file checksum
    seal(bad)
    with pytest.raises(ContainerError, match=r"flip.h5: models/Ball/slabs/\+x/index: checksum mismatch"):
        read_compressed(bad)  # the stream's own CRC-32, for a file sealed after the damage


@pytest.mark.parametrize("version", range(1, COMPRESSED_VERSION + 1))
def test_frozen_file_of_every_version_still_opens_and_decodes_the_same(version):
    """tests/data/compressed_vN.h5: a 2-model file (sphere, 4×4 uv, 2×2 st; K = 8 and raw)
    written by version N (tests/data/make_golden.py); the digest of its decoded arrays was
    recorded when version 1 was made, and version 2 (the same recipe) decodes to it too."""
    import hashlib
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "data" / f"compressed_v{version}.h5"
    f = decode_compressed(path)
    assert f.attrs["version"] == version
    assert f.scene_name == "golden" and f.attrs["scene_file"] == "golden.toml"
    assert {n: list(m.slabs) for n, m in f.models.items()} == {"Ball": ["+x", "-z"], "Raw": ["+y"]}
    h = hashlib.sha256()
    for n in sorted(f.models):
        for s in sorted(f.models[n].slabs):
            sf = f.models[n].slabs[s]
            assert sf.depth.shape == (2, 2, 4, 4) and sf.ambient.dtype == np.uint8
            for k in ("ambient", "diffuse", "depth"):
                h.update(getattr(sf, k).tobytes())
    assert h.hexdigest() == "501cdeb5fc5c02b85c169704ec1dd9a04afb349d4f2c42014983c9685d8b6dbe"
    cf = read_compressed(path)
    assert cf.models["Ball"].codewords <= 8 and cf.models["Raw"].raw
