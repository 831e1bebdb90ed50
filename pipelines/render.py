"""Stage `render`: light field container (fields or compressed) + scene → frames (EXR, PNG)."""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

HELP = "render the scene's frames from light fields alone (no mesh is read)"


@dataclass
class Config:
    container: Path
    """Fields container (out/fields.h5) or compressed container (out/compressed.h5)."""
    scene: Path
    """Scene file: poses, lights and camera per frame (its meshes are not read)."""
    output: Path = Path("out/frames")
    """Folder for frame_NNNN.exr (linear) and frame_NNNN.png (sRGB)."""
    interp: str = "quadrilinear"
    """Interpolation: nearest, bilinear-uv, quadrilinear, depth-corrected."""
    engine: str = "numba"
    """Render engine: numba (fast) or numpy (the reference)."""
    frames: list[int] | None = None
    """Frame indices to render (default: all)."""


def add_arguments(p):
    p.add_argument("container", type=Path, help="fields or compressed container")
    p.add_argument("scene", type=Path, help="scene file (poses, lights, camera per frame)")
    p.add_argument("-o", "--output", type=Path, default=Config.output, help="output folder")
    p.add_argument("--interp", default=Config.interp, help="nearest | bilinear-uv | quadrilinear | depth-corrected")
    p.add_argument("--engine", default=Config.engine, help="numba (fast) | numpy (the reference)")
    p.add_argument("--frames", type=int, nargs="+", default=None, help="frame indices (default: all)")


def run(ns):
    return main(Config(container=ns.container, scene=ns.scene, output=ns.output, interp=ns.interp, engine=ns.engine, frames=ns.frames))


def load_light_fields(path):
    """Fields from a fields container, or decoded from a compressed container (at load)."""
    from lftools.containers import container_format
    from lftools.fields.container import ContainerError, read_fields

    path = Path(path)
    try:
        # not h5py.File: the checksum must be verified before HDF5 parses the file
        fmt, _ = container_format(path)
    except ContainerError:
        return read_fields(path)  # raises the one-line ContainerError
    if fmt == "lftools-compressed":
        from lftools.codec.container import decode_compressed

        return decode_compressed(path)
    if fmt != "lftools-fields":
        raise ContainerError(f"{path.name}: neither a fields nor a compressed container (format {fmt!r})")
    return read_fields(path)


def frame_indices(scene, wanted):
    from lftools.errors import ConfigError

    n = len(scene.frames)
    if wanted is None:
        return list(range(n))
    bad = [i for i in wanted if not 0 <= i < n]
    if bad:
        raise ConfigError(f"frame {bad[0]} does not exist (the scene has {n} frames)")
    return list(wanted)


def main(cfg: Config) -> int:
    from lftools.render.frames import frame_attrs, write_exr, write_png
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.scene.model import read_scene

    from .common import progress, save_config

    scene = read_scene(cfg.scene)
    t = time.perf_counter()
    fields = load_light_fields(cfg.container)
    load_s = time.perf_counter() - t
    renderer = make_renderer(fields, scene.object_models, scene.ambient, RenderOptions(interp=cfg.interp), engine=cfg.engine)
    times = []
    for i in progress(frame_indices(scene, cfg.frames), desc="render frames", unit="frame"):
        fr = scene.frames[i]
        res = renderer.render(fr)
        times.append(res.seconds)
        stem = cfg.output / f"frame_{i:04d}"
        write_exr(stem.with_suffix(".exr"), res.rgb,
                  frame_attrs(fr, seconds=res.seconds, renderer=f"lightfield/{cfg.interp}", scene_name=scene.name))
        write_png(stem.with_suffix(".png"), res.rgb)
    import numpy as np

    stats = {"load_seconds": load_s, "ms_per_frame_median": 1000 * float(np.median(times)), "frames": len(times)}
    save_config(cfg, cfg.output / "render.config.json", stats=stats)
    print(json.dumps({"output": str(cfg.output), **{k: round(v, 2) for k, v in stats.items()}}))
    return 0
