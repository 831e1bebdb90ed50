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


def main(cfg: Config) -> int:
    import json

    from lftools.fields.bake import bake_model
    from lftools.errors import ConfigError
    from lftools.fields.container import Fields, write_fields
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import read_scene

    from .common import progress, save_config

    scene = read_scene(cfg.scene)
    names = cfg.models or list(scene.models)
    unknown = [n for n in names if n not in scene.models]
    if unknown:
        raise ConfigError(f"no model named {unknown[0]!r} in {cfg.scene.name}")
    models = [scene.models[n] for n in names]
    meshes = {m.name: load_mesh(m) for m in models}  # fail on a bad mesh before any work
    total = 0
    from lftools.fields.bake import model_box, make_slabs

    for m in models:
        c, h = model_box(*meshes[m.name].bounds)
        total += sum(s.rays for s in make_slabs(c, h, m.bake.slabs, m.bake.uv, m.bake.st, m.bake.st_distance).values())
    t0 = time.perf_counter()
    out = {}
    per_model = {}
    with progress(total=total, desc="bake rays", unit="ray") as bar:
        for m in models:
            bar.set_postfix_str(m.name)
            t = time.perf_counter()
            out[m.name] = bake_model(m, meshes[m.name], progress=bar.update)
            per_model[m.name] = {"seconds": time.perf_counter() - t, "rays": out[m.name].rays, "triangles": len(meshes[m.name].triangles)}
    seconds = time.perf_counter() - t0
    fields = Fields(models=out, scene_name=scene.name, attrs={"ambient": scene.ambient, "scene_file": str(cfg.scene)})
    write_fields(cfg.output, fields)
    stats = {"seconds": seconds, "rays": total, "rays_per_second": total / max(seconds, 1e-9), "models": per_model}
    if cfg.bare_cast:
        bare = bare_cast_seconds(models, meshes, out, bar_total=total)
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


def bare_cast_seconds(models, meshes, baked, bar_total: int) -> float:
    """Seconds of a bare RaycastingScene.cast_rays loop over exactly the rays the bake cast
    (rays generated before the clock starts: this is the ray casting alone)."""
    import numpy as np
    import open3d as o3d

    from lftools.fields.bake import BATCH_RAYS, raycasting_scene

    from .common import progress

    spent = 0.0
    with progress(total=bar_total, desc="bare cast_rays", unit="ray") as bar:
        for m in models:
            scene = raycasting_scene(meshes[m.name])
            for sf in baked[m.name].slabs.values():
                o, d, _ = sf.slab.grid_rays()
                rays = np.concatenate([o, d], axis=-1).reshape(-1, 6).astype(np.float32)
                t = time.perf_counter()
                for i in range(0, len(rays), BATCH_RAYS):
                    scene.cast_rays(o3d.core.Tensor.from_numpy(rays[i:i + BATCH_RAYS]))
                spent += time.perf_counter() - t
                bar.update(len(rays))
    return spent
