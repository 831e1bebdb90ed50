"""Stage `render`: light field container (fields or compressed) + scene → frames (EXR with
data layers, PNG; optionally one animated WebP). The scene's mesh files are not read and
need not exist."""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

HELP = "render the scene's frames from light fields alone (no mesh is read)"


@dataclass
class Config:
    POSITIONAL = ("container", "scene")
    OUTPUTS = {"output": "folder", "animation": "file"}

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
    half: bool = False
    """Store the EXR's RGB as 16-bit half floats instead of 32-bit floats (Z and id stay 32-bit)."""
    animation: Path | None = None
    """Also write the rendered frames as one looping animated WebP here (e.g. out/frames/animation.webp)."""
    animation_fps: float = 12.0
    """Frames per second of the animation."""
    animation_width: int | None = None
    """Scale the animation's frames to this width in pixels, aspect kept (default: the frames' own)."""
    coverage: str = "auto"
    """Hit decision at silhouettes: auto (the baked signed distance where the fields have
    boundary data, the paper's coverage where not) or classic (always the paper's)."""
    pinhole: str = "march"
    """Lookup in 1x1 st slabs: march (ray-march the depth image, other slabs as fallback) or classic."""
    cache_mb: float | None = None
    """Compressed container (version 4), numba engine: MB of decoded chunks kept between frames
    (least recently used dropped first; a frame's own chunks are always decoded); default
    lftools.codec.access.CACHE_MB."""


def main(cfg: Config) -> int:
    from lftools.fields.load import load_light_fields
    from lftools.render.frames import (check_animation_options, frame_attrs, frame_layers, to_srgb8, write_animation,
                                       write_exr, write_png)
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.scene.model import read_scene
    from lftools.scene.selection import frame_indices

    from .common import progress, save_config

    if cfg.animation is not None:  # refused now, not after every frame is rendered
        check_animation_options(fps=cfg.animation_fps, width=cfg.animation_width)
    scene = read_scene(cfg.scene, check_meshes=False)  # poses, lights, camera: no mesh is read
    t = time.perf_counter()
    # numba: a compressed container of version 4 decoded chunk by chunk as frames read it, a
    # fields container read straight into the renderer's layout (the renderer copies nothing)
    fields = load_light_fields(cfg.container, chunked=cfg.engine == "numba", cache_mb=cfg.cache_mb, packed=cfg.engine == "numba")
    load_s = time.perf_counter() - t
    t = time.perf_counter()
    renderer = make_renderer(fields, scene.object_models, scene.ambient, RenderOptions(interp=cfg.interp, coverage=cfg.coverage, pinhole=cfg.pinhole), engine=cfg.engine)
    build_s = time.perf_counter() - t
    times, shown = [], []
    for i in progress(frame_indices(scene, cfg.frames), desc="render frames", unit="frame"):
        fr = scene.frames[i]
        res = renderer.render(fr)
        times.append(res.seconds)
        stem = cfg.output / f"frame_{i:04d}"
        write_exr(stem.with_suffix(".exr"), res.rgb,
                  frame_attrs(fr, seconds=res.seconds, renderer=f"lightfield/{cfg.interp}", scene_name=scene.name),
                  half=cfg.half, layers=frame_layers(res, fr))
        srgb = to_srgb8(res.rgb)
        write_png(stem.with_suffix(".png"), srgb)
        if cfg.animation is not None:
            shown.append(srgb)
    if cfg.animation is not None:
        write_animation(cfg.animation, shown, fps=cfg.animation_fps, width=cfg.animation_width)
    import numpy as np

    # The first frame pays for loading the numba kernels from their cache, or for compiling
    # them when the cache is cold: it is reported apart from the steady state.
    steady = times[1:] or times
    # warm start: from opening the container to the first frame's pixels (load + renderer +
    # first frame; with numba's cache warm, the first frame loads the kernels from it)
    stats = {"load_seconds": load_s, "renderer_seconds": build_s, "first_frame_ms": 1000 * times[0] if times else None,
             "ms_per_frame_median": 1000 * float(np.median(steady)) if steady else None, "frames": len(times),
             "warm_start_seconds": load_s + build_s + times[0] if times else None}
    compiled = getattr(renderer, "kernels_compiled", None)
    if compiled is not None:
        stats["kernels_compiled"] = compiled()
    if getattr(renderer, "cache", None) is not None:  # chunks decoded on demand (lftools.render.access)
        stats["chunks"] = {**renderer.cache.stats, "total": len(renderer.cache.chunks)}
    save_config(cfg, cfg.output / "render.config.json", stats=stats)
    print(json.dumps({"output": str(cfg.output), **{k: round(v, 2) if isinstance(v, float) else v for k, v in stats.items()}}))
    return 0
