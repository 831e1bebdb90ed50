"""Stage `scene`: write a built-in scene (meshes as PLY or OBJ + scene.toml) into a folder.

``lftools scene benchmark -o out/scenes/benchmark`` writes ``meshes/<model>.ply`` (binary
PLY with vertex normals and linear vertex colours) and ``scene.toml`` (formats/scene.md),
then ``scene.config.json`` beside them for provenance. A mesh with a texture image is
written as ``meshes/<model>.obj`` with its ``.mtl`` and ``.png`` (`map_Kd`). The scenes are
built in memory by lftools/scene/builtin.py (benchmark) and lftools/scene/corpus.py (the
corpus: room, closeup, far_object, textured, crowd, tilted, fly_through, light_between);
this stage only writes them.
"""
from __future__ import annotations

import typing
from dataclasses import dataclass
from pathlib import Path

HELP = ("write a built-in scene (benchmark: the paper's room with a walking girl; or a corpus scene) "
        "as meshes + scene.toml")


def _scene_names() -> tuple:
    from lftools.scene.corpus import CORPUS

    return ("benchmark",) + tuple(CORPUS)


SCENES = _scene_names()
SceneName = typing.Literal[SCENES]


@dataclass
class Config:
    POSITIONAL = ("name",)
    METAVAR = {"resolution": ("W", "H")}
    OUTPUTS = {"output": "folder"}

    name: SceneName = "benchmark"
    """Built-in scene to write (benchmark, or a corpus scene: lftools/scene/corpus.py)."""
    output: Path = Path("out/scenes/benchmark")
    """Folder to write scene.toml and meshes/ into."""
    frames: int | None = None
    """Animation length in frames (default: the scene's own; the benchmark's 24, as the paper's walk)."""
    resolution: tuple[int, int] | None = None
    """Camera resolution (width, height) in pixels (default: the scene's own; the benchmark's 320×240)."""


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


def write_obj(path: Path, mesh) -> None:
    """A MeshData with a texture image as OBJ (positions, per-corner texture coordinates,
    vertex normals) + MTL (`map_Kd`) + PNG beside it, each atomically; the PNG is written
    first, the OBJ last, so that a complete OBJ always finds its material and image.

    The image's row 0 is v = 0 (lftools.scene.meshes._sample_bilinear), the bottom row of
    the file in OBJ's v-up convention: it is flipped on write, as open3d flips it on read."""
    import numpy as np
    from PIL import Image

    from lftools.atomic import atomic_path, atomic_write_text

    path = Path(path)
    png, mtl = path.with_suffix(".png"), path.with_suffix(".mtl")
    img = np.clip(np.rint(np.asarray(mesh.texture)[::-1] * 255), 0, 255).astype(np.uint8)
    with atomic_path(png) as tmp:
        Image.fromarray(img).save(tmp, format="PNG")
    atomic_write_text(mtl, f"newmtl surface\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nmap_Kd {png.name}\n")
    v, f, uv = mesh.vertices, mesh.triangles, mesh.uvs.reshape(-1, 2)
    lines = [f"mtllib {mtl.name}"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    lines += [f"vt {a:.9g} {b:.9g}" for a, b in uv]
    if mesh.normals is not None:
        lines += [f"vn {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.normals]
    lines.append("usemtl surface")
    for k, tri in enumerate(f):  # OBJ indices are 1-based; texture coordinates are per corner
        if mesh.normals is not None:
            lines.append("f " + " ".join(f"{i + 1}/{3 * k + c + 1}/{i + 1}" for c, i in enumerate(tri)))
        else:
            lines.append("f " + " ".join(f"{i + 1}/{3 * k + c + 1}" for c, i in enumerate(tri)))
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_mesh(folder: Path, name: str, mesh) -> Path:
    """Write `mesh` into `folder` as NAME.obj (with a texture image) or NAME.ply; returns the path."""
    if mesh.texture is not None and mesh.uvs is not None:
        write_obj(folder / f"{name}.obj", mesh)
        return folder / f"{name}.obj"
    write_ply(folder / f"{name}.ply", mesh)
    return folder / f"{name}.ply"


def main(cfg: Config) -> int:
    import json

    from lftools.errors import ConfigError
    from lftools.scene.builtin import build_benchmark
    from lftools.scene.corpus import build_corpus_scene
    from lftools.scene.model import write_scene

    from .common import progress, save_config

    if cfg.name not in SCENES:
        raise ConfigError(f"no built-in scene named {cfg.name!r} (known: {', '.join(SCENES)})")
    if cfg.frames is not None and cfg.frames < 2:
        raise ConfigError(f"--frames must be >= 2, got {cfg.frames}")
    if cfg.resolution is not None and (len(cfg.resolution) != 2 or min(cfg.resolution) < 1):
        raise ConfigError(f"--resolution needs two positive integers, got {cfg.resolution}")
    if cfg.name == "benchmark":
        kw = {k: v for k, v in (("frames", cfg.frames), ("resolution", None if cfg.resolution is None else tuple(cfg.resolution)))
              if v is not None}
        doc, meshes = build_benchmark(**kw)
    else:
        doc, meshes = build_corpus_scene(cfg.name, frames=cfg.frames, resolution=cfg.resolution)
    out = Path(cfg.output)
    with progress(total=len(meshes), desc="write meshes", unit="mesh") as bar:
        for name, mesh in meshes.items():
            write_mesh(out / "meshes", name, mesh)
            bar.update(1)
    write_scene(out / "scene.toml", doc)  # validates against formats/scene.schema.json first
    n_tri = {name: int(len(m.triangles)) for name, m in meshes.items()}
    save_config(cfg, out / "scene.config.json", triangles=n_tri, objects=len(doc["objects"]), frames=len(doc["frames"]))
    print(json.dumps({"output": str(out / "scene.toml"), "models": len(meshes), "objects": len(doc["objects"]),
                      "frames": len(doc["frames"]), "triangles": sum(n_tri.values())}))
    return 0
