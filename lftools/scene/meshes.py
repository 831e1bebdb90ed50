"""Meshes and surface attributes at a hit: shading normal and albedo.

The numpy bake and the ground truth call `surface_at`; the numba bake
(`lftools.fields.bake_kernels`) calls the scalar functions that `surface_at` runs over its
arrays (`lftools.shading`: barycentric interpolation, shading and face normals, the solid
texture), so all three agree on shading normals and albedo by construction (docs/design.md §4:
interpolated vertex normals when the mesh has them, else face normals; albedo = vertex
colour or texture image or model colour, times the procedural solid texture).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lftools import shading
from lftools.scene.model import Model, Texture
from lftools.errors import MeshError




@dataclass(frozen=True)
class MeshData:
    """A triangle mesh in model coordinates (metres).

    vertices: (V, 3) float64; triangles: (F, 3) int64 vertex indices;
    normals: (V, 3) unit vertex normals or None (then face normals are used);
    colors: (V, 3) linear albedo in [0, 1] or None;
    uvs: (F, 3, 2) texture coordinates per triangle corner or None; texture: (H, W, 3) in [0, 1] or None.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    uvs: np.ndarray | None = None
    texture: np.ndarray | None = None

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit face normals, (v1 - v0) × (v2 - v0) normalised (`lftools.shading.face_normal`)."""
        return shading.face_normal_array(np.asarray(self.vertices, np.float64), self.triangles)


def _from_legacy(mesh, name: str) -> MeshData:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.triangles, dtype=np.int64)
    if len(v) == 0 or len(f) == 0:
        raise MeshError(f"{name}: mesh is empty (no vertices or no triangles)")
    if not np.all(np.isfinite(v)):
        raise MeshError(f"{name}: mesh has non-finite (NaN or infinite) vertex coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"{name}: triangle indices out of range")
    area = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    keep = area > 1e-14 * max(float(np.ptp(v, axis=0).max()) ** 2, 1e-300)
    if not keep.any():
        raise MeshError(f"{name}: every triangle has zero area")
    f = f[keep]  # zero-area faces carry no surface and would give NaN normals
    normals = colors = uvs = texture = None
    if mesh.has_vertex_normals():
        normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        ln = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = None if not np.all(np.isfinite(normals)) or (ln < 1e-12).any() else normals / ln
    if mesh.has_vertex_colors():
        colors = np.clip(np.asarray(mesh.vertex_colors, dtype=np.float64), 0, 1)
    if mesh.has_triangle_uvs() and len(mesh.textures) > 0:
        # open3d's OBJ reader puts an empty image first (the default material) and points
        # triangles at theirs through triangle_material_ids: use the non-empty ones in use.
        ids = np.asarray(mesh.triangle_material_ids) if mesh.has_triangle_material_ids() else np.zeros(len(f), int)
        used = sorted({int(i) for i in np.unique(ids) if 0 <= i < len(mesh.textures) and not mesh.textures[int(i)].is_empty()})
        if not used and not mesh.textures[0].is_empty():
            used = [0]
        if len(used) > 1:
            raise MeshError(f"{name}: uses {len(used)} texture images; lftools reads one per mesh (bake them into one atlas)")
        if used:
            uvs = np.asarray(mesh.triangle_uvs, dtype=np.float64).reshape(-1, 3, 2)[keep]
            img = np.asarray(mesh.textures[used[0]])
            img = img[..., None] if img.ndim == 2 else img  # grey images
            texture = np.repeat(img[..., :1], 3, axis=-1) if img.shape[-1] == 1 else img[..., :3]
            texture = texture.astype(np.float64) / (255.0 if img.dtype == np.uint8 else 65535.0 if img.dtype == np.uint16 else 1.0)
    return MeshData(v, f, normals, colors, uvs, texture)


def procedural_mesh(spec: dict):
    """An open3d legacy TriangleMesh for a built-in shape (formats/scene.md, 'procedural')."""
    import open3d as o3d

    kind = spec["kind"]
    res = int(spec.get("resolution", 24))
    if kind == "sphere":
        m = o3d.geometry.TriangleMesh.create_sphere(radius=spec["radius"], resolution=res)
    elif kind == "box":
        sx, sy, sz = spec["size"]
        m = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
        m.translate((-sx / 2, -sy / 2, -sz / 2))
        m = _split_box_faces(m)
    elif kind == "plane":
        sx, sy = spec["size"][:2]
        # A plane in z = 0 facing +z, two triangles per grid cell.
        n = max(1, res)
        xs, ys = np.linspace(-sx / 2, sx / 2, n + 1), np.linspace(-sy / 2, sy / 2, n + 1)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        verts = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
        idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts), o3d.utility.Vector3iVector(tris))
        m.vertex_normals = o3d.utility.Vector3dVector(np.tile([0.0, 0.0, 1.0], (len(verts), 1)))
        return m
    elif kind == "cylinder":
        m = o3d.geometry.TriangleMesh.create_cylinder(radius=spec["radius"], height=spec["length"], resolution=res, split=max(1, res // 4))
        # open3d builds it along z; along y like the capsule (formats/scene.md)
        m.rotate(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]), center=(0.0, 0.0, 0.0))
    elif kind == "capsule":
        m = _capsule(spec["radius"], spec["length"], res)
    else:  # guarded by the schema
        raise MeshError(f"unknown procedural kind {kind!r}")
    m.compute_vertex_normals()
    return m


def _split_box_faces(m):
    """Give each box face its own vertices so that vertex normals are the face normals."""
    import open3d as o3d

    v = np.asarray(m.vertices)[np.asarray(m.triangles)].reshape(-1, 3)
    tris = np.arange(len(v)).reshape(-1, 3)
    out = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(tris))
    fn = shading.face_normal_array(v, tris)
    out.vertex_normals = o3d.utility.Vector3dVector(np.repeat(fn, 3, axis=0))
    return out


def _capsule(radius: float, length: float, res: int):
    """A capsule along y, centred at the origin: cylinder of `length` plus two hemispheres."""
    import open3d as o3d

    n_lat = max(4, res // 2)
    # Profile from bottom pole to top pole, then revolve.
    phis = np.linspace(-np.pi / 2, np.pi / 2, 2 * n_lat + 1)
    prof_r = radius * np.cos(phis)
    prof_y = radius * np.sin(phis) + np.where(phis >= 0, length / 2, -length / 2)
    # duplicate the equator ring so that the cylinder has its own band
    mid = n_lat
    prof_r = np.insert(prof_r, mid + 1, prof_r[mid])
    prof_y = np.insert(prof_y, mid + 1, length / 2)
    prof_y[mid] = -length / 2
    thetas = np.linspace(0, 2 * np.pi, res, endpoint=False)
    verts = np.stack([prof_r[:, None] * np.cos(thetas), np.broadcast_to(prof_y[:, None], (len(prof_r), res)),
                      prof_r[:, None] * np.sin(thetas)], axis=-1).reshape(-1, 3)
    rows = len(prof_r)
    idx = np.arange(rows * res).reshape(rows, res)
    a = idx[:-1]; b = np.roll(idx[:-1], -1, axis=1); c = np.roll(idx[1:], -1, axis=1); d = idx[1:]
    tris = np.concatenate([np.stack([a, d, c], -1).reshape(-1, 3), np.stack([a, c, b], -1).reshape(-1, 3)])
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts), o3d.utility.Vector3iVector(tris))
    m.remove_duplicated_vertices()
    m.remove_degenerate_triangles()
    return m


def load_mesh(model: Model) -> MeshData:
    """The model's mesh in model coordinates: a file read with open3d, or a procedural shape."""
    import open3d as o3d

    if model.procedural is not None:
        return _from_legacy(procedural_mesh(model.procedural), f"models.{model.name}.procedural")
    path = Path(model.mesh)
    if not path.is_file():
        raise MeshError(f"{path.name}: mesh file not found ({path})")
    if path.suffix.lower() not in (".ply", ".obj", ".gltf", ".glb", ".off", ".stl"):
        raise MeshError(f"{path.name}: unsupported mesh format {path.suffix!r} (PLY, OBJ, glTF, OFF, STL)")
    mesh, said = _read_quietly(o3d, path)
    if said and (len(mesh.vertices) == 0 or len(mesh.triangles) == 0):
        # open3d returns an empty mesh for a file it cannot parse: say what it said
        raise MeshError(f"{path.name}: cannot read the mesh: {said[0]}")
    return _from_legacy(mesh, path.name)


def _read_quietly(o3d, path: Path):
    """open3d's reader with what it prints captured, so that a bad file gives one error line.
    open3d's logger writes to Python's sys.stdout, RPly (its PLY parser) to the C stderr:
    both are captured. Returns (mesh, the lines printed, colour codes and '[Open3D WARNING]'
    stripped)."""
    import contextlib
    import ctypes
    import io
    import os
    import re
    import sys
    import tempfile

    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    py = io.StringIO()
    with tempfile.TemporaryFile() as cap:
        saved = (os.dup(1), os.dup(2))
        try:
            os.dup2(cap.fileno(), 1)
            os.dup2(cap.fileno(), 2)
            with contextlib.redirect_stdout(py), contextlib.redirect_stderr(py):
                try:
                    mesh = o3d.io.read_triangle_mesh(str(path), enable_post_processing=False, print_progress=False)
                except UnicodeDecodeError:
                    # open3d's warning quoted bytes of the file that are not UTF-8 and its
                    # Python logger could not decode them: the file is not a text mesh
                    mesh = o3d.geometry.TriangleMesh()
                    py.write(f"not a valid {path.suffix.lstrip('.').upper()} file (bytes that are not text)\n")
            libc.fflush(None)  # C stdio buffers must land in `cap`, not after the restore
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        cap.seek(0)
        text = cap.read().decode("utf-8", "replace") + py.getvalue()
    lines = [re.sub(r"\x1b\[[0-9;]*m|\[Open3D \w+\]", "", ln).strip() for ln in text.splitlines()]
    return mesh, [ln.replace(str(path), path.name) for ln in lines if ln]


def texture_factor(tex: Texture | None, points: np.ndarray) -> np.ndarray:
    """(N, 3) multiplicative albedo of a procedural solid texture at model points (N, 3)
    (`lftools.shading.texture_weight` and `texture_blend`, which the numba bake calls too)."""
    if tex is None:
        return np.ones_like(points)
    return shading.texture_factor_array(shading.TEXTURE_KINDS[tex.kind], float(tex.scale), int(tex.axis),
                                        np.asarray(tex.colors[0], np.float64), np.asarray(tex.colors[1], np.float64),
                                        np.asarray(points, np.float64))


def surface_at(mesh: MeshData, model: Model, prim: np.ndarray, bary: np.ndarray, points: np.ndarray):
    """Shading normal and albedo at ray hits.

    prim: (N,) triangle indices; bary: (N, 2) open3d primitive_uvs (P = (1-u-v) v0 + u v1 + v v2);
    points: (N, 3) hit points in model coordinates.
    Returns normals (N, 3) unit, model frame; albedo (N, 3) linear in [0, 1].
    """
    bary = np.asarray(bary, np.float64)
    has_normals = mesh.normals is not None
    n = shading.shading_normal_array(np.asarray(mesh.vertices, np.float64), mesh.triangles,
                                     mesh.normals if has_normals else np.zeros((1, 3)), has_normals, prim, bary)
    tri = mesh.triangles[prim]
    if mesh.colors is not None:
        albedo = shading.barycentric_array(mesh.colors[tri[:, 0]], mesh.colors[tri[:, 1]], mesh.colors[tri[:, 2]], bary)
    elif mesh.texture is not None and mesh.uvs is not None:
        uv = shading.barycentric_array(mesh.uvs[prim, 0], mesh.uvs[prim, 1], mesh.uvs[prim, 2], bary)
        albedo = _sample_bilinear(mesh.texture, uv)
    else:
        albedo = np.broadcast_to(np.asarray(model.color, dtype=np.float64), points.shape)
    albedo = albedo * texture_factor(model.texture, points)
    return n, np.clip(albedo, 0.0, 1.0)


def _sample_bilinear(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear, wrapping texture lookup of uv in [0,1] as open3d holds them.

    open3d flips images on read (for OBJ and glTF alike, and turns glTF's v down into v up),
    so v = 0 is row 0 of `img`, which is the bottom row of the image file: the OBJ
    convention (tests/test_meshes.py checks both formats).
    """
    h, w = img.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0 %= w; y0 %= h
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    return ((1 - fx) * (1 - fy) * img[y0, x0] + fx * (1 - fy) * img[y0, x1]
            + (1 - fx) * fy * img[y1, x0] + fx * fy * img[y1, x1])
