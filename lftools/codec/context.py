"""Context-coded streams of the compressed container, version 4 (formats/compressed.md).

Two lossless streams per slab, each coded with constriction's ANS coder under a model whose
probabilities depend on already-coded neighbours in (s, t, u, v):

- **coverage** (`encode_coverage_stream`): the slab's hit flags. First one class per block
  of the VQ's block grid (0 all MISS, 1 mixed, 2 all hit), in the context of the classes of
  its neighbours at CLASS_NEIGHBOURS; then the hit flag of every ray of a mixed
  block, in the context of the flags of the rays at (u−1), (v−1), (u−1, v−1), (t−1), (s−1),
  (t−1, v−1) and (s−1, u−1). A ray in a uniform block is known from its class.
- **indices** (`encode_index_stream`): the codeword index of every non-empty block. The
  candidates are the indices of eight already-coded neighbour blocks, at (s−1), (t−1),
  (u−1), (v−1), (t−1, v−1), (s−1, u−1), (u−1, v−1) and (s−1, t−1), ranked by how many of
  them agree (then by that order). A *mode* says which ranked candidate the index is, or
  *new*; a new index is coded as its group (a contiguous range of the codebook: the
  subtree of one child of the tree's root, `tree_groups`) by the same ranking of the
  candidates' groups (or a new group, from a static table), then its place in the group
  from a static table per group. Modes are coded in the context (number of distinct
  candidates, votes of the first): a flat region copies its neighbour for ~1 bit.

Every probability comes from counts stored with the model (`ContextModel`, fitted on all of
a model's streams, two passes), so the coding is static and exactly reproducible. Both
streams are decoded along wavefronts: every neighbour above has a smaller coordinate sum
s + t + u + v, so the elements with one coordinate sum are decoded in one vectorised call
once the smaller sums are done (a slab of 32×32×64×64 rays: 189 calls). The streams of a
(partial) grid are independent of anything outside it: a neighbour outside the grid is
absent, so a range of s blocks can be coded on its own.

Decoding checks everything it decodes (a mode pointing at a candidate that is not there, a
group or place outside the codebook, a stream that does not end with its last symbol) and
raises ValueError; it never returns a silently different result.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

INDEX_NEIGHBOURS = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1),
                    (0, 1, 0, 1), (1, 0, 1, 0), (0, 0, 1, 1), (1, 1, 0, 0))
"""Offsets (ds, dt, du, dv) of the blocks whose indices are a block's candidates (all with a
smaller coordinate sum). 4 instead of 8 candidates: 11.7% instead of 14.3% below H0 on the
benchmark's upper body (modes alone, before groups)."""
CLASS_NEIGHBOURS = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1), (0, 1, 0, -1), (1, 0, -1, 0))
"""Offsets of the blocks whose classes are a block class's context (3**6 contexts)."""
RAY_NEIGHBOURS = ((0, 0, 1, 0), (0, 0, 0, 1), (0, 0, 1, 1), (0, 1, 0, 1), (0, 1, 0, 0), (0, 1, 0, -1),
                  (1, 0, 1, 0), (1, 0, 0, 0), (1, 0, -1, 0), (0, 1, 1, 0), (0, 1, -1, 0))
"""Offsets of the rays whose hit flags are a ray's context (2**11 contexts): the causal
neighbours in the ray's own view and the 3-neighbourhoods across the silhouette's parallax
in the previous views along s and t. Ideal cost of the benchmark head's mixed-block rays
(1.58 M): 85.7 KB with (u−1), (v−1), (u−1, v−1), (t−1), (s−1), (t−1, v−1), (s−1, u−1);
57.4 KB with the 3-neighbourhoods in v at t−1 and in u at s−1; 51.9 KB with these 11."""
WAVE_WEIGHTS = (3, 3, 1, 1)
"""Wavefront number of a position: 3 s + 3 t + u + v. A neighbour at offset (ds, dt, du, dv)
is decoded before the position when 3 ds + 3 dt + du + dv >= 1: every offset above is."""

_J = len(INDEX_NEIGHBOURS)
MODE_CONTEXTS = (_J + 1) * (_J + 1)
"""Contexts of a mode: (distinct candidates 0…J) × (votes of the first 0…J)."""
NEW = _J
"""The mode (and group mode) that says: none of the candidates."""


# ---------------------------------------------------------------------------------------
# Wavefronts and neighbours


def wavefronts(shape: tuple, flat: np.ndarray, offsets) -> list[tuple[np.ndarray, np.ndarray]]:
    """The flat C-order positions `flat` of a 4-D grid split by wavefront number
    WAVE_WEIGHTS · (s, t, u, v), ascending (within one number in the order of `flat`); each
    part with the flat positions of its neighbours p − offset, (m, len(offsets)) int64, −1
    where that is outside the grid. Every neighbour at an offset of positive wavefront number
    lies in an earlier part."""
    flat = np.ascontiguousarray(flat, np.int64)
    if len(flat) == 0:
        return []
    order, nb, cuts = _wave_table(np.asarray(shape, np.int64), flat, np.asarray(WAVE_WEIGHTS, np.int64),
                                  np.asarray(offsets, np.int64).reshape(-1, 4))
    return [(order[a:b], nb[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]


@njit(cache=True)
def _wave_table(shape, flat, weights, offsets):
    """`wavefronts` as arrays: (positions sorted by wavefront number, stably; their neighbours
    (m, J), −1 outside the grid; (parts + 1,) bounds of the parts), by a counting sort."""
    m, J = flat.shape[0], offsets.shape[0]
    coords = np.empty((m, 4), np.int64)
    key = np.empty(m, np.int64)
    kmax = 0
    for i in range(m):
        p = flat[i]
        k = 0
        for ax in range(3, -1, -1):
            coords[i, ax] = p % shape[ax]
            p //= shape[ax]
            k += weights[ax] * coords[i, ax]
        key[i] = k
        kmax = max(kmax, k)
    start = np.zeros(kmax + 2, np.int64)
    for i in range(m):
        start[key[i] + 1] += 1
    parts = 0
    for k in range(kmax + 1):
        parts += start[k + 1] > 0
        start[k + 1] += start[k]
    cuts = np.empty(parts + 1, np.int64)
    j = 0
    for k in range(kmax + 1):
        if start[k + 1] > start[k]:
            cuts[j] = start[k]
            j += 1
    cuts[parts] = m
    where = start[:-1].copy()
    order = np.empty(m, np.int64)
    nb = np.empty((m, J), np.int64)
    for i in range(m):
        q = where[key[i]]
        where[key[i]] += 1
        order[q] = flat[i]
        for jj in range(J):
            ok = True
            r = 0
            for ax in range(4):
                c = coords[i, ax] - offsets[jj, ax]
                if c < 0 or c >= shape[ax]:
                    ok = False
                    break
                r = r * shape[ax] + c
            nb[q, jj] = r if ok else -1
    return order, nb, cuts


@njit(cache=True)
def gather(values, positions, fill):
    """values[positions] (values flat), `fill` where a position is −1."""
    out = np.empty(positions.shape, values.dtype)
    for i in range(positions.shape[0]):
        for j in range(positions.shape[1]):
            p = positions[i, j]
            out[i, j] = values[p] if p >= 0 else fill
    return out


@njit(cache=True)
def _bits_context(values, positions):
    """(m,) int64 context number sum_j v_j 2**j of the 0/1 values at the (m, n) `positions`
    (0 outside the grid)."""
    out = np.zeros(positions.shape[0], np.int64)
    for i in range(positions.shape[0]):
        for j in range(positions.shape[1]):
            p = positions[i, j]
            if p >= 0 and values[p]:
                out[i] += 1 << j
    return out


@njit(cache=True)
def _class_context(values, positions):
    """(m,) int64 base-3 context number of the classes 0…2 at the (m, n) `positions` (outside
    the grid read as 0)."""
    out = np.zeros(positions.shape[0], np.int64)
    for i in range(positions.shape[0]):
        w = 1
        for j in range(positions.shape[1]):
            p = positions[i, j]
            if p >= 0:
                out[i] += w * values[p]
            w *= 3
    return out


# ---------------------------------------------------------------------------------------
# The ANS stream: segments in decode order, encoded in reverse


def _probs(counts: np.ndarray) -> np.ndarray:
    """Count rows → float64 probability rows (a row never seen: uniform)."""
    c = np.asarray(counts, np.float64)
    return np.where(c.sum(axis=-1, keepdims=True) > 0, c, 1.0)


class _Writer:
    """Symbols with their per-symbol probability rows, in decode order; `data()` encodes."""

    def __init__(self):
        self.segments = []

    def put(self, symbols: np.ndarray, rows: np.ndarray) -> None:
        if len(symbols):
            self.segments.append((np.ascontiguousarray(symbols, np.int32), np.ascontiguousarray(rows, np.float64)))

    def data(self) -> bytes:
        import constriction

        enc = constriction.stream.stack.AnsCoder()
        for sym, rows in reversed(self.segments):
            if rows.ndim == 1:  # Bernoulli probabilities of 1
                enc.encode_reverse(sym, constriction.stream.model.Bernoulli(perfect=False), rows)
            else:
                enc.encode_reverse(sym, constriction.stream.model.Categorical(perfect=False), rows)
        return enc.get_compressed().astype("<u4").tobytes()


class _Reader:
    """Decodes what a _Writer wrote, segment by segment; `finish()` checks the end."""

    def __init__(self, data: bytes, what: str):
        import constriction

        if len(data) % 4:
            raise ValueError(f"{what} stream: length is not a multiple of 4 bytes (truncated?)")
        self.what = what
        self.dec = constriction.stream.stack.AnsCoder(np.frombuffer(data, "<u4").astype(np.uint32))

    def get(self, rows: np.ndarray) -> np.ndarray:
        import constriction

        if len(rows) == 0:
            return np.zeros(0, np.int64)
        try:
            rows = np.ascontiguousarray(rows, np.float64)
            if rows.ndim == 1:
                out = self.dec.decode(constriction.stream.model.Bernoulli(perfect=False), rows)
            else:
                out = self.dec.decode(constriction.stream.model.Categorical(perfect=False), rows)
        except (ValueError, RuntimeError, TypeError) as e:
            raise ValueError(f"{self.what} stream: {e}") from None
        return out.astype(np.int64)

    def finish(self) -> None:
        if not self.dec.is_empty():
            raise ValueError(f"{self.what} stream: does not end with its last symbol (cut, padded or not this stream)")


# ---------------------------------------------------------------------------------------
# Models


@dataclass
class ContextModel:
    """Symbol counts per context of a model's context-coded streams (all slabs together).

    coverage: class_counts (729, 3) block classes per class context, bit_counts (128, 2) hit
    flags per ray context (2048, 2). indices: mode_counts and group_mode_counts (MODE_CONTEXTS, J + 1),
    group_counts (G,) of new groups, place_counts (K,) of new indices (the places of group g
    are entries bounds[g]…bounds[g+1] − 1); bounds (G + 1,) the groups (not stored: from the
    tree, `tree_groups`)."""

    class_counts: np.ndarray
    bit_counts: np.ndarray
    mode_counts: np.ndarray
    group_mode_counts: np.ndarray
    group_counts: np.ndarray
    place_counts: np.ndarray
    bounds: np.ndarray

    @classmethod
    def empty(cls, bounds: np.ndarray) -> "ContextModel":
        b = np.asarray(bounds, np.int64)
        z = np.zeros
        return cls(z((3 ** len(CLASS_NEIGHBOURS), 3), np.int64), z((1 << len(RAY_NEIGHBOURS), 2), np.int64),
                   z((MODE_CONTEXTS, _J + 1), np.int64), z((MODE_CONTEXTS, _J + 1), np.int64),
                   z(len(b) - 1, np.int64), z(int(b[-1]), np.int64), b)

    def pack(self, tables: tuple) -> bytes:
        """The counts of `tables` (COVERAGE_TABLES or INDEX_TABLES) as LEB128 varints, one
        table after the other in C order, then zstd (lftools.codec.entropy.pack_counts)."""
        from lftools.codec.entropy import pack_counts

        return pack_counts(np.concatenate([getattr(self, k).reshape(-1) for k in tables]))

    @classmethod
    def unpack(cls, data: bytes, bounds: np.ndarray, tables: tuple) -> "ContextModel":
        """Inverse of `pack` for the groups `bounds` (the alphabet is bounds[-1]); the other
        tables are zero."""
        from lftools.codec.entropy import unpack_counts

        m = cls.empty(bounds)
        sizes = [getattr(m, k).size for k in tables]
        flat = unpack_counts(data, sum(sizes))
        for k, a, b in zip(tables, np.cumsum([0] + sizes[:-1]), np.cumsum(sizes)):
            setattr(m, k, flat[a:b].reshape(getattr(m, k).shape))
        return m

    def place_table(self) -> np.ndarray:
        """(G, W) float64 probability rows of the places of each group (W the largest group,
        at least 2; zero past a group's end; a group never seen: uniform over its places)."""
        size = np.diff(self.bounds)
        width = max(int(size.max(initial=1)), 2)
        ok = np.arange(width)[None, :] < size[:, None]
        pos = np.minimum(self.bounds[:-1, None] + np.arange(width)[None, :], max(len(self.place_counts) - 1, 0))
        rows = np.where(ok, self.place_counts[pos] if len(self.place_counts) else 0, 0).astype(np.float64)
        return np.where(rows.sum(axis=1, keepdims=True) > 0, rows, ok.astype(np.float64))


COVERAGE_TABLES = ("class_counts", "bit_counts")
"""The tables of a coverage model (the container's `coverage_model`)."""
INDEX_TABLES = ("mode_counts", "group_mode_counts", "group_counts", "place_counts")
"""The tables of a context index model (the container's `index_model`)."""


def tree_groups(tree_shape: np.ndarray, alphabet: int) -> np.ndarray:
    """(G + 1,) group bounds of a codebook of `alphabet` codewords from its tree (children per
    node in depth-first preorder, leaves = codewords in order; lftools.codec.vq.TreeVQ.tree_shape_):
    group g is the leaves under the root's g-th child; codewords past the tree's leaves (added
    by coverage repair) are one more group. A tree of a single leaf is one group."""
    ts = np.asarray(tree_shape, np.int64)
    if len(ts) == 0 or ts[0] == 0:
        sizes = [min(1, alphabet)] if alphabet else []
    else:
        sizes, pos = [], 1
        for _ in range(int(ts[0])):  # each root child: walk its subtree, counting leaves
            need, leaves = 1, 0
            while need:
                if pos >= len(ts):
                    raise ValueError("tree shape: ends inside a subtree")
                need += int(ts[pos]) - 1
                leaves += ts[pos] == 0
                pos += 1
            sizes.append(leaves)
        if pos != len(ts):
            raise ValueError(f"tree shape: {len(ts) - pos} entries after the root's subtrees")
    if sum(sizes) > alphabet:
        raise ValueError(f"tree shape: {sum(sizes)} leaves, the codebook has {alphabet} codewords")
    if sum(sizes) < alphabet:
        sizes.append(alphabet - sum(sizes))
    return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)


# ---------------------------------------------------------------------------------------
# Coverage


def block_classes(hit: np.ndarray, block: tuple) -> np.ndarray:
    """(nbs, nbt, nbu, nbv) uint8 classes of the blocks (bs, bt, bu, bv) of a (Ns, Nt, Nu, Nv)
    hit mask: 0 all MISS, 1 mixed, 2 all hit (a block past the edge is padded by repetition,
    as lftools.codec.blocks.to_blocks pads)."""
    pad = [(0, (-n) % b) for n, b in zip(hit.shape, block)]
    h = np.pad(hit, pad, mode="edge") if any(p[1] for p in pad) else hit
    g = tuple(n // b for n, b in zip(h.shape, block))
    n = h.reshape(g[0], block[0], g[1], block[1], g[2], block[2], g[3], block[3]).sum(axis=(1, 3, 5, 7))
    full = int(np.prod(block))
    return np.where(n == 0, 0, np.where(n == full, 2, 1)).astype(np.uint8)


def _class_pass(classes: np.ndarray, model: ContextModel, io, counts: np.ndarray | None) -> np.ndarray:
    """Code (io a _Writer, classes given) or decode (io a _Reader, classes filled in) the block
    classes along wavefronts; counts (81, 3) accumulates the symbols when given."""
    shape, flat_cls = classes.shape, classes.reshape(-1)
    rows_all = _probs(model.class_counts)
    for part, nb in wavefronts(shape, np.arange(flat_cls.size), CLASS_NEIGHBOURS):
        sym = _code_part(io, flat_cls, part, _class_context(flat_cls, nb), rows_all, counts)
        if len(sym) and sym.max() > 2:
            raise ValueError(f"coverage stream: block class {int(sym.max())}")
    return classes


def _code_part(io, flat: np.ndarray, part: np.ndarray, ctx: np.ndarray, probs: np.ndarray, counts: np.ndarray | None) -> np.ndarray:
    """Code (io a _Writer) or decode (io a _Reader, into flat[part]) the symbols at `part` of
    one wavefront, each with the model probs[ctx] of its context; counts (contexts, symbols)
    accumulates the coded symbols when given. Returns the symbols."""
    if isinstance(io, _Writer):
        sym = flat[part].astype(np.int64)
        if counts is not None:
            np.add.at(counts, (ctx, sym), 1)
        io.put(sym, probs[ctx])
    else:
        sym = io.get(probs[ctx])
        flat[part] = sym
    return sym


def _ray_pass(hit: np.ndarray, mixed: np.ndarray, model: ContextModel, io, counts: np.ndarray | None) -> None:
    """Code or decode the hit flags of the rays in mixed blocks (`mixed` (Ns, Nt, Nu, Nv) bool)
    along wavefronts; `hit` holds the known flags (uniform blocks) and receives the decoded ones."""
    shape, flat_hit, flat_mixed = hit.shape, hit.reshape(-1), mixed.reshape(-1)
    bit_counts = np.asarray(model.bit_counts, np.float64)
    tot = bit_counts.sum(axis=1)
    p1 = np.where(tot > 0, bit_counts[:, 1] / np.maximum(tot, 1), 0.5)
    for part, nb in wavefronts(shape, np.flatnonzero(flat_mixed), RAY_NEIGHBOURS):
        _code_part(io, flat_hit, part, _bits_context(flat_hit, nb), p1, counts)


def _ray_block_mask(classes: np.ndarray, block: tuple, shape: tuple, value: int) -> np.ndarray:
    """(Ns, Nt, Nu, Nv) bool: the ray's block has class `value`."""
    m = classes == value
    for ax, b in enumerate(block):
        m = np.repeat(m, b, axis=ax)
    return np.ascontiguousarray(m[: shape[0], : shape[1], : shape[2], : shape[3]])


def _coverage_writer(hit: np.ndarray, block: tuple, model: ContextModel, counts: ContextModel | None) -> _Writer:
    hit = np.ascontiguousarray(hit, np.uint8)
    classes = block_classes(hit.astype(bool), block)
    w = _Writer()
    _class_pass(classes, model, w, None if counts is None else counts.class_counts)
    _ray_pass(hit, _ray_block_mask(classes, block, hit.shape, 1), model, w, None if counts is None else counts.bit_counts)
    return w


def coverage_counts(hit: np.ndarray, block: tuple, model: ContextModel) -> None:
    """Add the symbols of this hit mask's coverage stream to model.class_counts and bit_counts
    (the first pass of a two-pass fit)."""
    _coverage_writer(hit, block, model, model)


def encode_coverage_stream(hit: np.ndarray, block: tuple, model: ContextModel) -> bytes:
    """The coverage stream of a (Ns, Nt, Nu, Nv) bool hit mask (a slab, or a range of its s
    samples that starts at a block boundary), with blocks (bs, bt, bu, bv), under `model`."""
    return _coverage_writer(hit, block, model, None).data()


def decode_coverage_stream(data: bytes, shape: tuple, block: tuple, model: ContextModel) -> np.ndarray:
    """Inverse of `encode_coverage_stream`: the (Ns, Nt, Nu, Nv) bool hit mask."""
    from lftools.containers import check_allocation

    check_allocation(2 * int(np.prod(shape)), "coverage")
    grid = tuple(-(-int(n) // b) for n, b in zip(shape, block))
    r = _Reader(data, "coverage")
    classes = _class_pass(np.zeros(grid, np.uint8), model, r, None)
    hit = _ray_block_mask(classes, block, shape, 2).astype(np.uint8)
    _ray_pass(hit, _ray_block_mask(classes, block, shape, 1), model, r, None)
    r.finish()
    return hit.astype(bool)


# ---------------------------------------------------------------------------------------
# Indices


@njit(cache=True)
def _ranked(cand):
    """Candidates (m, J) int64 (−1 = none) → (ranked (m, J), n distinct (m,), context (m,)):
    the distinct candidates by votes (how many of the J agree), ties by position, then −1;
    the context n (J + 1) + votes of the first."""
    m, J = cand.shape
    ranked = np.full((m, J), -1, np.int64)
    n = np.zeros(m, np.int64)
    ctx = np.zeros(m, np.int64)
    vals = np.empty(J, np.int64)
    votes = np.empty(J, np.int64)
    for i in range(m):
        k = 0
        for j in range(J):
            c = cand[i, j]
            if c < 0:
                continue
            q = 0
            while q < k and vals[q] != c:
                q += 1
            if q < k:
                votes[q] += 1
            else:
                vals[k] = c
                votes[k] = 1
                k += 1
        for a in range(1, k):  # stable insertion sort by votes, descending
            va, vo = vals[a], votes[a]
            b = a - 1
            while b >= 0 and votes[b] < vo:
                vals[b + 1] = vals[b]
                votes[b + 1] = votes[b]
                b -= 1
            vals[b + 1] = va
            votes[b + 1] = vo
        for q in range(k):
            ranked[i, q] = vals[q]
        n[i] = k
        ctx[i] = k * (J + 1) + (votes[0] if k > 0 else 0)
    return ranked, n, ctx


def _index_pass(grid_idx: np.ndarray, model: ContextModel, io, counts: ContextModel | None) -> None:
    """Code (io a _Writer; grid_idx holds every index, −1 at empty blocks) or decode (io a
    _Reader; grid_idx −1 at empty blocks, −2 at blocks to decode, filled in) along wavefronts;
    `counts` accumulates the symbols when given."""
    shape, flat = grid_idx.shape, grid_idx.reshape(-1)
    bounds = model.bounds
    group_of = np.repeat(np.arange(len(bounds) - 1), np.diff(bounds))
    G = len(bounds) - 1
    mode_rows, gmode_rows = _probs(model.mode_counts), _probs(model.group_mode_counts)
    group_row = _probs(np.pad(model.group_counts, (0, max(0, 2 - G)))[None, :])[0]
    places = model.place_table()
    writing = isinstance(io, _Writer)
    for part, nb in wavefronts(shape, np.flatnonzero(flat != -1), INDEX_NEIGHBOURS):
        cand = gather(flat, nb, -1)
        ranked, n, ctx = _ranked(cand)
        if writing:
            x = flat[part]
            hitc = ranked == x[:, None]
            mode = np.where(hitc.any(axis=1), hitc.argmax(axis=1), NEW)
            io.put(mode, mode_rows[ctx])
        else:
            mode = io.get(mode_rows[ctx])
            if ((mode != NEW) & (mode >= n)).any():
                raise ValueError("index stream: a mode points at a candidate that is not there")
            x = np.where(mode != NEW, np.take_along_axis(ranked, np.minimum(mode, _J - 1)[:, None], 1)[:, 0], -1)
        new = mode == NEW
        gr, gn, gctx = _ranked(np.where(cand[new] >= 0, group_of[np.maximum(cand[new], 0)], -1))
        if writing:
            g = group_of[x[new]]
            hitg = gr == g[:, None]
            gmode = np.where(hitg.any(axis=1), hitg.argmax(axis=1), NEW)
            io.put(gmode, gmode_rows[gctx])
            gnew = gmode == NEW
            io.put(g[gnew], np.broadcast_to(group_row, (int(gnew.sum()), len(group_row))))
            place = x[new] - bounds[g]
            io.put(place, places[g])
            if counts is not None:
                np.add.at(counts.mode_counts, (ctx, mode), 1)
                np.add.at(counts.group_mode_counts, (gctx, gmode), 1)
                np.add.at(counts.group_counts, g[gnew], 1)
                np.add.at(counts.place_counts, x[new], 1)
        else:
            gmode = io.get(gmode_rows[gctx])
            if ((gmode != NEW) & (gmode >= gn)).any():
                raise ValueError("index stream: a group mode points at a candidate group that is not there")
            g = np.take_along_axis(gr, np.minimum(gmode, _J - 1)[:, None], 1)[:, 0]
            gnew = gmode == NEW
            g[gnew] = io.get(np.broadcast_to(group_row, (int(gnew.sum()), len(group_row))))
            if len(g) and g.max() >= G:
                raise ValueError(f"index stream: group {int(g.max())} outside the codebook's {G}")
            place = io.get(places[g])
            if (place >= np.diff(bounds)[g]).any():
                raise ValueError("index stream: a place past the end of its group")
            x[new] = bounds[g] + place
            flat[part] = x


def index_grid(idx: np.ndarray, empty: np.ndarray) -> np.ndarray:
    """(nbs, nbt, nbu, nbv) int64 grid of the indices of the non-empty blocks (block order),
    −1 at the empty blocks."""
    g = np.full(empty.shape, -1, np.int64)
    g[~empty] = np.asarray(idx, np.int64)
    return g


def index_counts(idx: np.ndarray, empty: np.ndarray, model: ContextModel) -> None:
    """Add the symbols of this (partial) grid's index stream to the model's index tables (the
    first pass of a two-pass fit). idx: (n,) the non-empty blocks' indices in block order;
    empty (nbs, nbt, nbu, nbv) bool."""
    _index_pass(index_grid(idx, empty), model, _Writer(), model)


def encode_index_stream(idx: np.ndarray, empty: np.ndarray, model: ContextModel) -> bytes:
    """The context-coded index stream of a (partial) block grid: idx (n,) in [0, K) the
    indices of its non-empty blocks in block order, empty (nbs, nbt, nbu, nbv) bool."""
    idx = np.asarray(idx, np.int64)
    if len(idx) and (idx.min() < 0 or idx.max() >= model.bounds[-1]):
        raise ValueError(f"indices outside [0, {int(model.bounds[-1])})")
    w = _Writer()
    _index_pass(index_grid(idx, empty), model, w, None)
    return w.data()


def decode_index_stream(data: bytes, empty: np.ndarray, model: ContextModel) -> np.ndarray:
    """Inverse of `encode_index_stream`: (n,) int64 indices of the non-empty blocks in block order."""
    from lftools.containers import check_allocation

    check_allocation(8 * int(np.size(empty)), "index grid")
    g = np.where(np.asarray(empty, bool), -1, -2).astype(np.int64)
    r = _Reader(data, "index")
    _index_pass(g, model, r, None)
    r.finish()
    return g[~np.asarray(empty, bool)]
