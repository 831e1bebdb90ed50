"""Stage `info`: what a fields (or compressed) container holds, in the paper's accounting."""
from __future__ import annotations

import json
from pathlib import Path

HELP = "print what a container holds: models, slabs, resolutions, rays, raw MB (5 B/ray, MB = 1e6 B)"


def add_arguments(p):
    p.add_argument("file", type=Path, help="fields container (.h5)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def describe(fields) -> dict:
    models = []
    for name, mf in fields.models.items():
        first = next(iter(mf.slabs.values())).slab
        models.append({"name": name, "slabs": len(mf.slabs), "slab_names": list(mf.slabs),
                       "uv": list(first.uv_res), "st": list(first.st_res), "rays": mf.rays,
                       "bytes_per_ray": mf.bytes_per_ray, "raw_mb": mf.rays * 5 / 1e6,
                       "stored_mb": mf.raw_bytes / 1e6, "diffuse": mf.diffuse_kind,
                       "half_extents_m": [round(float(x), 4) for x in mf.half]})
    return {"scene": fields.scene_name, "format": fields.attrs.get("format"), "version": int(fields.attrs.get("version", 0)),
            "models": models, "total_raw_mb": sum(m["raw_mb"] for m in models)}


def run(ns):
    from lftools.fields.container import read_fields

    d = describe(read_fields(ns.file))
    if ns.json:
        print(json.dumps(d, indent=2))
        return 0
    print(f"{ns.file}: {d['format']} v{d['version']}, scene {d['scene']!r}")
    print(f"{'model':16s} {'slabs':>5s} {'uv':>9s} {'st':>7s} {'rays':>11s} {'raw MB':>8s}  diffuse")
    for m in d["models"]:
        print(f"{m['name']:16s} {m['slabs']:5d} {'x'.join(map(str, m['uv'])):>9s} {'x'.join(map(str, m['st'])):>7s} "
              f"{m['rays']:11d} {m['raw_mb']:8.2f}  {m['diffuse']}")
    print(f"{'total':16s} {'':5s} {'':9s} {'':7s} {sum(m['rays'] for m in d['models']):11d} {d['total_raw_mb']:8.2f}")
    return 0
