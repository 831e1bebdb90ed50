"""Stage `compress`: fields container → compressed container + the paper's Table 1.

``lftools compress out/fields.h5 -o out/compressed.h5 --table out/table1`` writes
out/compressed.h5, out/table1.md, out/table1.csv and out/compressed.config.json (the
resolved config, and the run's timings: ``stats.models.NAME.train_s`` / ``encode_s`` /
``decode_s``, which the container does not store).
Per-model block shape and codewords come from the scene file's [models.NAME.codec]
(`--scene`, default: the fields container's `scene_file` attribute); `--block` and
`--codewords` override them per model. Models run in `--workers` (2) forked processes with
one BLAS/OpenMP thread each, largest first; `--workers 1` runs them in process on both cores.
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
    """Per-model block overrides MODEL=SHAPE, SHAPE a preset (80, 20, 16) or bu,bv,bs,bt; or SHAPE for all."""
    codewords: list[str] = field(default_factory=list)
    """Per-model codebook size overrides MODEL=K (0 = raw), or K for all."""
    quantizer: str = "tree"
    """Quantizer (lftools.registry.QUANTIZERS)."""
    search: str = "tree"
    """Encoder search: 'tree' or 'full' (the exhaustive reference)."""
    coder: str = "ans"
    """Entropy coder of the index streams (lftools.codec.entropy.CODERS)."""
    depth_weight: float = 4.0
    """Distortion weight of depth against colour (lftools.codec.blocks.CHANNEL_WEIGHTS)."""
    train_size: int = 524288
    """Training sample of vectors per model (seeded)."""
    beam: int = 2
    """Root children followed by each vector in tree search (lftools.codec.vq.TreeVQ.beam)."""
    seed: int = 0
    """Seed of training samples and k-means; results depend on it."""
    workers: int = 2
    """Models compressed at once, in forked processes (one BLAS thread each); 1 = in process."""
    coverage: str = "vq"
    """Hit flags: 'vq' (in the vectors, repaired exact, skip maps) or 'stream' (lossless context-coded streams)."""
    indices: str = "static"
    """Index streams: 'static' (memoryless) or 'context' (conditioned on neighbouring blocks' indices)."""


def main(cfg: Config) -> int:
    import json

    from lftools.atomic import atomic_write_text
    from lftools.codec.compress import compress_models, only_models, resolve_codecs, scene_codec_settings
    from lftools.codec.container import RUN_STATS, write_compressed
    from lftools.codec.table import COLUMNS, TABLE_NOTES, container_table, format_csv, format_markdown
    from lftools.fields.container import read_fields

    from .common import progress, save_config

    t0 = time.perf_counter()
    fields = only_models(read_fields(cfg.fields), cfg.models, cfg.fields.name)
    settings, source, note = scene_codec_settings(fields, cfg.scene)
    if note:
        print(f"lftools compress: note: {note}", file=sys.stderr)
    codecs = resolve_codecs(fields, settings, block=cfg.block, codewords=cfg.codewords, quantizer=cfg.quantizer,
                            search=cfg.search, coder=cfg.coder, depth_weight=cfg.depth_weight, train_size=cfg.train_size,
                            beam=cfg.beam, seed=cfg.seed, coverage=cfg.coverage, indices=cfg.indices)
    with progress(total=len(fields.models), desc="compress", unit="model") as bar:
        def report(name, status):
            bar.set_postfix_str(name if status is None else f"{name}: {status}")
            if status is None:
                bar.update(1)

        cf = compress_models(fields, codecs, workers=cfg.workers, progress=report)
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
                codecs={n: c.to_dict() for n, c in codecs.items()}, stats={"seconds": seconds, "total": tot, "models": timings})
    print(json.dumps({"output": str(cfg.output), "seconds": round(seconds, 1), "raw_mb": round(tot["raw_mb"], 2),
                      "total_mb": round(tot["total_mb"], 3), "rate": round(tot["rate"], 1),
                      "total_coded_mb": round(tot["total_coded_mb"], 3), "rate_coded": round(tot["rate_coded"], 1)}))
    return 0
