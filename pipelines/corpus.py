"""Stage `corpus`: every corpus scene written, planned, baked, rendered and verified.

``lftools corpus -o out/corpus`` runs, for each scene of lftools/scene/corpus.py: `lftools
scene NAME` into ``out/corpus/NAME/scene/`` (meshes as PLY, OBJ + MTL + PNG), the planner's
closed loop (`lftools.plan.loop.refine_plan`) at the scene's target into
``out/corpus/NAME/plan.json`` and ``planned/scene.toml``, a fresh bake of the plan (time and
peak memory, against the plan's estimate), the light field render of every frame against the
ground truth, and the same bake and render with the scene's own settings. It writes
``out/corpus/results.json`` (per scene: target_psnr_db, planned_mean_psnr_db,
planned_min_psnr_db, planned_raw_mb and own_raw_mb, bake s, render ms, the loop's steps; a
summary against the issue's targets) and ``out/corpus/chart.png`` (mean PSNR against raw MB,
planned against own settings), then corpus.config.json. A plan over budget is recorded
with its one-line error and the run goes on. The results are rewritten after every scene,
so a killed run keeps what it finished.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

HELP = "plan, bake, render and verify every corpus scene (lftools/scene/corpus.py): results.json + a PSNR-against-MB chart"


@dataclass
class Config:
    OUTPUTS = {"output": "folder"}

    output: Path = Path("out/corpus")
    """Folder for results.json, chart.png and, per scene, its scene, plan and planned scene."""
    scenes: list[str] = field(default_factory=list)
    """Corpus scenes to run (default: all of lftools/scene/corpus.py CORPUS)."""
    target_psnr: float | None = None
    """Mean rendered PSNR every plan aims at, dB (default: each scene's own, corpus.TARGETS)."""
    max_mb: float = 2000.0
    """Largest plan, raw MB (a plan that needs more is recorded with its error)."""
    rounds: int = 4
    """Closed-loop re-bakes per plan (PlanOptions.loop_rounds)."""
    chart_only: bool = False
    """Only redraw chart.png from results.json."""


def main(cfg: Config) -> int:
    from lftools.atomic import atomic_write_text
    from lftools.errors import ConfigError
    from lftools.scene.corpus import CORPUS

    from .common import save_config

    names = list(cfg.scenes) or list(CORPUS)
    unknown = [n for n in names if n not in CORPUS]
    if unknown:
        raise ConfigError(f"no corpus scene named {unknown[0]!r} (known: {', '.join(CORPUS)})")
    out = Path(cfg.output)
    results_path = out / "results.json"
    if cfg.chart_only:
        if not results_path.is_file():
            raise ConfigError(f"--chart-only needs {results_path} (run lftools corpus first)")
        write_chart(json.loads(results_path.read_text()), out / "chart.png")
        return 0
    if cfg.rounds < 0 or not cfg.max_mb > 0:
        raise ConfigError(f"--rounds must be >= 0 and --max-mb > 0, got {cfg.rounds} and {cfg.max_mb}")
    results = {"target": "mean PSNR within 1 dB of target_psnr_db (8-bit sRGB against the ground truth, every frame)",
               "machine": machine(), "scenes": {}}
    t0 = time.perf_counter()
    for name in names:
        results["scenes"][name] = run_scene(name, out / name, cfg)
        results["summary"] = summarize(results["scenes"])
        atomic_write_text(results_path, json.dumps(results, indent=1) + "\n")
    results["seconds"] = round(time.perf_counter() - t0, 1)
    atomic_write_text(results_path, json.dumps(results, indent=1) + "\n")
    write_chart(results, out / "chart.png")
    save_config(cfg, out / "corpus.config.json", summary=results["summary"])
    print(json.dumps({"output": str(results_path), "chart": str(out / "chart.png"), **results["summary"]}))
    return 0


def machine() -> dict:
    import os

    return {"cpus": os.cpu_count(), "load_before": [round(x, 2) for x in os.getloadavg()]}


def run_scene(name: str, folder: Path, cfg: Config) -> dict:
    """One scene: write, plan, bake, verify, own settings; its record for results.json."""
    import numpy as np

    from lftools.atomic import atomic_write_text
    from lftools.cli import main as lftools_main
    from lftools.plan.loop import fmt_step, refine_plan
    from lftools.plan.measure import Measurer
    from lftools.plan.planner import BudgetError, PlanOptions, _given, planned_document, write_plan
    from lftools.scene.corpus import CORPUS, TARGETS, DEFAULT_TARGET_DB
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import read_scene, write_scene

    def say(line):
        if not os.environ.get("LFTOOLS_QUIET"):
            print(line, file=sys.stderr, flush=True)

    # The scene as a user has it: files written by `lftools scene`, read back.
    with contextlib.redirect_stdout(io.StringIO()):  # its one JSON line is not this stage's output
        if lftools_main(["scene", name, "-o", str(folder / "scene")]) != 0:
            raise RuntimeError(f"lftools scene {name} failed")
    scene_file = folder / "scene" / "scene.toml"
    scene = read_scene(scene_file)
    meshes = {n: load_mesh(m) for n, m in scene.models.items()}
    frames = list(range(len(scene.frames)))
    target = cfg.target_psnr if cfg.target_psnr is not None else TARGETS.get(name, DEFAULT_TARGET_DB)
    rec = {"description": (CORPUS[name].__doc__ or "").strip().splitlines()[0], "frames": len(frames),
           "resolution": list(scene.frames[0].camera.resolution), "target_psnr_db": target,
           "triangles": int(sum(len(m.triangles) for m in meshes.values())), "error": None}
    measurer = Measurer(scene, meshes)  # one ground truth per frame serves the loop, the plan and own settings
    opts = PlanOptions(target_psnr_db=target, max_mb=cfg.max_mb, loop_rounds=cfg.rounds)
    t = time.perf_counter()
    try:
        plan = refine_plan(scene, meshes, options=opts, measurer=measurer, log=lambda s: say(f"{name}: {fmt_step(s)}"))
    except BudgetError as e:
        plan, rec["error"] = None, str(e)
    rec["plan_s"] = round(time.perf_counter() - t, 2)
    if plan is not None:
        plan["scene"] = str(scene_file)
        doc = _document(scene_file)
        planned_file = folder / "planned" / "scene.toml"
        planned_file.parent.mkdir(parents=True, exist_ok=True)
        write_scene(planned_file, planned_document(doc, plan, scene_dir=scene_file.parent, out_dir=planned_file.parent))
        plan["scene_out"] = str(planned_file)
        write_plan(folder / "plan.json", plan)
        rec.update(_bake_and_verify("planned", planned_file, folder / "planned" / "fields.h5", measurer, frames))
        rec["planned_bake_peak_mb_estimated"] = round(plan["totals"]["bake_peak_mb"], 1)
        rec["pipeline_s"] = round(rec["plan_s"] + rec["planned_bake_s"] + rec["planned_verify_s"], 2)
        rec["steps"] = [_brief_step(s) for s in plan["steps"]]
        rec["loop"] = plan["loop"]
        rec["planned_settings"] = {n: _settings(m["bake"]) for n, m in plan["models"].items()}
    own = {n: _given(m) for n, m in scene.models.items()}
    rec.update(_bake_and_verify("own", scene_file, folder / "own_fields.h5", measurer, frames))
    rec["own_settings"] = {n: _settings(b) for n, b in own.items()}
    rec["truth_ms"] = round(float(np.median(list(measurer.truth_ms.values()))), 2)
    if plan is not None:
        est = plan["given_totals"]["bake_peak_mb"]
        rec["own_bake_peak_mb_estimated"] = round(est, 1)
    atomic_write_text(folder / "record.json", json.dumps(rec, indent=1) + "\n")
    return rec


def _bake_and_verify(label, scene_file: Path, fields_file: Path, measurer, frames) -> dict:
    """`lftools bake` of a scene file in a child process, as a user runs it (its seconds and
    peak resident memory), then every frame rendered from the container it wrote against the
    ground truth. The container is removed afterwards (it is only a means here)."""
    from lftools.fields.container import read_fields

    seconds, peak = bake_child(scene_file, fields_file)
    fields = read_fields(fields_file)
    t = time.perf_counter()
    meas = measurer.measure(fields.models, frames)
    verify_s = time.perf_counter() - t
    rays = sum(f.rays for f in fields.models.values())
    del fields
    fields_file.unlink()
    return {f"{label}_raw_mb": round(rays * 5 / 1e6, 3), f"{label}_rays": int(rays), f"{label}_bake_s": round(seconds, 2),
            f"{label}_bake_peak_mb": None if peak is None else round(peak, 1), f"{label}_mean_psnr_db": round(meas.mean_psnr_db, 3),
            f"{label}_min_psnr_db": round(meas.min_psnr_db, 3), f"{label}_psnr_db": [round(x, 3) for x in meas.psnr_db],
            f"{label}_render_ms": round(meas.render_ms, 2), f"{label}_verify_s": round(verify_s, 2),
            f"{label}_models_psnr_db": {m: round(v["psnr_db"], 2) for m, v in meas.models.items()}}


def bake_child(scene_file: Path, fields_file: Path) -> tuple[float, float | None]:
    """Run `lftools bake SCENE -o FIELDS` in a child Python; returns (the seconds it reports,
    its peak resident memory in MB, VmHWM: None where /proc does not tell)."""
    import re
    import subprocess

    # VmHWM, not getrusage's ru_maxrss: Linux carries the forking parent's resident size into
    # ru_maxrss across exec, while VmHWM belongs to the new process image alone.
    code = ("import sys\nfrom lftools.cli import main\nrc = main(sys.argv[1:])\n"
            "hwm = [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM:')]\n"
            "print('PEAK_KB', hwm[0] if hwm else -1, file=sys.stderr)\nsys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code, "bake", str(scene_file), "-o", str(fields_file)], capture_output=True,
                       text=True, env=dict(os.environ, LFTOOLS_QUIET="1"))
    if r.returncode != 0:
        raise RuntimeError(f"lftools bake {scene_file} failed: {r.stderr.strip().splitlines()[-1:] or r.returncode}")
    seconds = json.loads(r.stdout.strip().splitlines()[-1])["seconds"]
    m = re.search(r"PEAK_KB (\d+)", r.stderr)
    return float(seconds), (int(m.group(1)) * 1024 / 1e6 if m else None)  # VmHWM is in kB (1024 B)


def _document(path: Path) -> dict:
    import tomllib

    return tomllib.loads(Path(path).read_text(encoding="utf-8"))


def _settings(b: dict) -> str:
    return f"{','.join(b['slabs'])} uv {b['uv'][0]}x{b['uv'][1]} st {b['st'][0]}x{b['st'][1]} {b['diffuse']} D {b.get('st_distance', 2.0):g}"


def _brief_step(s: dict) -> dict:
    m = s["measured"]
    return {"round": s["round"], "raw_mb": s["raw_mb"], "rebaked": s["rebaked"], "bake_s": s["bake_s"], "capped": s["capped"],
            "frames": m["frames"], "mean_psnr_db": m["mean_psnr_db"], "min_psnr_db": m["min_psnr_db"],
            "models_psnr_db": {n: v["psnr_db"] for n, v in m["models"].items()}, "offsets_db": s["offsets_db"],
            "settings": s["settings"], "next": s.get("next", {}), "stopped": s.get("stopped")}


def summarize(scenes: dict) -> dict:
    """The issue's targets, counted over the scenes run so far."""
    ok = {n: r for n, r in scenes.items() if r.get("planned_mean_psnr_db") is not None}
    within = [n for n, r in ok.items() if abs(r["planned_mean_psnr_db"] - r["target_psnr_db"]) <= 1.0]
    reach = [n for n, r in scenes.items() if r["own_mean_psnr_db"] >= r["target_psnr_db"] - 1.0]
    cheaper = [n for n in reach if n in ok and ok[n]["planned_raw_mb"] <= scenes[n]["own_raw_mb"]]
    mem = {}
    for n, r in ok.items():
        if r.get("planned_bake_peak_mb") and r.get("planned_bake_peak_mb_estimated"):
            mem[n] = round(r["planned_bake_peak_mb"] / r["planned_bake_peak_mb_estimated"], 3)
    return {"scenes": len(scenes), "planned": len(ok), "errors": sorted(set(scenes) - set(ok)),
            "within_1db_of_target": f"{len(within)}/{len(scenes)}",
            "outside_1db": sorted(set(ok) - set(within)),
            "planned_mb_le_own_where_own_reaches_target": f"{len(cheaper)}/{len(reach)}",
            "own_reaches_target": sorted(reach),
            "max_planned_raw_mb": max((r["planned_raw_mb"] for r in ok.values()), default=0.0),
            "bake_peak_measured_over_estimated": mem,
            "max_pipeline_s": max((r["pipeline_s"] for r in ok.values()), default=0.0)}


def write_chart(results: dict, path: Path) -> None:
    """Mean rendered PSNR against raw MB: each scene's own settings (open) → its plan (filled),
    its target as a band of ±1 dB at the plan's MB."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lftools.atomic import atomic_path

    fig, ax = plt.subplots(figsize=(9.5, 5.2), dpi=110)
    cmap = plt.get_cmap("tab10")
    for i, (name, r) in enumerate(results["scenes"].items()):
        c = cmap(i % 10)
        ax.scatter([r["own_raw_mb"]], [r["own_mean_psnr_db"]], facecolors="none", edgecolors=[c], s=60, zorder=3)
        if r.get("planned_mean_psnr_db") is None:
            ax.annotate(f"{name}: over budget", (r["own_raw_mb"], r["own_mean_psnr_db"]), fontsize=7, color=c)
            continue
        x, y = r["planned_raw_mb"], r["planned_mean_psnr_db"]
        ax.annotate("", xy=(x, y), xytext=(r["own_raw_mb"], r["own_mean_psnr_db"]),
                    arrowprops={"arrowstyle": "->", "color": c, "lw": 1.0, "alpha": 0.7})
        ax.scatter([x], [y], color=[c], s=60, zorder=4, label=name)
        ax.errorbar([x], [r["target_psnr_db"]], yerr=1.0, color=c, alpha=0.35, capsize=6, lw=0, elinewidth=6)
    ax.set_xscale("log")
    ax.set_xlabel("raw MB (5 B a ray)")
    ax.set_ylabel("mean rendered PSNR, dB (every frame, vs ground truth)")
    ax.set_title("Scene corpus: the scene's own settings (open) → the plan (filled); shaded: target ± 1 dB", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
