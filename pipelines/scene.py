"""Stage `scene`: write a built-in scene (meshes as PLY + scene.toml) into a folder.

``lftools scene benchmark -o out/scenes/benchmark`` writes ``meshes/<model>.ply`` (binary
PLY with vertex normals and linear vertex colours) and ``scene.toml`` (formats/scene.md),
then ``scene.config.json`` beside them for provenance. The scene itself is built in memory
by lftools/scene/builtin.py; this stage only writes it.
"""
from __future__ import annotations

import typing
from dataclasses import dataclass
from pathlib import Path

HELP = "write a built-in scene (benchmark: the paper's room with a walking girl) as PLY meshes + scene.toml"
SceneName = typing.Literal["benchmark"]
SCENES = typing.get_args(SceneName)


@dataclass
class Config:
    POSITIONAL = ("name",)
    METAVAR = {"resolution": ("W", "H")}

    name: SceneName = "benchmark"
    """Built-in scene to write."""
    output: Path = Path("out/scenes/benchmark")
    """Folder to write scene.toml and meshes/ into."""
    frames: int = 24
    """Animation length in frames (the paper's figures are 320×240 frames of a walk)."""
    resolution: tuple[int, int] = (320, 240)
    """Camera resolution (width, height) in pixels."""


def write_ply(path: Path, mesh) -> None:
    """A MeshData as binary PLY with vertex normals and colours, atomically."""
    import numpy as np
    import open3d as o3d

    from lftools.atomic import atomic_path

    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.triangles.astype(np.int32)))
    if mesh.normals is not None:
        m.vertex_normals = o3d.utility.Vector3dVector(mesh.normals)
    if mesh.colors is not None:
        m.vertex_colors = o3d.utility.Vector3dVector(mesh.colors)
    with atomic_path(path) as tmp:
        ply = tmp.with_suffix(".ply")  # open3d picks the writer by the suffix
        if not o3d.io.write_triangle_mesh(str(ply), m, write_ascii=False, compressed=False, print_progress=False):
            raise OSError(f"open3d could not write {path}")
        ply.replace(tmp)


def main(cfg: Config) -> int:
    import json

    from lftools.scene.builtin import build_benchmark
    from lftools.errors import ConfigError
    from lftools.scene.model import write_scene

    from .common import progress, save_config

    if cfg.name not in SCENES:
        raise ConfigError(f"no built-in scene named {cfg.name!r} (known: {', '.join(SCENES)})")
    if cfg.frames < 2:
        raise ConfigError(f"--frames must be >= 2, got {cfg.frames}")
    if len(cfg.resolution) != 2 or min(cfg.resolution) < 1:
        raise ConfigError(f"--resolution needs two positive integers, got {cfg.resolution}")
    doc, meshes = build_benchmark(frames=cfg.frames, resolution=tuple(cfg.resolution))
    out = Path(cfg.output)
    with progress(total=len(meshes), desc="write meshes", unit="mesh") as bar:
        for name, mesh in meshes.items():
            write_ply(out / "meshes" / f"{name}.ply", mesh)
            bar.update(1)
    write_scene(out / "scene.toml", doc)  # validates against formats/scene.schema.json first
    n_tri = {name: int(len(m.triangles)) for name, m in meshes.items()}
    save_config(cfg, out / "scene.config.json", triangles=n_tri, objects=len(doc["objects"]), frames=len(doc["frames"]))
    print(json.dumps({"output": str(out / "scene.toml"), "models": len(meshes), "objects": len(doc["objects"]),
                      "frames": len(doc["frames"]), "triangles": sum(n_tri.values())}))
    return 0
