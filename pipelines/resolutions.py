"""Stage `resolutions`: which bake resolutions reach the render targets?

Re-bakes the benchmark (or any scene) with named variants of its per-model bake settings,
verifies each against the ground truth and prints one JSON line per variant (PSNR, shadow
IoU, raw MB). Answers the [render] issue's "if the paper's resolutions cannot reach it,
show which resolutions do", and the cost of the paper's single-direction ratio on flat
models ('flat-ratio': walls and floor with the ratio channel instead of stored normals).
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

HELP = "re-bake a scene with variants of its bake resolutions and verify each"

FIGURE = ["upper_arm", "forearm", "thigh", "crus", "foot"]
BODY = ["head", "upper_body", "lower_body", "upper_column"]


def _col8(m):
    m["lower_column"]["bake"].update(st=[8, 8], diffuse="ratio")


def _st2(m):
    _col8(m)
    for n in FIGURE + BODY:
        m[n]["bake"]["st"] = [2 * x for x in m[n]["bake"]["st"]]


def _uv2(m):
    _col8(m)
    for n in FIGURE:
        m[n]["bake"]["uv"] = [2 * x for x in m[n]["bake"]["uv"]]


def _both(m):
    _st2(m)
    for n in FIGURE:
        m[n]["bake"]["uv"] = [2 * x for x in m[n]["bake"]["uv"]]


def _flat_ratio(m):
    for n in ("wall", "ceiling_floor"):
        m[n]["bake"]["diffuse"] = "ratio"


VARIANTS = {"paper": lambda m: None, "column-st8": _col8, "column-st8+limbs-uv2": _uv2, "column-st8+st2": _st2,
            "column-st8+st2+limbs-uv2": _both, "flat-ratio": _flat_ratio}
"""Named edits of the benchmark's models (the paper's Table 1 settings are 'paper')."""


def add_arguments(p):
    p.add_argument("scene", type=Path, nargs="?", default=Path("out/scenes/benchmark/scene.toml"), help="scene file (the benchmark)")
    p.add_argument("-o", "--output", type=Path, default=Path("out/resolutions"), help="output folder")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), help=f"variants to run ({', '.join(VARIANTS)})")


def run(ns):
    import tomli_w

    from lftools.errors import ConfigError

    from . import bake as bake_stage
    from . import verify as verify_stage
    from .info import describe

    bad = [v for v in ns.variants if v not in VARIANTS]
    if bad:
        raise ConfigError(f"unknown variant {bad[0]!r} (known: {', '.join(VARIANTS)})")
    doc = tomllib.loads(Path(ns.scene).read_text())
    rows = []
    for name in ns.variants:
        d = json.loads(json.dumps(doc))
        VARIANTS[name](d["models"])
        out = ns.output / name
        out.mkdir(parents=True, exist_ok=True)
        for m in d["models"].values():  # keep mesh paths valid from the new folder
            if "mesh" in m:
                m["mesh"] = str((Path(ns.scene).parent / m["mesh"]).resolve())
        (out / "scene.toml").write_text(tomli_w.dumps(d))
        fields = out / "fields.h5"
        bake_stage.main(bake_stage.Config(scene=out / "scene.toml", output=fields))
        verify_stage.main(verify_stage.Config(scene=out / "scene.toml", fields=fields, output=out / "verify", sheets=False))
        from lftools.fields.container import read_fields

        raw = describe(read_fields(fields))["total_raw_mb"]
        s = json.loads((out / "verify" / "report.json").read_text())["summary"]
        row = {"variant": name, "raw_mb": round(raw, 1), "mean_psnr_db": round(s["mean_psnr_db"], 2),
               "min_psnr_db": round(s["min_psnr_db"], 2), "shadow_iou": {k: round(v, 3) for k, v in s["shadow_iou"].items()},
               "shadow_iou_outside_edge_band": {k: round(v, 3) for k, v in s["shadow_iou_outside_edge_band"].items()}}
        rows.append(row)
        print(json.dumps(row), flush=True)
        fields.unlink()  # hundreds of MB each; the report stays
    (ns.output / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0
