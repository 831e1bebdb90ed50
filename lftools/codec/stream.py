"""Compressing one model of a fields container chunk by chunk, so that its fields are never
all in memory (the compress stage's path; lftools.codec.container.compress_model is the
in-memory one, and the bytes are the same).

Each slab is read in chunks of whole block rows of s (`s_chunks`, about CHUNK_RAYS rays),
and the model is read four times:

1. the depth codes: which blocks are empty, how many are coded, the slab's boundary codes
   checked against its hits;
2. the training sample: the rows TreeVQ.training_rows draws from all coded vectors (the
   fit's own seeded draw), gathered chunk by chunk; the tree is fitted on them alone;
3. encoding: each chunk's vectors through the tree (TreeVQ.transform treats every vector on
   its own), the coverage statistics of lftools.codec.blocks.CoverageStats;
4. the coverage re-choice (`rechoose`) with the repaired codebook and the verification: every
   chunk decoded from the stored codebook and compared with what was read
   (lftools.codec.container.field_error_sums: sums of integers, exact in any order).

Then the model's streams are coded as compress_model codes them (code_streams: skip maps or
coverage streams, static or context-coded indices; the boundary codes requantized to the
codec's boundary_bits) and decoded again. What stays in memory beyond a chunk: the model's
codeword indices (8 bytes per coded block), its skip maps (one byte per block), its coded
streams, and per slab the boundary codes and the hit flags (one byte per ray each: the
CompressedModel keeps the codes as compress_model does, the coverage stream codes the flags
whole) and, with depth beside the vector, the depth codes. With coverage 'stream' MISS
samples are filled in depth too and no coverage is repaired, as in compress_model.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from lftools.codec.blocks import (CoverageStats, channel_weights, empty_blocks, empty_vector, from_blocks, rechoose,
                                  to_blocks)
from lftools.codec.container import (CompressedModel, _meta, canonical_codebook, clamp_block, code_streams, coded_slab,
                                     decode_streams, field_error_sums, psnr_of_sums, with_boundary_bits)
from lftools.codec.entropy import entropy_bits, pack_array
from lftools.fields.container import SlabFields

CHUNK_RAYS = 1 << 22
"""Rays per chunk read (at least one block row of s): about 21 MB of fields and, at 16 rays
a block, 0.26 M vectors; the tree search's temporaries are a few times that."""


def s_chunks(shape: tuple, bs: int, max_rays: int = CHUNK_RAYS) -> list[slice]:
    """Rows of s of a slab of `shape` (Ns, Nt, Nu, Nv) in chunks of a multiple of `bs` (the
    block's s extent) rows, at most `max_rays` rays where bs rows fit, in order."""
    ns, nt, nu, nv = shape
    rows = max(bs, max_rays // max(1, nt * nu * nv) // bs * bs)
    return [slice(a, min(ns, a + rows)) for a in range(0, ns, rows)]


def streamable(codec) -> bool:
    """Whether `compress_streamed` takes this codec: a VQ (not raw) codec whose quantizer
    can train on a sample it is handed (TreeVQ.training_rows), without depth 'near' (whose
    stream predicts each slab's depth whole: such a model is read whole)."""
    from lftools.registry import make_quantizer

    return codec.codewords > 0 and codec.block.depth != "near" and \
        hasattr(make_quantizer(codec.quantizer, 1, **codec.params), "training_rows")


class _Slab:
    """One slab of the model being read: its metadata, checked pieces and per-block facts."""

    def __init__(self, r, h, sf: SlabFields, kind: str, spec, fill_depth: bool = False):
        from lftools.fields.container import check_depth_codes, read_slab_boundary, slab_arrays_spec

        self.r, self.h, self.sf, self.kind, self.spec, self.fill_depth = r, h, sf, kind, spec, fill_depth
        self.arrays = slab_arrays_spec(sf.slab, kind, sf.depth_bits)
        self.chunks = s_chunks(sf.slab.shape, spec.shape[2])
        empty, hit = [], np.empty(sf.slab.shape, bool)
        for si in self.chunks:
            depth = self.read("depth", si)
            check_depth_codes(r, r.path(h, "depth"), depth, sf.depth_bits)
            empty.append(empty_blocks(depth, sf.depth_miss, spec))
            hit[si] = depth != sf.depth_miss
        self.empty = np.concatenate(empty)
        self.chunk_empty = empty
        self.hit = hit  # the coverage stream codes it whole (codec coverage 'stream')
        self.sf = SlabFields(sf.slab, None, None, None, sf.depth_offset, sf.depth_scale, sf.depth_bits,
                             **read_slab_boundary(r, h, sf.slab, hit))

    def read(self, key: str, si: slice) -> np.ndarray:
        dtype, shape = self.arrays[key]
        return self.r.dataset(self.h, key, dtype, shape, rows=si)

    def pieces(self):
        """Yield (s rows, SlabFields of those rows, their Blocks) for each chunk, in order."""
        sl = self.sf
        for si in self.chunks:
            piece = SlabFields(sl.slab, self.read("ambient", si), self.read("diffuse", si), self.read("depth", si),
                               sl.depth_offset, sl.depth_scale, sl.depth_bits)
            yield si, piece, to_blocks(piece.ambient, piece.diffuse, piece.depth, sl.depth_miss, self.spec, fill_depth=self.fill_depth)


def _coded(b) -> np.ndarray:
    return b.vectors[~b.empty]


def compress_streamed(path, name: str, codec, *, progress=None):
    """Model `name` of the fields container `path` compressed with `codec` (`streamable`),
    chunk by chunk (see the module docstring): the CompressedModel, stats included, that
    compress_model gives for the model read whole. progress(str) is told each step."""
    from lftools.containers import read_container
    from lftools.fields.container import FIELDS_FORMAT, FIELDS_VERSION, SEALED_SINCE, read_fields
    from lftools.registry import make_quantizer

    say = progress or (lambda s: None)
    mf = read_fields(path, models=[name], arrays=False).models[name]
    codec = clamp_block(codec, mf)
    spec, kind = codec.block, mf.diffuse_kind
    lossless = codec.coverage == "stream"
    w = channel_weights(spec, kind, codec.weights)
    vq = make_quantizer(codec.quantizer, int(codec.codewords), weights=w, random_state=int(codec.seed), **codec.params)
    with read_container(path, FIELDS_FORMAT, FIELDS_VERSION, sealed_since=SEALED_SINCE) as r:
        g = dict(r.groups(r.f, "models"))[name]
        say("blocks")
        slabs = {n: _Slab(r, h, mf.slabs[n], kind, spec, fill_depth=lossless) for n, h in r.groups(g, "slabs")}
        n_coded = sum(int((~s.empty).sum()) for s in slabs.values())
        say("train")
        t0 = time.perf_counter()
        sample = _gather(slabs.values(), vq.training_rows(n_coded), spec.dim(kind))
        vq.fit(sample, sampled_from=n_coded)
        train_s = time.perf_counter() - t0
        say("encode")
        t0 = time.perf_counter()
        repairs = spec.depth == "vector" and not lossless
        stats = CoverageStats(vq.codebook_, spec.samples, spec.channels(kind)) if repairs else None
        idx = {n: [] for n in slabs}
        for n, s in slabs.items():
            for _, _, b in s.pieces():
                x = _coded(b)
                i = vq.transform(x, search=codec.search) if len(x) else np.zeros(0, np.int64)
                if stats is not None:
                    stats.add(x, i)
                idx[n].append(i)
        codebook, repair = stats.repaired() if stats is not None else (vq.codebook_, None)
        stored = canonical_codebook(codebook, spec, kind)
        K = len(stored)
        counts = np.zeros(K, np.int64)
        sums, dec_s = field_error_sums(None, None), 0.0
        hit_codes = {n: [] for n in slabs}
        for n, s in slabs.items():
            for c, (si, piece, b) in enumerate(s.pieces()):
                if repair is not None:
                    idx[n][c], moved = rechoose(_coded(b), idx[n][c], codebook, spec.samples, spec.channels(kind), w)
                    repair.rechosen += moved
                counts += np.bincount(idx[n][c], minlength=K)
                t1 = time.perf_counter()
                dec = _decoded(stored, b, idx[n][c], spec, kind, piece, lossless)
                sums = field_error_sums(piece, dec, sums)
                hit_codes[n].extend(dec.hit_codes())
                dec_s += time.perf_counter() - t1
        out, parts = {}, {}
        sfs = with_boundary_bits(replace(mf, slabs={n: sl.sf for n, sl in slabs.items()}), codec.boundary_bits).slabs
        for n, sl in slabs.items():
            side = np.concatenate([sl.read("depth", si) for si in sl.chunks]) if spec.depth == "side" else None
            out[n] = coded_slab(sfs[n], _grid(sl), sl.empty, side, spec, codec.chunk_blocks)
            out[n].hit_codes = (min(hit_codes[n]), max(hit_codes[n])) if hit_codes[n] else ()
            parts[n] = (np.concatenate(idx[n]), sl.empty.reshape(_grid(sl)))
    cm = CompressedModel(_meta(mf), codec, out, stored, pack_array(stored, codec.codebook_coder, groups=spec.channels(kind)),
                         _tree_blob(vq))
    code_streams(cm, parts, {n: sl.hit for n, sl in slabs.items()})
    t1 = time.perf_counter()
    for n, (got, _, _) in decode_streams(cm).items():
        if not np.array_equal(got, parts[n][0]):
            raise AssertionError(f"{name}/{n}: the index stream does not decode to its indices")
    dec_s += time.perf_counter() - t1
    cm.stats = {"train_s": train_s, "encode_s": time.perf_counter() - t0 - dec_s, "decode_s": dec_s,
                "vectors": int(sum(len(s.empty) for s in slabs.values())),
                "empty_blocks": int(sum(s.empty.sum() for s in slabs.values())), "coded_vectors": n_coded,
                "codewords_trained": int(vq.n_codewords_), "entropy_bits": entropy_bits(counts),
                "tree_depth": int(vq.depth_), "coverage_repair": repair.to_dict() if repair else None,
                **psnr_of_sums(sums, float(list(slabs.values())[-1].sf.depth_miss) if slabs else 255.0)}
    cm.quantizer = vq
    return cm


def _gather(slabs, rows, dim: int) -> np.ndarray:
    """The coded vectors at `rows` (sorted positions in the model's coded vectors, slab by
    slab; None: all of them), read chunk by chunk."""
    out, pos = [], 0
    for s in slabs:
        for _, _, b in s.pieces():
            x = _coded(b)
            if rows is None:
                out.append(x)
            else:
                a, z = np.searchsorted(rows, [pos, pos + len(x)])
                out.append(x[rows[a:z] - pos])
            pos += len(x)
    return np.concatenate(out) if out else np.zeros((0, dim), np.uint8)


def _decoded(codebook: np.ndarray, b, idx: np.ndarray, spec, kind: str, piece: SlabFields, exact_hits: bool) -> SlabFields:
    """The decoded fields of a chunk `piece` (what decode_model gives for its rows): its
    blocks `b`, their indices `idx` into the stored `codebook`; exact_hits: the coverage is
    coded apart (codec coverage 'stream'), so the hits are the piece's own."""
    vec = np.empty((len(b.empty), codebook.shape[1]), np.uint8)
    vec[b.empty] = empty_vector(spec, kind)
    vec[~b.empty] = codebook[idx]
    a, d, z = from_blocks(vec, b.grid, b.shape, spec, kind, b.depth_miss, side_depth=piece.depth if spec.depth == "side" else None,
                          hit=piece.depth != b.depth_miss if exact_hits else None)
    return replace(piece, ambient=a, diffuse=d, depth=z)


def _grid(s: _Slab) -> tuple:
    from lftools.codec.container import block_grid

    return block_grid(s.sf.slab.shape, s.spec)


def _tree_blob(vq) -> bytes:
    from lftools.codec.entropy import zstd_compress

    return zstd_compress(vq.tree_shape_.astype("<u4").tobytes())
