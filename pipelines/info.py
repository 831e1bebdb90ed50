"""Stage `info`: what a fields container holds, in the paper's accounting
(`lftools.fields.load.describe_fields`)."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

HELP = "print what a container holds: models, slabs, resolutions, rays, raw MB (5 B/ray, MB = 1e6 B)"


@dataclass
class Config:
    POSITIONAL = ("file",)
    FLAGS = ("json",)

    file: Path
    """Fields container (.h5)."""
    json: bool = False
    """Print JSON instead of a table."""


def main(cfg: Config) -> int:
    from lftools.fields.container import read_fields
    from lftools.fields.load import describe_fields

    d = describe_fields(read_fields(cfg.file))
    if cfg.json:
        print(json.dumps(d, indent=2))
        return 0
    print(f"{cfg.file}: {d['format']} v{d['version']}, scene {d['scene']!r}")
    print(f"{'model':16s} {'slabs':>5s} {'uv':>9s} {'st':>7s} {'rays':>11s} {'raw MB':>8s}  diffuse")
    for m in d["models"]:
        print(f"{m['name']:16s} {m['slabs']:5d} {'x'.join(map(str, m['uv'])):>9s} {'x'.join(map(str, m['st'])):>7s} "
              f"{m['rays']:11d} {m['raw_mb']:8.2f}  {m['diffuse']}")
    print(f"{'total':16s} {'':5s} {'':9s} {'':7s} {sum(m['rays'] for m in d['models']):11d} {d['total_raw_mb']:8.2f}")
    return 0
