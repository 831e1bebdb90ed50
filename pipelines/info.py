"""Stage `info`: what a container holds. A fields container in the paper's accounting
(`lftools.fields.load.describe_fields`); a compressed container as its Table 1 rows
(`lftools.codec.table.container_table`): per model the storage (VQ or raw), K, sizes, rates."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

HELP = ("print what a container holds: a fields container's models, slabs, resolutions, rays, raw MB (5 B/ray, "
        "MB = 1e6 B), boundary MB (bits/8 B/ray); a compressed container's models, storage, K, sizes and rates")


@dataclass
class Config:
    POSITIONAL = ("file",)
    FLAGS = ("json",)

    file: Path
    """Fields container or compressed container (.h5)."""
    json: bool = False
    """Print JSON instead of a table."""


COMPRESSED_KEYS = ("object", "storage", "slabs", "uv", "st", "dim", "codewords", "vectors", "empty_blocks", "raw_mb",
                   "codebook_mb", "index_mb", "total_mb", "rate", "total_coded_mb", "rate_coded", "bits_per_index",
                   "entropy_bits", "psnr_field")
"""What `info --json` reports per model of a compressed container (Table 1's columns,
lftools.codec.table.COLUMNS, plus storage); the full table is `lftools table FILE`."""


def main(cfg: Config) -> int:
    from lftools.codec.container import COMPRESSED_FORMAT

    if container_format(cfg.file) == COMPRESSED_FORMAT:
        return compressed_info(cfg)
    from lftools.fields.container import read_fields
    from lftools.fields.load import describe_fields

    d = describe_fields(read_fields(cfg.file))
    if cfg.json:
        print(json.dumps(d, indent=2))
        return 0
    print(f"{cfg.file}: {d['format']} v{d['version']}, scene {d['scene']!r}")
    print(f"{'model':16s} {'slabs':>5s} {'uv':>9s} {'st':>7s} {'rays':>11s} {'raw MB':>8s} {'bnd MB':>8s}  diffuse")
    for m in d["models"]:
        print(f"{m['name']:16s} {m['slabs']:5d} {'x'.join(map(str, m['uv'])):>9s} {'x'.join(map(str, m['st'])):>7s} "
              f"{m['rays']:11d} {m['raw_mb']:8.2f} {m['boundary_mb']:8.2f}  {m['diffuse']}")
    print(f"{'total':16s} {'':5s} {'':9s} {'':7s} {sum(m['rays'] for m in d['models']):11d} {d['total_raw_mb']:8.2f} "
          f"{d['total_boundary_mb']:8.2f}")
    return 0


def container_format(path: Path) -> str | None:
    """The `format` root attribute of a container (its checksum verified before HDF5 parses
    it); None when it cannot be read (the fields reader then says why, in one line)."""
    from lftools.containers import container_format as read_format
    from lftools.errors import ContainerError

    try:
        return read_format(path)[0]
    except ContainerError:
        return None


def compressed_info(cfg: Config) -> int:
    from lftools.codec.container import read_compressed
    from lftools.codec.table import container_table

    cf = read_compressed(cfg.file)
    rows = container_table(cf)
    for r, cm in zip(rows, cf.models.values()):
        r["storage"] = "raw" if cm.raw else "vq"
    rows[-1]["storage"] = ""
    if cfg.json:
        d = {"scene": cf.scene_name, "format": cf.attrs.get("format"), "version": int(cf.attrs.get("version", 0)),
             "models": [{k: _finite(r.get(k)) for k in COMPRESSED_KEYS} for r in rows[:-1]],
             "total": {k: _finite(rows[-1].get(k)) for k in COMPRESSED_KEYS if k not in ("object", "storage")}}
        print(json.dumps(d, indent=2))
        return 0
    print(f"{cfg.file}: {cf.attrs.get('format')} v{int(cf.attrs.get('version', 0))}, scene {cf.scene_name!r}")
    print(f"{'model':16s} {'storage':>7s} {'slabs':>5s} {'uv':>9s} {'st':>7s} {'K':>6s} {'raw MB':>8s} {'VQ MB':>8s} "
          f"{'rate':>6s} {'coded MB':>9s} {'rate':>6s} {'bits/idx':>8s}")
    for r in rows:
        print(f"{r['object']:16s} {r['storage']:>7s} {r['slabs']:5d} {r['uv']:>9s} {r['st']:>7s} {_num(r['codewords'] or None, 'd'):>6s} "
              f"{r['raw_mb']:8.2f} {r['total_mb']:8.2f} {_num(r['rate'], '.1f'):>6s} {r['total_coded_mb']:9.2f} "
              f"{_num(r['rate_coded'], '.1f'):>6s} {_num(r['bits_per_index'], '.2f'):>8s}")
    print("MB = 1e6 B. VQ MB: the paper's fixed-length accounting (codebook + index); coded MB: the bytes stored. "
          "Every column: lftools table FILE.")
    return 0


def _num(v, spec: str) -> str:
    return "" if v is None else format(v, spec)


def _finite(v):
    """JSON has no infinity: a lossless PSNR (inf) is written "inf", as in the table CSV."""
    return "inf" if isinstance(v, float) and math.isinf(v) else v
