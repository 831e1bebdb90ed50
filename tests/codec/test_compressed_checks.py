"""The compressed container's reader on files crafted here: every size and count the file
states (grids, block counts, stream lengths, codebook rows) is checked against the others
and against the file before it is used, every coded stream must be consumed exactly, and a
defect common to both containers gets the same message from both readers.

Crafted streams get a fresh CRC-32, so only these checks can catch them (a CRC covers
damage on disk, not a writer that stored the wrong thing). Fields are baked from procedural
meshes at tiny resolutions; k-means is seeded by Codec.seed, so nothing else varies.
"""
import json
import zlib

import h5py
import numpy as np
import pytest

from lftools.codec.container import Codec, compress_fields, decode_compressed, read_compressed, write_compressed
from lftools.codec.entropy import get_coder, pack_counts, unpack_counts, zstd_compress
from lftools.containers import seal
from lftools.errors import ContainerError
from lftools.fields.bake import bake_model
from lftools.fields.container import Fields, read_fields, write_fields
from lftools.fields.load import load_light_fields
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, Model

BALL = "models/Ball"
SLAB = "models/Ball/slabs/+x"


def baked(name, kind="sphere", slabs=("+x", "-z"), uv=(8, 8), st=(4, 4)):
    proc = {"kind": "sphere", "radius": 0.1} if kind == "sphere" else {"kind": "plane", "size": [1.0, 0.5]}
    m = Model(name=name, procedural=proc, bake=BakeSettings(slabs=slabs, uv=uv, st=st))
    return bake_model(m, load_mesh(m))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """(compressed bytes, fields bytes): Ball (vq, K 16), Flat (vq, depth beside the
    vectors), Raw (stored raw; the same bake as the fields container's Raw)."""
    d = tmp_path_factory.mktemp("c")
    fields = Fields({"Ball": baked("Ball"), "Flat": baked("Flat", kind="plane", slabs=("+z",), uv=(16, 8), st=(1, 1)),
                     "Raw": baked("Raw", slabs=("+y",), uv=(4, 4), st=(2, 2))}, scene_name="checks")
    cf = compress_fields(fields, {"Ball": Codec("80", 16, chunk_blocks=1), "Flat": Codec("16", 8, chunk_blocks=1), "Raw": Codec("80", 0)})
    write_compressed(d / "c.h5", cf)
    write_fields(d / "f.h5", fields)
    return (d / "c.h5").read_bytes(), (d / "f.h5").read_bytes()


def crafted(tmp_path, data, edit, name="c.h5"):
    """The file edited with h5py, then sealed again: a well-formed file with a correct
    whole-file checksum, as if a writer had written it so."""
    p = tmp_path / name
    p.write_bytes(data)
    with h5py.File(p, "r+") as f:
        edit(f)
    seal(p)
    return p


def put_blob(f, path, data: bytes):
    """Replace a stream by `data`, keeping its attributes, with a valid CRC-32."""
    attrs = dict(f[path].attrs)
    del f[path]
    ds = f.create_dataset(path, data=np.frombuffer(data, np.uint8))
    for k, v in attrs.items():
        ds.attrs[k] = v
    ds.attrs["crc32"] = zlib.crc32(data)


def blob(f, path) -> bytes:
    return f[path][()].tobytes()


def chunk_streams(f, slab) -> tuple[list, np.ndarray]:
    """A slab's index chunk streams and its chunk table (symbols, index and coverage bytes)."""
    table = np.frombuffer(blob(f, f"{slab}/chunks"), "<u4").reshape(-1, 3).astype(np.int64)
    data, ends = blob(f, f"{slab}/index"), np.cumsum(table[:, 1])
    return [data[e - n:e] for e, n in zip(ends, table[:, 1])], table


def put_chunks(f, slab, streams: list, table: np.ndarray):
    """Replace a slab's index by these chunk streams, with a chunk table that agrees (bytes;
    symbols as given): a consistent file as a writer could have made it."""
    table = table.copy()
    table[:, 1] = [len(x) for x in streams]
    put_blob(f, f"{slab}/index", b"".join(streams))
    put_blob(f, f"{slab}/chunks", table.astype("<u4").tobytes())


def decode_error(path, match) -> str:
    read_compressed(path)  # the container itself reads: the defect is in what a stream decodes to
    with pytest.raises(ContainerError, match=match) as e:
        decode_compressed(path)
    msg = str(e.value)
    assert msg.startswith(f"{path.name}: ") and "\n" not in msg, msg
    return msg


def read_error(path, match) -> str:
    with pytest.raises(ContainerError, match=match) as e:
        read_compressed(path)
    msg = str(e.value)
    assert msg.startswith(f"{path.name}: ") and "\n" not in msg, msg
    return msg


def test_the_valid_file_decodes(tmp_path, files):
    f = decode_compressed(crafted(tmp_path, files[0], lambda f: None))
    assert set(f.models) == {"Ball", "Flat", "Raw"}


def test_an_index_stream_that_ends_early_but_passes_its_crc_is_an_error(tmp_path, files):
    def edited(change):
        def edit(f):
            streams, table = chunk_streams(f, SLAB)
            c = int(np.flatnonzero(table[:, 0] > 0)[0])
            streams[c] = change(streams[c])
            put_chunks(f, SLAB, streams, table)
        return edit
    msg = decode_error(crafted(tmp_path, files[0], edited(lambda x: x[:-4])), r"does not end with its \d+ symbols")
    assert msg.startswith("c.h5: models/Ball/slabs/+x/index: chunk 0: ans stream:"), msg
    decode_error(crafted(tmp_path, files[0], edited(lambda x: x + b"\x01\x00\x00\x00")),
                 r"\+x/index: chunk 0: ans stream: does not end with its")


def test_a_chunk_table_that_disagrees_with_its_streams_is_an_error(tmp_path, files):
    def longer(f):
        streams, table = chunk_streams(f, SLAB)
        table[0, 1] += 4
        put_blob(f, f"{SLAB}/chunks", table.astype("<u4").tobytes())
    read_error(crafted(tmp_path, files[0], longer), r"\+x/chunks: sums \(\d+, \d+, 0\) of symbols, index, coverage; "
                                                    r"the slab's blocks and streams make")

    def moved(f):
        """A symbol moved from chunk 0 to chunk 1: the sums agree, the skip map does not."""
        streams, table = chunk_streams(f, SLAB)
        table[0, 0] -= 1
        table[1, 0] += 1
        put_blob(f, f"{SLAB}/chunks", table.astype("<u4").tobytes())
    decode_error(crafted(tmp_path, files[0], moved), r"\+x/skip: chunk 0: \d+ coded blocks, the chunk table says \d+")



def test_a_skip_map_of_the_wrong_length_or_count_is_an_error(tmp_path, files):
    def short(f):
        put_blob(f, f"{SLAB}/skip", zstd_compress(b"\x00"))
    decode_error(crafted(tmp_path, files[0], short), r"\+x/skip: zstd: the frame holds 1 bytes, expected \d+")

    def one_more_empty(f):
        bits = np.unpackbits(np.frombuffer(zstd_compress_inverse(blob(f, f"{SLAB}/skip")), np.uint8))
        i = int(np.flatnonzero(bits[: int(f[SLAB].attrs["blocks"])] == 0)[0])
        bits[i] = 1
        put_blob(f, f"{SLAB}/skip", zstd_compress(np.packbits(bits).tobytes()))
    decode_error(crafted(tmp_path, files[0], one_more_empty), r"\+x/skip: \d+ empty blocks, the slab says \d+")


def zstd_compress_inverse(data: bytes) -> bytes:
    import zstandard

    return zstandard.ZstdDecompressor().decompress(data)


def test_grid_block_and_symbol_counts_must_agree_with_the_slab(tmp_path, files):
    cases = [
        (lambda f: f[SLAB].attrs.__setitem__("grid", np.array([2, 2, 4, 5])), r"\+x: attributes grid \(2, 2, 4, 5\) and blocks 64"),
        (lambda f: f[SLAB].attrs.__setitem__("blocks", 65), r"\+x: attributes grid \(2, 2, 4, 4\) and blocks 65"),
        (lambda f: f[SLAB].attrs.__setitem__("empty_blocks", 65), r"attribute empty_blocks: 65 outside 0..64"),
        (lambda f: f[f"{SLAB}/index"].attrs.__setitem__("symbols", 3), r"\+x/index: attribute symbols: 3, the slab's blocks make"),
        (lambda f: f[f"{SLAB}/skip"].attrs.__setitem__("count", 3), r"\+x/skip: attribute count: 3, the slab's blocks make 64"),
        (lambda f: f[BALL].attrs.__setitem__("dim", 20), r"models/Ball: attribute dim: 20, the codec's block makes 80"),
        (lambda f: f[BALL].attrs.__setitem__("codewords", f[BALL].attrs["codewords"] + 1),
         r"models/Ball/codebook: coded array is (\d+) x 80, expected (?!\1 )\d+ x 80 \(disagrees with the model attributes"),
    ]
    for edit, match in cases:
        read_error(crafted(tmp_path, files[0], edit), match)


def test_a_huge_codebook_size_is_refused_before_anything_is_allocated(tmp_path, files):
    def huge(f):
        f[BALL].attrs["codewords"] = 1 << 50
    read_error(crafted(tmp_path, files[0], huge), r"models/Ball/codebook: .*more than this machine can hold")


def test_the_frequency_table_must_be_the_streams_own_counts(tmp_path, files):
    def other_symbol(f):
        """One index of +x changed to another codeword and the stream re-encoded with the
        stored model: every stream decodes, but the counts are no longer theirs."""
        k = int(f[BALL].attrs["codewords"])
        counts = unpack_counts(blob(f, f"{BALL}/index_model"), k)
        ans = get_coder("ans")
        streams, table = chunk_streams(f, SLAB)
        c = int(np.flatnonzero(table[:, 0] > 0)[0])
        idx = ans.decode(streams[c], int(table[c, 0]), counts)
        idx[0] = (idx[0] + 1) % k
        streams[c] = ans.encode(idx, counts)
        put_chunks(f, SLAB, streams, table)
    decode_error(crafted(tmp_path, files[0], other_symbol), r"Ball/index_model: the frequency table is not the symbol counts")

    def more(f):
        k = int(f[BALL].attrs["codewords"])
        counts = unpack_counts(blob(f, f"{BALL}/index_model"), k)
        counts[0] += 1
        put_blob(f, f"{BALL}/index_model", pack_counts(counts))
    decode_error(crafted(tmp_path, files[0], more), r"Ball/index_model: counts \d+ symbols, the slabs code \d+ blocks")


def test_side_depth_must_hold_exactly_the_slab_s_codes(tmp_path, files):
    def short(f):
        put_blob(f, "models/Flat/slabs/+z/side_depth", zstd_compress(bytes(10)))
    decode_error(crafted(tmp_path, files[0], short), r"models/Flat/slabs/\+z/side_depth: zstd: the frame holds 10 bytes, expected 128")


def test_a_codec_this_lftools_cannot_decode_is_refused(tmp_path, files):
    def coder(name, value):
        def edit(f):
            d = json.loads(f[BALL].attrs["codec"])
            d[name] = value
            f[BALL].attrs["codec"] = json.dumps(d)
        return edit
    read_error(crafted(tmp_path, files[0], coder("coder", "huffman")), r"models/Ball: attribute codec: unknown coder 'huffman'")
    read_error(crafted(tmp_path, files[0], coder("depth_top", 150)), r"attribute codec: depth_top 150, this lftools decodes 191 only")
    read_error(crafted(tmp_path, files[0], coder("block", {"shape": [2, 2, 0, 2]})), r"attribute codec: ValueError: block shape")


SLAB_DEFECTS = {
    "axis": (lambda h: h.attrs.__setitem__("axis", 0), "axis/sign attributes disagree with its name +y (axis 0, sign 1)"),
    "depth_bits": (lambda h: h.attrs.__setitem__("depth_bits", 40), "attribute depth_bits: 40 outside 1..16"),
    "uv_res": (lambda h: h.attrs.__setitem__("uv_res", np.array([4.0, 4.0])), "attribute uv_res: expected an integer, got dtype float64"),
    "missing": (lambda h: h.__delitem__("depth"), "missing"),
    "object": (lambda h: (h.__delitem__("diffuse"), h.create_dataset("diffuse", shape=(2, 2, 4, 4), dtype=h5py.string_dtype())),
               "dtype object, expected uint8"),
    "shape": (lambda h: (h.__delitem__("ambient"), h.create_dataset("ambient", data=np.zeros((2, 2, 4, 3, 3), np.uint8))),
              "shape (2, 2, 4, 3, 3), expected (2, 2, 4, 4, 3)"),
}


@pytest.mark.parametrize("defect", sorted(SLAB_DEFECTS))
def test_both_readers_say_the_same_of_the_same_slab_defect(tmp_path, files, defect):
    """The Raw model's slab is the same in both containers (the compressed one stores it raw):
    the same edit gives the same message, after the file's name."""
    edit, words = SLAB_DEFECTS[defect]
    c = crafted(tmp_path, files[0], lambda f: edit(f["models/Raw/slabs/+y"]), "c.h5")
    f = crafted(tmp_path, files[1], lambda f: edit(f["models/Raw/slabs/+y"]), "f.h5")
    with pytest.raises(ContainerError) as ec:
        read_compressed(c)
    with pytest.raises(ContainerError) as ef:
        read_fields(f)
    mc, mf = str(ec.value), str(ef.value)
    assert mc.startswith("c.h5: models/Raw/slabs/+y") and mf.startswith("f.h5: models/Raw/slabs/+y"), (mc, mf)
    assert mc.removeprefix("c.h5") == mf.removeprefix("f.h5"), (mc, mf)
    assert words in mc, mc


def test_a_huge_slab_whose_attributes_agree_is_refused_before_decoding(tmp_path, files):
    """uv_res 2**20 × 2**20 with grid, blocks, empty blocks and the streams' counts all made to
    agree: the file's numbers are consistent, but 2**40 blocks cannot come from it."""
    def huge(f):
        h, n = f[SLAB], 1 << 20
        symbols = int(h["index"].attrs["symbols"])
        grid = np.array([2, 2, n // 2, n // 2])
        blocks = int(np.prod(grid))
        h.attrs["uv_res"], h.attrs["grid"], h.attrs["blocks"] = np.array([n, n]), grid, blocks
        h.attrs["empty_blocks"] = blocks - symbols
        h["skip"].attrs["count"] = blocks
    msg = decode_error(crafted(tmp_path, files[0], huge), r"more than this machine can hold")
    assert msg.startswith("c.h5: models/Ball/slabs/+x: block vectors: 87960930222080 bytes"), msg


def first_hit_made_miss(codes: np.ndarray, hit: np.ndarray, bits: int) -> tuple:
    """(codes with the first hit ray's code made the nearest MISS code 2^(bits-1) - 1, that
    ray's index [s, t, u, v])."""
    at = np.unravel_index(int(np.argmax(hit)), hit.shape)
    out = codes.copy()
    out[at] = (1 << (bits - 1)) - 1
    return out, at


def boundary_edit(slab):
    """An edit of a compressed container: `slab`'s boundary stream re-coded with
    first_hit_made_miss (against the slab's stored depth, or its decoded depth for a vq model)."""
    def edit(f):
        from lftools.codec.entropy import zstd_decompress

        h = f[slab]
        shape = tuple(int(x) for x in h.attrs["st_res"]) + tuple(int(x) for x in h.attrs["uv_res"])
        codes = np.frombuffer(zstd_decompress(blob(f, f"{slab}/boundary"), int(np.prod(shape))), np.uint8).reshape(shape)
        hit = codes >= 128 if "depth" not in h else h["depth"][()] != int(h.attrs["depth_miss"])
        put_blob(f, f"{slab}/boundary", zstd_compress(first_hit_made_miss(codes, hit, 8)[0].tobytes()))
    return edit


def test_a_raw_model_whose_boundary_disagrees_with_its_depth_is_refused(tmp_path, files):
    """A raw model is stored losslessly, so a boundary code whose sign disagrees with the depth
    stored beside it is a damaged file: refused with the fields reader's words for the same
    slab (not repaired, as a vq model's decoded codes are; below)."""
    slab = "models/Raw/slabs/+y"
    c = crafted(tmp_path, files[0], boundary_edit(slab), "c.h5")

    def fields_edit(f):
        h = f[slab]
        codes, _ = first_hit_made_miss(h["boundary"][()], h["depth"][()] != int(h.attrs["depth_miss"]), 8)
        h["boundary"][...] = codes
    ff = crafted(tmp_path, files[1], fields_edit, "f.h5")
    mc = read_error(c, r"samples disagree")
    for reader in (decode_compressed, load_light_fields):
        with pytest.raises(ContainerError) as e:
            reader(c)
        assert str(e.value) == mc
    with pytest.raises(ContainerError) as ef:
        read_fields(ff)
    assert mc.removeprefix("c.h5") == str(ef.value).removeprefix("f.h5"), (mc, str(ef.value))
    assert mc.startswith(f"c.h5: {slab}/boundary: 1 of 64 samples disagree, first at [") and \
        mc.endswith("]: the boundary code says MISS, the depth says hit"), mc


def test_a_vq_model_s_decoded_boundary_takes_the_decoded_depth_s_sign(tmp_path, files):
    """By design (formats/compressed.md): the VQ may move coverage, so a vq model's decoded
    codes take the decoded depth's sign; a stored code of the other sign is moved to the
    nearest code of the right one (2^(bits-1) at a hit)."""
    slab = "models/Ball/slabs/+x"
    stored = decode_compressed(crafted(tmp_path, files[0], lambda f: None)).models["Ball"].slabs["+x"]
    c = crafted(tmp_path, files[0], boundary_edit(slab), "c.h5")
    got = decode_compressed(c).models["Ball"].slabs["+x"]
    _, at = first_hit_made_miss(stored.boundary, stored.boundary >= 128, 8)
    np.testing.assert_array_equal(got.boundary >= 128, got.hit)
    np.testing.assert_array_equal(got.depth, stored.depth)
    assert got.hit[at] and got.boundary[at] == 128
    changed = got.boundary != stored.boundary
    assert changed.sum() == (0 if stored.boundary[at] == 128 else 1)
