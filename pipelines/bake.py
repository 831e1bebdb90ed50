"""Stage `bake`: scene file → fields container (out/fields.h5)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

HELP = "bake every model's ambient, diffuse and depth fields with open3d ray casting"


@dataclass
class Config:
    POSITIONAL = ("scene",)
    FLAGS = ("bare_cast",)
    OUTPUTS = {"output": "file"}

    scene: Path
    """Scene file (TOML) to bake."""
    output: Path = Path("out/fields.h5")
    """Fields container to write (atomically)."""
    models: list[str] | None = None
    """Bake only these models (default: all)."""
    bare_cast: bool = False
    """Afterwards cast the same rays with a bare cast_rays loop and report both rates."""
    scheduler: str | None = None
    """Dask scheduler address (tcp://HOST:PORT): bake the slab chunks on that cluster."""
    workers: int = 0
    """Start a Dask LocalCluster of this many worker processes here (0: bake in process)."""


def main(cfg: Config) -> int:
    import json
    import sys

    from lftools.atomic import check_output_path
    from lftools.errors import ConfigError
    from lftools.fields.estimate import bake_estimate
    from lftools.fields.stream import bake_to_file
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import read_scene

    from .common import progress, save_config

    scene = read_scene(cfg.scene)
    names = cfg.models or list(scene.models)
    unknown = [n for n in names if n not in scene.models]
    if unknown:
        raise ConfigError(f"no model named {unknown[0]!r} in {cfg.scene.name}")
    models = [scene.models[n] for n in names]
    est = bake_estimate(models)
    check_output_path(cfg.output, need_bytes=est.output_bytes + est.scratch_bytes)  # before any work
    meshes = {m.name: load_mesh(m) for m in models}  # fail on a bad mesh before any work
    print(f"lftools bake: {est.line()}", file=sys.stderr)  # every input checked: the work starts
    t0 = time.perf_counter()
    with cluster_runner(cfg.scheduler, cfg.workers) as runner, progress(total=est.rays, desc="bake rays", unit="ray") as bar:
        per_model = bake_to_file(cfg.output, scene.name, {"ambient": scene.ambient, "scene_file": str(cfg.scene)}, models,
                                 meshes, runner=runner, progress=bar.update)
    seconds = time.perf_counter() - t0
    total = est.rays
    stats = {"seconds": seconds, "rays": total, "rays_per_second": total / max(seconds, 1e-9), "models": per_model,
             "estimate": {"output_bytes": est.output_bytes, "scratch_bytes": est.scratch_bytes, "seconds": est.seconds}}
    if cfg.bare_cast:
        bare = bare_cast_seconds(models, meshes, bar_total=total)
        stats.update(bare_cast_seconds=bare, bare_rays_per_second=total / bare, bake_over_bare=bare / seconds)
    save_config(cfg, cfg.output.with_suffix(".config.json"), stats=stats)
    line = {"output": str(cfg.output), "seconds": round(seconds, 2), "rays": total,
            "mrays_per_second": round(total / max(seconds, 1e-9) / 1e6, 2)}
    if cfg.bare_cast:
        line.update(bare_cast_seconds=round(stats["bare_cast_seconds"], 2),
                    bare_mrays_per_second=round(stats["bare_rays_per_second"] / 1e6, 2),
                    bake_rate_over_bare=round(stats["bake_over_bare"], 3))
    print(json.dumps(line))
    return 0


def cluster_runner(scheduler: str | None, workers: int):
    """A context giving the bake's chunk runner: in process (no Dask import) unless a
    scheduler address or a number of local workers is given (lftools.cluster)."""
    import contextlib

    if not scheduler and not workers:
        from lftools.fields.stream import SerialRunner

        return contextlib.nullcontext(SerialRunner())
    from lftools.cluster import dask_client, DaskRunner

    @contextlib.contextmanager
    def runner():
        with dask_client(scheduler, workers) as client:
            yield DaskRunner(client)

    return runner()


def bare_cast_seconds(models, meshes, bar_total: int) -> float:
    """Seconds of a bare RaycastingScene.cast_rays loop over exactly the rays the bake cast
    (rays generated before the clock starts: this is the ray casting alone)."""
    import numpy as np
    import open3d as o3d

    from lftools.fields.bake import BATCH_RAYS, model_layout, raycasting_scene

    from .common import progress

    spent = 0.0
    with progress(total=bar_total, desc="bare cast_rays", unit="ray") as bar:
        for m in models:
            scene = raycasting_scene(meshes[m.name])
            for slab in model_layout(m, meshes[m.name])[1].values():
                o, d, _ = slab.grid_rays()
                rays = np.concatenate([o, d], axis=-1).reshape(-1, 6).astype(np.float32)
                t = time.perf_counter()
                for i in range(0, len(rays), BATCH_RAYS):
                    scene.cast_rays(o3d.core.Tensor.from_numpy(rays[i:i + BATCH_RAYS]))
                spent += time.perf_counter() - t
                bar.update(len(rays))
    return spent
