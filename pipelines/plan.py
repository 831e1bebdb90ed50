"""Stage `plan`: scene → per-model bake and codec settings with their reasons (formats/plan.md).

``lftools plan SCENE --target-psnr 30 -o out/plan.json --scene-out out/scenes/planned/scene.toml``
reads the scene and its meshes, proposes by rule (`lftools.plan.planner.plan_scene`), then
with --rounds N (default 4) measures and refines: it bakes, renders a few frames against the
ground truth and re-bakes the models that miss or overshoot, at most N times
(`lftools.plan.loop.refine_plan`; --rounds 0: rule only). A plan that needs more than
--max-mb raw MB to hold the target is a one-line error (exit 2) naming the models that need
the most and what they would get at the cap. Writes the plan file and, with --scene-out, a
derived scene file with the planned settings (mesh paths rewritten relative to it) that
`lftools bake` and `lftools compress` take unchanged; plan.config.json beside the plan.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

HELP = "choose every model's slabs, uv/st resolution, diffuse channel and codec from the scene (writes a plan and a planned scene)"


@dataclass
class Config:
    POSITIONAL = ("scene",)
    OUTPUTS = {"output": "file", "scene_out": "file"}

    scene: Path
    """Scene file (TOML or JSON) to plan for."""
    output: Path = Path("out/plan.json")
    """Plan file to write (formats/plan.md)."""
    scene_out: Path | None = None
    """Derived scene file with the planned settings (none when not given)."""
    target_psnr: float = 33.9
    """Rendered PSNR to aim at, dB (8-bit sRGB against the ground truth)."""
    max_mb: float = 2000.0
    """Largest plan, raw MB (5 B a ray): a plan that needs more to hold the target is an error."""
    rounds: int = 4
    """Re-bakes of the closed loop (measure, refine); 0 plans by rule only."""


def read_document(path: Path) -> dict:
    """The scene file as a parsed document (read_scene has validated it already)."""
    import json
    import tomllib

    text = Path(path).read_bytes()
    return json.loads(text) if Path(path).suffix == ".json" else tomllib.loads(text.decode("utf-8"))


def main(cfg: Config) -> int:
    import json
    import math

    import os
    import sys

    from lftools.errors import ConfigError
    from lftools.plan.loop import fmt_step, refine_plan
    from lftools.plan.planner import PlanOptions, check_budget, mesh_shape, plan_scene, planned_document, survey, write_plan
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import read_scene, write_scene

    from .common import save_config

    if not math.isfinite(cfg.target_psnr) or cfg.target_psnr <= 0:
        raise ConfigError(f"--target-psnr must be a positive number of dB, got {cfg.target_psnr}")
    if not (math.isfinite(cfg.max_mb) and cfg.max_mb > 0) or cfg.rounds < 0:
        raise ConfigError(f"--max-mb must be > 0 and --rounds >= 0, got {cfg.max_mb} and {cfg.rounds}")
    scene = read_scene(cfg.scene)
    meshes = {name: load_mesh(m) for name, m in scene.models.items()}
    options = PlanOptions(target_psnr_db=cfg.target_psnr, max_mb=cfg.max_mb, loop_rounds=cfg.rounds)
    if cfg.rounds > 0:
        def log(step):
            if not os.environ.get("LFTOOLS_QUIET"):
                print(fmt_step(step), file=sys.stderr, flush=True)

        plan = refine_plan(scene, meshes, options=options, log=log)  # BudgetError is a ConfigError: exit 2
    else:
        bounds = {n: m.bounds for n, m in meshes.items()}
        shapes = {n: mesh_shape(m) for n, m in meshes.items()}
        seen = survey(scene, bounds, options, meshes)
        plan = plan_scene(scene, bounds, options=options, shapes=shapes, seen=seen)
        check_budget(plan, lambda d: plan_scene(scene, bounds, options=options, shapes=shapes, seen=seen,
                                                offsets={n: d for n in bounds}), cfg.max_mb)
        plan["steps"] = []
    plan["scene"] = str(cfg.scene)
    if cfg.scene_out is not None:
        doc = planned_document(read_document(cfg.scene), plan, scene_dir=Path(cfg.scene).parent, out_dir=Path(cfg.scene_out).parent)
        # mesh paths are checked through the new folder ('..' must resolve): create it first
        Path(cfg.scene_out).parent.mkdir(parents=True, exist_ok=True)
        write_scene(cfg.scene_out, doc)  # validates, mesh files included, before writing
        plan["scene_out"] = str(cfg.scene_out)
    write_plan(cfg.output, plan)
    save_config(cfg, cfg.output.with_name(cfg.output.stem + ".config.json"), totals=plan["totals"], given_totals=plan["given_totals"])
    print(json.dumps({"output": str(cfg.output), "scene_out": None if cfg.scene_out is None else str(cfg.scene_out),
                      "models": len(plan["models"]), **{f"planned_{k}": round(v, 3) for k, v in plan["totals"].items()},
                      **{f"given_{k}": round(v, 3) for k, v in plan["given_totals"].items()}}))
    return 0
