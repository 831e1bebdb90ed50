"""What each depth coding costs and renders (issue 12, item 1: depth errors bounded where
they move shadows): per model, the coded bytes and the rendered loss of

- depth in the VQ vector (the compress stage's defaults: coverage stream, context indices,
  depth weight 8);
- the lossless side stream (`side`: zstd-19 of the depth codes, coverage exact from it);
- the near-lossless stream (`near`, lftools.codec.depthcode) at each delta of `--deltas`,
  with the coverage stream.

The side and near variants share one colour VQ (trained once, on the side codec: depth
beside the vector is not in it), so they differ only in their depth and coverage streams.
The loss is rate control's (lftools.codec.rate.Judge: PSNR over the model's own pixels on
its `--frames` frames where it is largest, from its fields minus from its decoded fields,
every other model uncompressed; numba engine).

``python -m lftools.experiments.depthcodes out/fields3.h5 out/scenes/benchmark/scene.toml
--models head upper_body lower_body`` prints the table and writes it as JSON (`--output`).
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

DELTAS = (0, 1, 2, 4, 8)
"""Deltas of the near-lossless stream compared."""


def variants(codec, deltas=DELTAS) -> list:
    """(label, codec, trains) of the compared codings of one model from its stage codec:
    depth in the vector, side, near at each delta; `trains` false where the side codec's
    colour VQ is reused."""
    from lftools.codec.blocks import BlockSpec

    shape = codec.block.shape
    out = [("vector", replace(codec, block=BlockSpec(shape), coverage="stream"), True),
           ("side", replace(codec, block=BlockSpec(shape, "side"), coverage="vq"), True)]
    out += [(f"near {d}", replace(codec, block=BlockSpec(shape, "near", d), coverage="stream"), False) for d in deltas]
    return out


def run(fields_path: Path, scene_path: Path, models, *, frames: int = 3, train_size: int = 131072, deltas=DELTAS,
        progress=print) -> dict:
    """{model: {label: {coded_bytes, depth_bytes, coverage_bytes, loss_db, psnr_depth, seconds}}} (module docstring)."""
    from lftools.codec.compress import resolve_codecs
    from lftools.codec.container import compress_model, decode_model
    from lftools.codec.rate import Judge, coded_bytes
    from lftools.fields.container import read_fields
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import read_scene

    fields = read_fields(fields_path)
    scene = read_scene(scene_path)
    t0 = time.perf_counter()
    judge = Judge(fields, scene, {n: load_mesh(m) for n, m in scene.models.items()}, frames)
    progress(f"judge: {time.perf_counter() - t0:.0f} s")
    codecs = resolve_codecs(fields, {n: m.codec for n, m in scene.models.items()}, depth_weight=8.0, train_size=train_size,
                            coverage="stream", indices="context", boundary_bits=6)
    out = {}
    for n in models:
        mf, out[n], fitted = fields.models[n], {}, None
        for label, codec, trains in variants(codecs[n], deltas):
            t0 = time.perf_counter()
            cm = compress_model(mf, codec, fitted=None if trains else fitted)
            if label == "side":
                fitted = cm.quantizer
            b = cm.stored_bytes()
            out[n][label] = {"coded_bytes": coded_bytes(cm), "depth_bytes": int(b["side"]), "coverage_bytes": int(b["skip"]),
                             "codewords": int(cm.codewords), "loss_db": round(judge.loss(n, decode_model(cm)), 4),
                             "psnr_depth": round(float(cm.stats["psnr_depth"]), 3), "seconds": round(time.perf_counter() - t0, 1)}
            progress(f"{n} {label}: {json.dumps(out[n][label])}")
    return {"models": out, "frames": {n: judge.frames[n] for n in models}, "train_size": train_size}


def markdown(out: dict, raw_bytes: dict) -> str:
    """Per model and coding: coded MB (depth stream MB), rate at 5 B a ray, rendered loss."""
    models = list(out["models"])
    lines = ["| depth coding | " + " | ".join(f"{m} MB (depth) / rate / loss dB" for m in models) + " |",
             "|---|" + "---:|" * len(models)]
    for label in out["models"][models[0]]:
        cells = []
        for m in models:
            r = out["models"][m][label]
            cells.append(f"{r['coded_bytes'] / 1e6:.3f} ({r['depth_bytes'] / 1e6:.3f}) / {raw_bytes[m] / r['coded_bytes']:.1f} / "
                         f"{r['loss_db']:.2f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m lftools.experiments.depthcodes", description=__doc__.splitlines()[0])
    p.add_argument("fields", type=Path)
    p.add_argument("scene", type=Path)
    p.add_argument("--models", nargs="+", default=["head", "upper_body", "lower_body"])
    p.add_argument("--frames", type=int, default=3, help="sample frames a model (where it is largest)")
    p.add_argument("--train-size", type=int, default=131072)
    p.add_argument("--deltas", type=int, nargs="+", default=list(DELTAS))
    p.add_argument("--output", type=Path, default=Path("out/depthcodes.json"))
    ns = p.parse_args(argv)
    from lftools.atomic import atomic_write_text
    from lftools.fields.container import read_fields

    t0 = time.perf_counter()
    out = run(ns.fields, ns.scene, ns.models, frames=ns.frames, train_size=ns.train_size, deltas=ns.deltas)
    atomic_write_text(ns.output, json.dumps(out, indent=1) + "\n")
    layout = read_fields(ns.fields, models=ns.models, arrays=False)
    print(f"({time.perf_counter() - t0:.0f} s)\n")
    print(markdown(out, {m: layout.models[m].rays * 5 for m in ns.models}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
