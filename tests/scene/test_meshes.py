"""Mesh loading (lftools/scene/meshes.py): texture images from OBJ and glTF, the right way up.

A 4×4 image, top half red and bottom half blue, on a unit quad in z = 0 whose texture
coordinates put the image's top at the quad's top (y = 1) in each format's own convention
(OBJ: v up; glTF: v down). open3d flips images on read and turns glTF's v around.
"""
from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest
from PIL import Image

from lftools.scene.meshes import MeshError, load_mesh, surface_at
from lftools.scene.model import Model

QUAD = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)


def _png() -> bytes:
    img = np.zeros((4, 4, 3), np.uint8)
    img[:2] = (255, 0, 0)
    img[2:] = (0, 0, 255)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, "PNG")
    return buf.getvalue()


def _obj(tmp_path):
    (tmp_path / "tex.png").write_bytes(_png())
    (tmp_path / "q.mtl").write_text("newmtl mat\nKd 1 1 1\nmap_Kd tex.png\n")
    lines = ["mtllib q.mtl"] + [f"v {x} {y} {z}" for x, y, z in QUAD] + ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1",
                                                                         "usemtl mat", "f 1/1 2/2 3/3", "f 1/1 3/3 4/4"]
    (tmp_path / "q.obj").write_text("\n".join(lines) + "\n")
    return tmp_path / "q.obj"


def _gltf(tmp_path):
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)  # glTF: v = 0 is the image's top
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    buf = QUAD.tobytes() + uv.tobytes() + idx.tobytes()
    b64 = lambda b: base64.b64encode(b).decode()
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}],
           "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
           "textures": [{"source": 0}], "images": [{"uri": "data:image/png;base64," + b64(_png())}],
           "buffers": [{"byteLength": len(buf), "uri": "data:application/octet-stream;base64," + b64(buf)}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 32},
                           {"buffer": 0, "byteOffset": 80, "byteLength": 12}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
                         {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
                         {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}]}
    (tmp_path / "q.gltf").write_text(json.dumps(doc))
    return tmp_path / "q.gltf"


@pytest.mark.parametrize("make", [_obj, _gltf], ids=["obj", "gltf"])
def test_texture_image_right_way_up(tmp_path, make):
    model = Model("quad", mesh=make(tmp_path))
    mesh = load_mesh(model)
    assert mesh.texture is not None and mesh.uvs is not None
    tri = np.flatnonzero((mesh.vertices[mesh.triangles][:, :, 1] > 0.5).sum(axis=1) == 2)[0]  # the upper triangle
    corners = mesh.vertices[mesh.triangles[tri]]
    # barycentric weights (open3d primitive_uvs: P = (1-u-v) v0 + u v1 + v v2) of a high and a low point
    def bary(p):
        a = np.stack([corners[1] - corners[0], corners[2] - corners[0]], 1)[:2]
        return np.linalg.solve(a, p[:2] - corners[0][:2])
    pts = np.array([[0.1, 0.9, 0.0], [0.1, 0.2, 0.0]])
    _, albedo = surface_at(mesh, model, np.array([tri, tri]), np.stack([bary(p) for p in pts]), pts)
    assert albedo[0, 0] > 0.6 and albedo[0, 2] < 0.4  # top: red
    assert albedo[1, 2] > 0.6 and albedo[1, 0] < 0.4  # bottom: blue


def test_missing_and_unsupported_mesh_files(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        load_mesh(Model("m", mesh=tmp_path / "none.ply"))
    (tmp_path / "m.fbx").write_text("")
    with pytest.raises(MeshError, match="unsupported mesh format"):
        load_mesh(Model("m", mesh=tmp_path / "m.fbx"))


def test_procedural_cylinder_and_capsule_lie_along_y():
    for spec in ({"kind": "cylinder", "radius": 0.2, "length": 1.0}, {"kind": "capsule", "radius": 0.2, "length": 1.0}):
        lo, hi = load_mesh(Model("m", procedural=spec)).bounds
        assert np.argmax(hi - lo) == 1, spec
        np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-9)
