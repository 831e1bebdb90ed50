"""Entropy coding: lossless for arbitrary streams (hypothesis), and close to the zeroth-order
entropy. Big-stream figures use a Zipf-like source drawn from a seeded numpy generator."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from lftools.codec.entropy import (BYTE_CODERS, CODERS, CodedIndices, decode_indices, encode_indices, entropy_bits,
                             pack_array, pack_counts, stream_stats, symbol_counts, unpack_array, unpack_counts,
                             varint_bytes, varint_values)


@st.composite
def streams(draw):
    alphabet = draw(st.integers(1, 70000))
    n = draw(st.integers(0, 400))
    syms = draw(st.lists(st.integers(0, alphabet - 1), min_size=n, max_size=n))
    return np.array(syms, np.int64), alphabet


@pytest.mark.parametrize("coder", sorted(CODERS))
@settings(max_examples=60, deadline=None)
@given(case=streams())
def test_round_trip_arbitrary_streams(coder, case):
    s, k = case
    c = encode_indices(s, k, coder=coder)
    np.testing.assert_array_equal(decode_indices(c), s)


@pytest.mark.parametrize("coder", sorted(CODERS))
def test_single_symbol_stream(coder):
    for k in (1, 2, 16384):
        s = np.full(1000, k - 1, np.int64)
        c = encode_indices(s, k, coder=coder)
        np.testing.assert_array_equal(decode_indices(c), s)
        assert len(c.payload) <= 8  # ~0 bits a symbol: a flush word or two


@pytest.mark.parametrize("coder", sorted(CODERS))
def test_every_symbol_once(coder):
    k = 16384
    s = np.random.default_rng(0).permutation(k)
    c = encode_indices(s, k, coder=coder)
    np.testing.assert_array_equal(decode_indices(c), s)
    assert 8 * len(c.payload) / k <= np.log2(k) + 0.02


@pytest.mark.parametrize("coder", sorted(CODERS))
def test_empty_stream(coder):
    c = encode_indices(np.zeros(0, np.int64), 16384, coder=coder)
    assert c.payload == b""
    assert decode_indices(c).shape == (0,)


def test_payload_and_model_against_the_entropy_on_a_big_stream():
    rng = np.random.default_rng(1)
    k = 16384
    p = 1.0 / np.arange(1, k + 1) ** 0.7
    p /= p.sum()
    s = rng.choice(k, size=600_000, p=p)
    c = encode_indices(s, k)
    st_ = stream_stats(c)
    assert st_.payload_bits - st_.entropy_bits <= 0.02  # per index
    assert st_.total_bits <= 1.02 * st_.entropy_bits  # payload + stored model
    assert len(c.model) < 0.5 * 4 * k  # far below a uint32 table


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 2 ** 40), max_size=200))
def test_varints_round_trip(values):
    v = np.array(values, np.int64)
    np.testing.assert_array_equal(varint_values(varint_bytes(v), len(v)), v)


def test_counts_round_trip_and_truncation():
    counts = np.random.default_rng(2).integers(0, 300, 16385)
    np.testing.assert_array_equal(unpack_counts(pack_counts(counts), 16385), counts)
    with pytest.raises(ValueError):
        varint_values(varint_bytes(counts)[:-3], 16385)


def test_entropy_bits():
    assert entropy_bits(np.array([5, 5])) == pytest.approx(1.0)
    assert entropy_bits(np.array([7])) == 0.0
    assert entropy_bits(np.zeros(4)) == 0.0
    assert symbol_counts(np.array([0, 2, 2]), 4).tolist() == [1, 0, 2, 0]
    with pytest.raises(ValueError):
        symbol_counts(np.array([4]), 4)


@pytest.mark.parametrize("coder", BYTE_CODERS)
@settings(max_examples=25, deadline=None)
@given(rows=st.integers(0, 40), cols=st.integers(1, 30), seed=st.integers(0, 2 ** 32 - 1))
def test_byte_arrays_round_trip(coder, rows, cols, seed):
    a = np.random.default_rng(seed).integers(0, 256, (rows, cols), dtype=np.uint8)
    np.testing.assert_array_equal(unpack_array(pack_array(a, coder, groups=min(5, cols)), coder), a)


def test_corrupt_stream_lengths_are_errors():
    c = encode_indices(np.arange(100) % 7, 7)
    with pytest.raises(ValueError):
        decode_indices(CodedIndices(c.payload[:-1], c.model, c.n, c.alphabet))
    with pytest.raises(ValueError):
        unpack_array(pack_array(np.ones((4, 4), np.uint8))[:-2])


# ---------------------------------------------------------------------------------------
# Every decoder consumes its stream exactly: a stream cut short, or padded, is an error even
# where its bytes would still decode to something (the container's CRC-32 covers damage on
# disk, not a writer that stored the wrong length).


@pytest.mark.parametrize("coder", sorted(CODERS))
def test_an_index_stream_cut_or_padded_by_one_word_is_an_error(coder):
    s = np.random.default_rng(3).integers(0, 16, 1000)
    c = encode_indices(s, 16, coder=coder)
    np.testing.assert_array_equal(decode_indices(c), s)
    for payload in (c.payload[:-4], c.payload[4:], c.payload + b"\x07\x00\x00\x00", b"\x07\x00\x00\x00" + c.payload):
        with pytest.raises(ValueError, match="does not end with its 1000 symbols"):
            decode_indices(CodedIndices(payload, c.model, c.n, c.alphabet, coder))
    # the same words read as a stream of fewer symbols: not this stream either
    with pytest.raises(ValueError, match="does not end with its 999 symbols"):
        decode_indices(CodedIndices(c.payload, c.model, 999, c.alphabet, coder))
    with pytest.raises(ValueError, match="bytes for no symbol"):
        decode_indices(CodedIndices(c.payload, c.model, 0, c.alphabet, coder))


def test_zstd_frames_must_declare_and_hold_exactly_the_size_expected(monkeypatch):
    import zstandard

    import lftools.containers as C
    from lftools.codec.entropy import zstd_compress, zstd_decompress

    data = bytes(range(256)) * 4
    frame = zstd_compress(data)
    assert zstd_decompress(frame, len(data)) == data
    with pytest.raises(ValueError, match="holds 1024 bytes, expected 1000"):
        zstd_decompress(frame, 1000)
    with pytest.raises(ValueError, match="unused data"):
        zstd_decompress(frame + b"\x00", len(data))
    with pytest.raises(ValueError, match="zstd"):
        zstd_decompress(frame[:-3], len(data))
    with pytest.raises(ValueError, match="does not declare its content size"):
        zstd_decompress(zstandard.ZstdCompressor(write_content_size=False).compress(data))
    # The declared size is what is checked, before anything is allocated: a frame of 1 GB of
    # zeros (a few hundred bytes) is refused when the limit is below it.
    bomb = zstandard.ZstdCompressor(level=1).compress(bytes(1 << 24))
    assert len(bomb) < 2000
    monkeypatch.setattr(C, "ARRAY_LIMIT_BYTES", 1 << 20)
    with pytest.raises(ValueError, match="more than this machine can hold"):
        zstd_decompress(bomb)
    with pytest.raises(ValueError, match="at most 100 expected"):
        zstd_decompress(frame, limit=100)


@pytest.mark.parametrize("coder", ["lzma", "zstd"])
def test_a_coded_array_holds_exactly_its_header_s_bytes(coder):
    from lftools.codec.entropy import array_header

    a = np.random.default_rng(4).integers(0, 4, (16, 10), dtype=np.uint8)
    blob = pack_array(a, coder)
    assert array_header(blob) == (16, 10, 1)
    np.testing.assert_array_equal(unpack_array(blob, coder, shape=(16, 10)), a)
    with pytest.raises(ValueError, match="expected 8 x 10"):
        unpack_array(blob, coder, shape=(8, 10))
    head = np.array([8, 10, 1], "<u4").tobytes()  # a header that under-states the body
    with pytest.raises(ValueError, match="more than 80 bytes|expected 80"):
        unpack_array(head + blob[12:], coder)
    head = np.array([32, 10, 1], "<u4").tobytes()  # one that over-states it
    with pytest.raises(ValueError, match="ends early|expected 320"):
        unpack_array(head + blob[12:], coder)
    with pytest.raises(ValueError, match="after the end of the stream|unused data"):
        unpack_array(blob + b"\x00\x00", coder)


def test_an_lzma_stream_without_its_end_is_an_error():
    from lftools.codec.entropy import lzma_compress, lzma_decompress

    data = bytes(range(200)) * 5
    s = lzma_compress(data)
    assert lzma_decompress(s, len(data)) == data
    with pytest.raises(ValueError, match="ends early"):
        lzma_decompress(s[:-1], len(data))  # everything but the end marker


def test_a_varint_table_ends_with_its_last_count():
    counts = np.array([3, 0, 200, 1 << 40])
    b = varint_bytes(counts)
    np.testing.assert_array_equal(varint_values(b, 4), counts)
    with pytest.raises(ValueError, match="1 bytes after its 4 values"):
        varint_values(b + b"\x05", 4)
    with pytest.raises(ValueError, match="beyond 63 bits"):
        varint_values(b"\xff" * 9 + b"\x01", 1)
    with pytest.raises(ValueError, match="after its"):
        unpack_counts(pack_counts(counts), 3)


def test_ans_byte_arrays_check_their_inner_lengths():
    from lftools.codec.entropy import pack_bytes, unpack_bytes

    a = np.random.default_rng(5).integers(0, 8, (20, 6), dtype=np.uint8)
    blob = pack_bytes(a, groups=3)
    np.testing.assert_array_equal(unpack_bytes(blob), a)
    with pytest.raises(ValueError, match="ends early"):
        unpack_bytes(blob[:-5])
    with pytest.raises(ValueError, match="trailing"):
        unpack_bytes(blob + b"\x00")
    with pytest.raises(ValueError, match="column groups"):
        unpack_bytes(np.array([20, 6, 0], "<u4").tobytes() + blob[12:])
