"""What the boundary data cost a bake: every model of a scene baked without and with it, in one
process, paired (docs/design.md §10):

    python -m lftools.experiments.boundary_cost [SCENE] [--json OUT]

Per model the bake of all its slabs with `boundary_bits = 0` and with the scene's own setting
(8 by default), which of the two goes first alternating model by model, after the numba
kernels have been compiled on a tiny model; then the totals, their ratio, the load average
before and after, and the raw bytes with the boundary's share. Times are wall-clock seconds
(`time.perf_counter`); on a shared machine quote the ratio.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

SCENE = Path("out/scenes/benchmark/scene.toml")


def _warm_up() -> None:
    """Compile the bake's and the boundary bake's numba kernels (cached on disk after the first run)."""
    from lftools.fields.bake import bake_model
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import BakeSettings, Model

    m = Model("warm", procedural={"kind": "sphere", "radius": 0.3, "resolution": 12},
              bake=BakeSettings(slabs=("+x",), uv=(8, 8), st=(2, 2)))
    bake_model(m, load_mesh(m))


def paired_bake_seconds(scene) -> dict:
    """{models: [{name, rays, without_s, with_s, raw_bytes, boundary_bytes}], without_s,
    with_s, ratio, raw_bytes, boundary_bytes} for every model of `scene` (a read Scene)."""
    from lftools.fields.bake import bake_model
    from lftools.scene.meshes import load_mesh

    rows = []
    for k, m in enumerate(scene.models.values()):
        mesh = load_mesh(m)
        runs = [(replace(m, bake=replace(m.bake, boundary_bits=0)), "without_s"), (m, "with_s")]
        row = {"name": m.name}
        for model, key in runs if k % 2 == 0 else runs[::-1]:
            t = time.perf_counter()
            mf = bake_model(model, mesh)
            row[key] = time.perf_counter() - t
            if key == "with_s":
                row.update(rays=mf.rays, raw_bytes=mf.raw_bytes, boundary_bytes=mf.boundary_bytes)
        rows.append(row)
    out = {k: sum(r[k] for r in rows) for k in ("without_s", "with_s", "raw_bytes", "boundary_bytes")}
    return {"models": rows, **out, "ratio": out["with_s"] / out["without_s"]}


def main(argv=None) -> int:
    from lftools.scene.model import read_scene

    p = argparse.ArgumentParser(prog="python -m lftools.experiments.boundary_cost", description=__doc__.splitlines()[0])
    p.add_argument("scene", type=Path, nargs="?", default=SCENE)
    p.add_argument("--json", type=Path, help="also write the figures here")
    ns = p.parse_args(argv)
    scene = read_scene(ns.scene)
    _warm_up()
    load = [os.getloadavg()]
    d = paired_bake_seconds(scene)
    load.append(os.getloadavg())
    d["load_before_after"] = [[round(x, 2) for x in la] for la in load]
    for r in d["models"]:
        print(f"{r['name']:16s} {r['rays']:10d} rays  without {r['without_s']:7.2f} s  with {r['with_s']:7.2f} s  "
              f"{r['with_s'] / r['without_s']:.2f}x")
    print(f"total without {d['without_s']:.1f} s, with {d['with_s']:.1f} s: {d['ratio']:.2f}x; load (1, 5, 15 min) "
          f"before {d['load_before_after'][0]}, after {d['load_before_after'][1]}")
    print(f"raw {d['raw_bytes'] / 1e6:.1f} MB, of which boundary {d['boundary_bytes'] / 1e6:.1f} MB "
          f"(+{100 * d['boundary_bytes'] / (d['raw_bytes'] - d['boundary_bytes']):.1f}%)")
    if ns.json:
        from lftools.atomic import atomic_write_text

        atomic_write_text(ns.json, json.dumps(d, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
