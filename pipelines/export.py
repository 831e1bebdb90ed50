"""Stage `export`: fields or compressed container → per model and slab, a folder of
sub-aperture views in the HCI 4D light field layout (formats/export.md)."""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

HELP = ("write every slab as sub-aperture views other light field tools read (HCI 4D layout: PNG/EXR views, "
        "PFM depth and disparity, coverage masks, parameters.cfg, manifest.json)")


@dataclass
class Config:
    POSITIONAL = ("input",)
    OUTPUTS = {"output": "folder"}

    input: Path
    """Fields container (out/fields.h5) or compressed container (out/compressed.h5, decoded)."""
    output: Path = Path("out/export")
    """Folder to write: OUTPUT/<model>/<slab folder>/ per slab (px nx py ny pz nz)."""
    models: list[str] | None = None
    """Export only these models (default: all)."""
    slabs: list[str] | None = None
    """Export only these slabs, by name (+z) or folder name (nx: a leading '-' reads as an option) (default: all)."""
    format: Literal["hci", "views"] = "hci"
    """Layout: hci (the HCI benchmark's file names, one folder) or views (one folder per kind)."""
    previews: bool = True
    """Also write preview_views.png (a contact sheet) and preview_epi.png (an EPI) per slab."""


def main(cfg: Config) -> int:
    from lftools.errors import ConfigError
    from lftools.export.files import LAYOUTS, SLAB_DIRS, sha256_file, write_slab_export
    from lftools.fields.load import load_light_fields
    from lftools.export.views import hci_parameters, slab_views

    from .common import progress, save_config

    if cfg.format not in LAYOUTS:
        raise ConfigError(f"--format {cfg.format!r}: expected one of {', '.join(LAYOUTS)}")
    by_dir = {d: s for s, d in SLAB_DIRS.items()}
    bad = [s for s in cfg.slabs or () if s not in SLAB_DIRS and s not in by_dir]
    if bad:
        raise ConfigError(f"--slabs {bad[0]!r}: expected slab names ({' '.join(SLAB_DIRS)}) or folder names "
                          f"({' '.join(by_dir)})")
    wanted = {by_dir.get(s, s) for s in cfg.slabs or ()}
    t0 = time.perf_counter()
    fields = load_light_fields(cfg.input)
    names = cfg.models or list(fields.models)
    unknown = [n for n in names if n not in fields.models]
    if unknown:
        raise ConfigError(f"no model named {unknown[0]!r} in {cfg.input.name} (it has {', '.join(fields.models)})")
    todo = [(m, s) for m in names for s in fields.models[m].slabs if not wanted or s in wanted]
    if not todo:
        raise ConfigError(f"none of the models {', '.join(names)} has a slab among {' '.join(cfg.slabs or ())}")
    source = {"path": str(cfg.input), "name": cfg.input.name, "format": fields.attrs.get("format"),
              "version": int(fields.attrs.get("version", 0)), "tool": fields.attrs.get("tool"),
              "scene": fields.scene_name, "sha256": sha256_file(cfg.input)}
    per_slab = {}
    total = sum(fields.models[m].slabs[s].slab.st_res[0] * fields.models[m].slabs[s].slab.st_res[1] for m, s in todo)
    with progress(total=total, desc="export views", unit="view") as bar:
        for m, s in todo:
            bar.set_postfix_str(f"{m} {s}")
            views = slab_views(fields.models[m].slabs[s])
            params = hci_parameters(views, scene=fields.scene_name, model=m, slab=s)
            folder = cfg.output / m / SLAB_DIRS[s]
            manifest = write_slab_export(folder, views, layout=cfg.format, parameters=params, source=source, model=m,
                                         previews=cfg.previews, progress=bar.update)
            per_slab[f"{m}/{s}"] = {"folder": str(folder), "views": views.geometry.rows * views.geometry.cols,
                                    "files": len(manifest["files"]), "disparity_range": manifest["disparity"]["range"]}
    seconds = time.perf_counter() - t0
    save_config(cfg, cfg.output / "export.config.json", stats={"seconds": seconds, "slabs": per_slab})
    print(json.dumps({"output": str(cfg.output), "slabs": len(per_slab), "views": total,
                      "files": sum(v["files"] for v in per_slab.values()), "seconds": round(seconds, 2)}))
    return 0
