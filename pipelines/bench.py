"""Stage `bench`: speed against accuracy, measured side by side in one run (issue 5).

``lftools bench -o bench`` (``make bench``) writes bench/results.json (every point, the
machine: core count, load average before and after each section, the time), one PNG chart
per question (below) and bench.config.json. Sections (``--sections``, all by default):

- ``rd``: rate against distortion on one or two models (``--rd-sweep MODEL:BLOCKS``): tree VQ
  over codebook sizes and block shapes, tree and full-search encoding, fixed-length and
  entropy-coded accounting; baselines on the same fields: zstd (lossless, several levels;
  and with the low bits of colour/diffuse dropped), WebP and AVIF (where Pillow writes it)
  per st view of the ambient field. Rendered PSNR: only that model's fields replaced by the
  decoded ones, frames rendered with the numba engine, against the ground truth, over the
  model's own pixels. Charts: rd_field.png, rd_rendered.png (every model side by side) and
  rd_rendered_MODEL.png (one per model).
- ``render``: ms per 320×240 frame against rendered PSNR for every interpolation at re-baked
  uv/st resolutions, from the fields and from the compressed container (load time too);
  numba against numpy in the same run (the paper's coverage and pinhole lookups), and the
  numpy reference and the numba engine in the [edges] modes (coverage auto, pinhole march: the
  renderer's defaults) at uv x1, st x1; the numba engine against its frozen pre-[speed]
  version (lftools/experiments/numba_engine_v0.py) at each of ``--speed-resolutions``, paired,
  wall and CPU time, with a check that both draw the same pixels; where a frame's time goes,
  for both kernels in the same loop. Chart: render_time.png.
- ``complexity``: ms per frame of the light field renderer and the ground truth as the
  figure's meshes are decimated / midpoint-subdivided (the base fields are reused: midpoint
  subdivision does not move the surface). Chart: complexity.png.
- ``throughput``: bake rays/s (numba, numpy) against bare cast_rays on the same rays; entropy
  coders' symbols/s; VQ train and encode time against codebook size (from the rd section).
  Charts: throughput.png, vq_time.png.
- ``scaling`` (only when named): bake and compress throughput of ``--scaling-models`` in
  process and on Dask LocalClusters of ``--scaling-workers`` workers, paired in one run,
  outputs checked byte for byte; bytes per task and a note on N machines
  (lftools.experiments.scaling). No chart.

The machine is shared: every comparison is between two things measured in this run, each
timing the median of ``--repeat`` runs.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

HELP = "benchmarks: rate-distortion, render time vs PSNR, cost vs scene complexity, throughput -> results.json + charts"
SECTIONS = ("rd", "render", "complexity", "throughput", "container", "scaling")
DEFAULT_SECTIONS = SECTIONS[:5]
"""Sections run when --sections is not given (scaling starts Dask clusters: only when named)."""
RESULTS_FORMAT, RESULTS_VERSION = "lftools-bench", 1
"""results.json's `format` and `version` (formats/reports.md)."""


@dataclass
class Config:
    OUTPUTS = {"output": "folder", "work": "folder"}

    output: Path = Path("bench")
    """Folder for results.json, the PNG charts and bench.config.json."""
    scene: Path = Path("out/scenes/benchmark/scene.toml")
    """Benchmark scene file (`make scene`)."""
    fields: Path = Path("out/fields.h5")
    """Fields container of that scene at its own settings (`make bake`)."""
    compressed: Path = Path("out/compressed.h5")
    """Compressed container (`make compress`); when missing, a quick one is built once into --work."""
    work: Path = Path("out/bench")
    """Folder for what the bench builds and reuses (the quick compressed container)."""
    sections: list[str] = field(default_factory=lambda: list(DEFAULT_SECTIONS))
    """Sections to run: rd, render, complexity, throughput, container (default), scaling."""
    frames: list[int] = field(default_factory=lambda: [0, 11, 22])
    """Frames rendered by the rd and render sections (and timed)."""
    repeat: int = 3
    """Runs per timing; the median is reported."""
    rd_sweep: list[str] = field(default_factory=lambda: ["head:80", "upper_arm:80,20,16"])
    """Rate-distortion models and their block presets, MODEL:B1,B2 (presets of lftools.codec.blocks)."""
    rd_codewords: list[int] = field(default_factory=lambda: [256, 1024, 4096, 16384])
    """Codebook sizes of the rate-distortion sweep."""
    rd_full_max: float = 2.5e9
    """Full-search encoding only where coded vectors × K is at most this (its cost)."""
    train_size: int = 65536
    """Training vectors per VQ in the sweep (the compress stage trains on 524288)."""
    zstd_levels: list[int] = field(default_factory=lambda: [1, 3, 9, 19])
    """zstd levels of the lossless baseline."""
    zstd_drop_bits: list[int] = field(default_factory=lambda: [2, 4, 5, 6, 7])
    """Low bits of colour/diffuse dropped before zstd (the lossy zstd curve; empty for none)."""
    webp_qualities: list[int] = field(default_factory=lambda: [1, 10, 40, 80, 95])
    """WebP qualities of the image-codec baseline."""
    scales: list[str] = field(default_factory=lambda: ["0.25,0.25", "0.5,0.5", "1,1", "2,1", "1,2"])
    """uv,st resolution factors of the re-baked variants (1,1 = the fields container)."""
    interps: list[str] = field(default_factory=lambda: ["nearest", "bilinear-uv", "quadrilinear", "depth-corrected"])
    """Interpolations timed in the render section."""
    numpy_interps: list[str] = field(default_factory=lambda: ["nearest", "bilinear-uv", "quadrilinear", "depth-corrected"])
    """Interpolations also timed with the numpy engine (at 1,1)."""
    complexity_levels: list[int] = field(default_factory=lambda: [-1, 0, 1, 2, 3])
    """Figure mesh levels: -1 = decimated to a quarter, n >= 0 = n midpoint subdivisions (x4 each)."""
    complexity_frames: list[int] = field(default_factory=lambda: [0, 12])
    """Frames of the complexity section."""
    complexity_models: list[str] = field(default_factory=list)
    """Models whose meshes the complexity section refines (default: the benchmark figure's)."""
    quick_train_size: int = 32768
    """Training vectors per model of the quick compressed container (when --compressed is missing)."""
    vq_time_sample: int = 32768
    """Vectors encoded when timing tree against full search."""
    charts_only: bool = False
    """Redraw the charts from OUTPUT/results.json without measuring anything."""
    speed_resolutions: list[str] = field(default_factory=lambda: ["320,240", "640,480"])
    """Frame sizes W,H at which the numba engine is timed against its frozen old version."""
    old_kernel: bool = True
    """Pair the numba engine with its frozen pre-[speed] version (render section and profile)."""
    scaling_models: list[str] = field(default_factory=lambda: ["head", "upper_body"])
    """Models the scaling section bakes and compresses (default: the benchmark's two largest)."""
    scaling_workers: list[int] = field(default_factory=lambda: [1, 2])
    """Dask LocalCluster sizes the scaling section pairs with the in-process path."""
    scaling_train_size: int = 65536
    """Training vectors per model in the scaling section's compress runs."""
    avif_qualities: list[int] = field(default_factory=lambda: [10, 50, 90])
    """AVIF qualities of the image-codec baseline (speed 8), where this Pillow writes AVIF; empty for none."""
    chunk_sizes: list[int] = field(default_factory=lambda: [64, 0])
    """st blocks per chunk measured by the container section (64: the compress default, 4 s
    block rows of a 16 x 16 st block slab; 0: every slab one chunk)."""


def _say(msg: str) -> None:
    import os

    if not os.environ.get("LFTOOLS_QUIET"):
        print(f"bench: {msg}", file=sys.stderr, flush=True)


def _scales(items):
    from lftools.errors import ConfigError

    out = []
    for it in items:
        try:
            a, b = (float(x) for x in str(it).split(","))
        except ValueError:
            raise ConfigError(f"--scales {it}: want UV,ST factors such as 0.5,0.5") from None
        out.append((a, b))
    return out


def _resolutions(items):
    from lftools.errors import ConfigError

    out = []
    for it in items:
        try:
            w, h = (int(x) for x in str(it).split(","))
        except ValueError:
            raise ConfigError(f"--speed-resolutions {it}: want W,H in pixels such as 320,240") from None
        if w < 1 or h < 1:
            raise ConfigError(f"--speed-resolutions {it}: want positive W,H")
        out.append((w, h))
    return out


def _sweep_spec(items, fields):
    from lftools.codec.blocks import BLOCK_PRESETS
    from lftools.errors import ConfigError

    out = []
    for it in items:
        name, _, blocks = str(it).partition(":")
        if name not in fields.models:
            raise ConfigError(f"--rd-sweep {it}: no model named {name!r} in the fields")
        bl = [b for b in (blocks or "80").split(",") if b]
        bad = [b for b in bl if b not in BLOCK_PRESETS]
        if bad:
            raise ConfigError(f"--rd-sweep {it}: unknown block preset {bad[0]!r} (known: {', '.join(BLOCK_PRESETS)})")
        out.append((name, bl))
    return out


class _Context:
    """What the sections share: scene, meshes, fields, ground-truth frames."""

    def __init__(self, cfg: Config):
        from lftools.fields.container import read_fields
        from lftools.scene.meshes import load_mesh
        from lftools.scene.model import read_scene

        self.cfg = cfg
        self.scene = read_scene(cfg.scene)
        self.meshes = {n: load_mesh(m) for n, m in self.scene.models.items()}
        t = time.perf_counter()
        self.fields = read_fields(cfg.fields)
        self.fields_load_s = time.perf_counter() - t
        self._truth = None
        self.stash = {}

    def truths(self):
        """Ground truth of cfg.frames, timed with cfg.repeat (shared by rd and render)."""
        if self._truth is None:
            from lftools.experiments.bench import truth_frames

            self._truth = truth_frames(self.scene, self.meshes, self.cfg.frames, repeat=self.cfg.repeat)
        return self._truth


# ---------------------------------------------------------------------------------------
# Sections


def section_rd(ctx: _Context) -> dict:
    import numpy as np

    from lftools.experiments import bench as B
    from lftools.render.reference import RenderOptions, make_renderer

    cfg = ctx.cfg
    truths, _ = ctx.truths()
    scene, fields = ctx.scene, ctx.fields
    out = {"frames": list(cfg.frames), "train_size": cfg.train_size, "models": {},
           "rendered_psnr": "PSNR (8-bit sRGB) pooled over the pixels of the model's instances in the ground truth; "
                            "only that model's fields replaced by the decoded ones; numba engine, quadrilinear",
           "bits": "bits_per_ray_fixed: the paper's fixed-length accounting; bits_per_ray_coded: bytes stored"}
    base = make_renderer(fields, scene.object_models, scene.ambient, RenderOptions(**B.PAPER_MODES), engine="numba")
    spec = _sweep_spec(cfg.rd_sweep, fields)
    first = spec[0][0] if spec else None
    for name, blocks in spec:
        mf = fields.models[name]
        res = {"rays": int(mf.rays), "raw_bits_per_ray": B.raw_bits_per_ray(mf), "blocks": blocks, "points": [],
               "vq_time": []}

        def rendered(dec):
            if B.swap_model(base, dec):
                try:
                    ev = B.render_eval(None, scene, cfg.frames, truths, models=[name], repeat=1, renderer=base)
                finally:
                    B.swap_model(base, mf)
            else:
                ev = B.render_eval(B.substitute(fields, {name: dec}), scene, cfg.frames, truths, models=[name], repeat=1)
            return {"rendered_psnr_db": ev["model_psnr_db"].get(name), "frame_psnr_db": ev["psnr_db"]}

        ref = rendered(mf)
        res["raw_rendered_psnr_db"], res["raw_frame_psnr_db"] = ref["rendered_psnr_db"], ref["frame_psnr_db"]
        for block in blocks:
            X = B.model_vectors(mf, block)
            for K in cfg.rd_codewords:
                _say(f"rd {name} block {block} K {K}")
                row, dec, cm = B.vq_point(mf, block=block, codewords=K, train_size=cfg.train_size)
                row.update(rendered(dec))
                res["points"].append(row)
                full = row["coded_vectors"] * K <= cfg.rd_full_max
                t = B.vq_encode_throughput(cm.quantizer, X, searches=("tree", "full") if full else ("tree",),
                                           sample=cfg.vq_time_sample, repeat=cfg.repeat)
                train_all = [row["train_s"]]
                if name == first:  # the paper's main configuration: training timed cfg.repeat times
                    train_all += B.vq_train_seconds(mf, block=block, codewords=K, train_size=cfg.train_size,
                                                    repeat=cfg.repeat - 1, X=X) if cfg.repeat > 1 else []
                res["vq_time"].append({"block": block, "dim": row["dim"], "codewords": row["codewords"], "codewords_requested": K,
                                       "train_s": float(np.median(train_all)), "train_all_s": train_all,
                                       "train_vectors": min(cfg.train_size, row["coded_vectors"]), **t})
                prev = ctx.stash.get("coder_stream")
                if name == first and (prev is None or row["codewords"] > prev[1]):
                    ctx.stash["coder_stream"] = (B.index_stream(cm), row["codewords"], f"{name} block {block} K {K}")
                if full:
                    row2, dec2, _ = B.vq_point(mf, block=block, codewords=K, search="full", fitted=cm.quantizer,
                                               train_size=cfg.train_size)
                    row2["train_s"] = row["train_s"]
                    row2.update(rendered(dec2))
                    res["points"].append(row2)
                del dec, cm
        if Path(cfg.compressed).is_file():
            got = B.container_point(cfg.compressed, name, mf)
            if got is not None:
                row, dec = got
                row.update(rendered(dec))
                res["points"].append(row)
        _say(f"rd {name} baselines")
        for row in B.zstd_points(mf, cfg.zstd_levels):
            row.update(rendered_psnr_db=res["raw_rendered_psnr_db"], frame_psnr_db=res["raw_frame_psnr_db"])
            res["points"].append(row)
        for row, dec in B.zstd_lossy_points(mf, cfg.zstd_drop_bits):
            row.update(rendered(dec))
            res["points"].append(row)
        res["avif"] = "Pillow writes AVIF" if B.image_codec_available("avif") else "this Pillow cannot write AVIF: no AVIF points"
        for codec, qualities, effort in (("webp", cfg.webp_qualities, 4), ("avif", cfg.avif_qualities, 8)):
            if not qualities or not B.image_codec_available(codec):
                continue
            for row, dec in B.image_points(mf, qualities, codec=codec, effort=effort):
                row.update(rendered(dec))
                res["points"].append(row)
        tree = [p for p in res["points"] if p["codec"] == "vq" and p["search"] == "tree"]  # sweep and compress stage
        zs = [p for p in res["points"] if p["codec"] in ("zstd", "zstd-lsb")]
        res["tree_vs_zstd"] = B.compare_at_equal_psnr(tree, zs)
        res["tree_vs_zstd_field"] = B.compare_at_equal_psnr(tree, [p for p in zs if p["codec"] == "zstd-lsb"], y="psnr_field")
        for codec in ("webp", "avif"):
            pts = [p for p in res["points"] if p["codec"] == codec]
            if pts:
                res[f"tree_vs_{codec}"] = B.compare_at_equal_psnr(tree, pts)
                res[f"tree_vs_{codec}_field"] = B.compare_at_equal_psnr(tree, pts, y="psnr_field")
        out["models"][name] = res
    del base
    return out


def _quick_compressed(ctx: _Context):
    """The compressed container to render from: --compressed, or a quick one built once."""
    cfg = ctx.cfg
    if Path(cfg.compressed).is_file():
        return Path(cfg.compressed), "given"
    quick = Path(cfg.work) / "compressed_quick.h5"
    if quick.is_file() and quick.stat().st_mtime >= Path(cfg.fields).stat().st_mtime:
        return quick, f"quick (reused; train_size {cfg.quick_train_size})"
    from lftools.codec.compress import compress_models, resolve_codecs, scene_codec_settings
    from lftools.codec.container import write_compressed

    _say(f"{cfg.compressed} is missing: building {quick} (train_size {cfg.quick_train_size}, once)")
    settings, _, _ = scene_codec_settings(ctx.fields, cfg.scene)
    codecs = resolve_codecs(ctx.fields, settings, train_size=cfg.quick_train_size)
    write_compressed(quick, compress_models(ctx.fields, codecs))
    return quick, f"quick (built now; train_size {cfg.quick_train_size})"


def section_render(ctx: _Context) -> dict:
    import gc

    import numpy as np

    from lftools.experiments import bench as B
    from lftools.scene.builtin import SKELETON
    from lftools.codec.container import decode_compressed
    from lftools.fields.container import read_fields
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.render.truth import TruthRenderer

    cfg = ctx.cfg
    scene = ctx.scene
    truths, _ = ctx.truths()
    # The default configuration (fields as baked, quadrilinear, numba) is rendered alongside
    # every other measurement (lftools.experiments.bench.paired_ms): each point's time is also a ratio to
    # it, which a change of the machine's load does not move.
    ref = make_renderer(ctx.fields, scene.object_models, scene.ambient, RenderOptions(**B.PAPER_MODES), engine="numba")
    gt = TruthRenderer(scene, ctx.meshes)
    _say("render: light field against ground truth")
    pair = B.paired_ms({"lf": ref, "gt": gt}, scene, cfg.frames, repeat=cfg.repeat)
    big = B.scaled_scene(scene, uv_scale=2, st_scale=2)
    out = {"frames": list(cfg.frames), "reference": "fields as baked, quadrilinear, numba engine",
           "lf_vs_gt": B.strip_last(pair), "gt_over_lf": pair["ratio"]["gt"], "variants": [],
           "not_measured": [{"uv_scale": 2.0, "st_scale": 2.0, "rays": B.scene_rays(big),
                             "why": f"{B.scene_rays(big) / 1e9:.2f} G rays: {5 * B.scene_rays(big) / 1e9:.1f} GB of fields plus "
                                    f"{7 * B.scene_rays(big) / 1e9:.1f} GB of numba renderer arrays, more than this shared "
                                    "machine can spare; uv x2 and st x2 are measured one at a time instead"}]}
    ref_ms = list(pair["lf"]["ms_frames"])
    for uvs, sts in _scales(cfg.scales):
        label = f"uv x{uvs:g}, st x{sts:g}"
        if (uvs, sts) == (1.0, 1.0):
            fields, bake = ctx.fields, {"reused": str(cfg.fields), "rays": sum(m.rays for m in ctx.fields.models.values())}
        else:
            sc = B.scaled_scene(scene, uv_scale=uvs, st_scale=sts)
            _say(f"render: bake {label} ({B.scene_rays(sc) / 1e6:.0f} M rays)")
            fields, bake = B.bake_scene(sc, ctx.meshes)
        var = {"uv_scale": uvs, "st_scale": sts, "label": label, "source": "fields", "bake": bake,
               "bytes": int(sum(m.raw_bytes for m in fields.models.values())), "runs": []}
        for interp in cfg.interps:
            _say(f"render: {label} {interp}")
            var["runs"].append(B.render_eval(fields, scene, cfg.frames, truths, interp=interp, repeat=cfg.repeat, reference=ref))
        if (uvs, sts) == (1.0, 1.0):
            for interp in cfg.numpy_interps:
                _say(f"render: numpy engine {interp}")
                var["runs"].append(B.render_eval(fields, scene, cfg.frames, truths, interp=interp, engine="numpy",
                                                 repeat=cfg.repeat, reference=ref))
            # The [edges] modes (the numpy reference renders them; quadrilinear): the baked
            # signed distance where the fields carry boundary data, the pinhole ray-march.
            _say("render: numpy engine, coverage auto + pinhole march")
            var["runs"].append(B.render_eval(fields, scene, cfg.frames, truths, engine="numpy", options=RenderOptions(),
                                             repeat=cfg.repeat, reference=ref))
            # ... and in the numba engine: the renderer's default options (issue 13's targets)
            _say("render: numba engine, coverage auto + pinhole march")
            var["runs"].append(B.render_eval(fields, scene, cfg.frames, truths, options=RenderOptions(), repeat=cfg.repeat,
                                             reference=ref))
        for run in var["runs"]:
            ref_ms += run.get("ref_ms_frames", [])
        out["variants"].append(var)
        del fields
        gc.collect()
    # from the compressed container: load (read + decode) and render, timed alongside the fields
    path, how = _quick_compressed(ctx)
    _say(f"render: from {path}")
    load_s, load_all, dec = B.median_seconds(lambda: decode_compressed(path), repeat=cfg.repeat)
    read_s, read_all, _ = B.median_seconds(lambda: read_fields(cfg.fields), repeat=cfg.repeat)
    var = {"uv_scale": 1.0, "st_scale": 1.0, "label": "compressed", "source": "compressed", "path": str(path), "how": how,
           "load_s": load_s, "load_all_s": load_all, "fields_load_s": read_s, "fields_load_all_s": read_all,
           "bytes": Path(path).stat().st_size, "runs": []}
    for interp in cfg.interps:
        var["runs"].append(B.render_eval(dec, scene, cfg.frames, truths, interp=interp, repeat=cfg.repeat, reference=ref))
    for run in var["runs"]:
        ref_ms += run.get("ref_ms_frames", [])
    out["variants"].append(var)
    out["ref_ms"] = float(np.median(ref_ms))
    out["ref_ms_all"] = ref_ms
    old = None
    if cfg.old_kernel:
        # The engine before issue 13, frozen, timed in the same loops as the current one.
        _say("render: the numba engine against its frozen old version")
        old = B.old_engine()(ctx.fields, scene.object_models, scene.ambient, RenderOptions(**B.PAPER_MODES))
        out["old_vs_new"] = B.old_vs_new(ref, old, scene, cfg.frames, resolutions=_resolutions(cfg.speed_resolutions),
                                         repeat=max(cfg.repeat, 5))
    figure = {p.model for p in SKELETON.values()} & set(scene.models)
    groups = {"figure": figure, "room": set(scene.models) - figure} if figure else None
    _say("render: where a frame's time goes")
    out["profile"] = {"frame": cfg.frames[0], "interp": "quadrilinear", "baseline": None,
                      **B.profile_render(ref, scene.frames[cfg.frames[0]], repeat=max(cfg.repeat, 5), groups=groups,
                                         baseline=old)}
    if old is not None:
        out["profile"]["baseline_engine"] = "lftools/experiments/numba_engine_v0.py (the numba engine before issue 13)"
    return out


def section_container(ctx: _Context) -> dict:
    """Random access to the compressed container (docs/design.md §6.7): per chunk size
    (--chunk-sizes, the container re-coded by lftools.experiments.bench.rechunk), the file's
    bytes, its load seconds (open_chunked against read_fields and a whole decode), the
    resident memory of a fresh process rendering the frames (fields against chunked), and the
    numba frame times from the fields and from the chunked container, paired. `warm_start`:
    from opening the fields container to the first frame's pixels in fresh processes, the
    load before the packed read ("old") and today's ("new") alternating
    (lftools.experiments.bench.warm_start: load, build, first and warm frame seconds and CPU
    seconds, resident MB, paired ratios)."""
    from lftools.codec.access import open_chunked
    from lftools.codec.container import decode_compressed, fit_chunk, read_compressed, write_compressed
    from lftools.experiments import bench as B
    from lftools.fields.container import read_fields

    cfg = ctx.cfg
    path, how = _quick_compressed(ctx)
    cf = read_compressed(path)
    out = {"source": str(path), "how": how, "frames": list(cfg.frames), "points": []}
    out["fields_load_s"], out["fields_load_all_s"], _ = B.median_seconds(lambda: read_fields(cfg.fields), repeat=cfg.repeat)
    out["fields_memory"] = B.memory_point(cfg.fields, cfg.scene, cfg.frames)
    _say("container: warm start from the fields container, before and after the packed read")
    out["warm_start"] = B.warm_start(cfg.fields, cfg.scene, cfg.frames[0] if cfg.frames else 0, repeat=cfg.repeat)
    for cb in cfg.chunk_sizes:
        _say(f"container: chunks of {cb} s blocks")
        p = Path(cfg.work) / f"compressed_chunks{cb}.h5"
        if all(cs.chunk_blocks == fit_chunk(cb, cs.grid) for cm in cf.models.values() if not cm.raw for cs in cm.slabs.values()):
            p = Path(path)  # the container is chunked so already
        else:
            write_compressed(p, B.rechunk(cf, cb))
        row = {"chunk_blocks": cb, "path": str(p), "bytes": p.stat().st_size}
        row["load_s"], row["load_all_s"], chunked = B.median_seconds(lambda: open_chunked(p), repeat=cfg.repeat)
        row["decode_s"], row["decode_all_s"], _ = B.median_seconds(lambda: decode_compressed(p), repeat=1)
        row["memory"] = B.memory_point(p, cfg.scene, cfg.frames)
        row.update(B.access_timing(ctx.fields, chunked, ctx.scene, cfg.frames, repeat=cfg.repeat))
        out["points"].append(row)
    return out


def section_complexity(ctx: _Context) -> dict:
    import numpy as np

    from lftools.experiments import bench as B
    from lftools.scene.builtin import SKELETON
    from lftools.eval.metrics import psnr_srgb8
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.render.truth import TruthRenderer

    cfg = ctx.cfg
    scene = ctx.scene
    figure = sorted(set(cfg.complexity_models or {p.model for p in SKELETON.values()}) & set(scene.models))
    if not figure:
        from lftools.errors import ConfigError

        raise ConfigError("complexity: none of the models to refine is in the scene (--complexity-models)")
    frames = list(cfg.complexity_frames)
    lf = make_renderer(ctx.fields, scene.object_models, scene.ambient, RenderOptions(**B.PAPER_MODES), engine="numba")
    out = {"frames": frames, "figure_models": figure, "fields": "base fields reused at every level (midpoint "
           "subdivision leaves the surface where it was; the decimated level moves it, so its PSNR is not comparable)",
           "levels": []}
    for level in cfg.complexity_levels:
        _say(f"complexity level {level}")
        meshes = dict(ctx.meshes)
        t = time.perf_counter()
        for n in figure:
            m = ctx.meshes[n]
            meshes[n] = B.decimate(m, len(m.triangles) // 4) if level < 0 else B.subdivide_midpoint(m, level)
        prep_s = time.perf_counter() - t
        pair = B.paired_ms({"lf": lf, "gt": TruthRenderer(scene, meshes)}, scene, frames, repeat=cfg.repeat)
        psnr = [float(psnr_srgb8(pair["gt"]["last"][i].rgb, pair["lf"]["last"][i].rgb)) for i in frames]
        head = "head" if "head" in figure else figure[0]
        bt = B.bake_throughput(scene.models[head], meshes[head], repeat=1, engines=("numba",))
        out["levels"].append({"level": level, "triangles": B.frame_triangles(scene, meshes),
                              "figure_triangles": B.frame_triangles(scene, meshes, figure), "mesh_prep_s": prep_s,
                              "gt_ms": pair["gt"]["ms"], "gt_ms_frames": pair["gt"]["ms_frames"],
                              "lf_ms": pair["lf"]["ms"], "lf_ms_frames": pair["lf"]["ms_frames"],
                              "gt_over_lf": pair["ratio"]["gt"], "lf_psnr_db": float(np.mean(psnr)),
                              "bake_slab": {"model": head, **{k: bt[k] for k in ("slab", "rays", "triangles")},
                                            "seconds": bt["bake_numba"]["seconds"], "cast_s": bt["cast_rays"]["seconds"]}})
    lv = out["levels"]
    out["crossing_triangles"] = B.crossing([l["triangles"] for l in lv], [l["lf_ms"] for l in lv], [l["gt_ms"] for l in lv])
    return out


def section_throughput(ctx: _Context) -> dict:
    from lftools.experiments import bench as B

    cfg = ctx.cfg
    scene = ctx.scene
    name = "head" if "head" in scene.models else next(iter(scene.models))
    _say("throughput: bake")
    out = {"bake": B.bake_throughput(scene.models[name], ctx.meshes[name], slab="+z" if "+z" in scene.models[name].bake.slabs else None,
                                     repeat=cfg.repeat)}
    if "coder_stream" not in ctx.stash:
        _say("throughput: an index stream for the coders (small VQ)")
        mf = ctx.fields.models[name]
        _, _, cm = B.vq_point(mf, block="80", codewords=1024, train_size=min(cfg.train_size, 32768))
        ctx.stash["coder_stream"] = (B.index_stream(cm), cm.codewords, f"{name} block 80 K 1024")
    sym, k, what = ctx.stash["coder_stream"]
    _say("throughput: entropy coders")
    out["coders"] = {"stream": what, **B.coder_throughput(sym, k, repeat=cfg.repeat)}
    return out


def section_scaling(ctx: _Context) -> dict:
    """Bake and compress throughput in process and on LocalClusters (lftools.experiments.scaling)."""
    from lftools.codec.compress import only_models, resolve_codecs
    from lftools.errors import ConfigError
    from lftools.experiments import scaling as S
    from lftools.fields.container import read_fields

    cfg = ctx.cfg
    unknown = [n for n in cfg.scaling_models if n not in ctx.scene.models]
    if unknown:
        raise ConfigError(f"--scaling-models: no model named {unknown[0]!r} in {cfg.scene.name}")
    models = [ctx.scene.models[n] for n in cfg.scaling_models]
    work = Path(cfg.work)
    work.mkdir(parents=True, exist_ok=True)
    layout = only_models(read_fields(cfg.fields, arrays=False), cfg.scaling_models, cfg.fields.name)
    codecs = resolve_codecs(layout, {n: m.codec for n, m in ctx.scene.models.items()}, train_size=cfg.scaling_train_size)
    with S.clusters(cfg.scaling_workers) as (clients, start_s):
        _say(f"scaling: bake {', '.join(cfg.scaling_models)}")
        bake = S.bake_scaling(ctx.scene, models, {m.name: ctx.meshes[m.name] for m in models}, work, clients,
                              repeat=cfg.repeat)
        _say(f"scaling: compress {', '.join(cfg.scaling_models)}")
        comp = S.compress_scaling(Path(cfg.fields), layout, codecs, work, clients, repeat=cfg.repeat)
    for p in work.glob("scaling_*.h5"):
        p.unlink()
    return {"models": list(cfg.scaling_models), "cluster_start_s": {str(k): v for k, v in start_s.items()},
            "bake": bake, "compress": comp, "n_machines": S.n_machines_note(bake, comp)}


# ---------------------------------------------------------------------------------------
# Charts


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


BLOCK_COLORS = {"80": "tab:blue", "20": "tab:orange", "16": "tab:green"}
INTERP_COLORS = {"nearest": "tab:gray", "bilinear-uv": "tab:orange", "quadrilinear": "tab:blue", "depth-corrected": "tab:red"}


def chart_rd(rd: dict, path: Path, *, y: str, ylabel: str, title: str, models=None) -> None:
    """Rate against distortion, one panel per model of the rd section (or of `models`)."""
    plt = _plt()
    models = [(n, r) for n, r in rd["models"].items() if models is None or n in models]
    fig, axes = plt.subplots(1, len(models), figsize=(6.4 * len(models), 5.0), squeeze=False)
    for ax, (name, res) in zip(axes[0], models):
        _draw_rd(ax, name, res, y, ylabel)
    fig.suptitle(title, fontsize=10, y=1.02)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


EDGES_MARKER = "P"
"""render_time.png: the marker of runs in the [edges] modes (coverage auto, pinhole march)."""
IMAGE_STYLE = {"zstd-lsb": ("drop_bits", "tab:purple", "s", "zstd-9, low bits of colour/diffuse dropped"),
               "webp": ("quality", "tab:brown", "D", "WebP per st view + zstd ratio/depth"),
               "avif": ("quality", "tab:olive", "v", "AVIF (speed 8) per st view + zstd ratio/depth")}


def _draw_rd(ax, name: str, res: dict, y: str, ylabel: str) -> None:
    pts = res["points"]
    for block in res["blocks"]:
        for search, ls, mk in (("tree", "-", "o"), ("full", ":", "x")):
            ps = sorted((p for p in pts if p["codec"] == "vq" and p.get("source") == "sweep" and p["block"] == block
                         and p["search"] == search and p.get(y) is not None), key=lambda p: p["codewords"])
            if not ps:
                continue
            c = BLOCK_COLORS.get(block, None)
            ax.plot([p["bits_per_ray_coded"] for p in ps], [p[y] for p in ps], ls, marker=mk, color=c,
                    label=f"VQ {block}-dim, {search} search, entropy-coded")
            if search == "tree":
                ax.plot([p["bits_per_ray_fixed"] for p in ps], [p[y] for p in ps], "--", marker=".", color=c, alpha=0.6,
                        label=f"VQ {block}-dim, tree, fixed-length (paper)")
                for p in ps:
                    ax.annotate(f"{p['codewords']}", (p["bits_per_ray_coded"], p[y]), textcoords="offset points",
                                xytext=(3, -9), fontsize=6, color=c)
    for p in pts:
        if p["codec"] == "vq" and p.get("source") == "compress stage" and p.get(y) is not None:
            ax.plot([p["bits_per_ray_coded"]], [p[y]], "*", ms=12, color=BLOCK_COLORS.get(p["block"], "k"), mec="k",
                    label=f"{Path(p['container']).name} (compress stage: {p['block']}, K={p['codewords']}, "
                          f"{p['train_size'] // 1024}k training vectors)")
            ax.plot([p["bits_per_ray_fixed"]], [p[y]], "*", ms=9, color=BLOCK_COLORS.get(p["block"], "k"), alpha=0.5)
    for codec, (key, color, mk, lab) in IMAGE_STYLE.items():
        ps = sorted((p for p in pts if p["codec"] == codec and p.get(y) is not None), key=lambda p: p["bits_per_ray_coded"])
        if ps:
            ax.plot([p["bits_per_ray_coded"] for p in ps], [p[y] for p in ps], "-", marker=mk, color=color, label=lab)
            for p in ps:
                ax.annotate(f"{key[0]}{p[key]}", (p["bits_per_ray_coded"], p[y]), textcoords="offset points",
                            xytext=(3, 3), fontsize=6, color=color)
    zs = [p for p in pts if p["codec"] == "zstd"]
    if y == "psnr_field":
        for p in zs:
            ax.axvline(p["bits_per_ray_coded"], color="tab:purple", ls=":", lw=0.8)
            ax.annotate(f"zstd-{p['level']} lossless", (p["bits_per_ray_coded"], 0.98), xycoords=("data", "axes fraction"),
                        rotation=90, va="top", ha="right", fontsize=6, color="tab:purple")
    else:
        ax.plot([p["bits_per_ray_coded"] for p in zs], [p[y] for p in zs], "s", mfc="none", color="tab:purple",
                label="zstd lossless (levels " + ",".join(str(p["level"]) for p in zs) + ")")
        if res.get("raw_rendered_psnr_db") is not None:
            ax.axhline(res["raw_rendered_psnr_db"], color="k", lw=0.8, ls="--", label="raw fields (8-bit, uncompressed)")
            ax.axhline(res["raw_rendered_psnr_db"] - 0.5, color="tab:red", lw=0.8, ls=":", label="raw fields - 0.5 dB")
    ax.axvline(res["raw_bits_per_ray"], color="k", lw=0.8)
    ax.annotate("raw", (res["raw_bits_per_ray"], 0.02), xycoords=("data", "axes fraction"), fontsize=7)
    ax.axvline(res["raw_bits_per_ray"] / 100, color="tab:red", lw=0.8, ls=":")
    ax.annotate("100:1", (res["raw_bits_per_ray"] / 100, 0.02), xycoords=("data", "axes fraction"), fontsize=7, color="tab:red")
    ax.set_xscale("log")
    ax.set_xlabel("bits per ray (log)")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{name}: {res['rays'] / 1e6:.1f} M rays")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)


def chart_render(rs: dict, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.5, 5.5))
    ref = rs["ref_ms"]  # every time is its ratio to the default configuration timed alongside, times this
    markers = {}
    shapes = "v^osD*Ph"
    for var in rs["variants"]:
        comp = var["source"] == "compressed"
        key = "compressed" if comp else var["label"]
        mk = markers.setdefault(key, shapes[len(markers) % len(shapes)])
        for run in var["runs"]:
            c = INTERP_COLORS.get(run["interp"], None)
            numpy_ = run["engine"] == "numpy"
            edges = run.get("coverage", "classic") != "classic"
            ax.plot(run["ratio_to_ref"] * ref, run["psnr_db"], marker=EDGES_MARKER if edges else "x" if numpy_ else mk, ls="none",
                    ms=7 if not numpy_ else 8, mfc="none" if comp or (edges and numpy_) else c, color=c)
    for key, mk in markers.items():
        ax.plot([], [], marker=mk, ls="none", color="k", mfc="none" if key == "compressed" else "k",
                label=key if key != "compressed" else "from the compressed container (uv x1, st x1)")
    ax.plot([], [], marker="x", ls="none", color="k", label="numpy engine (uv x1, st x1)")
    ax.plot([], [], marker=EDGES_MARKER, ls="none", color="k",
            label="coverage auto (baked signed distance) + pinhole march, numba (uv x1, st x1)")
    ax.plot([], [], marker=EDGES_MARKER, ls="none", color="k", mfc="none",
            label="coverage auto + pinhole march, numpy engine (uv x1, st x1)")
    for interp, c in INTERP_COLORS.items():
        ax.plot([], [], "-", color=c, label=interp)
    ax.axvline(33.3, color="k", ls=":", lw=0.8)
    ax.annotate("33 ms (30 fps)", (33.3, 0.02), xycoords=("data", "axes fraction"), fontsize=7)
    ax.axvline(16.7, color="k", ls=":", lw=0.8)
    ax.annotate("16.7 ms (60 fps)", (16.7, 0.02), xycoords=("data", "axes fraction"), fontsize=7)
    speed = rs.get("old_vs_new", {}).get("320x240")
    base = next((r for v in rs["variants"] if v["source"] == "fields" and v["uv_scale"] == 1 and v["st_scale"] == 1
                 for r in v["runs"] if r["interp"] == "quadrilinear" and r["engine"] == "numba"), None)
    if speed and base and speed.get("new_over_old"):
        # the old kernel draws the same pixels: the default's PSNR, at its paired time
        ax.plot(base["ratio_to_ref"] * ref / speed["new_over_old"], base["psnr_db"], marker="D", ms=8, ls="none", mfc="none",
                color="k", label="numba engine before issue 13 (frozen; same pixels)")
    ax.axvline(rs["gt_over_lf"] * ref, color="tab:green", ls="--", lw=0.8)
    ax.annotate("ground truth (open3d ray casting)", (rs["gt_over_lf"] * ref, 0.98), xycoords=("data", "axes fraction"), fontsize=7,
                va="top",
                rotation=90, color="tab:green")
    ax.set_xscale("log")
    ax.set_xlabel(f"ms per 320x240 frame, log (paired ratio to the default config x its median, {ref:.0f} ms)")
    ax.set_ylabel("rendered PSNR vs ground truth, dB (whole frame)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right", ncol=2)
    ax.set_title("Render time against rendered PSNR (numba engine unless marked)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def chart_complexity(cx: dict, path: Path) -> None:
    plt = _plt()
    lv = cx["levels"]
    x = [l["triangles"] for l in lv]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.6), gridspec_kw={"width_ratios": [3, 2]})
    ax.plot(x, [l["lf_ms"] for l in lv], "o-", color="tab:blue", label="light field renderer (numba, same fields)")
    ax.plot(x, [l["gt_ms"] for l in lv], "s-", color="tab:green", label="ground truth (open3d BVH per frame)")
    for l in lv:
        ax.annotate("decimated" if l["level"] < 0 else f"x{4 ** l['level']}", (l["triangles"], l["gt_ms"]),
                    textcoords="offset points", xytext=(3, 4), fontsize=7)
    if cx.get("crossing_triangles"):
        ax.axvline(cx["crossing_triangles"], color="k", ls=":", lw=0.8)
        ax.annotate(f"cross at {cx['crossing_triangles'] / 1e3:.0f}k", (cx["crossing_triangles"], 0.9),
                    xycoords=("data", "axes fraction"), fontsize=7)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("triangles in the frame (figure decimated / subdivided; room fixed), log")
    ax.set_ylabel("ms per 320x240 frame (median), log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    cross = cx.get("crossing_triangles")
    ax.set_title("Per-frame cost against scene complexity" + ("" if cross else
                 ": the curves do not cross in this range (light field faster throughout)"), fontsize=9)
    b = [l["bake_slab"] for l in lv]
    ax2.plot(x, [v["seconds"] for v in b], "o-", color="tab:blue", label="bake one slab (numba)")
    ax2.plot(x, [v["cast_s"] for v in b], "s--", color="tab:gray", label="bare cast_rays, same rays")
    ax2.set_xscale("log")
    ax2.set_xlabel("triangles in the frame, log")
    ax2.set_ylabel("seconds")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=7)
    ax2.set_title(f"One-time cost: bake of {b[0]['model']} {b[0]['slab']} ({b[0]['rays'] / 1e6:.1f} M rays)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def chart_throughput(tp: dict, path: Path) -> None:
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    b = tp["bake"]
    names = ["cast_rays (bare)"] + [k.replace("bake_", "bake, ") for k in b if k.startswith("bake_")]
    vals = [b["cast_rays"]["rays_per_s"] / 1e6] + [b[k]["rays_per_s"] / 1e6 for k in b if k.startswith("bake_")]
    a1.bar(names, vals, color=["tab:gray", "tab:blue", "tab:orange"][:len(vals)])
    for i, v in enumerate(vals):
        a1.annotate(f"{v:.1f}", (i, v), ha="center", va="bottom", fontsize=8)
    a1.set_ylabel("M rays per second (median)")
    a1.set_title(f"Bake: {b['model']} slab {b['slab']}, {b['rays'] / 1e6:.1f} M rays, same rays", fontsize=9)
    c = tp["coders"]
    labels, vals = [], []
    for name in ("ans", "range"):
        if name in c:
            labels += [f"{name} encode", f"{name} decode"]
            vals += [c[name]["encode_symbols_per_s"] / 1e6, c[name]["decode_symbols_per_s"] / 1e6]
    a2.bar(labels, vals, color=["tab:blue", "tab:cyan", "tab:orange", "tab:olive"][:len(vals)])
    for i, v in enumerate(vals):
        a2.annotate(f"{v:.1f}", (i, v), ha="center", va="bottom", fontsize=8)
    a2.set_ylabel("M symbols per second (median)")
    a2.set_title(f"Entropy coders: {c['symbols'] / 1e6:.2f} M indices, K={c['alphabet']} ({c['stream']})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def chart_vq_time(rd: dict, path: Path) -> None:
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 4.2))
    for name, res in rd["models"].items():
        for block in res["blocks"]:
            ts = sorted((t for t in res["vq_time"] if t["block"] == block), key=lambda t: t.get("codewords_requested", t["codewords"]))
            if not ts:
                continue
            c = BLOCK_COLORS.get(block)
            ls = "-" if name == next(iter(rd["models"])) else "--"
            a1.plot([t.get("codewords_requested", t["codewords"]) for t in ts], [t["train_s"] for t in ts], ls, marker="o", color=c,
                    label=f"{name} {block}-dim ({ts[0]['train_vectors'] // 1000}k training vectors)")
            for search, mk in (("tree", "o"), ("full", "x")):
                pts = [t for t in ts if search in t]
                if pts:
                    a2.plot([t.get("codewords_requested", t["codewords"]) for t in pts], [1e6 / t[search]["vectors_per_s"] for t in pts], ls, marker=mk,
                            color=c, label=f"{name} {block}-dim, {search}")
    for a in (a1, a2):
        a.set_xscale("log", base=2)
        a.set_yscale("log")
        a.set_xlabel("requested codebook size K (log2)")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=6)
    a1.set_ylabel("train seconds")
    a1.set_title("Tree VQ training time (first model: median of --repeat runs; others: one run)", fontsize=8)
    a2.set_ylabel("encode seconds per 1M vectors (median)")
    a2.set_title("Encoding: tree descent against full search (same codebook)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def charts(results: dict, out: Path) -> list[str]:
    written = []
    s = results["sections"]
    if "rd" in s:
        chart_rd(s["rd"], out / "rd_field.png", y="psnr_field", ylabel="field PSNR, dB (decoded 8-bit codes, hit rays)",
                 title="Rate against distortion of the fields (lossless zstd: dotted lines)")
        chart_rd(s["rd"], out / "rd_rendered.png", y="rendered_psnr_db",
                 ylabel="rendered PSNR vs truth, dB (model pixels)",
                 title="Rate against rendered distortion (only this model's fields decoded; numba, quadrilinear)")
        chart_vq_time(s["rd"], out / "vq_time.png")
        written += ["rd_field.png", "rd_rendered.png", "vq_time.png"]
        for name in s["rd"]["models"]:
            chart_rd(s["rd"], out / f"rd_rendered_{name}.png", y="rendered_psnr_db",
                     ylabel="rendered PSNR vs truth, dB (this model's pixels)", models=[name],
                     title=f"{name}: rate against rendered distortion over its own pixels (only its fields decoded)")
            written.append(f"rd_rendered_{name}.png")
    if "render" in s:
        chart_render(s["render"], out / "render_time.png")
        written.append("render_time.png")
    if "complexity" in s:
        chart_complexity(s["complexity"], out / "complexity.png")
        written.append("complexity.png")
    if "throughput" in s:
        chart_throughput(s["throughput"], out / "throughput.png")
        written.append("throughput.png")
    return written


# ---------------------------------------------------------------------------------------


def main(cfg: Config) -> int:
    import os

    from lftools.experiments import bench as B
    from lftools.atomic import atomic_write_text
    from lftools.errors import ConfigError

    from .common import save_config

    unknown = [s for s in cfg.sections if s not in SECTIONS]
    if unknown:
        raise ConfigError(f"unknown section {unknown[0]!r} (known: {', '.join(SECTIONS)})")
    _scales(cfg.scales)
    _resolutions(cfg.speed_resolutions)
    if cfg.charts_only:
        path = cfg.output / "results.json"
        if not path.is_file():
            raise ConfigError(f"--charts-only: {path} does not exist (run the bench first)")
        written = charts(_read_results(path), cfg.output)
        print(json.dumps({"output": str(cfg.output), "charts": written}))
        return 0
    t0 = time.perf_counter()
    cfg.output.mkdir(parents=True, exist_ok=True)
    results = {"format": RESULTS_FORMAT, "version": RESULTS_VERSION, "machine": B.machine_info(), "sections": {},
               "parallel_probe_start": B.parallel_probe()}
    ctx = _Context(cfg)
    results["fields_load_s"] = ctx.fields_load_s
    order = [s for s in SECTIONS if s in cfg.sections]
    funcs = {"rd": section_rd, "render": section_render, "complexity": section_complexity, "throughput": section_throughput,
             "container": section_container, "scaling": section_scaling}
    for name in order:
        load0, ts = os.getloadavg(), time.perf_counter()
        res = funcs[name](ctx)
        res["seconds"] = time.perf_counter() - ts
        res["loadavg_before"], res["loadavg_after"] = [round(x, 2) for x in load0], [round(x, 2) for x in os.getloadavg()]
        results["sections"][name] = res
        _say(f"{name} done in {res['seconds']:.0f} s")
    results["headline"] = B.headlines(results["sections"])
    results["machine_end"] = B.machine_info()
    results["parallel_probe_end"] = B.parallel_probe()
    results["seconds"] = time.perf_counter() - t0
    results = _finite(results)
    atomic_write_text(cfg.output / "results.json", json.dumps(results, indent=1, default=_json_default, allow_nan=False) + "\n")
    written = charts(results, cfg.output)
    save_config(cfg, cfg.output / "bench.config.json", charts=written, seconds=results["seconds"])
    print(json.dumps({"output": str(cfg.output), "seconds": round(results["seconds"]), "charts": written,
                      "cpu_count": results["machine"]["cpu_count"], "loadavg": results["machine"]["loadavg"]}))
    for k, v in results["headline"].items():
        print(f"{k}: {json.dumps(v, default=_json_default)}")
    return 0


def _read_results(path: Path) -> dict:
    """A bench results.json (formats/reports.md), refused in one line when it is not one
    this version writes."""
    from lftools.errors import ConfigError

    try:
        doc = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"{path}: not JSON ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != RESULTS_FORMAT or not isinstance(doc.get("version"), int) \
            or not 1 <= doc["version"] <= RESULTS_VERSION:
        got = (doc.get("format"), doc.get("version")) if isinstance(doc, dict) else type(doc).__name__
        raise ConfigError(f"{path}: not an {RESULTS_FORMAT} results file of version 1..{RESULTS_VERSION} (got {got})")
    return doc


def _finite(o):
    """JSON has no Infinity or NaN: such numbers become null (a lossless codec's PSNR)."""
    import numpy as np

    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(float(o)) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def _json_default(o):
    import numpy as np

    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")
