"""The near-lossless depth stream of a `vq` model (block depth `near`, container version 4;
formats/compressed.md, "Near-lossless depth"; docs/design.md §6.1).

The depth codes of a slab's hit rays, beside the VQ vector (which then carries colour and
diffuse only), with every decoded code within `delta` code units of the baked one
(delta 0: lossless). The hit flags are not in this stream: the model's coverage stream
codes them exactly, and a MISS decodes to MISS.

Per ray, in C order over (s, t, u, v), from the already-decoded codes of hit rays only
(a MISS or a ray outside the chunk is *absent*):

- **prediction**: the LOCO-I / JPEG-LS median (MED) predictor over the ray's (u, v) view,
  med(a, b, c) with a = (u, v−1), b = (u−1, v), c = (u−1, v−1); the same over its (s, t)
  image, a = (t−1), b = (s−1), c = (s−1, t−1) (the same (u, v) in the neighbouring views);
  a plane with its three neighbours present gives its MED, else its a, else its b, else
  nothing. The prediction is the mean of the two, rounded up (one alone: that one; none:
  (miss − 1) // 2). On the benchmark head the mean's residuals have a zeroth-order entropy
  of 2.70 bits a hit against 2.89 for (u, v) alone and 2.70 for (s, t) alone.
- **context** (CONTEXTS = 49): 7·G + D, G the class of the (u, v) gradient |a − c| + |b − c|
  and D the class of the planes' disagreement |MED_uv − MED_st| (`_class`: 0, 1, ≤ 3, ≤ 7,
  ≤ 15, more; 6 when absent); on the head 2.06 bits a hit instead of 2.70 (lossless).
- **residual**: e = code − prediction, q = sign(e)·⌊(|e| + delta) / (2·delta + 1)⌋; the
  decoded code is clip(prediction + q·(2·delta + 1), 0, miss − 1), so |error| ≤ delta.
  q is the symbol q + LIMIT when |q| ≤ LIMIT, else ESCAPE, and q + Q (Q the largest |q|
  possible: (miss − 1 + delta) // (2·delta + 1)) follows in the escape segment.

A slab is coded in *chunks* of `s_rows` rows of s (0: the whole slab, one chunk); a chunk's
prediction reads nothing outside it, so every chunk decodes on its own. A chunk is
``uint32 LE table bytes, uint32 LE words, table, words``: the table is the (CONTEXTS,
ALPHABET) symbol counts of the chunk (C order, lftools.codec.entropy.pack_counts: LEB128
varints, zstd), the words a constriction `stack.AnsCoder` stream (uint32 LE) that pops, for
every context in ascending order with a count, its symbols in ray order under the
categorical model of its counts (`Categorical(perfect=False)`), then the escapes' q + Q
under `Uniform(2Q + 1)`. Encoder and decoder share one numba loop (`_kernel`; sequential:
each prediction needs the codes decoded before it); the entropy coding is one vectorised
constriction call per context, since the table's counts say how many symbols each context
holds. Decoding checks the sizes before it allocates, that the counts are the chunk's hits,
that every context's symbols and the escapes are consumed exactly and that the ANS stack
ends empty (ValueError otherwise).
"""
from __future__ import annotations

import struct

import numpy as np
from numba import njit

CONTEXTS = 49
"""Contexts of a residual: 7 gradient classes × 7 disagreement classes."""
LIMIT = 127
"""Largest |q| coded directly."""
ESCAPE = 2 * LIMIT + 1
"""The symbol of a q beyond LIMIT (its value follows in the escape segment)."""
ALPHABET = ESCAPE + 1
"""Symbols per context: q + LIMIT for |q| ≤ LIMIT, and ESCAPE."""
_HEAD = struct.Struct("<II")
_NO_INT32 = np.zeros(0, np.int32)


# ---------------------------------------------------------------------------------------
# Kernels (numba): prediction, context, the encoder's and decoder's loops


@njit(cache=True, inline="always")
def _class(x):
    if x == 0:
        return 0
    if x <= 1:
        return 1
    if x <= 3:
        return 2
    if x <= 7:
        return 3
    if x <= 15:
        return 4
    return 5


@njit(cache=True, inline="always")
def _med(a, b, c):
    lo, hi = min(a, b), max(a, b)
    if c >= hi:
        return lo
    if c <= lo:
        return hi
    return a + b - c


@njit(cache=True, inline="always")
def _plane(a, b, c):
    """(MED prediction or −1, gradient |a − c| + |b − c| or −1) of one plane's neighbours
    (−1 = absent)."""
    if a >= 0 and b >= 0 and c >= 0:
        return _med(a, b, c), abs(a - c) + abs(b - c)
    if a >= 0:
        return a, -1
    return b, -1


@njit(cache=True, inline="always")
def _predict(rec, s, t, u, v, mid):
    """(prediction, context) of ray (s, t, u, v) from the decoded codes `rec` (−1 = absent)."""
    a = rec[s, t, u, v - 1] if v > 0 else -1
    b = rec[s, t, u - 1, v] if u > 0 else -1
    c = rec[s, t, u - 1, v - 1] if u > 0 and v > 0 else -1
    p_uv, g = _plane(a, b, c)
    a = rec[s, t - 1, u, v] if t > 0 else -1
    b = rec[s - 1, t, u, v] if s > 0 else -1
    c = rec[s - 1, t - 1, u, v] if s > 0 and t > 0 else -1
    p_st, _ = _plane(a, b, c)
    gc = _class(g) if g >= 0 else 6
    if p_uv >= 0 and p_st >= 0:
        return (p_uv + p_st + 1) >> 1, gc * 7 + _class(abs(p_uv - p_st))
    if p_uv >= 0:
        return p_uv, gc * 7 + 6
    if p_st >= 0:
        return p_st, gc * 7 + 6
    return mid, gc * 7 + 6


@njit(cache=True)
def _kernel(depth, hit, delta, top, big, decode, sym_in, starts, esc_in):
    """The one loop of both directions over a chunk's rays in C order. Encoding (`decode`
    false; `depth` the codes): (decoded codes (−1 at MISS), the hits' symbols and contexts in
    ray order, escape values q + big, 0). Decoding (`depth` unused; the symbols `sym_in`
    grouped by context, context c's at starts[c] … starts[c + 1] − 1, the escapes `esc_in`):
    (decoded codes, -, -, -, status: 0 done, 1 a context's symbols ran out, 2 the escapes
    ran out, 3 symbols or escapes left over)."""
    ns, nt, nu, nv = hit.shape
    rec = np.full(hit.shape, -1, np.int32)
    n = 0
    if not decode:
        for i in range(hit.size):
            n += hit.flat[i]
    sym = np.empty(n, np.int32)
    ctx = np.empty(n, np.int32)
    esc = np.empty(n, np.int32)
    ptr = starts[:-1].copy()
    step = 2 * delta + 1
    k = 0
    m = 0
    for s in range(ns):
        for t in range(nt):
            for u in range(nu):
                for v in range(nv):
                    if not hit[s, t, u, v]:
                        continue
                    pred, c = _predict(rec, s, t, u, v, top // 2)
                    if decode:
                        if ptr[c] >= starts[c + 1]:
                            return rec, sym, ctx, esc, 1
                        x = sym_in[ptr[c]]
                        ptr[c] += 1
                        if x == ESCAPE and m >= len(esc_in):
                            return rec, sym, ctx, esc, 2
                        if x == ESCAPE:
                            q = esc_in[m] - big
                            m += 1
                        else:
                            q = x - LIMIT
                    else:
                        e = np.int32(depth[s, t, u, v]) - pred
                        q = (abs(e) + delta) // step
                        if e < 0:
                            q = -q
                        ctx[k] = c
                        sym[k] = q + LIMIT if abs(q) <= LIMIT else ESCAPE
                        if abs(q) > LIMIT:
                            esc[m] = q + big
                            m += 1
                        k += 1
                    rec[s, t, u, v] = min(max(pred + q * step, 0), top)
    if decode and ((ptr != starts[1:]).any() or m != len(esc_in)):
        return rec, sym, ctx, esc, 3
    return rec, sym, ctx, esc[:m], 0


# ---------------------------------------------------------------------------------------
# Streams


def largest_q(delta: int, miss: int) -> int:
    """Q: the largest |q| of a residual of codes in [0, miss − 1] at this delta."""
    return (miss - 1 + delta) // (2 * delta + 1)


def s_ranges(ns: int, s_rows: int) -> list[slice]:
    """The chunks' rows of s of a slab of `ns` rows (s_rows 0: one chunk)."""
    rows = s_rows if s_rows > 0 else max(ns, 1)
    return [slice(a, min(ns, a + rows)) for a in range(0, ns, rows)]


def encode_near(depth: np.ndarray, hit: np.ndarray, delta: int, miss: int, s_rows: int = 0) -> tuple[bytes, np.ndarray]:
    """(the near-lossless stream of a slab's depth codes, the codes it decodes to).

    depth (Ns, Nt, Nu, Nv) uint8|uint16 codes, hit (same shape) bool: the rays coded (MISS
    elsewhere, whatever `depth` says there); delta ≥ 0 the bound on |error| in code units;
    miss the slab's MISS code; s_rows the rows of s per independent chunk (0: one)."""
    depth = np.ascontiguousarray(depth)
    hit = np.ascontiguousarray(hit, np.bool_)
    big = largest_q(delta, miss)
    out, dec = [], np.full(depth.shape, miss, depth.dtype)
    for si in s_ranges(depth.shape[0], s_rows):
        rec, sym, ctx, esc, _ = _kernel(depth[si], hit[si], int(delta), int(miss - 1), int(big), False,
                                        _NO_INT32, np.zeros(CONTEXTS + 1, np.int64), _NO_INT32)
        out.append(_chunk_bytes(sym, ctx, esc, big))
        dec[si][hit[si]] = rec[hit[si]]
    return b"".join(out), dec


def _chunk_bytes(sym: np.ndarray, ctx: np.ndarray, esc: np.ndarray, big: int) -> bytes:
    import constriction

    from lftools.codec.entropy import pack_counts

    counts = np.zeros((CONTEXTS, ALPHABET), np.int64)
    np.add.at(counts, (ctx, sym), 1)
    by_ctx = sym[np.argsort(ctx, kind="stable")]
    ends = np.cumsum(counts.sum(axis=1))
    enc = constriction.stream.stack.AnsCoder()
    if len(esc):
        enc.encode_reverse(np.ascontiguousarray(esc, np.int32), constriction.stream.model.Uniform(2 * big + 1))
    for c in range(CONTEXTS - 1, -1, -1):
        seg = by_ctx[ends[c] - counts[c].sum():ends[c]]
        if len(seg):
            enc.encode_reverse(np.ascontiguousarray(seg, np.int32),
                               constriction.stream.model.Categorical(counts[c].astype(np.float64), perfect=False))
    words = enc.get_compressed().astype("<u4").tobytes()
    table = pack_counts(counts.reshape(-1))
    return _HEAD.pack(len(table), len(words) // 4) + table + words


def near_chunks(data: bytes, count: int) -> list[tuple[bytes, bytes]]:
    """The (table, words) of each of the `count` chunks of a stream, every size checked
    against the bytes there are; the chunks must end the data (ValueError otherwise)."""
    out, pos = [], 0
    for i in range(count):
        if len(data) - pos < _HEAD.size:
            raise ValueError(f"near depth: chunk {i} of {count}: header cut short at byte {pos}")
        tlen, words = _HEAD.unpack_from(data, pos)
        pos += _HEAD.size
        if tlen + 4 * words > len(data) - pos:
            raise ValueError(f"near depth: chunk {i} of {count}: {tlen} table bytes and {words} words, "
                             f"{len(data) - pos} bytes left")
        out.append((data[pos:pos + tlen], data[pos + tlen:pos + tlen + 4 * words]))
        pos += tlen + 4 * words
    if pos != len(data):
        raise ValueError(f"near depth: {len(data) - pos} bytes after the last of its {count} chunks")
    return out


def decode_near_chunk(table: bytes, words: bytes, hit: np.ndarray, delta: int, miss: int) -> np.ndarray:
    """One chunk's codes: (rows, Nt, Nu, Nv) int32, −1 at MISS (`hit` its rays' flags)."""
    import constriction

    from lftools.codec.entropy import unpack_counts

    counts = unpack_counts(table, CONTEXTS * ALPHABET).reshape(CONTEXTS, ALPHABET)
    hits = int(np.count_nonzero(hit))
    if int(counts.sum()) != hits:
        raise ValueError(f"near depth: the table counts {int(counts.sum())} symbols, the chunk has {hits} hits")
    big = largest_q(delta, miss)
    dec = constriction.stream.stack.AnsCoder(np.frombuffer(words, "<u4").astype(np.uint32))
    rows = counts.sum(axis=1)
    try:
        sym = [dec.decode(constriction.stream.model.Categorical(counts[c].astype(np.float64), perfect=False), int(rows[c]))
               for c in range(CONTEXTS) if rows[c]]
        esc = dec.decode(constriction.stream.model.Uniform(2 * big + 1), int(counts[:, ESCAPE].sum()))
    except (ValueError, RuntimeError, TypeError) as e:
        raise ValueError(f"near depth: {e}") from None
    if not dec.is_empty():
        raise ValueError("near depth: the ANS stream does not end with its last symbol (cut, padded or not this stream)")
    sym = np.concatenate(sym).astype(np.int32) if sym else np.zeros(0, np.int32)
    starts = np.concatenate([[0], np.cumsum(rows)]).astype(np.int64)
    hit = np.ascontiguousarray(hit, np.bool_)
    rec, _, _, _, status = _kernel(np.zeros((1, 1, 1, 1), np.uint8), hit, int(delta), int(miss - 1), int(big), True, sym,
                                   starts, np.asarray(esc, np.int32))
    if status:
        raise ValueError("near depth: " + {1: "a context's symbols run out before its rays",
                                           2: "the escapes run out", 3: "symbols left over after the last ray"}[status])
    return rec


def decode_near(data: bytes, hit: np.ndarray, delta: int, miss: int, s_rows: int, dtype) -> np.ndarray:
    """Inverse of `encode_near`: the (Ns, Nt, Nu, Nv) codes (`dtype`), MISS where `hit` is false."""
    from lftools.containers import check_allocation

    check_allocation(5 * int(np.size(hit)), "near depth")
    ranges = s_ranges(hit.shape[0], s_rows)
    out = np.full(hit.shape, miss, dtype)
    for si, (table, words) in zip(ranges, near_chunks(data, len(ranges))):
        rec = decode_near_chunk(table, words, hit[si], delta, miss)
        out[si][hit[si]] = rec[hit[si]]
    return out
