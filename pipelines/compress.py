"""Stage `compress`: fields container → compressed container + the paper's Table 1.

``lftools compress out/fields.h5 -o out/compressed.h5 --table out/table1`` writes
out/compressed.h5, out/table1.md, out/table1.csv and out/compressed.config.json (the
resolved config, and the run's timings: ``stats.models.NAME.train_s`` / ``encode_s`` /
``decode_s``, which the container does not store).
Per-model block shape and codewords come from the scene file's [models.NAME.codec]
(`--scene`, default: the fields container's `scene_file` attribute), under the stage's
defaults: bs and bt at most `--st-block` (1), depth beside the vector within `--depth` (near1:
one code) of the baked, K at least `--min-codewords` (16384), and the models whose slabs are
all st 1×1 with exact depth and boundary codes (`--pinhole-exact`); `--depth vector --st-block 0
--min-codewords 0 --no-pinhole-exact` gives the scene's codecs as they are (what the stage wrote
before; README "Compression defaults"). `--block` and `--codewords` override them per model.
Models run in `--workers` (2) forked processes with one BLAS/OpenMP thread each, largest first; `--workers 1` runs them in process on both cores. `--scheduler ADDRESS` (or `local`: a Dask
LocalCluster of `--workers` processes here) runs one task per model on a Dask cluster
(lftools.cluster); the container's bytes are the same.

Rate control (`--max-loss-db X`, e.g. 0.5; off by default: lftools.codec.rate): every model gets the block
and K (or raw storage) of the smallest coded size whose rendered loss over its own pixels
stays under the bound, searched from the scene's settings; the models an override names
keep their codec (loss measured all the same). It needs the scene file (meshes, frames);
without one, or with `--max-loss-db 0` (the default: a search trains and renders each model
many times, minutes per trial), the codecs are the scene's as given.
The decisions go into the container (formats/compressed.md, "Rate control") and Table 1's
`rendered_loss_db`; the search's seconds into the config (`stats.rate_control_s`).
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

HELP = "compress every model's fields (block vectors, tree VQ, entropy-coded indices) and write Table 1"


@dataclass
class Config:
    POSITIONAL = ("fields",)
    OUTPUTS = {"output": "file", "table": "stem"}

    fields: Path
    """Fields container to compress (from `lftools bake`)."""
    output: Path = Path("out/compressed.h5")
    """Compressed container to write (atomically)."""
    table: Path | None = Path("out/table1")
    """Stem of the Table 1 files STEM.md and STEM.csv ('' for none)."""
    scene: Path | None = None
    """Scene file with the per-model codec settings (default: the fields' scene_file attribute)."""
    models: list[str] | None = None
    """Compress only these models (default: all)."""
    block: list[str] = field(default_factory=list)
    """Per-model block overrides MODEL=SHAPE, SHAPE a preset (80, 20, 16) or bu,bv,bs,bt, then :vector, :side or :nearN (depth within N codes); or SHAPE for all."""
    codewords: list[str] = field(default_factory=list)
    """Per-model codebook size overrides MODEL=K (0 = raw), or K for all."""
    quantizer: str = "tree"
    """Quantizer (lftools.registry.QUANTIZERS)."""
    search: str = "tree"
    """Encoder search: 'tree' or 'full' (the exhaustive reference)."""
    coder: str = "ans"
    """Entropy coder of the index streams (lftools.codec.entropy.CODERS)."""
    depth_weight: float = 8.0
    """Distortion weight of depth against colour (lftools.codec.blocks.CHANNEL_WEIGHTS); 8 measured better rendered than 4 (README)."""
    train_size: int = 524288
    """Training sample of vectors per model (seeded)."""
    beam: int = 2
    """Root children followed by each vector in tree search (lftools.codec.vq.TreeVQ.beam)."""
    seed: int = 0
    """Seed of training samples and k-means; results depend on it."""
    workers: int = 2
    """Models compressed at once, in forked processes (one BLAS thread each); 1 = in process."""
    scheduler: str | None = None
    """Dask scheduler address (tcp://HOST:PORT), or 'local' for a LocalCluster of --workers processes: one task per model."""
    max_loss_db: float = 0.0
    """Rate control: per model the smallest codec whose rendered loss over its pixels stays under this (dB); 0 = the codecs as given."""
    rate_frames: int = 3
    """Rate control: sample frames a model (where it is largest on screen)."""
    rate_trials: int = 12
    """Rate control: trainings a model at most during the search."""
    rate_train_size: int = 131072
    """Rate control: training sample of the search's trials (the choice is retrained on --train-size)."""
    coverage: str = "stream"
    """Hit flags: 'stream' (lossless context-coded streams) or 'vq' (in the vectors, repaired exact, skip maps; container version 3's)."""
    indices: str = "context"
    """Index streams: 'context' (conditioned on neighbouring blocks' indices) or 'static' (memoryless; version 3's)."""
    boundary_bits: int = 6
    """Bits of the stored boundary codes of VQ models (1-8; 0 = as baked; raw models keep them exact); fewer bits requantize the distance, never the hit flags (6: README)."""
    chunk_blocks: int = 64
    """st blocks per independently decodable chunk of a VQ model's streams, whole rows of s blocks where a row has fewer (random access, docs/design.md §6.7); 0 = one chunk per slab."""
    rate_near_deltas: list[int] = field(default_factory=lambda: [4, 2, 1])
    """Rate control: the deltas of the near-lossless depth stream among the candidates (depth within delta codes; empty: none)."""
    depth: str = "near1"
    """Depth coding of the models without a --block item, and of a bu,bv,bs,bt item that names none: 'vector' (in the vector), 'side' (lossless) or 'nearN' (within N codes). '--depth vector --st-block 0 --min-codewords 0 --no-pinhole-exact' writes what these defaults replaced (README "Compression defaults")."""
    st_block: int = 1
    """bs and bt of the scene's block of every model without a --block item at most this (0 = the scene's as given)."""
    min_codewords: int = 16384
    """The scene's K of every VQ model raised to at least this (not a --codewords item; 0 = the scene's as given)."""
    pinhole_exact: bool = True
    """Models whose slabs are all st 1x1 (walls, floors; marched as depth images) keep their boundary codes as baked and, with --depth nearN, exact depth (near0)."""


def main(cfg: Config) -> int:
    import json

    from lftools.atomic import atomic_write_text
    from lftools.codec.compress import (codec_scene, compress_models, compressed_fields, largest_first, only_models,
                                        resolve_codecs)
    from lftools.codec.container import RUN_STATS, write_compressed
    from lftools.codec.table import COLUMNS, TABLE_NOTES, container_table, format_csv, format_markdown
    from lftools.fields.container import read_fields

    from .common import progress, save_config

    t0 = time.perf_counter()
    layout = read_fields(cfg.fields, arrays=False)
    scene, source, note = codec_scene(layout, cfg.scene)
    rate = cfg.max_loss_db > 0 and scene is not None
    # Without rate control only the container's layout here: each model is read when it is
    # compressed (by its worker, forked or on a cluster), so that one model at a time is in
    # memory, not all. Rate control renders every model around the one it judges: all in memory.
    every = read_fields(cfg.fields) if rate else None
    fields = only_models(every or layout, cfg.models, cfg.fields.name)
    settings = {n: m.codec for n, m in scene.models.items()} if scene is not None else {}
    if note:
        print(f"lftools compress: note: {note}", file=sys.stderr)
    if cfg.max_loss_db > 0 and scene is None:
        print("lftools compress: note: rate control needs the scene file (its meshes and frames): the codecs as given",
              file=sys.stderr)
    codecs = resolve_codecs(fields, settings, block=cfg.block, codewords=cfg.codewords, quantizer=cfg.quantizer,
                            search=cfg.search, coder=cfg.coder, depth_weight=cfg.depth_weight, train_size=cfg.train_size,
                            beam=cfg.beam, seed=cfg.seed, coverage=cfg.coverage, indices=cfg.indices,
                            boundary_bits=cfg.boundary_bits, chunk_blocks=cfg.chunk_blocks, depth=cfg.depth,
                            st_block=cfg.st_block, min_codewords=cfg.min_codewords, pinhole_exact=cfg.pinhole_exact)
    with progress(total=len(fields.models), desc="compress", unit="model") as bar:
        def report(name, status):
            bar.set_postfix_str(name if status is None else f"{name}: {status}")
            if status is None:
                bar.update(1)

        rc = None
        if rate:
            cf, rc = _rate_control(cfg, every, fields, codecs, scene, report)
        elif cfg.scheduler:
            from lftools.cluster import compress_on_cluster, dask_client

            with dask_client(cfg.scheduler, cfg.workers) as client:
                done = compress_on_cluster(client, cfg.fields, largest_first(fields), codecs, progress=report)
            cf = compressed_fields(fields, done)
        else:
            cf = compress_models(fields, codecs, workers=cfg.workers, progress=report, source=cfg.fields)
    write_compressed(cfg.output, cf)
    rows = container_table(cf)
    if cfg.table:
        stem = Path(cfg.table)
        atomic_write_text(stem.with_suffix(".csv"), format_csv(rows, COLUMNS))
        atomic_write_text(stem.with_suffix(".md"), format_markdown(rows, COLUMNS, title=f"Table 1: {fields.scene_name or cfg.fields.name}",
                                                                  notes=TABLE_NOTES))
    seconds = time.perf_counter() - t0
    tot = rows[-1]
    # The container holds no wall-clock seconds (the same input gives the same bytes): each
    # model's train/encode/decode seconds are kept here, beside it.
    timings = {n: {k: cm.stats[k] for k in RUN_STATS if k in cm.stats} for n, cm in cf.models.items()}
    save_config(cfg, cfg.output.with_suffix(".config.json"), codec_source=source,
                codecs={n: c.to_dict() for n, c in codecs.items()}, stats={"seconds": seconds, "total": tot, "models": timings,
                                                                            **(rc or {})})
    print(json.dumps({"output": str(cfg.output), "seconds": round(seconds, 1), "raw_mb": round(tot["raw_mb"], 2),
                      "total_mb": round(tot["total_mb"], 3), "rate": round(tot["rate"], 1),
                      "total_coded_mb": round(tot["total_coded_mb"], 3), "rate_coded": round(tot["rate_coded"], 1),
                      **({"rate_control_s": round(rc["rate_control_s"], 1), "scene_loss_db": rc["rate_control"]["scene"]["loss_db"],
                          "max_model_loss_db": max(r["rendered_loss_db"] for r in rows[:-1])} if rc else {})}))
    return 0


def _rate_control(cfg: Config, every, fields, codecs: dict, scene, report):
    """The rate control of lftools.codec.rate over `fields` (`every`: all the scene's models,
    rendered around them). Returns (CompressedFields, the config's extra stats: the decisions
    and the seconds the search took)."""
    from lftools.codec.compress import overridden
    from lftools.codec.rate import RateOptions, rate_control
    from lftools.scene.meshes import load_mesh

    t0 = time.perf_counter()
    meshes = {n: load_mesh(m) for n, m in scene.models.items()}
    opts = RateOptions(max_loss_db=cfg.max_loss_db, frames=cfg.rate_frames, max_trials=cfg.rate_trials,
                       train_size=cfg.rate_train_size, near_deltas=tuple(cfg.rate_near_deltas))
    cf, rep = rate_control(fields, codecs, scene, meshes, options=opts, fixed=overridden(fields, cfg.block, cfg.codewords),
                           workers=cfg.workers, progress=report, scene_fields=every)
    return cf, {"rate_control": rep, "rate_control_s": time.perf_counter() - t0}
