"""Stage `truth`: scene file → geometric ground-truth frames (out/truth/frame_NNNN.exr with
data layers, .png; optionally one animated WebP)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

HELP = "render the scene's frames from the posed meshes (open3d ray casting): the reference for every accuracy figure"


@dataclass
class Config:
    POSITIONAL = ("scene",)
    OUTPUTS = {"output": "folder", "animation": "file"}

    scene: Path
    """Scene file (TOML) to render."""
    output: Path = Path("out/truth")
    """Folder for frame_NNNN.exr (linear), frame_NNNN.png (sRGB) and config.json."""
    frames: list[int] | None = None
    """Render only these frame indices (default: all)."""
    half: bool = False
    """Store the EXR's RGB as 16-bit half floats instead of 32-bit floats (Z and id stay 32-bit)."""
    png: bool = True
    """Also write an 8-bit sRGB PNG per frame."""
    animation: Path | None = None
    """Also write the rendered frames as one looping animated WebP here (e.g. out/truth/animation.webp)."""
    animation_fps: float = 12.0
    """Frames per second of the animation."""
    animation_width: int | None = None
    """Scale the animation's frames to this width in pixels, aspect kept (default: the frames' own)."""


def frame_stem(index: int) -> str:
    """File stem of frame `index` (frame_0007); the light field renderer uses the same names."""
    return f"frame_{index:04d}"


def main(cfg: Config) -> int:
    import json
    import statistics

    from lftools.errors import ConfigError
    from lftools.render.frames import (check_animation_options, frame_attrs, frame_layers, to_srgb8, write_animation,
                                       write_exr, write_png)
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import read_scene
    from lftools.render.truth import TruthRenderer

    from .common import progress, save_config

    if cfg.animation is not None:  # refused now, not after every frame is rendered
        check_animation_options(fps=cfg.animation_fps, width=cfg.animation_width)
    scene = read_scene(cfg.scene)
    n = len(scene.frames)
    wanted = list(range(n)) if cfg.frames is None else list(dict.fromkeys(cfg.frames))
    bad = [i for i in wanted if not 0 <= i < n]
    if bad:
        raise ConfigError(f"frame {bad[0]} does not exist: {cfg.scene.name} has frames 0 to {n - 1}")
    used = sorted({o.model for i in wanted for o in scene.frames[i].objects})
    t0 = time.perf_counter()
    meshes = {name: load_mesh(scene.models[name]) for name in used}  # once, before any frame
    load_s = time.perf_counter() - t0
    renderer = TruthRenderer(scene, meshes)
    per_frame, shown = [], []
    with progress(total=len(wanted), desc="truth frames", unit="frame") as bar:
        for i in wanted:
            frame = scene.frames[i]
            res = renderer.render(frame)
            t = time.perf_counter()
            stem = cfg.output / frame_stem(frame.index)
            write_exr(stem.with_suffix(".exr"), res.rgb, frame_attrs(frame, seconds=res.seconds, renderer="truth",
                                                                     scene_name=scene.name),
                      half=cfg.half, layers=frame_layers(res, frame))
            srgb = to_srgb8(res.rgb)
            if cfg.png:
                write_png(stem.with_suffix(".png"), srgb)
            if cfg.animation is not None:
                shown.append(srgb)
            per_frame.append({"frame": frame.index, "ms": res.seconds * 1e3, "write_ms": (time.perf_counter() - t) * 1e3,
                              "triangles": res.extra["triangles"], "pixels_hit": int((res.object_id >= 0).sum()),
                              "stages_ms": {k: v * 1e3 for k, v in res.extra["timing"].items()}})
            bar.set_postfix_str(f"{res.seconds * 1e3:.0f} ms")
            bar.update(1)
    if cfg.animation is not None:
        write_animation(cfg.animation, shown, fps=cfg.animation_fps, width=cfg.animation_width)
    ms = [f["ms"] for f in per_frame]
    summary = {"frames": len(ms), "ms_per_frame": statistics.fmean(ms) if ms else 0.0,
               "median_ms": statistics.median(ms) if ms else 0.0, "mesh_load_s": load_s,
               "resolution": list(scene.frames[wanted[0]].camera.resolution) if wanted else None}
    save_config(cfg, cfg.output / "config.json", stats={**summary, "per_frame": per_frame})
    print(json.dumps({"output": str(cfg.output), "frames": len(ms), "ms_per_frame": round(summary["ms_per_frame"], 1),
                      "median_ms": round(summary["median_ms"], 1)}))
    return 0
