"""Compression of per-model fields and the compressed container (formats/compressed.md).

Per model (docs/design.md §6): every slab's rays → block vectors (lftools.codec.blocks); all-MISS blocks
are skipped (a skip map per slab); the other blocks of all slabs train one tree-structured
VQ (lftools.codec.vq) and are encoded against its rounded codebook; coverage is then enforced
exactly (blocks.enforce_coverage); the index stream of each slab is entropy-coded with one
static model per model (lftools.codec.entropy), the codebook too. ``codewords == 0`` stores the
model raw (the paper's Lower column, rate 1).

`decode_compressed(path)` gives the same in-memory `Fields` as `lftools.fields.container.read_fields`
(same shapes, dtypes and metadata; the values are the quantised ones), so the renderer renders
from the compressed container directly.
"""
from __future__ import annotations

import json
import time
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lftools import __version__
from lftools.containers import brief as brief_error
from lftools.codec.blocks import (DEPTH_TOP, MISS_THRESHOLD, BlockSpec, block_axes, block_spec, channel_weights, empty_vector,
                     enforce_coverage, from_blocks, slab_to_blocks)
from lftools.codec.entropy import (BYTE_CODERS, CODERS, array_header, entropy_bits, get_coder, pack_array, pack_counts,
                                   symbol_counts, unpack_array, unpack_counts, zstd_compress, zstd_decompress)
from lftools.containers import READ_ERRORS, check_allocation, open_container, read_container, writing  # noqa: F401 - open_container: public name
from lftools.codec.context import COVERAGE_TABLES, INDEX_TABLES
from lftools.errors import ContainerError
from lftools.fields.container import (FIELDS_FORMAT, FIELDS_VERSION, Fields, ModelFields, SlabFields, hit_code_range,
                                      read_model_meta, read_slab_arrays, read_slab_meta, write_model_meta, write_slab_meta)

COMPRESSED_FORMAT = "lftools-compressed"
COMPRESSED_VERSION = 4
"""The newest version written (2: no wall-clock seconds in the file, and the whole-file
checksum header of lftools.containers; 3: each slab's boundary codes, when the fields have
them, in a lossless stream; 4: optional lossless coverage streams and context-coded index
streams, lftools.codec.context, and every `vq` slab's streams in independently decodable
chunks of st blocks, with a chunk table); read_compressed reads every version from 1 to it."""

BOUNDARY_SINCE = 3
"""The first version whose slabs may carry a `boundary` stream."""
STREAMS_SINCE = 4
"""The first version whose codecs may name `coverage` `stream` or `indices` `context`."""
CHUNKED_SINCE = 4
"""The first version whose `vq` slabs carry a chunk table (`chunks`); an older slab's
streams are read as one chunk of all its st blocks."""

CHUNK_BLOCKS = 64
"""st blocks per chunk, the unit of random access (docs/design.md §6.7): consecutive
(s block, t block) pairs in C order, all their uv blocks; a slab uses the largest count up to
this that divides its t blocks or is a multiple of them (`fit_chunk`)."""
CHUNK_COLUMNS = ("symbols", "index", "coverage")
"""Columns of a slab's chunk table: per chunk, its coded blocks and the bytes of its part of
each stream (0 for a stream the slab does not have). The boundary codes are one zstd frame a
slab (docs/design.md §6.7: zstd loses 29-37% on chunks of them)."""


def fit_chunk(chunk_blocks: int, grid: tuple) -> int:
    """The st blocks per chunk a slab of block `grid` (s, t, u, v) uses for a requested
    `chunk_blocks`: a divisor of its t blocks (a chunk inside one s block row) or a multiple
    of them (whole rows: a range of s blocks), at most all its st blocks (0: all of them)."""
    gs, gt = int(grid[0]), int(grid[1])
    cb = gs * gt if int(chunk_blocks) == 0 else max(1, min(int(chunk_blocks), gs * gt))
    if cb >= gt:
        return cb // gt * gt
    return max(d for d in range(1, cb + 1) if gt % d == 0)

COVERAGES = ("vq", "stream")
"""Codec.coverage values (version 4; older files are 'vq')."""
INDEX_MODELS = ("static", "context")
"""Codec.indices values (version 4; older files are 'static')."""

SEALED_SINCE = 2
"""The first version whose files carry the checksum header; one of this version or later
without it is refused."""

RUN_STATS = ("train_s", "encode_s", "decode_s")
"""Keys of CompressedModel.stats that differ from run to run (wall-clock seconds): kept in
memory and in the compress stage's ``*.config.json``, never written into the container, so
that the same fields and codecs give the same bytes."""


@dataclass(frozen=True)
class Codec:
    """Resolved compression settings of one model (stored with it, formats/compressed.md)."""

    block: BlockSpec = BlockSpec()
    """Block shape and where depth goes (lftools.codec.blocks.BlockSpec, or a preset name)."""
    codewords: int = 16384
    """Requested codebook size K; 0 stores the model raw."""
    quantizer: str = "tree"
    """Quantizer name in lftools.registry.QUANTIZERS."""
    params: dict = field(default_factory=dict)
    """Extra quantizer hyperparameters (e.g. branching, beam, train_size)."""
    weights: dict = field(default_factory=dict)
    """Distortion weight per channel group {'rgb', 'diffuse', 'depth'} (blocks.CHANNEL_WEIGHTS)."""
    search: str = "tree"
    """Encoder: 'tree' (descent) or 'full' (exhaustive search, the reference)."""
    coder: str = "ans"
    """Entropy coder of the index streams (lftools.codec.entropy.CODERS)."""
    codebook_coder: str = "lzma"
    """Lossless coder of the codebook bytes (lftools.codec.entropy.BYTE_CODERS)."""
    seed: int = 0
    """Seed of the training sample and of k-means; results depend on it."""
    coverage: str = "vq"
    """Where the hit flags go: 'vq' (the vectors' depth, made exact by coverage repair, and a
    skip map) or 'stream' (a lossless context-coded stream per slab, lftools.codec.context;
    the VQ then ignores MISS samples: they are filled with their block's mean hit values)."""
    indices: str = "static"
    """Index streams: 'static' (one memoryless model of the symbol counts) or 'context'
    (conditioned on neighbouring blocks' indices, lftools.codec.context; ANS only)."""
    boundary_bits: int = 0
    """Bits of a `vq` model's boundary codes stored (1 … 8; 0 = as the fields have them; a
    raw model stores them exactly). Fewer bits requantize the distance
    (lftools.fields.boundary.requantize_boundary); the hit flags, the codes' top bit, stay exact."""
    chunk_blocks: int = CHUNK_BLOCKS
    """st blocks per chunk of a `vq` model's streams, the unit of random access (`fit_chunk`;
    0: one chunk of all a slab's st blocks, docs/design.md §6.7)."""

    def __post_init__(self):
        object.__setattr__(self, "block", block_spec(self.block))
        if int(self.codewords) < 0:
            raise ValueError("codewords must be >= 0")
        if self.coverage not in COVERAGES or self.indices not in INDEX_MODELS:
            raise ValueError(f"coverage must be one of {COVERAGES} and indices one of {INDEX_MODELS}, "
                             f"got {self.coverage!r}, {self.indices!r}")
        if self.coverage == "stream" and self.block.depth == "side":
            raise ValueError("coverage 'stream' needs depth in the vector or 'near' (side depth is lossless already)")
        if self.block.depth == "near" and self.coverage != "stream":
            raise ValueError("block depth 'near' needs coverage 'stream' (its stream codes the depth of the hits only)")
        if self.indices == "context" and self.coder != "ans":
            raise ValueError(f"indices 'context' are ANS-coded; coder {self.coder!r} does not apply")
        if not 0 <= int(self.boundary_bits) <= 8:
            raise ValueError(f"boundary_bits must be 0 (as the fields) or 1 … 8, got {self.boundary_bits!r}")
        if int(self.chunk_blocks) < 0:
            raise ValueError(f"chunk_blocks must be >= 0 (0: one chunk per slab), got {self.chunk_blocks!r}")

    def to_dict(self) -> dict:
        return {"block": self.block.to_dict(), "codewords": int(self.codewords), "quantizer": self.quantizer,
                "params": dict(self.params), "weights": dict(self.weights), "search": self.search,
                "coder": self.coder, "codebook_coder": self.codebook_coder, "seed": int(self.seed), "depth_top": DEPTH_TOP, "miss_threshold": MISS_THRESHOLD,
                "coverage": self.coverage, "indices": self.indices, "boundary_bits": int(self.boundary_bits),
                "chunk_blocks": int(self.chunk_blocks)}

    @classmethod
    def from_dict(cls, d: dict) -> "Codec":
        keys = ("block", "codewords", "quantizer", "params", "weights", "search", "coder", "codebook_coder", "seed",
                "coverage", "indices", "boundary_bits", "chunk_blocks")
        return cls(**{k: d[k] for k in keys if k in d})


def coverage_for(block, coverage: str) -> str:
    """The coverage coding a block's depth allows: `coverage` with depth in the vector,
    'stream' with depth 'near' (its stream codes hits only), 'vq' with 'side' (exact already)."""
    depth = block_spec(block).depth
    return coverage if depth == "vector" else "stream" if depth == "near" else "vq"


@dataclass
class CompressedSlab:
    """One slab: its geometry and depth coding, skip map and coded index stream (or raw arrays)."""

    fields: SlabFields  # geometry + depth attributes; arrays are None (or the raw arrays)
    grid: tuple = ()
    blocks: int = 0
    empty: int = 0
    skip: bytes = b""
    index: bytes = b""
    side_depth: bytes = b""
    boundary: bytes = b""
    """The slab's boundary codes (fields.boundary), one zstd frame; b"" when it has none."""
    coverage: bytes = b""  # the lossless coverage streams (codec coverage 'stream'; replaces skip), one per chunk
    chunk_blocks: int = 0
    """st blocks per chunk (`fit_chunk`; the last chunk may have fewer)."""
    chunks: np.ndarray | None = None
    """(chunks, 3) int64, CHUNK_COLUMNS: coded blocks, bytes of its index and coverage streams."""
    hit_codes: tuple | None = None
    """(lowest, highest) depth code of the decoded hit rays, () when none hits, None when
    not known (before version 4): what a renderer needs of a slab's depth before any chunk
    of it is decoded (lftools.render.reference.is_flat)."""
    near_rows: int = 0
    """With block depth 'near': the rows of s of each chunk of `side_depth` (0: one chunk)."""

    @property
    def coded(self) -> int:
        return self.blocks - self.empty

    def chunk_span(self, c: int, bs: int, bt: int) -> tuple[int, int, int, int, int, int]:
        """Chunk c's rectangle of st samples, first and end s, first and end t, then its first
        and end block (block order), for st blocks of bs × bt samples."""
        gs, gt = int(self.grid[0]), int(self.grid[1])
        ns, nt = (int(x) for x in self.fields.slab.shape[:2])
        uv = self.blocks // (gs * gt)  # blocks per st block
        k0 = c * self.chunk_blocks
        k1 = min(gs * gt, k0 + self.chunk_blocks)
        sb0, tb0 = divmod(k0, gt)
        sb1, tb1 = (k1 - 1) // gt + 1, (k1 - 1) % gt + 1
        if sb1 > sb0 + 1:  # whole rows
            tb0, tb1 = 0, gt
        return sb0 * bs, min(ns, sb1 * bs), tb0 * bt, min(nt, tb1 * bt), k0 * uv, k1 * uv

    def chunk_spans(self, bs: int, bt: int) -> list[tuple[int, int, int, int, int, int]]:
        """`chunk_span` of every chunk."""
        n = -(-int(self.grid[0]) * int(self.grid[1]) // self.chunk_blocks)
        return [self.chunk_span(c, bs, bt) for c in range(n)]

    def part(self, c: int, stream: str) -> bytes:
        """Chunk c's part of `stream` ('index' or 'coverage')."""
        col = CHUNK_COLUMNS.index(stream)
        start = int(self.chunks[:c, col].sum())
        return getattr(self, stream)[start:start + int(self.chunks[c, col])]


@dataclass
class CompressedModel:
    meta: ModelFields  # metadata; slabs empty
    codec: Codec
    slabs: dict  # name -> CompressedSlab
    codebook: np.ndarray | None = None  # (K, dim) uint8
    codebook_blob: bytes = b""
    tree_blob: bytes = b""
    counts_blob: bytes = b""
    stats: dict = field(default_factory=dict)
    quantizer: object = None  # the fitted quantizer, in memory after compress_model only
    coverage_blob: bytes = b""  # the coverage streams' model (codec coverage 'stream')

    @property
    def raw(self) -> bool:
        return self.codebook is None and not self.codebook_blob

    @property
    def dim(self) -> int:
        return self.codec.block.dim(self.meta.diffuse_kind)

    @property
    def codewords(self) -> int:
        if self.codebook is None:
            return array_header(self.codebook_blob)[0] if self.codebook_blob else 0
        return len(self.codebook)

    def vectors(self) -> np.ndarray:
        """The (K, dim) uint8 codebook, decoded from its blob on first use (a container read
        with ``codebooks=False`` defers it to the first chunk decoded)."""
        if self.codebook is None:
            self.codebook = unpack_array(self.codebook_blob, self.codec.codebook_coder, shape=(self.codewords, self.dim))
        return self.codebook

    def stored_bytes(self) -> dict:
        """Bytes stored per part (what the table reports as coded sizes); "skip" is the
        coverage: the skip maps, or the coverage streams and their model that replace them."""
        boundary = sum(len(s.boundary) for s in self.slabs.values())
        if self.raw:
            raw = sum(sf.fields.ambient.nbytes + sf.fields.diffuse.nbytes + sf.fields.depth.nbytes for sf in self.slabs.values())
            return {"raw": raw, "codebook": 0, "tree": 0, "counts": 0, "skip": 0, "index": 0, "side": 0, "boundary": boundary}
        return {"raw": 0, "codebook": len(self.codebook_blob), "tree": len(self.tree_blob), "counts": len(self.counts_blob),
                "skip": sum(len(s.skip) + len(s.coverage) for s in self.slabs.values()) + len(self.coverage_blob),
                "index": sum(len(s.index) + _table_bytes(s) for s in self.slabs.values()),
                "side": sum(len(s.side_depth) for s in self.slabs.values()), "boundary": boundary}


def _table_bytes(cs: CompressedSlab) -> int:
    """Bytes of the slab's stored chunk table: none before version 4, whose slabs (read or
    compressed now) state their hit codes; 12 a chunk from it on (CHUNK_COLUMNS)."""
    return 0 if cs.hit_codes is None or cs.chunks is None else 4 * cs.chunks.size


@dataclass
class CompressedFields:
    models: dict  # name -> CompressedModel
    scene_name: str = ""
    attrs: dict = field(default_factory=dict)  # the fields container's root attributes


# ---------------------------------------------------------------------------------------
# Compute


def _shell(sf: SlabFields, arrays=(None, None, None)) -> SlabFields:
    """`sf`'s geometry, depth coding and boundary codes (stored apart from the VQ: they are the
    silhouettes, which the VQ must not move) with `arrays` (ambient, diffuse, depth)."""
    return SlabFields(sf.slab, *arrays, depth_offset=sf.depth_offset, depth_scale=sf.depth_scale, depth_bits=sf.depth_bits,
                      boundary=sf.boundary, boundary_bits=sf.boundary_bits, boundary_radius_cells=sf.boundary_radius_cells)


def _meta(mf: ModelFields) -> ModelFields:
    return replace(mf, slabs={})


def compress_model(mf: ModelFields, codec: Codec = Codec(), *, progress=None, fitted=None) -> CompressedModel:
    """Quantise and entropy-code one model's fields; `progress(str)` is told each step.

    `fitted`: a quantizer already fitted on this model's vectors with this codec (e.g. the
    ``.quantizer`` of an earlier result), reused instead of training; sweeps over
    `codec.search` or `codec.coder` then train once.
    Returns a CompressedModel whose ``stats`` holds timings (train_s, encode_s, decode_s;
    in memory only, see RUN_STATS), counts (vectors, empty_blocks, coverage repair) and
    per-channel PSNR over hit rays.
    """
    from lftools.registry import make_quantizer

    say = progress or (lambda s: None)
    if codec.codewords == 0:
        slabs = {n: CompressedSlab(_shell(sf, (sf.ambient, sf.diffuse, sf.depth)), boundary=boundary_blob(sf))
                 for n, sf in mf.slabs.items()}
        cm = CompressedModel(_meta(mf), codec, slabs)
        cm.stats = {"train_s": 0.0, "encode_s": 0.0, "decode_s": 0.0, "vectors": 0, "empty_blocks": 0,
                    "psnr_rgb": float("inf"), "psnr_diffuse": float("inf"), "psnr_depth": float("inf"), "psnr_field": float("inf")}
        return cm
    codec = clamp_block(codec, mf)
    mf = with_boundary_bits(mf, codec.boundary_bits)  # a raw model (above) keeps them exact, as everything else
    spec, kind = codec.block, mf.diffuse_kind
    lossless = codec.coverage == "stream"
    say("blocks")
    blocks = {n: slab_to_blocks(sf, spec, fill_depth=lossless) for n, sf in mf.slabs.items()}
    X = np.concatenate([b.vectors[~b.empty] for b in blocks.values()]) if blocks else np.zeros((0, spec.dim(kind)), np.uint8)
    w = channel_weights(spec, kind, codec.weights)
    say("train")
    t0 = time.perf_counter()
    if fitted is None:
        vq = make_quantizer(codec.quantizer, int(codec.codewords), weights=w, random_state=int(codec.seed), **codec.params).fit(X)
    else:
        vq = fitted
    train_s = time.perf_counter() - t0
    say("encode")
    t0 = time.perf_counter()
    idx = vq.transform(X, search=codec.search) if len(X) else np.zeros(0, np.int64)
    codebook = vq.codebook_
    repair = None
    if spec.depth == "vector" and not lossless:
        codebook, idx, repair = enforce_coverage(X, idx, codebook, spec.samples, spec.channels(kind), w)
    codebook = canonical_codebook(codebook, spec, kind)
    slabs, parts, pos = {}, {}, 0
    for n, b in blocks.items():
        m = int((~b.empty).sum())
        slabs[n] = coded_slab(mf.slabs[n], b.grid, b.empty, b.side_depth, spec, codec.chunk_blocks)
        parts[n] = (idx[pos:pos + m], b.empty.reshape(b.grid))
        pos += m
    cm = CompressedModel(_meta(mf), codec, slabs, codebook, pack_array(codebook, codec.codebook_coder, groups=spec.channels(kind)),
                         zstd_compress(vq.tree_shape_.astype("<u4").tobytes()))
    code_streams(cm, parts, {n: sf.hit for n, sf in mf.slabs.items()})
    encode_s = time.perf_counter() - t0
    say("verify")
    t0 = time.perf_counter()
    dec = decode_model(cm)
    decode_s = time.perf_counter() - t0
    for n, sf in dec.slabs.items():
        slabs[n].hit_codes = sf.hit_codes()
    cm.stats = {"train_s": train_s, "encode_s": encode_s, "decode_s": decode_s, "vectors": int(sum(len(b.empty) for b in blocks.values())),
                "empty_blocks": int(sum(b.empty.sum() for b in blocks.values())), "coded_vectors": int(len(X)),
                "codewords_trained": int(vq.n_codewords_), "entropy_bits": entropy_bits(symbol_counts(idx, len(codebook))),
                "tree_depth": int(vq.depth_), "coverage_repair": repair.to_dict() if repair else None,
                **field_psnr(mf, dec)}
    cm.quantizer = vq  # in memory only (not stored): lets a sweep reuse the training
    return cm


def with_boundary_bits(mf: ModelFields, bits: int) -> ModelFields:
    """`mf` with every slab's boundary codes of more than `bits` bits requantized to `bits`
    (0: `mf` itself); slabs without codes, or with `bits` or fewer, as they are."""
    from lftools.fields.boundary import requantize_boundary

    if not bits or all(sf.boundary is None or sf.boundary_bits <= bits for sf in mf.slabs.values()):
        return mf
    slabs = {n: sf if sf.boundary is None or sf.boundary_bits <= bits else
             replace(sf, boundary=requantize_boundary(sf.boundary, bits=sf.boundary_bits, to_bits=bits,
                                                      radius_cells=sf.boundary_radius_cells), boundary_bits=bits)
             for n, sf in mf.slabs.items()}
    return replace(mf, slabs=slabs)


def coded_slab(sf: SlabFields, grid, empty: np.ndarray, side_depth=None, spec: BlockSpec = BlockSpec(),
               chunk_blocks: int = CHUNK_BLOCKS) -> CompressedSlab:
    """A VQ slab as stored, but for its coverage and index streams (`code_streams` codes
    them): block grid, the counts of its `empty` (blocks,) bool, its chunking (`fit_chunk` of
    `chunk_blocks`), the boundary codes of `sf` and, with depth beside the vector,
    `side_depth` (the slab's depth codes): zstd with block `spec` depth 'side', the
    near-lossless stream of lftools.codec.depthcode with 'near'."""
    cs = CompressedSlab(_shell(sf), tuple(grid), len(empty), int(empty.sum()), boundary=boundary_blob(sf),
                        chunk_blocks=fit_chunk(chunk_blocks, grid))
    if side_depth is not None and spec.depth == "near":
        from lftools.codec.depthcode import encode_near

        cs.side_depth, _ = encode_near(side_depth, side_depth != sf.depth_miss, spec.delta, sf.depth_miss, cs.near_rows)
    elif side_depth is not None:
        cs.side_depth = zstd_compress(np.ascontiguousarray(side_depth).tobytes())
    return cs


def boundary_blob(sf: SlabFields) -> bytes:
    """The slab's boundary codes, zstd (b"" without), apart from the VQ: they are the silhouettes."""
    return b"" if sf.boundary is None else zstd_compress(np.ascontiguousarray(sf.boundary, np.uint8).tobytes())


def chunk_parts(cs: CompressedSlab, spec: BlockSpec, idx: np.ndarray, empty: np.ndarray) -> list:
    """The slab's chunks as (st samples (s0, s1, t0, t1), block rectangle (sb0, sb1, tb0, tb1),
    indices of the chunk's non-empty blocks, its empty (grid) bool): idx the slab's indices in
    block order, empty its (grid) bool. A chunk's blocks are consecutive in block order."""
    bs, bt = spec.shape[2:]
    out, pos = [], 0
    for s0, s1, t0, t1, _, _ in cs.chunk_spans(bs, bt):
        sb, tb = (s0 // bs, -(-s1 // bs)), (t0 // bt, -(-t1 // bt))
        e = empty[sb[0]:sb[1], tb[0]:tb[1]]
        m = int((~e).sum())
        out.append(((s0, s1, t0, t1), (*sb, *tb), idx[pos:pos + m], e))
        pos += m
    return out


def code_streams(cm: CompressedModel, parts: dict, hits: dict) -> None:
    """Entropy-code a `vq` model's streams into `cm` (its slabs' skip or coverage and index
    streams, one independent stream per chunk, their chunk tables, its index and coverage
    models), as its codec says. parts: slab → (indices of the non-empty blocks in block
    order, empty (grid) bool); hits: slab → (Ns, Nt, Nu, Nv) bool hit mask (read with
    coverage 'stream')."""
    from lftools.codec import context

    K, codec = cm.codewords, cm.codec
    chunks = {n: chunk_parts(cm.slabs[n], codec.block, np.asarray(idx, np.int64), empty) for n, (idx, empty) in parts.items()}
    covs = {n: [b""] * len(ch) for n, ch in chunks.items()}
    if codec.coverage == "stream":
        cov = context.ContextModel.empty(np.array([0, 0]))
        block = block_axes(codec.block.shape)
        for n, ch in chunks.items():
            for (s0, s1, t0, t1), *_ in ch:
                context.coverage_counts(hits[n][s0:s1, t0:t1], block, cov)
        cm.coverage_blob = cov.pack(context.COVERAGE_TABLES)
        for n, ch in chunks.items():
            covs[n] = [context.encode_coverage_stream(hits[n][s0:s1, t0:t1], block, cov) for (s0, s1, t0, t1), *_ in ch]
    else:
        for n, (_, empty) in parts.items():
            cm.slabs[n].skip = zstd_compress(np.packbits(empty.reshape(-1)).tobytes())
    if codec.indices == "context":
        model = context.ContextModel.empty(index_groups(cm))
        for ch in chunks.values():
            for _, _, idx, empty in ch:
                context.index_counts(idx, empty, model)
        cm.counts_blob = model.pack(context.INDEX_TABLES)
        encode = lambda idx, empty: context.encode_index_stream(idx, empty, model)  # noqa: E731
    else:
        counts = symbol_counts(np.concatenate([p[0] for p in parts.values()]) if parts else np.zeros(0, np.int64), K)
        coder = get_coder(codec.coder)
        cm.counts_blob = pack_counts(counts)
        encode = lambda idx, empty: coder.encode(idx, counts)  # noqa: E731
    for n, ch in chunks.items():
        cs = cm.slabs[n]
        streams = [encode(idx, empty) for _, _, idx, empty in ch]
        cs.index, cs.coverage = b"".join(streams), b"".join(covs[n])
        cs.chunks = np.array([[len(p[2]), len(x), len(y)] for p, x, y in zip(ch, streams, covs[n])],
                             np.int64).reshape(-1, len(CHUNK_COLUMNS))


def index_groups(cm: CompressedModel) -> np.ndarray:
    """(G + 1,) bounds of the codebook's groups for context-coded indices: the subtrees of the
    root's children in the stored tree shape (lftools.codec.context.tree_groups)."""
    from lftools.codec.context import tree_groups

    tree = np.frombuffer(zstd_decompress(cm.tree_blob, limit=4 * (2 * max(cm.codewords, 1) + 1)), "<u4")
    return tree_groups(tree.astype(np.int64), cm.codewords)


def clamp_block(codec: Codec, mf: ModelFields) -> Codec:
    """The codec with its block clamped to the model's grids: a 2×2 st block over a 1×1 st
    grid (walls, floors) is a 1×1 st block, instead of padding every vector with copies."""
    if not mf.slabs:
        return codec
    bu, bv, bs, bt = codec.block.shape
    lim = [max(getattr(sf.slab, a)[i] for sf in mf.slabs.values()) for a, i in (("uv_res", 0), ("uv_res", 1), ("st_res", 0), ("st_res", 1))]
    shape = tuple(min(b, n) for b, n in zip((bu, bv, bs, bt), lim))
    return codec if shape == codec.block.shape else replace(codec, block=replace(codec.block, shape=shape))


def canonical_codebook(codebook: np.ndarray, spec: BlockSpec, kind: str) -> np.ndarray:
    """The codebook as stored: colour and diffuse bytes of MISS samples set to 0.

    Those bytes are don't-care (the decoder writes 0 there, as the bake does, and the
    encoder filled them with the block's mean hit colour only to help k-means), so zeroing
    them changes no decoded ray and lets the codebook coder skip them."""
    cb = np.array(codebook, np.uint8, copy=True)
    if spec.depth != "vector" or len(cb) == 0:
        return cb
    v = cb.reshape(len(cb), spec.samples, spec.channels(kind))
    v[:, :, :-1][v[:, :, -1] >= MISS_THRESHOLD] = 0
    return cb


def block_grid(shape: tuple, spec: BlockSpec) -> tuple:
    """Blocks along (s, t, u, v) of a slab of `shape` (Ns, Nt, Nu, Nv): ceil(N / b)."""
    bu, bv, bs, bt = spec.shape
    return tuple(-(-int(n) // b) for n, b in zip(shape, (bs, bt, bu, bv)))


class DecodeError(ValueError):
    """A model's stream does not decode to what the model says; the message starts with the
    stream's path inside the model group (``slabs/+z/index: ...``)."""


def _stream(where: str, decode, *args):
    """Run a stream decoder (or check); its ValueError becomes a DecodeError naming `where`."""
    try:
        return decode(*args)
    except ValueError as e:
        raise DecodeError(f"{where}: {e}") from None


def check_slab(cm: CompressedModel, n: str) -> None:
    """A `vq` slab's counts against its shape and block, and its chunk table against its
    streams (DecodeError naming the slab)."""
    cs, where = cm.slabs[n], f"slabs/{n}"
    grid = block_grid(cs.fields.slab.shape, cm.codec.block)
    if tuple(cs.grid) != grid or cs.blocks != int(np.prod(grid)) or not 0 <= cs.empty <= cs.blocks:
        raise DecodeError(f"{where}: grid {tuple(cs.grid)}, {cs.blocks} blocks, {cs.empty} empty; the slab's "
                          f"shape and the block make grid {grid}, {int(np.prod(grid))} blocks")
    want = -(-grid[0] * grid[1] // max(cs.chunk_blocks, 1))
    t = cs.chunks
    if cs.chunk_blocks != fit_chunk(cs.chunk_blocks, grid) or t is None or t.shape != (want, len(CHUNK_COLUMNS)):
        raise DecodeError(f"{where}/chunks: {0 if t is None else len(t)} chunks of {cs.chunk_blocks} st blocks, "
                          f"the grid's {grid[0] * grid[1]} st blocks make {want}")
    sizes = (cs.coded, len(cs.index), len(cs.coverage))
    if tuple(int(x) for x in t.sum(axis=0)) != sizes:
        raise DecodeError(f"{where}/chunks: sums {tuple(int(x) for x in t.sum(axis=0))} of {', '.join(CHUNK_COLUMNS)}; "
                          f"the slab's blocks and streams make {sizes}")


def slab_skip(cm: CompressedModel, n: str) -> np.ndarray:
    """(blocks,) bool: the empty blocks of a `vq` slab's skip map (coverage 'vq'), checked
    against its block and empty-block counts."""
    cs, where = cm.slabs[n], f"slabs/{n}/skip"
    bits = np.unpackbits(np.frombuffer(_stream(where, zstd_decompress, cs.skip, (cs.blocks + 7) // 8), np.uint8))
    if bits[cs.blocks:].any():
        raise DecodeError(f"{where}: bits set past its {cs.blocks} blocks")
    if int(bits.sum()) != cs.empty:
        raise DecodeError(f"{where}: {int(bits.sum())} empty blocks, the slab says {cs.empty}")
    return bits[:cs.blocks].astype(bool)


@dataclass
class ChunkCodes:
    """A chunk of a `vq` slab decoded to codes (`decode_chunk_codes`): its rays are the slab's
    [s0:s1, t0:t1] (`span`, CompressedSlab.chunk_span), its blocks b0 … b1 − 1."""

    span: tuple
    """(s0, s1, t0, t1, b0, b1)."""
    empty: np.ndarray
    """(b1 − b0,) bool: the all-MISS blocks."""
    idx: np.ndarray
    """The codeword indices of the other blocks, in block order."""
    hit: np.ndarray | None
    """(s1 − s0, t1 − t0, Nu, Nv) bool from the coverage stream (coverage 'stream'), else None."""


def chunk_decoders(cm: CompressedModel):
    """(index decoder, coverage decoder or None, symbol counts to check or None) of a `vq`
    model (`_index_decoder`, `_coverage_decoder`), its models unpacked once."""
    index_stream, seen = _index_decoder(cm, sum(cs.coded for cs in cm.slabs.values()))
    return index_stream, _coverage_decoder(cm), seen


def decode_chunk_codes(cm: CompressedModel, n: str, c: int, decoders, skip: np.ndarray | None) -> ChunkCodes:
    """Chunk c of `vq` slab n decoded to codes: decoders from `chunk_decoders`, skip from
    `slab_skip` (None with coverage 'stream'). Checks its coded blocks against the chunk
    table, every stream part consumed exactly, every index below K (DecodeError naming the
    stream and the chunk)."""
    index_stream, coverage_stream, _ = decoders
    cs, spec = cm.slabs[n], cm.codec.block
    sf, where = cs.fields, f"slabs/{n}"
    span = cs.chunk_span(c, *spec.shape[2:])
    s0, s1, t0, t1, b0, b1 = span
    shape = (s1 - s0, t1 - t0, *sf.slab.shape[2:])
    hit = None
    if coverage_stream is None:
        empty = skip[b0:b1]
    else:
        hit, empty = _stream(f"{where}/coverage: chunk {c}", coverage_stream, cs.part(c, "coverage"), shape)
    sym = int(cs.chunks[c, 0])
    if int((~empty).sum()) != sym:
        raise DecodeError(f"{where}/{'skip' if hit is None else 'coverage'}: chunk {c}: {int((~empty).sum())} coded blocks, "
                          f"the chunk table says {sym}")
    grid = block_grid(shape, spec)
    idx = _stream(f"{where}/index: chunk {c}", index_stream, cs.part(c, "index"), empty.reshape(grid))
    if len(idx) and (idx.min() < 0 or idx.max() >= cm.codewords):
        raise DecodeError(f"{where}/index: chunk {c}: index {idx.max()} outside the codebook ({cm.codewords})")
    return ChunkCodes(span, empty, idx, hit)


def slab_hit(cm: CompressedModel, n: str, decoders) -> np.ndarray | None:
    """The hit flags (Ns, Nt, Nu, Nv) bool of `vq` slab n from its coverage streams alone
    (coverage 'stream'; None with a skip map): what a 'near' slab's depth stream needs,
    without decoding the index streams. decoders from `chunk_decoders`; each chunk's coded
    blocks are checked against the chunk table, each stream part consumed exactly."""
    coverage_stream = decoders[1]
    if coverage_stream is None:
        return None
    check_slab(cm, n)
    cs, spec = cm.slabs[n], cm.codec.block
    out = np.empty(cs.fields.slab.shape, bool)
    for c in range(len(cs.chunks)):
        s0, s1, t0, t1 = cs.chunk_span(c, *spec.shape[2:])[:4]
        hit, empty = _stream(f"slabs/{n}/coverage: chunk {c}", coverage_stream, cs.part(c, "coverage"),
                             (s1 - s0, t1 - t0, *cs.fields.slab.shape[2:]))
        if int((~empty).sum()) != int(cs.chunks[c, 0]):
            raise DecodeError(f"slabs/{n}/coverage: chunk {c}: {int((~empty).sum())} coded blocks, "
                              f"the chunk table says {int(cs.chunks[c, 0])}")
        out[s0:s1, t0:t1] = hit
    return out


def slab_boundary(cm: CompressedModel, n: str) -> np.ndarray | None:
    """The stored boundary codes (Ns, Nt, Nu, Nv) uint8 of `vq` slab n (before
    `agree_with_depth`), None without: its zstd frame decoded to exactly the slab's rays
    (size checked first), every code below 2^bits (DecodeError naming the stream)."""
    cs = cm.slabs[n]
    if not cs.boundary:
        return None
    sf, where = cs.fields, f"slabs/{n}/boundary"
    _stream(where, check_allocation, sf.slab.rays, "boundary codes")
    codes = np.frombuffer(_stream(where, zstd_decompress, cs.boundary, sf.slab.rays), np.uint8).reshape(sf.slab.shape)
    if int(codes.max(initial=0)) >= 1 << sf.boundary_bits:
        raise DecodeError(f"{where}: code {int(codes.max())} beyond the {(1 << sf.boundary_bits) - 1} of "
                          f"{sf.boundary_bits}-bit codes")
    return codes


def _assemble(shape: tuple, parts: list, key: str) -> np.ndarray | None:
    """The slab's (shape) array of ChunkCodes field `key` from its chunks (None when they have none)."""
    first = getattr(parts[0], key)
    if first is None or len(parts) == 1:
        return first
    out = np.empty(shape, first.dtype)
    for p in parts:
        s0, s1, t0, t1 = p.span[:4]
        out[s0:s1, t0:t1] = getattr(p, key)
    return out


def decode_streams(cm: CompressedModel) -> dict:
    """slab → (indices of its non-empty blocks in block order, empty (blocks,) bool, hit mask
    (Ns, Nt, Nu, Nv) bool or None) of a `vq` model: its streams decoded chunk by chunk (`decode_chunk_codes`), every size checked
    (a slab's grid, block and empty-block counts against its shape, its chunk table against
    its streams, the symbols of the index streams against the index model, which must be
    their own symbol counts, every stream consumed exactly); a mismatch raises DecodeError."""
    K = cm.codewords
    decoders = chunk_decoders(cm)
    seen = decoders[2]
    out = {}
    for n, cs in cm.slabs.items():
        check_slab(cm, n)
        skip = slab_skip(cm, n) if decoders[1] is None else None
        parts = [decode_chunk_codes(cm, n, c, decoders, skip) for c in range(len(cs.chunks))]
        idx = np.concatenate([p.idx for p in parts]).astype(np.int64)
        empty = np.concatenate([p.empty for p in parts])
        if int(empty.sum()) != cs.empty:
            raise DecodeError(f"slabs/{n}/{'skip' if skip is not None else 'coverage'}: {int(empty.sum())} empty blocks, "
                              f"the slab says {cs.empty}")
        if seen is not None:
            seen += np.bincount(idx, minlength=K)
        shape = cs.fields.slab.shape
        out[n] = (idx, empty, _assemble(shape, parts, "hit"))
    if seen is not None and (seen != _stream("index_model", unpack_counts, cm.counts_blob, K)).any():
        raise DecodeError("index_model: the frequency table is not the symbol counts of the index streams")
    return out


def slab_side_depth(cm: CompressedModel, n: str, hit: np.ndarray | None = None) -> np.ndarray | None:
    """The slab's depth codes (Ns, Nt, Nu, Nv) stored beside the vectors: block depth 'side'
    (lossless, zstd) or 'near' (within the codec's delta of the baked codes,
    lftools.codec.depthcode, coded over the hit rays: `hit` the slab's decoded hit flags,
    decoded here from the model's streams when not given); None with depth in the vector."""
    spec = cm.codec.block
    if spec.depth not in ("side", "near"):
        return None
    cs = cm.slabs[n]
    sf = cs.fields
    item = 1 if sf.depth_bits <= 8 else 2
    if spec.depth == "near":
        from lftools.codec.depthcode import decode_near

        if hit is None:
            hit = decode_streams(cm)[n][2]
        return _stream(f"slabs/{n}/near_depth", decode_near, cs.side_depth, hit, spec.delta, sf.depth_miss, cs.near_rows,
                       np.uint8 if item == 1 else np.uint16)
    where = f"slabs/{n}/side_depth"
    raw = _stream(where, zstd_decompress, cs.side_depth, sf.slab.rays * item)
    side = np.frombuffer(raw, "<u1" if item == 1 else "<u2").reshape(sf.slab.shape).astype(np.uint8 if item == 1 else np.uint16)
    if int(side.max(initial=0)) > sf.depth_miss:
        raise DecodeError(f"{where}: depth code {int(side.max())} beyond the miss code {sf.depth_miss}")
    return side


def check_hit_codes(cs: CompressedSlab, n: str, what: str, got: tuple) -> None:
    """Decoded hit depth codes (lowest, highest; () for none) of the slab or one of its chunks
    (`what`) within the slab's stated ``hit_codes`` (unknown before version 4: not checked)."""
    if cs.hit_codes is not None and got and (not cs.hit_codes or got[0] < cs.hit_codes[0] or got[1] > cs.hit_codes[1]):
        raise DecodeError(f"slabs/{n}: {what}hit depth codes {got[0]}..{got[1]} outside the slab's hit_codes {cs.hit_codes}")


def decode_model(cm: CompressedModel) -> ModelFields:
    """The model's (quantised) fields, as lftools.fields.container.ModelFields.

    Every size is checked before it is used (`decode_streams`; the decoded arrays against
    lftools.containers.check_allocation); the decoded hit depth codes must be the slab's
    ``hit_codes``. A mismatch raises DecodeError naming the stream (``slabs/+z/index: ...``)."""
    mf = replace(cm.meta, slabs={})
    if cm.raw:
        for n, cs in cm.slabs.items():
            mf.slabs[n] = cs.fields
        return mf
    spec, kind = cm.codec.block, cm.meta.diffuse_kind
    K, dim = cm.vectors().shape
    if dim != spec.dim(kind):
        raise DecodeError(f"codebook: vectors of {dim} bytes, the codec's block makes {spec.dim(kind)}")
    for n, cs in cm.slabs.items():
        _stream(f"slabs/{n}", check_allocation, cs.blocks * dim, "block vectors")
        _stream(f"slabs/{n}", check_allocation, cs.fields.slab.rays * 3, "decoded ambient")
    for n, (idx, empty, hit) in decode_streams(cm).items():
        cs = cm.slabs[n]
        sf = cs.fields
        vec = np.empty((cs.blocks, dim), np.uint8)
        vec[empty] = empty_vector(spec, kind)
        vec[~empty] = cm.codebook[idx]
        a, d, z = from_blocks(vec, cs.grid, sf.slab.shape, spec, kind, sf.depth_miss, side_depth=slab_side_depth(cm, n, hit), hit=hit)
        got = hit_code_range(z, sf.depth_miss)
        if cs.hit_codes is not None and got != tuple(cs.hit_codes):
            raise DecodeError(f"slabs/{n}: hit depth codes {got}, the slab says {tuple(cs.hit_codes)}")
        out = _shell(sf, (a, d, z))
        codes = slab_boundary(cm, n)
        if codes is not None:
            out = replace(out, boundary=agree_with_depth(codes, z != sf.depth_miss, sf.boundary_bits))
        mf.slabs[n] = out
    return mf


def agree_with_depth(codes: np.ndarray, hit: np.ndarray, bits: int) -> np.ndarray:
    """Boundary codes whose sign (the top bit) is the decoded depth's hit flag: where the VQ
    moved a ray's coverage, its code becomes the nearest code of the other sign (the edge
    lies at that ray), so that the decoded fields keep the invariant of formats/fields.md;
    elsewhere the codes are the stored ones (with coverage streams the two always agree)."""
    mid = 1 << (bits - 1)
    out = np.where(hit, np.maximum(codes, mid), np.minimum(codes, mid - 1))
    return out.astype(np.uint8)


def _index_decoder(cm: CompressedModel, coded: int):
    """(decode(data, empty grid) → indices of the non-empty blocks, symbol counts to check
    against, or None) of a `vq` model's index streams; `coded` the blocks they code. A
    static model must count `coded` symbols; a context model's counts are its own."""
    from lftools.codec import context

    K = cm.codewords
    if cm.codec.indices == "context":
        bounds = _stream("tree_shape", index_groups, cm)
        model = _stream("index_model", context.ContextModel.unpack, cm.counts_blob, bounds, context.INDEX_TABLES)
        if int(model.mode_counts.sum()) != coded:
            raise DecodeError(f"index_model: counts {int(model.mode_counts.sum())} modes, the slabs code {coded} blocks")
        return (lambda data, empty: context.decode_index_stream(data, empty, model)), None
    counts = _stream("index_model", unpack_counts, cm.counts_blob, K)
    if int(counts.sum()) != coded:
        raise DecodeError(f"index_model: counts {int(counts.sum())} symbols, the slabs code {coded} blocks")
    coder = get_coder(cm.codec.coder)
    return (lambda data, empty: coder.decode(data, int((~empty).sum()), counts)), np.zeros(K, np.int64)


def _coverage_decoder(cm: CompressedModel):
    """decode(data, slab shape) → (hit (Ns, Nt, Nu, Nv) bool, empty blocks (blocks,) bool) of a
    model whose coverage is coded in streams; None for coverage 'vq' (skip maps)."""
    from lftools.codec import context

    if cm.codec.coverage != "stream":
        return None
    model = _stream("coverage_model", context.ContextModel.unpack, cm.coverage_blob, np.array([0, 0]), context.COVERAGE_TABLES)
    block = block_axes(cm.codec.block.shape)

    def decode(data, shape):
        hit = context.decode_coverage_stream(data, shape, block, model)
        return hit, (context.block_classes(hit, block) == 0).reshape(-1)
    return decode


def _psnr(err2: float, peak: float) -> float:
    return float("inf") if err2 <= 0 else float(10 * np.log10(peak * peak / err2))


def field_psnr(ref: ModelFields, dec: ModelFields) -> dict:
    """PSNR of the decoded fields over the reference's hit rays, per channel group, on the
    stored codes: psnr_rgb (ambient), psnr_diffuse, psnr_depth (peak 2**bits − 1: 8-bit
    codes at 8 bits), psnr_field (all channels of a ray pooled, depth on the same 8-bit-peak
    scale)."""
    sums, peak = field_error_sums(None, None), 255.0
    for n, a in ref.slabs.items():
        sums = field_error_sums(a, dec.slabs[n], sums)
        peak = float(a.depth_miss)
    return psnr_of_sums(sums, peak)


def field_error_sums(a: SlabFields | None, b: SlabFields | None, sums: dict | None = None) -> dict:
    """`sums` (default: zeros) plus, over the hit rays of the reference slab (or piece of a
    slab) `a`, the squared errors of its decoded `b`: {"rgb" | "diffuse" | "depth": [sum of
    squares, count]} on the stored codes. The sums are of integers, exact in float64, so
    pieces add up to the whole slab's figure."""
    sums = sums or {"rgb": [0.0, 0], "diffuse": [0.0, 0], "depth": [0.0, 0]}
    if a is not None:
        hit = a.hit
        for key, x, y in (("rgb", a.ambient, b.ambient), ("diffuse", a.diffuse, b.diffuse), ("depth", a.depth, b.depth)):
            e = (x[hit].astype(np.float64) - y[hit].astype(np.float64)) ** 2
            sums[key][0] += float(e.sum())
            sums[key][1] += e.size
    return sums


def psnr_of_sums(sums: dict, peak: float) -> dict:
    """`field_psnr`'s figures from `field_error_sums`; peak: the depth codes' miss code."""
    out = {f"psnr_{k}": _psnr(s / max(c, 1), 255.0 if k != "depth" else peak) for k, (s, c) in sums.items()}
    scale = (255.0 / peak) ** 2
    tot = sums["rgb"][0] + sums["diffuse"][0] + sums["depth"][0] * scale
    cnt = sums["rgb"][1] + sums["diffuse"][1] + sums["depth"][1]
    out["psnr_field"] = _psnr(tot / max(cnt, 1), 255.0)
    return out


def compress_fields(fields: Fields, codecs: dict, *, progress=None) -> CompressedFields:
    """Compress every model; codecs: model name → Codec (missing models get Codec())."""
    models = {}
    for name, mf in fields.models.items():
        models[name] = compress_model(mf, codecs.get(name, Codec()), progress=(lambda s, n=name: progress(n, s)) if progress else None)
    attrs = {k: v for k, v in fields.attrs.items() if k not in ("format", "version", "tool")}
    return CompressedFields(models, fields.scene_name, attrs)


# ---------------------------------------------------------------------------------------
# Container


def _blob(g, name: str, data: bytes, codec: str, **attrs):
    ds = g.create_dataset(name, data=np.frombuffer(data, np.uint8), track_times=False)
    ds.attrs["codec"] = codec
    ds.attrs["crc32"] = zlib.crc32(data)
    for k, v in attrs.items():
        ds.attrs[k] = v
    return ds


def write_compressed(path, cf: CompressedFields) -> None:
    """Write the compressed container atomically, sealed with its checksum (formats/compressed.md)."""
    with writing(path) as f:
        f.attrs["format"] = COMPRESSED_FORMAT
        f.attrs["version"] = COMPRESSED_VERSION
        f.attrs["tool"] = f"lftools {__version__}"
        f.attrs["scene"] = cf.scene_name
        f.attrs["source_format"] = FIELDS_FORMAT
        f.attrs["source_version"] = FIELDS_VERSION
        for k, v in cf.attrs.items():
            if k not in ("format", "version", "tool", "scene", "source_format", "source_version"):
                f.attrs[k] = v
        models = f.create_group("models")
        for name, cm in cf.models.items():
            g = models.create_group(name)
            write_model_meta(g, cm.meta)
            g.attrs["codec"] = json.dumps(cm.codec.to_dict())
            g.attrs["storage"] = "raw" if cm.raw else "vq"
            g.attrs["codewords"] = cm.codewords
            g.attrs["dim"] = cm.dim
            g.attrs["stats"] = json.dumps({k: v for k, v in cm.stats.items() if k not in RUN_STATS})
            if not cm.raw:
                _blob(g, "codebook", cm.codebook_blob, cm.codec.codebook_coder, rows=cm.codewords, cols=cm.dim,
                      axes="codeword, component (s,t,u,v,c order within the block)", units="vector-space uint8")
                _blob(g, "tree_shape", cm.tree_blob, "zstd", dtype="<u4",
                      meaning="children per node in depth-first preorder; leaves in that order are codewords")
                if cm.codec.indices == "context":
                    _blob(g, "index_model", cm.counts_blob, "varint+zstd", alphabet=cm.codewords,
                          tables=",".join(INDEX_TABLES), meaning="symbol counts per context of the index streams of all slabs")
                else:
                    _blob(g, "index_model", cm.counts_blob, "varint+zstd", alphabet=cm.codewords,
                          meaning="symbol counts of the index streams of all slabs")
                if cm.codec.coverage == "stream":
                    _blob(g, "coverage_model", cm.coverage_blob, "varint+zstd", tables=",".join(COVERAGE_TABLES),
                          meaning="symbol counts per context of the coverage streams of all slabs")
            sg = g.create_group("slabs")
            for sname, cs in cm.slabs.items():
                h = sg.create_group(sname)
                write_slab_meta(h, cs.fields)
                if cs.boundary:
                    _blob(h, "boundary", cs.boundary, "zstd",
                          bits=cs.fields.boundary_bits, radius_cells=cs.fields.boundary_radius_cells, axes="s,t,u,v",
                          meaning="the fields container's boundary codes (requantized to `bits` where the codec asks fewer)")
                if cm.raw:
                    for key in ("ambient", "diffuse", "depth"):
                        arr = getattr(cs.fields, key)
                        ds = h.create_dataset(key, data=arr, track_times=False)
                        ds.attrs["axes"] = "s,t,u,v" + (",c" if arr.ndim == 5 else "")
                        ds.attrs["codec"] = "raw"
                    continue
                h.attrs["grid"] = np.asarray(cs.grid, np.int64)
                h.attrs["blocks"] = cs.blocks
                h.attrs["empty_blocks"] = cs.empty
                if cm.codec.coverage == "stream":
                    _blob(h, "coverage", cs.coverage, "context-ans", count=cs.blocks, word="<u4",
                          axes="block classes, then rays of mixed blocks, by wavefront")
                else:
                    _blob(h, "skip", cs.skip, "zstd(packbits)", count=cs.blocks, axes="block (C order over grid s,t,u,v)")
                _blob(h, "index", cs.index, "context-ans" if cm.codec.indices == "context" else cm.codec.coder,
                      symbols=cs.coded, word="<u4", axes="non-empty block (C order over grid), one stream per chunk")
                h.attrs["chunk_blocks"] = cs.chunk_blocks
                h.attrs["hit_codes"] = np.asarray(cs.hit_codes or (-1, -1), np.int64)
                _blob(h, "chunks", np.asarray(cs.chunks, "<u4").tobytes(), "u32le", rows=len(cs.chunks),
                      columns=", ".join(CHUNK_COLUMNS))
                if cm.codec.block.depth == "side":
                    _blob(h, "side_depth", cs.side_depth, "zstd", dtype="<u1" if cs.fields.depth_bits <= 8 else "<u2",
                          axes="s,t,u,v")
                elif cm.codec.block.depth == "near":
                    _blob(h, "near_depth", cs.side_depth, "near-ans", s_rows=cs.near_rows, word="<u4",
                          axes="chunks of s rows: table, then ANS words (lftools.codec.depthcode)")


def read_codec(r, g) -> Codec:
    """The ``codec`` attribute of a model group, checked: a valid Codec whose coders this
    lftools has and whose depth map is the one it decodes."""
    where = r.path(g)
    d = r.json_attr(g, "codec", dict)
    try:
        codec = Codec.from_dict(d)
    except (KeyError, TypeError, ValueError) as e:
        raise r.error(where, f"attribute codec: {brief_error(e)}") from None
    if codec.coder not in CODERS or codec.codebook_coder not in BYTE_CODERS:
        raise r.error(where, f"attribute codec: unknown coder {codec.coder!r} or {codec.codebook_coder!r}")
    for k, v in (("depth_top", DEPTH_TOP), ("miss_threshold", MISS_THRESHOLD)):
        if d.get(k, v) != v:
            raise r.error(where, f"attribute codec: {k} {d[k]!r}, this lftools decodes {v} only")
    if r.version < STREAMS_SINCE and (codec.coverage, codec.indices, codec.block.depth == "near") != ("vq", "static", False):
        raise r.error(where, f"attribute codec: coverage {codec.coverage!r}, indices {codec.indices!r} in a version-{r.version} "
                             f"{'with depth near ' if codec.block.depth == 'near' else ''}"
                             f"file (coverage, index and near-depth streams exist since version {STREAMS_SINCE})")
    return codec


def read_compressed(path, *, codebooks: bool = True) -> CompressedFields:
    """Read a compressed container (versions 1 … COMPRESSED_VERSION; no decoding, but every
    stream's CRC and every size checked); raises ContainerError with a one-line message
    ``FILE: WHERE: WHAT`` (lftools.containers), the same checks and words as read_fields.
    codebooks=False leaves each codebook coded (its header checked) until
    CompressedModel.vectors() is first called. A `vq` slab older than version 4 gets a chunk
    table of one chunk: its whole streams."""
    with read_container(path, COMPRESSED_FORMAT, COMPRESSED_VERSION, sealed_since=SEALED_SINCE) as r:
        models = {}
        for mname, g in r.groups(r.f, "models"):
            meta = read_model_meta(r, g, mname)
            codec = read_codec(r, g)
            raw = r.attr(g, "storage", str, choices=("raw", "vq")) == "raw"
            cm = CompressedModel(meta, codec, {}, stats=r.json_attr(g, "stats", dict))
            if not raw:
                k, dim = r.attr(g, "codewords", int, lo=0), r.attr(g, "dim", int, lo=1)
                if dim != codec.block.dim(meta.diffuse_kind):
                    raise r.error(r.path(g), f"attribute dim: {dim}, the codec's block makes {codec.block.dim(meta.diffuse_kind)}")
                cm.codebook_blob, _ = r.blob(g, "codebook")
                cm.tree_blob, _ = r.blob(g, "tree_shape")
                cm.counts_blob, _ = r.blob(g, "index_model")
                if codec.coverage == "stream":
                    cm.coverage_blob, _ = r.blob(g, "coverage_model")
                with r.at(r.path(g, "codebook")):
                    check_allocation(k * dim, "codebook")
                    try:
                        if array_header(cm.codebook_blob)[:2] != (k, dim):
                            raise ValueError(f"coded array is {' x '.join(map(str, array_header(cm.codebook_blob)[:2]))}, "
                                             f"expected {k} x {dim}")
                        if codebooks:
                            cm.vectors()
                    except ValueError as e:
                        raise r.error(r.path(g, "codebook"), f"{e} (disagrees with the model attributes or damaged)") from None
            for sname, h in r.groups(g, "slabs"):
                slab, depth = read_slab_meta(r, h, sname, meta)
                bnd = read_boundary_stream(r, h, slab, decode=raw)
                bblob = bnd.pop("blob", b"")
                depth.update(bnd)
                if raw:
                    arrs = read_slab_arrays(r, h, slab, meta.diffuse_kind, depth["depth_bits"])
                    sf = SlabFields(slab, arrs["ambient"], arrs["diffuse"], arrs["depth"], **depth)
                    if sf.boundary is not None:  # stored losslessly: a disagreement is a damaged file
                        r.boundary_codes(r.path(h, "boundary"), sf.boundary, sf.boundary_bits, sf.hit)
                    cm.slabs[sname] = CompressedSlab(sf, boundary=bblob)
                    continue
                grid = r.attr(h, "grid", int, shape=(4,), lo=1)
                want = block_grid(slab.shape, codec.block)
                blocks = r.attr(h, "blocks", int, lo=1)
                if grid != want or blocks != int(np.prod(grid)):
                    raise r.error(r.path(h), f"attributes grid {grid} and blocks {blocks}: the slab's shape and the block "
                                             f"make grid {want}, {int(np.prod(want))} blocks")
                empty = r.attr(h, "empty_blocks", int, lo=0, hi=blocks)
                cover, cover_ds = r.blob(h, "coverage" if codec.coverage == "stream" else "skip")
                index, index_ds = r.blob(h, "index")
                for ds, key, want_n in ((cover_ds, "count", blocks), (index_ds, "symbols", blocks - empty)):
                    got = r.attr(ds, key, int, optional=True, default=want_n)
                    if got != want_n:
                        raise r.error(r.path(ds), f"attribute {key}: {got}, the slab's blocks make {want_n}")
                cs = CompressedSlab(SlabFields(slab, None, None, None, **depth), grid, blocks, empty, index=index,
                                    boundary=bblob)
                if codec.coverage == "stream":
                    cs.coverage = cover
                else:
                    cs.skip = cover
                if codec.block.depth == "side":
                    cs.side_depth, _ = r.blob(h, "side_depth")
                elif codec.block.depth == "near":
                    cs.side_depth, near_ds = r.blob(h, "near_depth")
                    cs.near_rows = r.attr(near_ds, "s_rows", int, lo=0, hi=slab.shape[0])
                read_chunk_table(r, h, cs, depth["depth_bits"])
                cm.slabs[sname] = cs
            models[mname] = cm
        scene = r.attr(r.f, "scene", str, optional=True, default="")
        return CompressedFields(models, scene, r.plain_attrs(r.f, skip=("scene",)))


def read_boundary_stream(r, h, slab, *, decode: bool = True) -> dict:
    """A compressed slab's boundary codes as SlabFields keywords and its stored bytes (`blob`;
    {} when it has none): its bits and clamp checked, and (`decode`: a raw slab's) the zstd
    stream decoded to exactly the slab's rays, codes below 2^bits (`boundary_codes`; the
    hit-flag invariant is checked against a raw model's depth by read_compressed). A `vq`
    slab's stream is decoded when its rays are (`slab_boundary`), and made to hold for the
    decoded depth (`decode_model`)."""
    if not r.has(h, "boundary"):
        return {}
    where = r.path(h, "boundary")
    if r.version < BOUNDARY_SINCE:
        raise r.error(where, f"a boundary stream in a version-{r.version} file (boundary streams exist since version {BOUNDARY_SINCE})")
    blob, ds = r.blob(h, "boundary")
    bits = r.attr(ds, "bits", int, lo=1, hi=8)
    radius = r.attr(ds, "radius_cells", float)
    if not radius > 0:
        raise r.error(where, f"attribute radius_cells: {radius} must be positive")
    if not decode:
        return dict(boundary_bits=bits, boundary_radius_cells=radius, blob=blob)
    with r.at(where):
        check_allocation(slab.rays, "boundary codes")
        try:
            codes = np.frombuffer(zstd_decompress(blob, slab.rays), np.uint8).reshape(slab.shape)
        except ValueError as e:
            raise r.error(where, brief_error(e)) from None
    r.boundary_codes(where, codes, bits)
    return dict(boundary=codes, boundary_bits=bits, boundary_radius_cells=radius, blob=blob)


def read_chunk_table(r, h, cs: CompressedSlab, depth_bits: int) -> None:
    """The chunk table and hit depth codes of a `vq` slab group `h` into `cs` (version 4), or
    one chunk of its whole streams (older versions); the table's shape, and its sums against
    the slab's coded blocks and stream lengths, checked."""
    gs, gt = int(cs.grid[0]), int(cs.grid[1])
    if r.version < CHUNKED_SINCE:
        cs.chunk_blocks = gs * gt
        cs.chunks = np.array([[cs.coded, len(cs.index), len(cs.coverage)]], np.int64)
        return
    miss = (1 << depth_bits) - 1
    cs.chunk_blocks = r.attr(h, "chunk_blocks", int, lo=1, hi=gs * gt)
    if cs.chunk_blocks != fit_chunk(cs.chunk_blocks, cs.grid):
        raise r.error(r.path(h), f"attribute chunk_blocks: {cs.chunk_blocks} neither divides nor is a multiple of the "
                                 f"grid's {gt} t blocks")
    lo, hi = r.attr(h, "hit_codes", int, shape=(2,), lo=-1, hi=miss - 1)
    if (lo < 0 or hi < 0) and (lo, hi) != (-1, -1) or lo > hi:
        raise r.error(r.path(h), f"attribute hit_codes: ({lo}, {hi}), expected codes lo <= hi below {miss}, or (-1, -1)")
    cs.hit_codes = () if lo < 0 else (lo, hi)
    where = r.path(h, "chunks")
    blob, _ = r.blob(h, "chunks")
    n, w = -(-gs * gt // cs.chunk_blocks), len(CHUNK_COLUMNS)
    if len(blob) != 4 * w * n:
        raise r.error(where, f"{len(blob)} bytes, {n} chunks of {cs.chunk_blocks} st blocks take {4 * w * n}")
    cs.chunks = np.frombuffer(blob, "<u4").reshape(n, w).astype(np.int64)
    sums = tuple(int(x) for x in cs.chunks.sum(axis=0))
    sizes = (cs.coded, len(cs.index), len(cs.coverage))
    if sums != sizes:
        raise r.error(where, f"sums {sums} of {', '.join(CHUNK_COLUMNS)}; the slab's blocks and streams make {sizes}")


def stage_seconds(path) -> dict:
    """Model → the compress stage's wall-clock seconds (train_s, encode_s, decode_s) of the
    container at `path`, from the ``*.config.json`` the stage wrote beside it (``stats.models``;
    version 2 and later keep no seconds in the file); {} without a readable sidecar."""
    side = Path(path).with_suffix(".config.json")
    try:
        models = json.loads(side.read_text()).get("stats", {}).get("models", {})
    except (OSError, ValueError, AttributeError):
        return {}
    return {n: t for n, t in models.items() if isinstance(t, dict)} if isinstance(models, dict) else {}


def decode_fields(cf: CompressedFields) -> Fields:
    """Decode every model of an in-memory CompressedFields."""
    attrs = {k: v for k, v in cf.attrs.items() if k not in ("source_format", "source_version")}
    return Fields(models={n: decode_model(cm) for n, cm in cf.models.items()}, scene_name=cf.scene_name, attrs=attrs)


def decode_compressed(path) -> Fields:
    """Read and decode a compressed container into the `Fields` that read_fields returns for
    the fields container it was made from: same models, slabs, shapes, dtypes and metadata;
    quantised values; ``attrs`` keeps this container's format/version/tool plus every other
    root attribute of the source (ambient, scene_file, …)."""
    cf = path if isinstance(path, CompressedFields) else read_compressed(path)
    name = "(in memory)" if isinstance(path, CompressedFields) else Path(path).name
    models = {}
    for n, cm in cf.models.items():
        try:
            models[n] = decode_model(cm)
        except DecodeError as e:
            raise ContainerError(f"{name}: models/{n}/{str(e).splitlines()[0]}") from None
        except READ_ERRORS as e:
            raise ContainerError(f"{name}: models/{n}: cannot decode ({brief_error(e)})") from None
    attrs = {k: v for k, v in cf.attrs.items() if k not in ("source_format", "source_version")}
    return Fields(models=models, scene_name=cf.scene_name, attrs=attrs)
