"""Random access to a compressed container (formats/compressed.md, version 4; docs/design.md §6.7).

`open_chunked(path)` reads the container's streams (the coded bytes only: the codebooks stay
coded until a chunk of their model is decoded) and returns `ChunkedFields`: the `Fields` of
the container with every slab's metadata and no arrays, plus `codes(model, slab, c)` (chunk
c decoded to block codes: its index and coverage streams), `boundary(model, slab)` (the
slab's stored boundary codes, one zstd frame) and `decode(model, slab, c)` (its arrays, rays
``[s0:s1, t0:t1]`` of the slab, `spans`). A renderer decodes the chunks a frame reads, when it
reads them (lftools.render.access).

Raw models are stored as arrays and are read whole; a chunk of theirs is the whole slab. The
checks that need every stream of a model (a static frequency table must be the streams'
symbol counts) are made by `decode_compressed` only; each chunk is checked when it is decoded
(lftools.codec.container.decode_chunk_codes), and a defect found then is the same one-line
ContainerError as at load.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lftools.codec.container import (CHUNKED_SINCE, CompressedFields, DecodeError, agree_with_depth, check_hit_codes,
                                     check_slab, chunk_decoders, decode_chunk_codes, decode_streams, read_compressed,
                                     slab_boundary, slab_hit, slab_side_depth, slab_skip)
from lftools.containers import READ_ERRORS, brief
from lftools.errors import ContainerError
from lftools.fields.container import Fields, SlabFields, hit_code_range

CACHE_MB = 256.0
"""Default bound of the renderer's decoded chunks, MB (lftools.render.access.ChunkCache):
about the chunks one benchmark frame reads (docs/design.md §6.7; 260 MB on the benchmark with
stored-normal limbs, so its frames keep slightly more than the bound), so that a moving camera
decodes mostly what comes into view."""


@dataclass
class ChunkedSlab(SlabFields):
    """A slab of a chunked container: metadata, no arrays until decoded; `codes` the
    (lowest, highest) hit depth code the container states; `stored_boundary` whether it has
    boundary codes (decoded when a chunk of the slab is, so `boundary` is None)."""

    codes: tuple = ()
    stored_boundary: bool = False

    def hit_codes(self) -> tuple:
        return tuple(self.codes)

    def has_boundary(self) -> bool:
        return self.stored_boundary or self.boundary is not None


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
    _decoders: dict = field(default_factory=dict)
    _skip: dict = field(default_factory=dict)
    _side: dict = field(default_factory=dict)

    def renderer_cache(self, total_rays: int, boundary_rays: int):
        """The numba renderer's arrays for these fields, `total_rays` rays and `boundary_rays`
        boundary codes, filled chunk by chunk as frames read them
        (lftools.render.access.ChunkCache; the engine asks the fields for it, so that it does
        not import the module that imports it)."""
        from lftools.render.access import ChunkCache

        return ChunkCache(self, total_rays, boundary_rays, poison=self.poison)

    def spans(self, model: str, slab: str) -> list[tuple[int, int, int, int]]:
        """Per chunk of the slab: its rectangle of st samples, first and end s, first and end t."""
        cm = self.source.models[model]
        if cm.raw:
            return [(0, cm.slabs[slab].fields.slab.shape[0], 0, cm.slabs[slab].fields.slab.shape[1])]
        return [sp[:4] for sp in cm.slabs[slab].chunk_spans(*cm.codec.block.shape[2:])]

    def decode(self, model: str, slab: str, c: int, stored=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """(ambient, diffuse, depth, boundary codes or None) of chunk c: the slab's arrays
        ``[s0:s1, t0:t1]`` (`spans`), boundary codes agreeing with the depth as
        decode_compressed gives them; stored: the slab's `boundary`, when the caller has
        decoded it already (else decoded here). A damaged chunk is a ContainerError
        ``FILE: models/M/slabs/S/index: chunk c: ...``."""
        from lftools.codec.blocks import empty_vector, from_blocks

        cm = self.source.models[model]
        if cm.raw:
            sf = cm.slabs[slab].fields
            return sf.ambient, sf.diffuse, sf.depth, sf.boundary

        def rays(ch):
            spec, kind, sf = cm.codec.block, cm.meta.diffuse_kind, cm.slabs[slab].fields
            s0, s1, t0, t1 = ch.span[:4]
            shape = (s1 - s0, t1 - t0, *sf.slab.shape[2:])
            vec = np.empty((len(ch.empty), cm.dim), np.uint8)
            vec[ch.empty] = empty_vector(spec, kind)
            vec[~ch.empty] = cm.vectors()[ch.idx]
            side = self.side_depth(model, slab)
            a, d, z = from_blocks(vec, (-(-shape[0] // spec.shape[2]), -(-shape[1] // spec.shape[3]), *cm.slabs[slab].grid[2:]),
                                  shape, spec, kind, sf.depth_miss, hit=ch.hit,
                                  side_depth=None if side is None else side[s0:s1, t0:t1])
            check_hit_codes(cm.slabs[slab], slab, f"chunk {c}: ", hit_code_range(z, sf.depth_miss))
            codes = self.boundary(model, slab) if stored is None else stored
            b = None if codes is None else agree_with_depth(codes[s0:s1, t0:t1], z != sf.depth_miss, sf.boundary_bits)
            return a, d, z, b
        return self._checked(model, slab, c, rays)

    def side_depth(self, model: str, slab: str) -> np.ndarray | None:
        """The slab's depth codes stored beside the vectors (block depth 'side' or 'near';
        None with depth in the vector), decoded whole once and kept: a 'near' slab's stream
        needs the slab's hit flags, which its coverage streams give (`slab_hit`, the index
        streams left alone; with a skip map, the slab's streams decoded whole)."""
        key = (model, slab)
        if key not in self._side:
            cm = self.source.models[model]
            hit = None
            if cm.codec.block.depth == "near":
                hit = slab_hit(cm, slab, self._model_decoders(model))  # a DecodeError: the caller's `_checked`
                if hit is None:
                    hit = decode_streams(cm)[slab][2]
            self._side[key] = slab_side_depth(cm, slab, hit)
        return self._side[key]

    def boundary(self, model: str, slab: str) -> np.ndarray | None:
        """The slab's stored boundary codes (Ns, Nt, Nu, Nv) uint8 of a `vq` model, before
        `agree_with_depth` (None without; a raw model's are in its fields): decoded whole, its
        one zstd frame (a few ms a slab); a damaged stream is the one-line ContainerError."""
        cm = self.source.models[model]
        if cm.raw:
            return cm.slabs[slab].fields.boundary
        try:
            return slab_boundary(cm, slab)
        except DecodeError as e:
            raise ContainerError(f"{self.name}: models/{model}/{str(e).splitlines()[0]}") from None

    def codes(self, model: str, slab: str, c: int):
        """Chunk c as (lftools.codec.container.ChunkCodes, codebook), checked, for a decoder
        that writes the rays itself (lftools.render.access); None for a raw model or depth
        beside the vectors."""
        cm = self.source.models[model]
        if cm.raw or cm.codec.block.depth != "vector":
            return None
        return self._checked(model, slab, c, lambda ch: (ch, cm.vectors()))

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
            check_hit_codes(self.source.models[model].slabs[slab], slab, f"chunk {c}: ", got)
        except DecodeError as e:
            return ContainerError(f"{self.name}: models/{model}/{e}")
        return None

    def _checked(self, model: str, slab: str, c: int, fn):
        """fn(chunk codes) with the model's decoders and the slab's skip map (each made once);
        a defect becomes the one-line ContainerError."""
        cm = self.source.models[model]
        try:
            self._model_decoders(model)
            if (model, slab) not in self._skip:
                check_slab(cm, slab)
                self._skip[model, slab] = slab_skip(cm, slab) if self._decoders[model][1] is None else None
            return fn(decode_chunk_codes(cm, slab, c, self._decoders[model], self._skip[model, slab]))
        except DecodeError as e:
            raise ContainerError(f"{self.name}: models/{model}/{str(e).splitlines()[0]}") from None
        except (ValueError, *READ_ERRORS) as e:
            raise ContainerError(f"{self.name}: models/{model}/slabs/{slab}: chunk {c}: cannot decode ({brief(e)})") from None


    def _model_decoders(self, model: str):
        """The model's chunk decoders (lftools.codec.container.chunk_decoders), made once."""
        if model not in self._decoders:
            self._decoders[model] = chunk_decoders(self.source.models[model])
        return self._decoders[model]



def open_chunked(path, *, cache_mb: float = CACHE_MB) -> ChunkedFields | None:
    """The container at `path` for random access, or None when it is older than version 4
    (CHUNKED_SINCE: its slabs are one chunk each, to be decoded whole)."""
    cf = read_compressed(path, codebooks=False)
    if int(cf.attrs.get("version", 0)) < CHUNKED_SINCE:
        return None
    models = {}
    for n, cm in cf.models.items():
        mf = replace(cm.meta, slabs={})
        for s, cs in cm.slabs.items():
            sf = cs.fields
            keep = dict(depth_offset=sf.depth_offset, depth_scale=sf.depth_scale, depth_bits=sf.depth_bits,
                        boundary=sf.boundary, boundary_bits=sf.boundary_bits, boundary_radius_cells=sf.boundary_radius_cells)
            if cm.raw:
                mf.slabs[s] = ChunkedSlab(sf.slab, sf.ambient, sf.diffuse, sf.depth, **keep, codes=sf.hit_codes())
            else:
                mf.slabs[s] = ChunkedSlab(sf.slab, None, None, None, **keep, codes=tuple(cs.hit_codes),
                                          stored_boundary=bool(cs.boundary))
        models[n] = mf
    attrs = {k: v for k, v in cf.attrs.items() if k not in ("source_format", "source_version")}
    return ChunkedFields(models=models, scene_name=cf.scene_name, attrs=attrs, source=cf, name=Path(path).name,
                         cache_bytes=int(cache_mb * 1e6))
