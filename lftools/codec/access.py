"""Random access to a compressed container (formats/compressed.md, version 3; docs/design.md §6.6).

`open_chunked(path)` reads the container's streams (the coded bytes only: the codebooks stay
coded until a chunk of their model is decoded) and returns `ChunkedFields`: the `Fields` of
the container with every slab's metadata and no arrays, plus `decode(model, slab, c)`, the
arrays of one chunk, rays ``[s0:s1, t0:t1]`` of the slab (`spans`). A renderer decodes the chunks a
frame reads, when it reads them (lftools.render.access).

Raw models are stored as arrays and are read whole; a chunk of theirs is a slice. The checks
that need every stream of a model (the frequency table must be the streams' symbol counts)
are made by `decode_compressed` only; each chunk is checked when it is decoded
(lftools.codec.container.decode_chunk), and a defect found then is the same one-line
ContainerError as at load.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lftools.codec.container import (CHUNKED_SINCE, CompressedFields, DecodeError, check_hit_codes, check_slab, chunk_indices,
                                     decode_chunk, read_compressed, slab_side_depth, slab_skip)
from lftools.codec.entropy import unpack_counts
from lftools.containers import READ_ERRORS, brief
from lftools.errors import ContainerError
from lftools.fields.container import Fields, SlabFields

CACHE_MB = 256.0
"""Default bound of the renderer's decoded chunks, MB (lftools.render.access.ChunkCache):
more than the chunks one benchmark frame reads (docs/design.md §6.6), so a moving camera
decodes only what comes into view."""


@dataclass
class ChunkedSlab(SlabFields):
    """A slab of a chunked container: metadata, no arrays until decoded; `codes` the
    (lowest, highest) hit depth code the container states."""

    codes: tuple = ()

    def hit_codes(self) -> tuple:
        return tuple(self.codes)


@dataclass
class ChunkedFields(Fields):
    """The models and slabs of a compressed container, decoded chunk by chunk on demand."""

    source: CompressedFields | None = None
    name: str = ""
    """The file's name, for messages."""
    cache_bytes: int = int(CACHE_MB * 1e6)
    """Bound of the decoded chunks a renderer keeps (lftools.render.access.ChunkCache)."""
    poison: bool = False
    """Tests: the renderer fills its arrays outside the decoded chunks with poison
    (lftools.render.access.POISON), so that a read there shows in the pixels."""
    _counts: dict = field(default_factory=dict)
    _skip: dict = field(default_factory=dict)

    def renderer_cache(self, total_rays: int):
        """The numba renderer's arrays for these fields, `total_rays` rays, filled chunk by
        chunk as frames read them (lftools.render.access.ChunkCache; the engine asks the
        fields for it, so that it does not import the module that imports it)."""
        from lftools.render.access import ChunkCache

        return ChunkCache(self, total_rays, poison=self.poison)

    def spans(self, model: str, slab: str) -> list[tuple[int, int, int, int]]:
        """Per chunk of the slab: its rectangle of st samples, first and end s, first and end t."""
        cm = self.source.models[model]
        if cm.raw:
            return [(0, cm.slabs[slab].fields.slab.shape[0], 0, cm.slabs[slab].fields.slab.shape[1])]
        return [sp[:4] for sp in cm.slabs[slab].chunk_spans(*cm.codec.block.shape[2:])]

    def decode(self, model: str, slab: str, c: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ambient, diffuse, depth) of chunk c: the slab's arrays ``[s0:s1, t0:t1]`` (`spans`).
        A damaged chunk is a ContainerError ``FILE: models/M/slabs/S/index: chunk c: ...``."""
        cm = self.source.models[model]
        if cm.raw:
            sf = cm.slabs[slab].fields
            return sf.ambient, sf.diffuse, sf.depth
        return self._checked(model, slab, c, lambda counts, skip: decode_chunk(
            cm, slab, c, counts, skip, slab_side_depth(cm, slab))[:3])

    def codes(self, model: str, slab: str, c: int):
        """Chunk c as (empty flags of its blocks, indices of the non-empty ones, codebook),
        checked (lftools.codec.container.chunk_indices), for a decoder that writes the rays
        itself (lftools.render.access); None for a raw model or depth beside the vectors."""
        cm = self.source.models[model]
        if cm.raw or cm.codec.block.depth != "vector":
            return None
        return self._checked(model, slab, c, lambda counts, skip: (*chunk_indices(cm, slab, c, counts, skip), cm.vectors()))

    def layout(self, model: str, slab: str) -> tuple:
        """What a decoder of `codes` needs: block shape (bu, bv, bs, bt), channels per ray in
        the vector, diffuse channels, the slab's miss code and (miss − 1) / DEPTH_TOP, the map
        of vector-space depth to codes (formats/compressed.md, Conventions)."""
        from lftools.codec.blocks import DEPTH_TOP

        cm = self.source.models[model]
        miss = cm.slabs[slab].fields.depth_miss
        return (*cm.codec.block.shape, cm.codec.block.channels(cm.meta.diffuse_kind),
                1 if cm.meta.diffuse_kind == "ratio" else 2, miss, (miss - 1) / DEPTH_TOP)

    def hit_error(self, model: str, slab: str, c: int, got: tuple):
        """The ContainerError for chunk c whose decoded hit depth codes `got` lie outside its
        slab's, else None."""
        try:
            check_hit_codes(self.source.models[model].slabs[slab], slab, c, got)
        except DecodeError as e:
            return ContainerError(f"{self.name}: models/{model}/{e}")
        return None

    def _checked(self, model: str, slab: str, c: int, fn):
        """fn(counts, skip) with the model's frequency table and the slab's skip map (each
        decoded once); a defect becomes the one-line ContainerError."""
        cm = self.source.models[model]
        try:
            if model not in self._counts:
                counts = unpack_counts(cm.counts_blob, cm.codewords)
                counts.flags.writeable = False  # the coder may then keep its model by the array's identity
                self._counts[model] = counts
            if (model, slab) not in self._skip:
                check_slab(cm, slab)
                self._skip[model, slab] = slab_skip(cm, slab)
            return fn(self._counts[model], self._skip[model, slab])
        except DecodeError as e:
            raise ContainerError(f"{self.name}: models/{model}/{str(e).splitlines()[0]}") from None
        except (ValueError, *READ_ERRORS) as e:
            raise ContainerError(f"{self.name}: models/{model}/slabs/{slab}: chunk {c}: cannot decode ({brief(e)})") from None


def open_chunked(path, *, cache_mb: float = CACHE_MB) -> ChunkedFields | None:
    """The container at `path` for random access, or None when it is older than version 3
    (CHUNKED_SINCE: its slabs are one chunk each, to be decoded whole)."""
    cf = read_compressed(path, codebooks=False)
    if int(cf.attrs.get("version", 0)) < CHUNKED_SINCE:
        return None
    models = {}
    for n, cm in cf.models.items():
        mf = replace(cm.meta, slabs={})
        for s, cs in cm.slabs.items():
            sf = cs.fields
            if cm.raw:
                mf.slabs[s] = ChunkedSlab(sf.slab, sf.ambient, sf.diffuse, sf.depth, sf.depth_offset, sf.depth_scale,
                                          sf.depth_bits, codes=sf.hit_codes())
            else:
                mf.slabs[s] = ChunkedSlab(sf.slab, None, None, None, sf.depth_offset, sf.depth_scale, sf.depth_bits,
                                          codes=tuple(cs.hit_codes))
        models[n] = mf
    attrs = {k: v for k, v in cf.attrs.items() if k not in ("source_format", "source_version")}
    return ChunkedFields(models=models, scene_name=cf.scene_name, attrs=attrs, source=cf, name=Path(path).name,
                         cache_bytes=int(cache_mb * 1e6))
