"""Compressing a whole fields container's models: the `compress` stage's work, and the bench's
quick compressed container.

Per model the codec comes from the scene file's ``[models.NAME.codec]`` settings
(`scene_codec_settings`), overridden by ``MODEL=VALUE`` items (or a bare VALUE for every
model) and the shared quantizer options (`resolve_codecs`); `compress_models` then runs the
models in forked worker processes with one BLAS/OpenMP thread each, largest first. File
reading and writing stay with the caller (`read_fields`, `write_compressed`), except the
scene file the settings come from and, given the fields container's path, each model's
fields, which are read chunk by chunk as they are compressed (lftools.codec.stream).
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from lftools.codec.container import CHUNK_BLOCKS, Codec, CompressedFields, compress_model, coverage_for
from lftools.errors import ConfigError
from lftools.fields.container import Fields

DEFAULT_WORKERS = 2
"""Models compressed at once (this project's machines have 2 cores)."""


def only_models(fields: Fields, names, where: str = "the fields") -> Fields:
    """`fields` with only the models `names` (all when empty), in that order; the input is
    not changed. ConfigError for a name the fields do not hold."""
    if not names:
        return fields
    unknown = [n for n in names if n not in fields.models]
    if unknown:
        raise ConfigError(f"no model named {unknown[0]!r} in {where}")
    return Fields(models={n: fields.models[n] for n in names}, scene_name=fields.scene_name, attrs=dict(fields.attrs))


def codec_scene(fields: Fields, scene=None) -> tuple:
    """(the Scene or None, where the codec settings come from, a note or None).

    The scene file `scene`, else the fields' `scene_file` attribute when that file exists;
    else None and, when the attribute names a file that is gone, a note saying so."""
    from lftools.scene.model import read_scene

    path = Path(scene) if scene is not None else (
        Path(str(fields.attrs["scene_file"])) if fields.attrs.get("scene_file") else None)
    if path is not None and (scene is not None or path.is_file()):
        return read_scene(path), str(path), None
    if path is not None:
        return None, "defaults (no scene file)", f"scene file {path} not found; default codec settings"
    return None, "defaults (no scene file)", None


def scene_codec_settings(fields: Fields, scene=None) -> tuple[dict, str, str | None]:
    """(model name → CodecSettings, where they came from, a note or None): the scene's
    (`codec_scene`), or none (every model gets CodecSettings()) without a scene file."""
    sc, source, note = codec_scene(fields, scene)
    return ({n: m.codec for n, m in sc.models.items()} if sc is not None else {}), source, note


def _overrides(items, names: list[str], what: str) -> dict:
    out = {}
    for it in items:
        if "=" in it:
            k, v = it.split("=", 1)
            if k not in names:
                raise ConfigError(f"--{what} {it}: no model named {k!r}")
            out[k] = v
        else:
            out.update({n: it for n in names})
    return out


def overridden(fields: Fields, block=(), codewords=()) -> set:
    """Models whose block or codewords an override item names (every model for a bare value):
    the rate control keeps their codec as resolved."""
    names = list(fields.models)
    return set(_overrides(block, names, "block")) | set(_overrides(codewords, names, "codewords"))


def _block(v: str, depth: str = ""):
    """SHAPE[:DEPTH]: SHAPE a preset or bu,bv,bs,bt; DEPTH 'vector', 'side' or 'nearN' (depth
    'near' with delta N), default the preset's for a preset, else `depth` (the same words;
    '' or 'vector': in the vector)."""
    from lftools.codec.blocks import BLOCK_PRESETS, BlockSpec, block_spec

    shape, _, given = v.partition(":")
    try:
        spec = block_spec(shape) if shape in BLOCK_PRESETS else block_spec(tuple(int(x) for x in shape.split(",")))
        if not given and (shape in BLOCK_PRESETS or not depth):
            return spec
        return _with_depth(spec, given or depth)
    except ValueError as e:
        raise ConfigError(f"--block {v}: {e}") from None


def _with_depth(spec, depth: str):
    """`spec` with its depth coding `depth`: 'vector', 'side' or 'nearN' (ValueError otherwise)."""
    import re

    from lftools.codec.blocks import BlockSpec

    m = re.fullmatch(r"(vector|side)|near(\d+)", depth)
    if not m:
        raise ValueError(f"depth {depth!r}: 'vector', 'side' or 'nearN' (N the bound on a depth code's error)")
    return BlockSpec(spec.shape, m.group(1) or "near", int(m.group(2) or 0))


def pinhole_model(mf) -> bool:
    """Whether every slab of the model (a ModelFields, arrays or not) is st 1×1: a wall or a
    floor, whose depth image the renderer ray-marches (lookup 'march')."""
    return bool(mf.slabs) and all(tuple(sf.slab.st_res) == (1, 1) for sf in mf.slabs.values())


def default_block(shape: tuple, mf, depth: str = "vector", st_block: int = 0, pinhole_exact: bool = False):
    """The BlockSpec of a scene's block `shape` (bu, bv, bs, bt; a BlockSpec keeps its depth)
    under the stage's defaults: bs and bt at most `st_block` (0: as given), depth coded as
    `depth` ('vector', 'side' or 'nearN'); with 'nearN' a model whose slabs are all st 1×1 (`pinhole_model`) gets N = 0,
    its depth exact (a flat model's near-lossless stream costs next to nothing, and the
    march reads its depth as geometry). ValueError for a bad `depth`."""
    from dataclasses import replace

    from lftools.codec.blocks import block_spec

    spec = block_spec(shape)
    if st_block > 0:
        spec = replace(spec, shape=spec.shape[:2] + tuple(min(b, int(st_block)) for b in spec.shape[2:]))
    if not depth or depth == "vector" or spec.depth != "vector":
        return spec
    spec = _with_depth(spec, depth)
    if spec.depth == "near" and pinhole_exact and mf is not None and pinhole_model(mf):
        spec = _with_depth(spec, "near0")
    return spec


def resolve_codecs(fields: Fields, settings: dict, *, block=(), codewords=(), quantizer: str = "tree", search: str = "tree",
                   coder: str = "ans", depth_weight: float = 4.0, train_size: int = 524288, beam: int = 2,
                   seed: int = 0, coverage: str = "vq", indices: str = "static", boundary_bits: int = 0,
                   chunk_blocks: int = CHUNK_BLOCKS, depth: str = "vector", st_block: int = 0, min_codewords: int = 0,
                   pinhole_exact: bool = False) -> dict[str, Codec]:
    """Model name → Codec for every model of `fields`.

    settings: model name → CodecSettings (missing models: the defaults); block: items
    MODEL=SHAPE or SHAPE for all, SHAPE a preset (80, 20, 16) or bu,bv,bs,bt, then
    optionally :vector, :side or :nearN (`_block`); codewords:
    items MODEL=K or K for all (0 = raw); the rest apply to every model (Codec;
    train_size and beam are tree-quantizer parameters, lftools.codec.vq.TreeVQ; coverage
    'stream' applies to the models with depth in the vector, depth 'near' always has it
    (`coverage_for`); boundary_bits 0 keeps the fields' boundary codes as they are; chunk_blocks
    0 codes each slab's streams whole).

    Beyond the scene's settings (the compress stage's defaults differ from these, which give
    what the stage wrote before; README "Compression defaults"): depth and st_block make the
    block of every model without a --block item (its scene shape, `default_block`), and depth
    is also the depth coding of a four-integer --block item that names none (a preset keeps
    its own); min_codewords raises the scene's K of a VQ model to at least that (not a
    --codewords item, not 0 = raw); pinhole_exact: a model whose slabs are all st 1×1
    (`pinhole_model`) keeps its boundary codes as baked and, with depth 'nearN', its depth
    exact."""
    from lftools.codec.blocks import BlockSpec
    from lftools.scene.model import CodecSettings

    if depth not in ("", "vector"):
        try:
            _with_depth(BlockSpec(), depth)
        except ValueError as e:
            raise ConfigError(f"--depth {depth}: {e}") from None
    if int(st_block) < 0:
        raise ConfigError(f"--st-block {st_block}: must be >= 0 (0: the scene's block as given)")
    if not 0 <= int(min_codewords) <= 65536:
        raise ConfigError(f"--min-codewords {min_codewords}: must be 0 (the scene's K) … 65536")
    names = list(fields.models)
    blocks = _overrides(block, names, "block")
    kws = _overrides(codewords, names, "codewords")
    codecs = {}
    for n in names:
        cs = settings.get(n, CodecSettings())
        mf = fields.models[n]
        shape = _block(blocks[n], depth) if n in blocks else default_block(cs.block, mf, depth, st_block, pinhole_exact)
        try:
            k = int(kws[n]) if n in kws else int(cs.codewords)
        except ValueError:
            raise ConfigError(f"--codewords {kws[n]}: not an integer") from None
        if n not in kws and k > 0:
            k = max(k, int(min_codewords))
        bits = 0 if pinhole_exact and pinhole_model(mf) else boundary_bits
        try:
            codecs[n] = Codec(block=shape, codewords=k, quantizer=quantizer, search=search, coder=coder,
                              weights={"depth": float(depth_weight)}, seed=seed,
                              params={"train_size": int(train_size), "beam": int(beam)} if quantizer.startswith("tree") else {},
                              coverage=coverage_for(shape, coverage), indices=indices,
                              boundary_bits=bits, chunk_blocks=chunk_blocks)
        except ValueError as e:
            raise ConfigError(f"model {n}: {e}") from None
    return codecs


_JOB = {}


def compress_single_threaded(compress, name: str, codec):
    """compress(name, codec) (a `model_compressor`) with one BLAS/OpenMP thread (two
    workers on two cores, not four threads fighting), without the fitted quantizer
    (in-memory training state, not worth sending back): what every worker, forked or on a
    cluster, runs for a model."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        cm = compress(name, codec)
    cm.quantizer = None
    return cm


def model_compressor(fields: Fields, path=None):
    """(name, codec, progress=None) → the CompressedModel of model `name`: compress_model of
    `fields`' model when its arrays are in memory (path None), else `compress_from_file`
    of the fields container `path` (one model's chunk in memory at a time)."""
    if path is None:
        return lambda name, codec, progress=None: compress_model(fields.models[name], codec, progress=progress)
    return lambda name, codec, progress=None: compress_from_file(path, name, codec, progress=progress)


def compress_from_file(path, name: str, codec, *, progress=None):
    """Model `name` of the fields container `path` compressed with `codec`: streamed chunk by
    chunk (lftools.codec.stream) where the codec allows, else read whole (raw storage, or a
    quantizer that cannot train on a sample it is handed); the same bytes either way."""
    from lftools.codec.stream import compress_streamed, streamable
    from lftools.fields.container import read_fields

    if streamable(codec):
        return compress_streamed(path, name, codec, progress=progress)
    return compress_model(read_fields(path, models=[name]).models[name], codec, progress=progress)


def _compress_one(name, codec=None):
    """Worker: compress model `name` of the job's source with `codec` (default: its codec in the job)."""
    return name, compress_single_threaded(_JOB["compress"], name, codec if codec is not None else _JOB["codecs"][name])


def _ready():
    return True


@contextmanager
def worker_pool(compress, workers: int, codecs: dict | None = None):
    """A pool of `workers` forked processes for `_compress_one` jobs over the models of
    `compress` (a `model_compressor`; in-memory fields are shared by fork, not pickled).
    Every worker is forked before the pool is yielded, so that what the caller starts
    afterwards (threads of a renderer, open3d) is not forked with it."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    _JOB.update(compress=compress, codecs=codecs or {})
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as pool:
            for fut in [pool.submit(_ready) for _ in range(workers)]:
                fut.result()
            yield pool
    finally:
        _JOB.clear()


def _compress_parallel(compress, order: list, codecs: dict, workers: int, progress) -> dict:
    """Models `order` in a pool of `workers` forked processes. Each model is seeded on its
    own, so the result does not depend on the order in which they finish."""
    from concurrent.futures import as_completed

    out = {}
    with worker_pool(compress, workers, codecs) as pool:
        for fut in as_completed([pool.submit(_compress_one, n) for n in order]):
            name, res = fut.result()
            out[name] = res
            if progress:
                progress(name, None)
    return out


def compress_models(fields: Fields, codecs: dict, *, workers: int = DEFAULT_WORKERS, progress=None,
                    source=None) -> CompressedFields:
    """Every model of `fields` compressed with its codec (codecs: model name → Codec).

    workers > 1: that many forked processes, one BLAS thread each, largest model first; 1:
    in this process (the BLAS threads on every core). progress(name, status): a step of a
    model in process (status a short text), or a model done (status None). source: the
    fields container `fields` was read from without its arrays (read_fields(arrays=False)):
    each model is read from it chunk by chunk when its turn comes (`compress_from_file`),
    so that a chunk of one model (per worker) is in memory, not the container. The container
    keeps the fields' model order and root attributes (less format, version and tool)."""
    compress = model_compressor(fields, source)
    out = {}
    if workers <= 1 or len(fields.models) == 1:
        for name in fields.models:
            out[name] = compress(name, codecs[name], progress=(lambda s, n=name: progress(n, s)) if progress else None)
            if progress:
                progress(name, None)
    else:
        out = _compress_parallel(compress, largest_first(fields), codecs, workers, progress)
    return compressed_fields(fields, out)


def largest_first(fields: Fields) -> list:
    """The model names of `fields`, most rays first (the order models are handed out)."""
    return sorted(fields.models, key=lambda n: -fields.models[n].rays)


def compressed_fields(fields: Fields, models: dict) -> CompressedFields:
    """The CompressedFields of `models` (name → CompressedModel) in the fields' model order,
    with the fields' root attributes (less format, version and tool)."""
    attrs = {k: v for k, v in fields.attrs.items() if k not in ("format", "version", "tool")}
    return CompressedFields({n: models[n] for n in fields.models}, fields.scene_name, attrs)
