"""Lossless entropy coding of index streams and codebooks, with the `constriction` package.

Index streams: a static categorical model over the alphabet {0, …, K−1} built from the
stream's own symbol counts; the counts are the stored *model* (the decoder rebuilds the same
fixed-point model from them), the coded words are the *payload*. A memoryless code cannot
beat the zeroth-order entropy of the stream, ``H = −Σ p log2 p`` bits per symbol with
p = counts / n, so that is what `StreamStats` compares the payload with.

Coders (registry names): 'ans' — constriction.stream.stack.AnsCoder (a stack: encode in
reverse, decode forwards); 'range' — constriction.stream.queue.RangeEncoder/RangeDecoder.
Both use ``constriction.stream.model.Categorical(counts, perfect=False)``; constriction gives
every symbol of the alphabet a non-zero probability, so the model is valid for any stream
the counts describe. A one-symbol alphabet is padded to two symbols (constriction needs two).
No coder is written here by hand.

Frequency tables (`pack_counts`): counts as LEB128 varints (7 bits a byte, high bit = more),
then zstd. 16385 counts take 64 KB as uint32 but a few KB this way (most counts of a
16384-codeword stream are below 128: one byte each, and zstd squeezes those).

Byte arrays (codebooks), `BYTE_CODERS`: 'lzma' (LZMA2 raw stream, preset 9e, lc=lp=pb=0:
an LZ coder whose literals and matches are range-coded with adaptive context models),
'zstd', and 'ans-bytes' (`pack_bytes`: a static categorical model over byte values per column
group, constriction's ANS). Measured on a 16384 × 80 codebook of a textured sphere (the
paper's Head configuration; 1,310,720 B): ans-bytes per channel 726 KB, zstd-19 508 KB,
lzma 441 KB, after MISS samples' don't-care bytes are zeroed (lftools.codec.container); a
codeword repeats its rays' bytes (flat colour, MISS runs), which only an LZ coder exploits.

Every coded blob is ``bytes``; ``len(blob)`` is what is stored.

Every decoder here checks that its stream was consumed exactly: a zstd frame declares its
content size, which must be the size expected and the frame must end the data; an LZMA2
stream must end (end marker) exactly after the bytes expected; a varint table must end
with its last value; an ANS stack must be back in its initial state after the symbols
expected (`AnsCoder.is_empty`); a range-coded stream must be the one its decoded symbols
encode to (constriction's RangeDecoder cannot tell trailing words). A stream that ends
early, or goes on past its content, is a ValueError, never a silently different result;
so is a declared size beyond what the caller expects or can allocate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ZSTD_LEVEL = 19
"""zstd level for the small side tables (frequency tables, skip maps): tiny inputs, so the
slowest level costs milliseconds."""


# ---------------------------------------------------------------------------------------
# Varints + zstd: the stored frequency tables


def varint_bytes(values: np.ndarray) -> bytes:
    """Non-negative integers → concatenated LEB128 varints (little-endian base 128)."""
    v = np.asarray(values, np.uint64).reshape(-1)
    if v.size == 0:
        return b""
    nb = np.maximum(1, (np.floor(np.log2(np.maximum(v, 1).astype(np.float64))).astype(np.int64) // 7) + 1)
    nb[v == 0] = 1
    width = int(nb.max())
    shifts = (7 * np.arange(width)).astype(np.uint64)
    groups = ((v[:, None] >> shifts[None, :]) & np.uint64(0x7F)).astype(np.uint8)
    k = np.arange(width)[None, :]
    groups[k < (nb[:, None] - 1)] |= 0x80
    return groups[k < nb[:, None]].tobytes()


def varint_values(data: bytes, count: int, *, exact: bool = True) -> np.ndarray:
    """Inverse of `varint_bytes`: the first `count` varints of `data` as int64; with
    `exact`, the data must end with the last of them."""
    b = np.frombuffer(data, np.uint8)
    ends = np.flatnonzero(b < 0x80)
    if len(ends) < count:
        raise ValueError(f"varint table truncated: {len(ends)} of {count} values")
    ends = ends[:count]
    used = int(ends[-1]) + 1 if count else 0
    if exact and used != len(b):
        raise ValueError(f"varint table has {len(b) - used} bytes after its {count} values")
    starts = np.r_[0, ends[:-1] + 1] if count else np.zeros(0, np.int64)
    out = np.zeros(count, np.int64)
    width = int((ends - starts).max()) + 1 if count else 0
    if width > 9:  # 9 groups of 7 bits = 63 bits: what an int64 count holds
        raise ValueError(f"varint of {width} bytes: a count beyond 63 bits")
    for k in range(width):
        pos = starts + k
        ok = pos <= ends
        out[ok] |= (b[pos[ok]].astype(np.int64) & 0x7F) << (7 * k)
    return out


def zstd_compress(data: bytes, level: int = ZSTD_LEVEL) -> bytes:
    import zstandard

    return zstandard.ZstdCompressor(level=level).compress(data)


def zstd_decompress(data: bytes, size: int | None = None, *, limit: int | None = None) -> bytes:
    """One zstd frame → bytes. The frame must declare its content size (zstd_compress
    writes it), equal to `size` when given and at most `limit` (default: what
    lftools.containers.check_allocation allows), checked before anything is allocated; the
    frame must end the data. A damaged, truncated or padded frame raises ValueError."""
    import zstandard

    from lftools.containers import check_allocation

    try:
        declared = zstandard.frame_content_size(data)
    except zstandard.ZstdError as e:
        raise ValueError(f"zstd: not a zstd frame ({e})") from None
    if declared < 0:
        raise ValueError("zstd: the frame does not declare its content size")
    if size is not None and declared != size:
        raise ValueError(f"zstd: the frame holds {declared} bytes, expected {size}")
    if limit is not None and declared > limit:
        raise ValueError(f"zstd: the frame holds {declared} bytes, at most {limit} expected")
    check_allocation(declared, "zstd frame")
    try:
        out = zstandard.ZstdDecompressor().decompress(data, max_output_size=declared, allow_extra_data=False)
    except zstandard.ZstdError as e:
        raise ValueError(f"zstd: {e}") from None
    if len(out) != declared:
        raise ValueError(f"zstd: the frame decodes to {len(out)} bytes, it declares {declared}")
    return out


def pack_counts(counts: np.ndarray) -> bytes:
    """Frequency table (alphabet,) non-negative ints → varints → zstd bytes."""
    return zstd_compress(varint_bytes(counts))


def unpack_counts(data: bytes, alphabet: int) -> np.ndarray:
    """Inverse of `pack_counts` for a table of exactly `alphabet` entries."""
    # A count below 2**63 takes 1 to 9 varint bytes: the bounds of the table's size.
    return varint_values(zstd_decompress(data, limit=9 * alphabet), alphabet)


# ---------------------------------------------------------------------------------------
# Entropy


def symbol_counts(symbols: np.ndarray, alphabet: int) -> np.ndarray:
    """(alphabet,) int64 counts of symbols in [0, alphabet)."""
    s = np.asarray(symbols).reshape(-1)
    if s.size and (s.min() < 0 or s.max() >= alphabet):
        raise ValueError(f"symbols outside [0, {alphabet})")
    return np.bincount(s.astype(np.int64), minlength=alphabet)[:alphabet] if alphabet else np.zeros(0, np.int64)


def entropy_bits(counts: np.ndarray) -> float:
    """Zeroth-order entropy in bits per symbol of a stream with these symbol counts (0 if empty)."""
    c = np.asarray(counts, np.float64)
    n = c.sum()
    if n <= 0:
        return 0.0
    p = c[c > 0] / n
    return float(-(p * np.log2(p)).sum())


# ---------------------------------------------------------------------------------------
# Coders


_MODELS: dict = {}
"""Frequency table bytes → its model, for the last few tables: the chunks of one model's
index streams (lftools.codec.container, one stream per chunk) build the model once (2 ms for
16384 symbols) instead of once per chunk; the key is the table itself, so a table changed in
place is a new key, or for a read-only array its identity (kept with it, so that the id
cannot be reused while the entry lives)."""


def _model(counts: np.ndarray):
    if not counts.flags.writeable:  # a table that cannot change: its identity is the key
        hit = _MODELS.get(id(counts))
        if hit is not None and hit[0] is counts:
            return hit[1]
        model = _build_model(counts)
        _remember(id(counts), (counts, model))
        return model
    key = np.ascontiguousarray(counts, np.int64).tobytes()
    model = _MODELS.get(key)
    if model is None:
        model = _build_model(counts)
        _remember(key, model)
    return model


def _remember(key, value) -> None:
    if len(_MODELS) >= 16:
        _MODELS.pop(next(iter(_MODELS)))
    _MODELS[key] = value


def _build_model(counts: np.ndarray):
    import constriction

    c = np.asarray(counts, np.float64)
    if c.size < 2:  # constriction needs two symbols; the pad has probability ~0
        c = np.concatenate([c, np.zeros(2 - c.size)])
    if not (c > 0).any():  # an empty stream: any valid model
        c = np.ones_like(c)
    return constriction.stream.model.Categorical(c, perfect=False)


def _words(data: bytes) -> np.ndarray:
    if len(data) % 4:
        raise ValueError("coded stream length is not a multiple of 4 bytes (truncated?)")
    return np.frombuffer(data, "<u4").astype(np.uint32)


def _decode_start(name: str, data: bytes, n: int) -> bool:
    """Checks before decoding `n` symbols; False when there is nothing to decode."""
    from lftools.containers import check_allocation

    if n < 0:
        raise ValueError(f"{name} stream: {n} symbols")
    if n == 0:
        if data:
            raise ValueError(f"{name} stream: {len(data)} bytes for no symbol")
        return False
    check_allocation(8 * n, f"{name} stream of {n} symbols")
    return True


class AnsCoder:
    """constriction's ANS stack coder with a static categorical model."""

    name = "ans"

    def encode(self, symbols: np.ndarray, counts: np.ndarray) -> bytes:
        import constriction

        s = np.ascontiguousarray(np.asarray(symbols).reshape(-1), np.int32)
        enc = constriction.stream.stack.AnsCoder()
        if s.size:
            enc.encode_reverse(s, _model(counts))
        return enc.get_compressed().astype("<u4").tobytes()

    def decode(self, data: bytes, n: int, counts: np.ndarray) -> np.ndarray:
        import constriction

        if not _decode_start("ans", data, int(n)):
            return np.zeros(0, np.int64)
        try:
            dec = constriction.stream.stack.AnsCoder(_words(data))
            out = dec.decode(_model(counts), int(n)).astype(np.int64)
        except (ValueError, RuntimeError, TypeError) as e:
            raise ValueError(f"ans stream: {e}") from None
        # The encoder starts from an empty stack, so the stream of exactly these symbols
        # leaves it empty again; a cut or padded stream does not.
        if not dec.is_empty():
            raise ValueError(f"ans stream: does not end with its {n} symbols (cut, padded or not this stream)")
        return out


class RangeCoder:
    """constriction's range coder (a queue) with a static categorical model."""

    name = "range"

    def encode(self, symbols: np.ndarray, counts: np.ndarray) -> bytes:
        import constriction

        s = np.ascontiguousarray(np.asarray(symbols).reshape(-1), np.int32)
        enc = constriction.stream.queue.RangeEncoder()
        if s.size:
            enc.encode(s, _model(counts))
        return enc.get_compressed().astype("<u4").tobytes()

    def decode(self, data: bytes, n: int, counts: np.ndarray) -> np.ndarray:
        import constriction

        if not _decode_start("range", data, int(n)):
            return np.zeros(0, np.int64)
        try:
            dec = constriction.stream.queue.RangeDecoder(_words(data))
            out = dec.decode(_model(counts), int(n)).astype(np.int64)
        except (ValueError, RuntimeError, TypeError) as e:
            raise ValueError(f"range stream: {e}") from None
        # RangeDecoder.maybe_exhausted() misses trailing words: the stream must be the one
        # its symbols encode to (the range coder encodes ~7x faster than it decodes: 138 M
        # against 20 M symbols/s, `lftools bench`).
        if self.encode(out, counts) != bytes(data):
            raise ValueError(f"range stream: does not end with its {n} symbols (cut, padded or not this stream)")
        return out


CODERS = {"ans": AnsCoder, "range": RangeCoder}


def get_coder(name: str):
    try:
        return CODERS[name]()
    except KeyError:
        raise ValueError(f"unknown entropy coder {name!r} (known: {', '.join(CODERS)})") from None


@dataclass
class CodedIndices:
    """An entropy-coded index stream: payload (coder words) + model (packed counts)."""

    payload: bytes
    model: bytes
    n: int
    alphabet: int
    coder: str = "ans"


@dataclass
class StreamStats:
    """Bits of a coded stream against its zeroth-order entropy (bits per symbol)."""

    n: int
    entropy_bits: float
    payload_bits: float
    model_bits: float

    @property
    def total_bits(self) -> float:
        return self.payload_bits + self.model_bits


def encode_indices(symbols: np.ndarray, alphabet: int, *, coder: str = "ans") -> CodedIndices:
    """Entropy-code symbols in [0, alphabet) with a static model of their own counts."""
    counts = symbol_counts(symbols, alphabet)
    return CodedIndices(get_coder(coder).encode(symbols, counts), pack_counts(counts), int(np.size(symbols)), int(alphabet), coder)


def decode_indices(coded: CodedIndices) -> np.ndarray:
    """Inverse of `encode_indices`: (n,) int64 symbols."""
    counts = unpack_counts(coded.model, coded.alphabet)
    return get_coder(coded.coder).decode(coded.payload, coded.n, counts)


def stream_stats(coded: CodedIndices, symbols: np.ndarray | None = None) -> StreamStats:
    """Bits per symbol of the payload and of the model against the stream's entropy."""
    counts = unpack_counts(coded.model, coded.alphabet) if symbols is None else symbol_counts(symbols, coded.alphabet)
    n = max(coded.n, 1)
    return StreamStats(coded.n, entropy_bits(counts), 8 * len(coded.payload) / n, 8 * len(coded.model) / n)


# ---------------------------------------------------------------------------------------
# Byte arrays (codebooks)


def pack_bytes(data: np.ndarray, *, groups: int = 1, coder: str = "ans") -> bytes:
    """Entropy-code a (rows, cols) uint8 array, columns split into `groups` interleaved
    classes (column j belongs to class j % groups: e.g. one class per ray channel), each with
    its own static categorical model over byte values. Layout: uint32 rows, uint32 cols,
    uint32 groups, then per class: uint32 len(table), table (packed counts), uint32
    len(payload), payload."""
    a = np.ascontiguousarray(np.asarray(data, np.uint8))
    if a.ndim != 2:
        a = a.reshape(1, -1)
    rows, cols = a.shape
    out = [np.array([rows, cols, groups], "<u4").tobytes()]
    for g in range(groups):
        sym = a[:, g::groups].reshape(-1)
        counts = symbol_counts(sym, 256)
        table, payload = pack_counts(counts), get_coder(coder).encode(sym, counts)
        out += [np.array([len(table)], "<u4").tobytes(), table, np.array([len(payload)], "<u4").tobytes(), payload]
    return b"".join(out)


def _lzma_filters():
    """LZMA2 raw-stream filter chain of the 'lzma' byte coder: preset 9 | extreme, no
    literal context (lc=lp=pb=0: the best of the few tried on a codebook, 1% apart)."""
    import lzma

    return [{"id": lzma.FILTER_LZMA2, "preset": 9 | lzma.PRESET_EXTREME, "lc": 0, "lp": 0, "pb": 0}]


def lzma_compress(data: bytes) -> bytes:
    import lzma

    return lzma.compress(data, format=lzma.FORMAT_RAW, filters=_lzma_filters())


def lzma_decompress(data: bytes, size: int) -> bytes:
    """LZMA2 raw stream of exactly `size` bytes → bytes (at most `size` are ever allocated);
    a damaged, truncated, longer or padded stream raises ValueError."""
    import lzma

    from lftools.containers import check_allocation

    check_allocation(size, "lzma stream")
    d = lzma.LZMADecompressor(format=lzma.FORMAT_RAW, filters=_lzma_filters())
    try:
        out = d.decompress(data, max_length=size)
        if not d.eof and d.decompress(b"", max_length=1):
            raise ValueError(f"lzma: the stream holds more than {size} bytes")
    except lzma.LZMAError as e:
        raise ValueError(f"lzma: {e}") from None
    if not d.eof:
        raise ValueError(f"lzma: the stream ends early ({len(out)} of {size} bytes, no end marker)")
    if d.unused_data:
        raise ValueError(f"lzma: {len(d.unused_data)} bytes after the end of the stream")
    if len(out) != size:
        raise ValueError(f"lzma: the stream holds {len(out)} bytes, expected {size}")
    return out


def pack_array(a: np.ndarray, coder: str = "lzma", *, groups: int = 1) -> bytes:
    """Losslessly code a 2-D uint8 array with a byte coder: 12-byte header (uint32 rows,
    cols, groups) then the coder's bytes ('ans-bytes' has its own layout, `pack_bytes`)."""
    a = np.ascontiguousarray(np.asarray(a, np.uint8))
    if coder == "ans-bytes":
        return pack_bytes(a, groups=groups)
    head = np.array([a.shape[0], a.shape[1], groups], "<u4").tobytes()
    if coder == "lzma":
        return head + lzma_compress(a.tobytes())
    if coder == "zstd":
        return head + zstd_compress(a.tobytes())
    raise ValueError(f"unknown byte coder {coder!r} (known: {', '.join(BYTE_CODERS)})")


def array_header(blob: bytes) -> tuple[int, int, int]:
    """(rows, cols, groups) of a `pack_array` / `pack_bytes` blob, read before decoding."""
    if len(blob) < 12:
        raise ValueError("coded array shorter than its header")
    rows, cols, groups = (int(x) for x in np.frombuffer(blob[:12], "<u4"))
    return rows, cols, groups


def unpack_array(blob: bytes, coder: str = "lzma", *, shape: tuple | None = None) -> np.ndarray:
    """Inverse of `pack_array`. `shape`: the (rows, cols) expected, checked against the
    header before anything is decoded."""
    rows, cols, _ = array_header(blob)
    if shape is not None and (rows, cols) != tuple(shape):
        raise ValueError(f"coded array is {rows} x {cols}, expected {shape[0]} x {shape[1]}")
    if coder == "ans-bytes":
        return unpack_bytes(blob)
    if coder == "lzma":
        raw = lzma_decompress(blob[12:], rows * cols)
    elif coder == "zstd":
        raw = zstd_decompress(blob[12:], rows * cols)
    else:
        raise ValueError(f"unknown byte coder {coder!r} (known: {', '.join(BYTE_CODERS)})")
    return np.frombuffer(raw, np.uint8).reshape(rows, cols).copy()


BYTE_CODERS = ("lzma", "zstd", "ans-bytes")


def unpack_bytes(blob: bytes, *, coder: str = "ans") -> np.ndarray:
    """Inverse of `pack_bytes`: the (rows, cols) uint8 array."""
    from lftools.containers import check_allocation

    rows, cols, groups = array_header(blob)
    if not 1 <= groups <= max(cols, 1):
        raise ValueError(f"byte stream: {groups} column groups for {cols} columns")
    check_allocation(rows * cols, "byte stream")
    pos = 12

    def take(n: int) -> bytes:
        nonlocal pos
        if pos + n > len(blob):
            raise ValueError(f"byte stream ends early: {n} bytes wanted at {pos} of {len(blob)}")
        pos += n
        return blob[pos - n:pos]

    a = np.zeros((rows, cols), np.uint8)
    for g in range(groups):
        ncol = len(range(g, cols, groups))
        lt = int(np.frombuffer(take(4), "<u4")[0])
        counts = unpack_counts(take(lt), 256)
        lp = int(np.frombuffer(take(4), "<u4")[0])
        sym = get_coder(coder).decode(take(lp), rows * ncol, counts)
        a[:, g::groups] = sym.reshape(rows, ncol)
    if pos != len(blob):
        raise ValueError(f"byte stream has {len(blob) - pos} trailing bytes")
    return a
