"""The near-lossless depth stream (block depth 'near', lftools.codec.depthcode): exact at
delta 0, every decoded code within delta of the input otherwise (checked against the input
itself), MISS exactly where the hit flags say, chunks of s rows that decode on their own,
and in the container: the same colour as the lossless side stream (the same VQ), the depth
within delta, damaged streams refused in one line naming the stream."""
import h5py
import numpy as np
import pytest

from lftools.codec.blocks import BlockSpec
from lftools.codec.compress import _block
from lftools.codec.container import Codec, compress_model, decode_compressed, decode_model, read_compressed, write_compressed
from lftools.codec.container import CompressedFields
from lftools.codec.depthcode import ALPHABET, CONTEXTS, decode_near, decode_near_chunk, encode_near, near_chunks, s_ranges
from lftools.codec.entropy import unpack_counts
from lftools.errors import ConfigError, ContainerError
from lftools.fields.bake import bake_model
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, Model


def smooth_depth(rng, shape, miss, *, noise=2):
    """Depth codes of a tilted plane with noise and holes: smooth where hit, like a bake."""
    s, t, u, v = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    d = (40 + 3 * u + 2 * v + s - t + rng.integers(-noise, noise + 1, shape)).clip(0, miss - 1)
    hit = rng.random(shape) > 0.2
    return np.where(hit, d, miss).astype(np.uint8 if miss <= 255 else np.uint16), hit


@pytest.mark.parametrize("delta", [0, 1, 2, 5])
@pytest.mark.parametrize("s_rows", [0, 2])
def test_round_trip_bound_on_random_data(delta, s_rows):
    rng = np.random.default_rng(delta * 10 + s_rows)
    for depth, hit in (smooth_depth(rng, (5, 3, 9, 7), 255), (rng.integers(0, 256, (3, 4, 6, 5)).astype(np.uint8), None)):
        hit = depth != 255 if hit is None else hit
        data, rec = encode_near(depth, hit, delta, 255, s_rows)
        out = decode_near(data, hit, delta, 255, s_rows, np.uint8)
        np.testing.assert_array_equal(out, rec)  # the encoder's reconstruction is what the decoder gives
        err = np.abs(out.astype(np.int64) - depth.astype(np.int64))[hit]
        assert err.max() <= delta
        if delta == 0:
            np.testing.assert_array_equal(out, depth)
        assert (out[~hit] == 255).all() and (out[hit] < 255).all()


def test_sixteen_bit_codes_and_escapes():
    """Residuals beyond the directly coded ones (12-bit codes jumping by hundreds) go
    through the escape segment and still decode within delta."""
    rng = np.random.default_rng(3)
    miss = 4095
    depth = rng.integers(0, miss, (2, 2, 8, 8)).astype(np.uint16)
    hit = np.ones(depth.shape, bool)
    for delta in (0, 3):
        data, _ = encode_near(depth, hit, delta, miss)
        (table, _), = near_chunks(data, 1)
        counts = unpack_counts(table, CONTEXTS * ALPHABET).reshape(CONTEXTS, ALPHABET)
        assert counts[:, -1].sum() > 0  # escapes were coded
        out = decode_near(data, hit, delta, miss, 0, np.uint16)
        assert out.dtype == np.uint16 and np.abs(out.astype(np.int64) - depth).max() <= delta


def test_each_chunk_decodes_on_its_own():
    rng = np.random.default_rng(7)
    depth, hit = smooth_depth(rng, (7, 2, 6, 6), 255)
    data, rec = encode_near(depth, hit, 1, 255, s_rows=3)
    ranges = s_ranges(7, 3)
    chunks = near_chunks(data, len(ranges))
    assert [r.start for r in ranges] == [0, 3, 6] and len(chunks) == 3
    last = decode_near_chunk(*chunks[2], hit[6:], 1, 255)
    np.testing.assert_array_equal(np.where(hit[6:], last, 255), rec[6:])


def test_smooth_depth_costs_fewer_bits_with_a_larger_delta():
    rng = np.random.default_rng(1)
    depth, hit = smooth_depth(rng, (4, 4, 16, 16), 255, noise=3)
    sizes = [len(encode_near(depth, hit, d, 255)[0]) for d in (0, 1, 2, 4)]
    assert sizes == sorted(sizes, reverse=True) and sizes[-1] < sizes[0] / 2


@pytest.mark.parametrize("cut", ["short", "padded", "table"])
def test_damaged_streams_are_errors(cut):
    rng = np.random.default_rng(2)
    depth, hit = smooth_depth(rng, (3, 3, 6, 6), 255)
    data, _ = encode_near(depth, hit, 1, 255)
    bad = {"short": data[:-4], "padded": data + bytes(4), "table": data[:8] + data[9:]}[cut]
    with pytest.raises(ValueError, match="near depth"):
        decode_near(bad, hit, 1, 255, 0, np.uint8)
    other = hit.copy()
    other[0, 0, 0, 0] = ~other[0, 0, 0, 0]
    with pytest.raises(ValueError, match="near depth: the table counts"):
        decode_near(data, other, 1, 255, 0, np.uint8)


def test_block_option_names_the_depth_coding():
    assert _block("2,2,2,2:near3") == BlockSpec((2, 2, 2, 2), "near", 3)
    assert _block("80:side") == BlockSpec((2, 2, 2, 2), "side") and _block("20") == BlockSpec((2, 2, 1, 1))
    for bad in ("80:far", "2,2,1,1:near99"):
        with pytest.raises(ConfigError, match="--block"):
            _block(bad)
    with pytest.raises(ValueError, match="needs coverage 'stream'"):
        Codec(BlockSpec((2, 2, 2, 2), "near", 1), 8, coverage="vq")


def ball():
    m = Model(name="Ball", procedural={"kind": "sphere", "radius": 0.1},
              bake=BakeSettings(slabs=("+x", "-z"), uv=(8, 8), st=(4, 4)))
    return bake_model(m, load_mesh(m))


@pytest.fixture(scope="module")
def near_file(tmp_path_factory):
    mf = ball()
    cm = compress_model(mf, Codec(BlockSpec((2, 2, 2, 2), "near", 2), 16, coverage="stream", indices="context"))
    path = tmp_path_factory.mktemp("near") / "near.h5"
    write_compressed(path, CompressedFields({"Ball": cm}, "near"))
    return mf, cm, path


def test_container_round_trip_keeps_colour_of_the_side_stream_and_depth_within_delta(near_file):
    mf, cm, path = near_file
    side = decode_model(compress_model(mf, Codec(BlockSpec((2, 2, 2, 2), "side"), 16)))
    dec = decode_compressed(path).models["Ball"]
    for n, sf in mf.slabs.items():
        d = dec.slabs[n]
        np.testing.assert_array_equal(d.hit, sf.hit)
        assert np.abs(d.depth.astype(int) - sf.depth.astype(int))[sf.hit].max() <= 2
        np.testing.assert_array_equal(d.ambient, side.slabs[n].ambient)  # the same colour VQ
    assert cm.stored_bytes()["side"] == sum(len(cs.side_depth) for cs in cm.slabs.values()) > 0
    with h5py.File(path) as f:
        ds = f["models/Ball/slabs/+x/near_depth"]
        assert ds.attrs["codec"] == "near-ans" and ds.attrs["s_rows"] == 0


def test_a_damaged_near_stream_in_the_container_is_one_line(near_file, tmp_path):
    import zlib

    from lftools.containers import seal

    _, _, path = near_file
    p = tmp_path / "bad.h5"
    p.write_bytes(path.read_bytes())
    with h5py.File(p, "r+") as f:
        data = f["models/Ball/slabs/+x/near_depth"][()].tobytes()[:-4]
        attrs = dict(f["models/Ball/slabs/+x/near_depth"].attrs)
        del f["models/Ball/slabs/+x/near_depth"]
        ds = f.create_dataset("models/Ball/slabs/+x/near_depth", data=np.frombuffer(data, np.uint8))
        ds.attrs.update({**attrs, "crc32": zlib.crc32(data)})
    seal(p)
    read_compressed(p)
    with pytest.raises(ContainerError, match=r"bad.h5: models/Ball/slabs/\+x/near_depth: near depth: ") as e:
        decode_compressed(p)
    assert "\n" not in str(e.value)


def test_rate_control_candidates_and_the_near_stream_s_bound(near_file):
    from lftools.codec.rate import ShapeFacts, candidate_shapes

    mf, cm, _ = near_file
    shapes = candidate_shapes(BlockSpec((2, 2, 2, 2)), mf, (4, 1))
    assert shapes == [BlockSpec((2, 2, 2, 2)), BlockSpec((2, 2, 2, 2), "near", 4), BlockSpec((2, 2, 2, 2), "near", 1),
                      BlockSpec((2, 2, 2, 2), "side"), BlockSpec((2, 2, 1, 1)), BlockSpec((2, 2, 1, 1), "near", 4),
                      BlockSpec((2, 2, 1, 1), "near", 1), BlockSpec((2, 2, 1, 1), "side")]
    # the bound a near shape is skipped by is the stream the container stores, whatever K
    assert ShapeFacts(mf).bound_bytes(cm.codec.block) == cm.stored_bytes()["side"]
