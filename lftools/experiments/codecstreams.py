"""Ablation of the compressed container's streams (issue 12, items 1 and 3).

Four containers of the benchmark: today's (coverage in the VQ, static index model); + the
lossless coverage streams; + the context-coded indices; both. Two trainings give them: the
'vq' container and the 'stream' one (``lftools compress --coverage stream``); the index
coding of each is then recoded both ways (`recode_indices`: the same indices, so the same
decoded fields). Per model: the coded bytes, the index payload against the zeroth-order
entropy H0 of the indices, and the rendered loss: PSNR over the model's own pixels of the
render from the compressed container against the render from the fields
(lftools.eval.compare, per-model PSNR), on a few frames.

``python -m lftools.experiments.codecstreams --vq out/compressed.h5 --stream out/c_both.h5``
prints the table and writes it as JSON (`--output`).
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

FRAMES = (0, 8, 16, 23)
"""Benchmark frames of the rendered loss."""


def index_parts(cm) -> dict:
    """slab → (indices of the non-empty blocks in block order, empty (grid) bool) of a `vq`
    model, decoded from its streams."""
    from lftools.codec.container import decode_streams

    return {n: (idx, empty.reshape(cm.slabs[n].grid)) for n, (idx, empty, *_) in decode_streams(cm).items()}


def recode_indices(cm, indices: str, parts: dict, hits: dict):
    """A copy of the `vq` model `cm` with its index streams coded as `indices` ('static' or
    'context'); parts from `index_parts`, hits: slab → hit mask (for coverage streams)."""
    from lftools.codec.container import code_streams

    out = replace(cm, codec=replace(cm.codec, indices=indices), slabs={n: replace(cs) for n, cs in cm.slabs.items()})
    code_streams(out, parts, hits)
    return out


def index_figures(cm, parts: dict) -> dict:
    """Index payload bits per index of `cm` and the zeroth-order entropy H0 of its indices."""
    from lftools.codec.entropy import entropy_bits, symbol_counts

    idx = np.concatenate([p[0] for p in parts.values()])
    n = max(len(idx), 1)
    return {"indices": int(len(idx)), "h0_bits": entropy_bits(symbol_counts(idx, cm.codewords)),
            "payload_bits": 8 * sum(len(cs.index) for cs in cm.slabs.values()) / n,
            "model_bits": 8 * len(cm.counts_blob) / n}


def rendered_loss(scene, reference, variants: dict, frames=FRAMES, *, engine: str = "numba") -> dict:
    """label → {model: PSNR dB over the model's own pixels} of each variant's renders (Fields)
    against the renders of `reference` (Fields), frames `frames` pooled; plus 'scene': the
    mean over the frames of the PSNR over their object pixels."""
    from lftools.eval.compare import compare_frame, pool_frames
    from lftools.render.reference import RenderOptions, make_renderer

    make = lambda f: make_renderer(f, scene.object_models, scene.ambient, RenderOptions(), engine=engine)  # noqa: E731
    ref = make(reference)
    rs = {k: make(v) for k, v in variants.items()}
    comps = {k: [] for k in rs}
    for i in frames:
        fr = scene.frames[i]
        a = ref.render(fr)
        for k, r in rs.items():
            comps[k].append(compare_frame(a, r.render(fr), fr))
    out = {}
    for k, c in comps.items():
        p = pool_frames(c)
        out[k] = {**p.model_psnr_db, "scene": p.mean_psnr_db}
    return out


def run(vq_path: Path, stream_path: Path, fields_path: Path, scene_path: Path, frames=FRAMES, progress=print) -> dict:
    """The ablation (module docstring) as {variant: {model: {...}}} plus the rendered loss."""
    from lftools.codec.container import decode_fields, read_compressed
    from lftools.fields.container import read_fields
    from lftools.scene.model import read_scene

    fields = read_fields(fields_path)
    trained = {"vq": read_compressed(vq_path), "stream": read_compressed(stream_path)}
    names = {"vq": ("today", "+context indices"), "stream": ("+lossless coverage", "both")}
    out = {"variants": {}, "frames": list(frames)}
    for key, cf in trained.items():
        static, context = {}, {}
        for n, cm in cf.models.items():
            if cm.raw:
                continue
            t0 = time.perf_counter()
            parts = index_parts(cm)
            hits = {s: sf.hit for s, sf in fields.models[n].slabs.items()}
            for label, target in ((names[key][0], static), (names[key][1], context)):
                indices = "static" if target is static else "context"
                c = cm if cm.codec.indices == indices else recode_indices(cm, indices, parts, hits)
                b = c.stored_bytes()
                target[n] = {"coded_bytes": int(sum(v for k, v in b.items() if k != "raw")), "coverage_bytes": int(b["skip"]),
                             **index_figures(c, parts)}
            progress(f"{key} {n}: recoded ({time.perf_counter() - t0:.1f} s)")
        out["variants"][names[key][0]], out["variants"][names[key][1]] = static, context
    progress("rendering")
    loss = rendered_loss(read_scene(scene_path), fields, {k: decode_fields(cf) for k, cf in trained.items()}, frames)
    out["rendered_psnr_db"] = {names["vq"][0]: loss["vq"], names["vq"][1]: loss["vq"],
                               names["stream"][0]: loss["stream"], names["stream"][1]: loss["stream"]}
    return out


def markdown(out: dict, models=("head", "upper_body", "lower_body")) -> str:
    """The ablation table: per variant and model, coded MB, index bits against H0, rendered PSNR."""
    lines = ["| variant | model | coded MB | coverage kB | index bit/idx | H0 | vs H0 | rendered PSNR dB |",
             "|---|---|---|---|---|---|---|---|"]
    for v, per in out["variants"].items():
        for m in list(models) + ["all"]:
            if m == "all":
                mb = sum(r["coded_bytes"] for r in per.values()) / 1e6
                lines.append(f"| {v} | all VQ models | {mb:.3f} | {sum(r['coverage_bytes'] for r in per.values()) / 1e3:.1f} | | | | "
                             f"{out['rendered_psnr_db'][v]['scene']:.2f} (scene) |")
                continue
            r = per[m]
            lines.append(f"| {v} | {m} | {r['coded_bytes'] / 1e6:.3f} | {r['coverage_bytes'] / 1e3:.1f} | {r['payload_bits']:.3f} | "
                         f"{r['h0_bits']:.3f} | {100 * (1 - r['payload_bits'] / r['h0_bits']):+.1f}% below | "
                         f"{out['rendered_psnr_db'][v].get(m, float('nan')):.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m lftools.experiments.codecstreams", description=__doc__.splitlines()[0])
    p.add_argument("--vq", type=Path, default=Path("out/compressed.h5"), help="container of `compress` (coverage vq)")
    p.add_argument("--stream", type=Path, default=Path("out/c_both.h5"), help="container of `compress --coverage stream`")
    p.add_argument("--fields", type=Path, default=Path("out/fields.h5"))
    p.add_argument("--scene", type=Path, default=Path("out/scenes/benchmark/scene.toml"))
    p.add_argument("--frames", type=int, nargs="+", default=list(FRAMES))
    p.add_argument("--output", type=Path, default=Path("out/codecstreams.json"))
    ns = p.parse_args(argv)
    t0 = time.perf_counter()
    out = run(ns.vq, ns.stream, ns.fields, ns.scene, ns.frames)
    from lftools.atomic import atomic_write_text

    atomic_write_text(ns.output, json.dumps(out, indent=1, default=float) + "\n")
    print(f"frames {ns.frames} ({time.perf_counter() - t0:.0f} s)\n")
    print(markdown(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
