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
