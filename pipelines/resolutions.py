"""Stage `resolutions`: which bake resolutions reach the render targets?

Re-bakes the benchmark (or any scene) with named variants of its per-model bake settings,
verifies each against the ground truth (running `lftools bake` and `lftools verify` as child
processes, as a user would) and prints one JSON line per variant (PSNR, shadow
IoU, raw MB). Answers the [render] issue's "if the paper's resolutions cannot reach it,
show which resolutions do", and the cost of the paper's single-direction ratio on flat
models ('flat-ratio': walls and floor with the ratio channel instead of stored normals).
"""
from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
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


@dataclass
class Config:
    POSITIONAL = ("scene",)
    OUTPUTS = {"output": "folder"}

    scene: Path = Path("out/scenes/benchmark/scene.toml")
    """Scene file whose models the variants edit (the benchmark's)."""
    output: Path = Path("out/resolutions")
    """Folder for one sub-folder per variant (scene.toml, verify/) and results.json."""
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    """Variants to run, names of VARIANTS."""


def _stage(*argv) -> int:
    """Run one stage as the console script does, in a child process (its JSON line goes to
    stdout, an error to stderr as its one line); its exit status."""
    sys.stdout.flush()
    return subprocess.run([sys.executable, "-m", "lftools.cli", *map(str, argv)]).returncode


def main(cfg: Config) -> int:
    import tomli_w

    from lftools.atomic import atomic_write_text
    from lftools.errors import ConfigError
    from lftools.fields.container import read_fields
    from lftools.fields.load import describe_fields

    from .common import save_config

    bad = [v for v in cfg.variants if v not in VARIANTS]
    if bad:
        raise ConfigError(f"unknown variant {bad[0]!r} (known: {', '.join(VARIANTS)})")
    doc = tomllib.loads(Path(cfg.scene).read_text())
    rows = []
    for name in cfg.variants:
        d = json.loads(json.dumps(doc))
        VARIANTS[name](d["models"])
        out = cfg.output / name
        out.mkdir(parents=True, exist_ok=True)
        for m in d["models"].values():  # keep mesh paths valid from the new folder
            if "mesh" in m:
                m["mesh"] = str((Path(cfg.scene).parent / m["mesh"]).resolve())
        atomic_write_text(out / "scene.toml", tomli_w.dumps(d))
        fields = out / "fields.h5"
        rc = _stage("bake", out / "scene.toml", "-o", fields) or \
            _stage("verify", out / "scene.toml", "--fields", fields, "-o", out / "verify", "--no-sheets")
        if rc:
            return rc  # the stage has said why on stderr
        raw = describe_fields(read_fields(fields))["total_raw_mb"]
        s = json.loads((out / "verify" / "report.json").read_text())["summary"]
        row = {"variant": name, "raw_mb": round(raw, 1), "mean_psnr_db": round(s["mean_psnr_db"], 2),
               "min_psnr_db": round(s["min_psnr_db"], 2), "shadow_iou": {k: round(v, 3) for k, v in s["shadow_iou"].items()},
               "shadow_iou_outside_edge_band": {k: round(v, 3) for k, v in s["shadow_iou_outside_edge_band"].items()}}
        rows.append(row)
        print(json.dumps(row), flush=True)
        fields.unlink()  # hundreds of MB each; the report stays
    atomic_write_text(cfg.output / "results.json", json.dumps(rows, indent=2) + "\n")
    save_config(cfg, cfg.output / "resolutions.config.json")
    return 0
