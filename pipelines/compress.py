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
    fields: Path
    """Fields container to compress (from `lftools bake`)."""
    output: Path = Path("out/compressed.h5")
    """Compressed container to write (atomically)."""
    table: Path | None = Path("out/table1")
    """Stem of the Table 1 files: STEM.md and STEM.csv (none when empty)."""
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


def add_arguments(p):
    p.add_argument("fields", type=Path, help="fields container to compress (from `lftools bake`)")
    p.add_argument("-o", "--output", type=Path, default=Config.output, help="compressed container to write (atomically)")
    # str, not Path: Path('') is '.', which would make "--table ''" mean "here" instead of "none"
    p.add_argument("--table", type=str, default=str(Config.table) if Config.table else "",
                   help="stem of the Table 1 files STEM.md, STEM.csv ('' for none)")
    p.add_argument("--scene", type=Path, default=None, help="scene file with [models.NAME.codec] (default: the fields' scene_file)")
    p.add_argument("--models", nargs="+", default=None, help="compress only these models")
    p.add_argument("--block", nargs="+", default=[], help="MODEL=SHAPE overrides: a preset 80|20|16 or bu,bv,bs,bt; bare SHAPE for all")
    p.add_argument("--codewords", nargs="+", default=[], help="MODEL=K overrides (0 = raw); bare K for all")
    for name, typ in (("quantizer", str), ("search", str), ("coder", str), ("depth_weight", float), ("train_size", int),
                      ("beam", int), ("seed", int), ("workers", int)):
        p.add_argument("--" + name.replace("_", "-"), type=typ, default=getattr(Config, name), help=f"(default {getattr(Config, name)})")


def run(ns):
    table = Path(ns.table) if ns.table else None
    return main(Config(fields=ns.fields, output=ns.output, table=table, scene=ns.scene, models=ns.models, block=ns.block,
                       codewords=ns.codewords, quantizer=ns.quantizer, search=ns.search, coder=ns.coder,
                       depth_weight=ns.depth_weight, train_size=ns.train_size, beam=ns.beam, seed=ns.seed,
                       workers=ns.workers))


def _overrides(items: list[str], names: list[str], what: str) -> dict:
    from lftools.errors import ConfigError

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


def _block(v: str):
    from lftools.codec.blocks import BLOCK_PRESETS, block_spec
    from lftools.errors import ConfigError

    try:
        return block_spec(v) if v in BLOCK_PRESETS else block_spec(tuple(int(x) for x in v.split(",")))
    except ValueError as e:
        raise ConfigError(f"--block {v}: {e}") from None


def resolve_codecs(cfg: Config, fields) -> tuple[dict, str]:
    """Per-model Codec from the scene file and the overrides; also says where they came from."""
    from lftools.codec.container import Codec
    from lftools.errors import ConfigError
    from lftools.scene.model import CodecSettings, read_scene

    names = list(fields.models)
    scene_path = cfg.scene or (Path(str(fields.attrs["scene_file"])) if fields.attrs.get("scene_file") else None)
    settings, source = {}, "defaults (no scene file)"
    if scene_path is not None and (cfg.scene is not None or scene_path.is_file()):
        scene = read_scene(scene_path)
        settings = {n: m.codec for n, m in scene.models.items()}
        source = str(scene_path)
    elif scene_path is not None:
        print(f"lftools compress: note: scene file {scene_path} not found; default codec settings", file=sys.stderr)
    blocks = _overrides(cfg.block, names, "block")
    kws = _overrides(cfg.codewords, names, "codewords")
    codecs = {}
    for n in names:
        cs = settings.get(n, CodecSettings())
        block = _block(blocks[n]) if n in blocks else cs.block
        try:
            k = int(kws[n]) if n in kws else int(cs.codewords)
        except ValueError:
            raise ConfigError(f"--codewords {kws[n]}: not an integer") from None
        codecs[n] = Codec(block=block, codewords=k, quantizer=cfg.quantizer, search=cfg.search, coder=cfg.coder,
                          weights={"depth": float(cfg.depth_weight)}, seed=cfg.seed,
                          params={"train_size": int(cfg.train_size), "beam": int(cfg.beam)} if cfg.quantizer.startswith("tree") else {})
    return codecs, source


_JOB = {}


def _compress_one(name):
    from threadpoolctl import threadpool_limits

    from lftools.codec.container import compress_model

    # One BLAS/OpenMP thread a worker: two workers on two cores, not four threads fighting.
    with threadpool_limits(limits=1):
        cm = compress_model(_JOB["fields"].models[name], _JOB["codecs"][name])
    cm.quantizer = None  # in-memory training state: not worth pickling back
    return name, cm


def _compress_parallel(fields, codecs, workers: int, bar) -> dict:
    """Models in a pool of `workers` forked processes, largest first (the fields are shared
    by fork, not pickled). Each model is seeded on its own, so the result does not depend
    on the order in which they finish."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    _JOB.update(fields=fields, codecs=codecs)
    order = sorted(fields.models, key=lambda n: -fields.models[n].rays)
    out = {}
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as pool:
            for fut in as_completed([pool.submit(_compress_one, n) for n in order]):
                name, res = fut.result()
                out[name] = res
                bar.set_postfix_str(name)
                bar.update(1)
    finally:
        _JOB.clear()
    return out


def main(cfg: Config) -> int:
    import json

    from lftools.atomic import atomic_write_text
    from lftools.codec.container import RUN_STATS, compress_model, CompressedFields, write_compressed
    from lftools.errors import ConfigError
    from lftools.fields.container import read_fields
    from lftools.codec.table import COLUMNS, TABLE_NOTES, container_table, format_csv, format_markdown

    from .common import progress, save_config

    t0 = time.perf_counter()
    fields = read_fields(cfg.fields)
    if cfg.models:
        unknown = [n for n in cfg.models if n not in fields.models]
        if unknown:
            raise ConfigError(f"no model named {unknown[0]!r} in {cfg.fields.name}")
        fields.models = {n: fields.models[n] for n in cfg.models}
    codecs, source = resolve_codecs(cfg, fields)
    out = {}
    with progress(total=len(fields.models), desc="compress", unit="model") as bar:
        if cfg.workers <= 1 or len(fields.models) == 1:
            for name, mf in fields.models.items():
                out[name] = compress_model(mf, codecs[name], progress=lambda s, n=name: bar.set_postfix_str(f"{n}: {s}"))
                bar.update(1)
        else:
            out = _compress_parallel(fields, codecs, cfg.workers, bar)
    out = {n: out[n] for n in fields.models}  # container order = fields order, whatever finished first
    attrs = {k: v for k, v in fields.attrs.items() if k not in ("format", "version", "tool")}
    cf = CompressedFields(out, fields.scene_name, attrs)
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
    timings = {n: {k: cm.stats[k] for k in RUN_STATS if k in cm.stats} for n, cm in out.items()}
    save_config(cfg, cfg.output.with_suffix(".config.json"), codec_source=source,
                codecs={n: c.to_dict() for n, c in codecs.items()}, stats={"seconds": seconds, "total": tot, "models": timings})
    print(json.dumps({"output": str(cfg.output), "seconds": round(seconds, 1), "raw_mb": round(tot["raw_mb"], 2),
                      "total_mb": round(tot["total_mb"], 3), "rate": round(tot["rate"], 1),
                      "total_coded_mb": round(tot["total_coded_mb"], 3), "rate_coded": round(tot["rate_coded"], 1)}))
    return 0
