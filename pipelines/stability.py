"""Stage `stability`: where the method fails (lftools.experiments.stability sweeps), one chart per sweep.

``lftools stability -o out/stability`` writes out/stability/results.json (every point of
every sweep, the measured thresholds, the limits), one PNG chart per sweep
(out/stability/<sweep>.png) and stability.config.json. A point that raised or gave a
non-finite number is kept in results.json with its error and makes the stage exit 1 after
everything is written (a wrong point is reported, never hidden).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

HELP = "sweep one parameter at a time into trouble (PSNR, shadow IoU vs the ground truth); charts + results.json"


@dataclass
class Config:
    METAVAR = {"resolution": ("W", "H")}
    OUTPUTS = {"output": "folder"}

    output: Path = Path("out/stability")
    """Folder for results.json and one PNG chart per sweep."""
    sweeps: list[str] = field(default_factory=list)
    """Sweeps to run (default: all of lftools.experiments.stability.SWEEPS)."""
    # 128×96: the silhouette of a 1 m ball 3 m away is ~140 px long, so one pixel more or less
    # does not swing the PSNR by a dB.
    resolution: tuple[int, int] = (128, 96)
    """Frame width and height in pixels."""
    engine: str = "numpy"
    """Light field render engine: numpy (the reference; no JIT start-up) or numba."""


def main(cfg: Config) -> int:
    from lftools.experiments import stability as S
    from lftools.atomic import atomic_write_text
    from lftools.errors import ConfigError

    from .common import progress, save_config

    names = list(cfg.sweeps) or list(S.SWEEPS)
    unknown = [n for n in names if n not in S.SWEEP_FUNCTIONS]
    if unknown:
        raise ConfigError(f"unknown sweep {unknown[0]!r} (known: {', '.join(S.SWEEPS)})")
    if len(cfg.resolution) != 2 or min(cfg.resolution) < 8:
        raise ConfigError(f"--resolution wants two sizes of at least 8 pixels, got {cfg.resolution}")
    cfg.output.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results, bad = {}, []
    for name in progress(names, desc="stability sweeps", unit="sweep"):
        sw = S.run_sweep(name, engine=cfg.engine, resolution=tuple(cfg.resolution))
        results[name] = sw
        for i, p in S.failures(sw):
            bad.append(f"{name}[{i}]: {p.get('error') or 'non-finite value'}")
        chart(sw, cfg.output / f"{name}.png")
    doc = {"format": "lftools-stability", "version": 1, "resolution": list(cfg.resolution), "engine": cfg.engine,
           "limits": {"psnr_db": S.PSNR_LIMIT_DB, "shadow_iou": S.IOU_LIMIT, "coverage_error": S.COVERAGE_LIMIT,
                      "acne": S.ACNE_LIMIT, "detached": S.DETACHED_LIMIT},
           "seconds": round(time.perf_counter() - t0, 1), "failures": bad,
           "thresholds": {n: sw.threshold.get("summary") for n, sw in results.items()},
           "sweeps": {n: sw.to_dict() for n, sw in results.items()}}
    atomic_write_text(cfg.output / "results.json", json.dumps(doc, indent=1, default=_json_default, allow_nan=False) + "\n")
    save_config(cfg, cfg.output / "stability.config.json", stats={"seconds": doc["seconds"], "failures": len(bad)})
    for n, s in doc["thresholds"].items():
        print(f"{n}: {s}")
    if bad:
        print(f"lftools stability: {len(bad)} point(s) raised or gave a non-finite value:", file=sys.stderr)
        for line in bad:
            print(f"  {line}", file=sys.stderr)
        return 1
    return 0


def _json_default(v):
    import numpy as np

    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


# ---------------------------------------------------------------------------------------
# Charts (matplotlib, Agg): which figures each sweep plots, grouped by which point key.

CHARTS = {
    "closing_in": {"x": "uv_samples_per_pixel", "group": "interp", "panels": [("psnr", "psnr_object")], "logx": True,
                   "invert_x": True},
    "slab_seam": {"x": "azimuth_deg", "group": "object", "panels": [("psnr", "psnr_object"), ("coverage_error",)], "vline": 45},
    "one_slab_oblique": {"x": "off_axis_deg", "panels": [("psnr", "psnr_object"), ("coverage_error",)], "vline": 45},
    "light_grazing": {"x": "elevation_deg", "panels": [("psnr", "psnr_object"), ("shadow_iou", "acne", "detached")],
                      "invert_x": True},
    "light_near_surface": {"x": "height_m", "panels": [("psnr", "psnr_object"), ("shadow_iou", "acne", "detached")],
                           "logx": True, "invert_x": True},
    "light_inside_slab": {"x": "distance_over_D", "panels": [("psnr", "psnr_object"), ("shadow_iou", "acne", "detached")],
                          "logx": True, "invert_x": True, "vline": 1.0},
    "light_between": {"x": "gap_m", "panels": [("psnr", "psnr_object"), ("shadow_iou", "acne", "detached")],
                      "logx": True, "invert_x": True},
    "depth_bits": {"x": "depth_bits", "group": ("bias_cells", "bias_steps"), "panels": [("acne",), ("detached",)]},
    "interpenetrating": {"x": "overlap", "panels": [("psnr", "psnr_object"), ("shadow_iou", "coverage_error")]},
    "partly_outside": {"x": "visible_fraction", "panels": [("psnr", "psnr_object"), ("coverage_error", "acne")],
                       "invert_x": True},
    "silhouettes": {"x": "st", "group": ("object", "interp"), "panels": [("coverage_error",), ("psnr",)], "logx": True,
                    "invert_x": True},
}
LIMIT_LINES = {"psnr": "PSNR_LIMIT_DB", "psnr_object": "PSNR_LIMIT_DB", "shadow_iou": "IOU_LIMIT",
               "coverage_error": "COVERAGE_LIMIT", "acne": "ACNE_LIMIT", "detached": "DETACHED_LIMIT"}


def chart(sw, path: Path) -> None:
    """One PNG of a sweep: a panel per group of figures against the swept parameter, limits dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lftools.experiments import stability as S
    from lftools.atomic import atomic_path

    spec = CHARTS.get(sw.name, {"x": sw.parameter, "panels": [("psnr", "psnr_object")]})
    x = spec["x"]
    pts = [p for p in sw.points if p.get("error") is None and x in p]
    group = spec.get("group")
    keys = (group,) if isinstance(group, str) else tuple(group or ())
    groups = {}
    for p in pts:
        groups.setdefault(tuple(p.get(k) for k in keys), []).append(p)
    panels = spec["panels"]
    fig, axes = plt.subplots(len(panels), 1, figsize=(7.5, 3.2 * len(panels)), sharex=True, squeeze=False)
    colours = plt.cm.tab20.colors
    for ax, metrics in zip(axes[:, 0], panels):
        ax.set_prop_cycle(color=colours)
        for gkey, gp in groups.items():
            gp = sorted(gp, key=lambda p: p[x])
            for m in metrics:
                xs = [p[x] for p in gp if p.get(m) is not None and math.isfinite(p[m])]
                ys = [p[m] for p in gp if p.get(m) is not None and math.isfinite(p[m])]
                if not xs:
                    continue
                label = " ".join(f"{k}={v}" for k, v in zip(keys, gkey)) + (" " if keys else "") + m
                ax.plot(xs, ys, marker="o", ms=3, lw=1.2, ls="--" if m == "psnr_object" else "-", label=label)
        for m in metrics:
            lim = getattr(S, LIMIT_LINES.get(m, ""), None)
            if lim is not None:
                ax.axhline(lim, color="grey", lw=0.8, ls=":")
        if "vline" in spec:
            ax.axvline(spec["vline"], color="grey", lw=0.8, ls="-.")
        thr = sw.threshold.get("value")
        if isinstance(thr, (int, float)) and sw.threshold.get("parameter") == x and set(metrics) & {sw.threshold.get("metric")}:
            ax.axvline(thr, color="red", lw=0.8, ls="--")
        ax.set_ylabel(", ".join(metrics))
        if spec.get("logx"):
            ax.set_xscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncol=2 if len(groups) * len(metrics) > 6 else 1)
    if spec.get("invert_x"):
        axes[0, 0].invert_xaxis()  # shared x: walking into trouble goes left to right
    axes[-1, 0].set_xlabel(f"{x}" + (f" ({sw.unit})" if sw.unit else ""))
    import textwrap

    summary = "\n".join(textwrap.wrap(sw.threshold.get("summary", ""), 120)[:4])
    fig.suptitle(f"{sw.title}\n{summary}", fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
