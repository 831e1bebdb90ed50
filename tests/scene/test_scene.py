"""The scene file format (formats/scene.md, formats/scene.schema.json) and its reader.

Every property of the schema has a row in MUTATIONS: a wrong value (type, range, length,
enum, missing, unknown key) must be rejected with one line naming the file and the field
path. `test_every_schema_field_has_a_mutation` keeps the table complete when the schema grows.
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from lftools.scene.model import SCHEMA_PATH, Pose, SceneError, read_scene, rotation_matrix, scene_from_dict, write_scene

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "formats" / "examples" / "scene.toml"
FROZEN_V1 = ROOT / "tests" / "data" / "scene_v1.toml"
DELETE = object()


def base_doc() -> dict:
    """A small valid document that uses every field of the schema at least once."""
    return {
        "format": "lftools-scene", "version": 1, "name": "test", "ambient": [0.2, 0.2, 0.2],
        "models": {
            "ball": {"procedural": {"kind": "sphere", "radius": 0.5, "resolution": 8}, "color": [0.8, 0.5, 0.3],
                     "texture": {"kind": "stripes", "scale": 0.2, "axis": 1, "colors": [[1, 1, 1], [0.5, 0.5, 0.5]]},
                     "bake": {"slabs": ["+x", "-x"], "uv": [8, 8], "st": [4, 4], "diffuse": "ratio", "depth_bits": 8,
                              "st_distance": 2.0, "boundary_bits": 6},
                     "codec": {"block": [2, 2, 2, 2], "codewords": 64}},
            "ground": {"procedural": {"kind": "plane", "size": [2.0, 2.0]}},
        },
        "objects": {"head": {"model": "ball", "rotation": [0, 0, 0], "translation": [0, 1, 0]},
                    "floor": {"model": "ground", "rotation": [-90, 0, 0]}},
        "lights": {"lamp": {"type": "point", "position": [0, 2, 0], "color": [1, 1, 1], "falloff": "none", "on": True},
                   "spot": {"type": "spot", "position": [1, 3, 0], "color": [1.5, 1.5, 1.5], "direction": [0, -1, 0],
                            "inner_deg": 10, "outer_deg": 20, "falloff": "inverse-square"}},
        "camera": {"position": [0, 1, 4], "target": [0, 1, 0], "up": [0, 1, 0], "fov_deg": 45, "resolution": [32, 24]},
        "frames": [
            {},
            {"objects": {"head": {"translation": [0.1, 1, 0]}}},
            {"lights": {"spot": {"color": [0, 0, 1]}}},
            {"objects": {"head": {"rotation": [0, 0, 0], "translation": [0, 1, 0]}},
             "lights": {"spot": {"position": [1, 3, 0], "color": [1, 1, 1], "direction": [0, -1, 0], "on": True}},
             "camera": {"position": [0, 1, 5], "target": [0, 1, 0], "up": [0, 1, 0], "fov_deg": 40}},
        ],
    }


def mutate(doc: dict, path: tuple, value) -> dict:
    doc = copy.deepcopy(doc)
    node = doc
    for k in path[:-1]:
        node = node.setdefault(k, {}) if isinstance(node, dict) else node[k]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


M, B, T, P, C = ("models", "ball"), ("models", "ball", "bake"), ("models", "ball", "texture"), \
    ("models", "ball", "procedural"), ("models", "ball", "codec")
L, S, CAM = ("lights", "lamp"), ("lights", "spot"), ("camera",)
F3 = ("frames", 3)
FO, FL, FC = F3 + ("objects", "head"), F3 + ("lights", "spot"), F3 + ("camera",)

# (schema field, path to change, new value, expected field path in the message, message fragment)
MUTATIONS = [
    # top level
    ("top.format", ("format",), "other-format", "format", "expected 'lftools-scene'"),
    ("top.format", ("format",), DELETE, "format", "missing required field"),
    ("top.version", ("version",), 0, "version", "expected 1"),
    ("top.version", ("version",), "1", "version", None),
    ("top.version", ("version",), DELETE, "version", "missing required field"),
    ("top.version", ("version",), 2, "version", "file is version 2, this lftools reads version 1"),
    ("top.name", ("name",), 5, "name", "expected a string"),
    ("top.ambient", ("ambient",), [0.2, 0.2], "ambient", "expected 3 numbers, got 2"),
    ("top.ambient", ("ambient",), [-0.1, 0.2, 0.2], "ambient[0]", "must be >= 0"),
    ("top.ambient", ("ambient",), "grey", "ambient", "expected an array"),
    ("top.models", ("models",), {}, "models", "must not be empty"),
    ("top.models", ("models",), DELETE, "models", "missing required field"),
    ("top.models", ("models",), {"bad name": {"procedural": {"kind": "sphere", "radius": 1}}, **base_doc()["models"]},
     "models", "name 'bad name' is not allowed"),
    ("top.objects", ("objects",), {}, "objects", "must not be empty"),
    ("top.objects", ("objects",), DELETE, "objects", "missing required field"),
    ("top.objects", ("objects",), [], "objects", "expected a table"),
    ("top.lights", ("lights",), [], "lights", "expected a table"),
    ("top.lights", ("lights", "sun/moon"), {"type": "point", "position": [0, 0, 0], "color": [1, 1, 1]}, "lights",
     "not allowed"),
    ("top.camera", ("camera",), DELETE, "camera", "missing required field"),
    ("top.camera", ("camera",), [0, 1, 4], "camera", "expected a table"),
    ("top.frames", ("frames",), {}, "frames", "expected an array"),
    ("top.*", ("colour",), 1, "colour", "unknown field"),
    # model
    ("model.mesh", M + ("mesh",), 3, "models.ball.mesh", "expected a string"),
    ("model.mesh", M + ("mesh",), "", "models.ball.mesh", "must not be empty"),
    ("model.mesh", M + ("mesh",), "ball.ply", "models.ball", "exactly one of 'mesh' or 'procedural'"),
    ("model.mesh", ("models", "ground"), {"mesh": "ground.fbx"}, "models.ground.mesh", "unsupported mesh format '.fbx'"),
    ("model.procedural", M + ("procedural",), "sphere", "models.ball.procedural", "expected a table"),
    ("model.procedural", M + ("procedural",), DELETE, "models.ball", "exactly one of 'mesh' or 'procedural'"),
    ("model.color", M + ("color",), [1.5, 0.5, 0.5], "models.ball.color[0]", "must be <= 1"),
    ("model.color", M + ("color",), [0.5], "models.ball.color", "expected 3 numbers, got 1"),
    ("model.texture", M + ("texture",), "checker", "models.ball.texture", "expected a table"),
    ("model.bake", M + ("bake",), [], "models.ball.bake", "expected a table"),
    ("model.codec", M + ("codec",), 1, "models.ball.codec", "expected a table"),
    ("model.*", M + ("colour",), [1, 1, 1], "models.ball.colour", "unknown field (known: mesh, procedural, color"),
    # texture
    ("texture.kind", T + ("kind",), "dots", "models.ball.texture.kind", "expected one of checker, stripes"),
    ("texture.kind", T + ("kind",), DELETE, "models.ball.texture.kind", "missing required field"),
    ("texture.scale", T + ("scale",), 0, "models.ball.texture.scale", "must be > 0"),
    ("texture.scale", T + ("scale",), "big", "models.ball.texture.scale", "expected a number"),
    ("texture.axis", T + ("axis",), 3, "models.ball.texture.axis", "must be <= 2"),
    ("texture.axis", T + ("axis",), 1.5, "models.ball.texture.axis", "expected an integer"),
    ("texture.colors", T + ("colors",), [[1, 1, 1]], "models.ball.texture.colors", "expected 2 items, got 1"),
    ("texture.colors", T + ("colors",), [[1, 1, 1], [2, 0, 0]], "models.ball.texture.colors[1][0]", "must be <= 1"),
    ("texture.*", T + ("period",), 1, "models.ball.texture.period", "unknown field"),
    # procedural
    ("procedural.kind", P + ("kind",), "torus", "models.ball.procedural.kind", "expected one of sphere, box"),
    ("procedural.kind", P + ("kind",), DELETE, "models.ball.procedural.kind", "missing required field"),
    ("procedural.radius", P + ("radius",), -1, "models.ball.procedural.radius", "must be > 0"),
    ("procedural.radius", P + ("radius",), DELETE, "models.ball.procedural.radius", "kind 'sphere' needs it"),
    ("procedural.size", P, {"kind": "box", "size": [1, 1]}, "models.ball.procedural.size", "expected 3 numbers for kind 'box', got 2"),
    ("procedural.size", P, {"kind": "box"}, "models.ball.procedural.size", "kind 'box' needs it"),
    ("procedural.size", ("models", "ground", "procedural", "size"), [0, 2], "models.ground.procedural.size[0]", "must be > 0"),
    ("procedural.size", ("models", "ground", "procedural", "size"), [2], "models.ground.procedural.size", "expected 2 or 3 numbers, got 1"),
    ("procedural.size", ("models", "ground", "procedural", "size"), [2, 2, 2], "models.ground.procedural.size",
     "expected 2 numbers for kind 'plane', got 3"),
    ("procedural.length", P, {"kind": "cylinder", "radius": 0.1}, "models.ball.procedural.length", "kind 'cylinder' needs it"),
    ("procedural.length", P, {"kind": "capsule", "radius": 0.1, "length": 0}, "models.ball.procedural.length", "must be > 0"),
    ("procedural.resolution", P + ("resolution",), 2, "models.ball.procedural.resolution", "must be >= 3"),
    ("procedural.resolution", P + ("resolution",), 2.5, "models.ball.procedural.resolution", "expected an integer"),
    ("procedural.*", P + ("radius_m",), 1, "models.ball.procedural.radius_m", "unknown field"),
    # bake
    ("bake.slabs", B + ("slabs",), ["+w"], "models.ball.bake.slabs[0]", "expected one of +x, -x, +y, -y, +z, -z"),
    ("bake.slabs", B + ("slabs",), [], "models.ball.bake.slabs", "expected 1 to 6 items, got 0"),
    ("bake.slabs", B + ("slabs",), ["+x", "+x"], "models.ball.bake.slabs", "items must be unique"),
    ("bake.slabs", B + ("slabs",), "+x", "models.ball.bake.slabs", "expected an array"),
    ("bake.uv", B + ("uv",), [8], "models.ball.bake.uv", "expected 2 numbers, got 1"),
    ("bake.uv", B + ("uv",), [0, 8], "models.ball.bake.uv[0]", "must be >= 1"),
    ("bake.uv", B + ("uv",), [8, 5000], "models.ball.bake.uv[1]", "must be <= 4096"),
    ("bake.uv", B + ("uv",), [8.5, 8], "models.ball.bake.uv[0]", "expected an integer"),
    ("bake.st", B + ("st",), [4, 4, 4], "models.ball.bake.st", "expected 2 numbers, got 3"),
    ("bake.st", B + ("st",), [4, -1], "models.ball.bake.st[1]", "must be >= 1"),
    ("bake.diffuse", B + ("diffuse",), "cosine", "models.ball.bake.diffuse", "expected one of ratio, normal"),
    ("bake.depth_bits", B + ("depth_bits",), 3, "models.ball.bake.depth_bits", "must be >= 4"),
    ("bake.depth_bits", B + ("depth_bits",), 17, "models.ball.bake.depth_bits", "must be <= 16"),
    ("bake.st_distance", B + ("st_distance",), 1.0, "models.ball.bake.st_distance", "must be > 1"),
    ("bake.st_distance", B + ("st_distance",), "far", "models.ball.bake.st_distance", "expected a number"),
    ("bake.boundary_bits", B + ("boundary_bits",), -1, "models.ball.bake.boundary_bits", "must be >= 0"),
    ("bake.boundary_bits", B + ("boundary_bits",), 9, "models.ball.bake.boundary_bits", "must be <= 8"),
    ("bake.*", B + ("resolution",), [8, 8], "models.ball.bake.resolution", "unknown field"),
    # codec
    ("codec.block", C + ("block",), [2, 2, 2], "models.ball.codec.block", "expected 4 numbers, got 3"),
    ("codec.block", C + ("block",), [0, 2, 2, 2], "models.ball.codec.block[0]", "must be >= 1"),
    ("codec.block", C + ("block",), [2, 2, 2, 9], "models.ball.codec.block[3]", "must be <= 8"),
    ("codec.codewords", C + ("codewords",), -1, "models.ball.codec.codewords", "must be >= 0"),
    ("codec.codewords", C + ("codewords",), 70000, "models.ball.codec.codewords", "must be <= 65536"),
    ("codec.codewords", C + ("codewords",), 2.5, "models.ball.codec.codewords", "expected an integer"),
    ("codec.*", C + ("dim",), 80, "models.ball.codec.dim", "unknown field"),
    # object
    ("object.model", ("objects", "head", "model"), DELETE, "objects.head.model", "missing required field"),
    ("object.model", ("objects", "head", "model"), "nomodel", "objects.head.model", "no model named 'nomodel'"),
    ("object.model", ("objects", "head", "model"), 3, "objects.head.model", "expected a string"),
    ("object.rotation", ("objects", "head", "rotation"), [0, 0], "objects.head.rotation", "expected 3 or 4 numbers, got 2"),
    ("object.rotation", ("objects", "head", "rotation"), [0, 0, 0, 0, 0], "objects.head.rotation", "expected 3 or 4 numbers, got 5"),
    ("object.rotation", ("objects", "head", "rotation"), [0, 0, 0, 0], "objects.head.rotation", "quaternion has zero"),
    ("object.rotation", ("objects", "head", "rotation"), ["a", 0, 0], "objects.head.rotation[0]", "expected a number"),
    ("object.translation", ("objects", "head", "translation"), [0, 1], "objects.head.translation", "expected 3 numbers, got 2"),
    ("object.*", ("objects", "head", "scale"), 2, "objects.head.scale", "unknown field"),
    # pose (an object's state in a frame)
    ("pose.rotation", FO + ("rotation",), [1, 2], "frames[3].objects.head.rotation", "expected 3 or 4 numbers, got 2"),
    ("pose.rotation", FO + ("rotation",), [0, 0, 0, 0], "frames[3].objects.head.rotation", "quaternion has zero"),
    ("pose.translation", FO + ("translation",), [1, 2, 3, 4], "frames[3].objects.head.translation", "expected 3 numbers, got 4"),
    ("pose.*", FO + ("model",), "ground", "frames[3].objects.head.model", "unknown field"),
    ("pose.*", ("frames", 1, "objects", "nobody"), {"translation": [0, 0, 0]}, "frames[1].objects.nobody", "no object named 'nobody'"),
    # light
    ("light.type", L + ("type",), "area", "lights.lamp.type", "expected one of point, spot"),
    ("light.type", L + ("type",), DELETE, "lights.lamp.type", "missing required field"),
    ("light.position", L + ("position",), DELETE, "lights.lamp.position", "missing required field"),
    ("light.position", L + ("position",), [0, 2], "lights.lamp.position", "expected 3 numbers, got 2"),
    ("light.color", L + ("color",), [-1, 1, 1], "lights.lamp.color[0]", "must be >= 0"),
    ("light.color", L + ("color",), DELETE, "lights.lamp.color", "missing required field"),
    ("light.direction", S + ("direction",), DELETE, "lights.spot.direction", "missing required field (spot lights need it)"),
    ("light.direction", S + ("direction",), [0, 0, 0], "lights.spot.direction", "must not be the zero vector"),
    ("light.direction", S + ("direction",), [0, -1], "lights.spot.direction", "expected 3 numbers, got 2"),
    ("light.inner_deg", S + ("inner_deg",), 95, "lights.spot.inner_deg", "must be <= 90"),
    ("light.inner_deg", S + ("inner_deg",), -1, "lights.spot.inner_deg", "must be >= 0"),
    ("light.inner_deg", S + ("inner_deg",), 25, "lights.spot.inner_deg", "must be <= outer_deg (20.0), got 25.0"),
    ("light.outer_deg", S + ("outer_deg",), 0, "lights.spot.outer_deg", "must be > 0"),
    ("light.outer_deg", S + ("outer_deg",), 91, "lights.spot.outer_deg", "must be <= 90"),
    ("light.falloff", L + ("falloff",), "linear", "lights.lamp.falloff", "expected one of none, inverse-square"),
    ("light.on", L + ("on",), 1, "lights.lamp.on", "expected a boolean"),
    ("light.*", L + ("intensity",), 2.0, "lights.lamp.intensity", "unknown field"),
    # light state (a light in a frame)
    ("light_state.position", FL + ("position",), [1], "frames[3].lights.spot.position", "expected 3 numbers, got 1"),
    ("light_state.color", FL + ("color",), [1, -1, 1], "frames[3].lights.spot.color[1]", "must be >= 0"),
    ("light_state.direction", FL + ("direction",), [0, 0, 0], "frames[3].lights.spot.direction", "must not be the zero vector"),
    ("light_state.direction", FL + ("direction",), [0, 1], "frames[3].lights.spot.direction", "expected 3 numbers, got 2"),
    ("light_state.on", FL + ("on",), "yes", "frames[3].lights.spot.on", "expected a boolean"),
    ("light_state.*", FL + ("inner_deg",), 5, "frames[3].lights.spot.inner_deg", "unknown field"),
    ("light_state.*", ("frames", 1, "lights", "sun"), {"on": False}, "frames[1].lights.sun", "no light named 'sun'"),
    # camera
    ("camera.position", CAM + ("position",), DELETE, "camera.position", "missing required field"),
    ("camera.position", CAM + ("position",), [0, 1], "camera.position", "expected 3 numbers, got 2"),
    ("camera.target", CAM + ("target",), DELETE, "camera.target", "missing required field"),
    ("camera.target", CAM + ("target",), [0, 1, 4], "camera.target", "must differ from position"),
    ("camera.up", CAM + ("up",), [0, 0, 2], "camera.up", "must not be parallel to the viewing direction"),
    ("camera.up", CAM + ("up",), [0, 1], "camera.up", "expected 3 numbers, got 2"),
    ("camera.fov_deg", CAM + ("fov_deg",), 0, "camera.fov_deg", "must be > 0"),
    ("camera.fov_deg", CAM + ("fov_deg",), 180, "camera.fov_deg", "must be < 180"),
    ("camera.resolution", CAM + ("resolution",), [32], "camera.resolution", "expected 2 numbers, got 1"),
    ("camera.resolution", CAM + ("resolution",), [0, 24], "camera.resolution[0]", "must be >= 1"),
    ("camera.resolution", CAM + ("resolution",), [32.5, 24], "camera.resolution[0]", "expected an integer"),
    ("camera.*", CAM + ("fov",), 45, "camera.fov", "unknown field"),
    # camera state (the camera in a frame)
    ("camera_state.position", FC + ("position",), [0], "frames[3].camera.position", "expected 3 numbers, got 1"),
    ("camera_state.target", FC + ("target",), [0, 1, 5], "frames[3].camera.target", "must differ from position"),
    ("camera_state.up", FC + ("up",), [0, 0, 1], "frames[3].camera.up", "must not be parallel"),
    ("camera_state.fov_deg", FC + ("fov_deg",), 200, "frames[3].camera.fov_deg", "must be < 180"),
    ("camera_state.*", FC + ("resolution",), [64, 48], "frames[3].camera.resolution", "unknown field"),
    # frame
    ("frame.camera", F3 + ("camera",), 3, "frames[3].camera", "expected a table"),
    ("frame.objects", F3 + ("objects",), [], "frames[3].objects", "expected a table"),
    ("frame.lights", F3 + ("lights",), 1, "frames[3].lights", "expected a table"),
    ("frame.*", F3 + ("time",), 0.5, "frames[3].time", "unknown field"),
    ("frame.*", ("frames", 1), [], "frames[1]", "expected a table"),
    # NaN and infinities, wherever they are (the schema's range checks let NaN through)
    ("finite", ("ambient",), [0.2, math.nan, 0.2], "ambient[1]", "must be a finite number, got nan"),
    ("finite", CAM + ("fov_deg",), math.inf, "camera.fov_deg", "must be a finite number, got inf"),
    ("finite", S + ("inner_deg",), math.nan, "lights.spot.inner_deg", "must be a finite number"),
    ("finite", B + ("st_distance",), math.nan, "models.ball.bake.st_distance", "must be a finite number"),
    ("finite", T + ("scale",), math.inf, "models.ball.texture.scale", "must be a finite number"),
    ("finite", FO + ("translation",), [0, 1, -math.inf], "frames[3].objects.head.translation[2]", "must be a finite number, got -inf"),
    ("finite", FO + ("rotation",), [1, math.nan, 0, 0], "frames[3].objects.head.rotation[1]", "must be a finite number"),
]


def _ids():
    seen = {}
    out = []
    for row in MUTATIONS:
        key = f"{row[0]}:{row[3]}"
        seen[key] = seen.get(key, 0) + 1
        out.append(key if seen[key] == 1 else f"{key}#{seen[key]}")
    return out


def test_base_doc_is_valid():
    scene = scene_from_dict(base_doc(), name="scene.toml")
    assert len(scene.frames) == 4


@pytest.mark.parametrize("field, path, value, where, fragment", MUTATIONS, ids=_ids())
def test_wrong_value_names_file_and_field(field, path, value, where, fragment):
    doc = mutate(base_doc(), path, value)
    with pytest.raises(SceneError) as e:
        scene_from_dict(doc, name="scene.toml")
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"scene.toml: {where}: "), msg
    if fragment is not None:
        assert fragment in msg, msg


def _schema_fields() -> set[str]:
    schema = json.loads(SCHEMA_PATH.read_text())
    fields = {f"top.{k}" for k in schema["properties"]} | {"top.*"}
    for name, d in schema["$defs"].items():
        for k in d.get("properties", {}):
            fields.add(f"{name}.{k}")
        if d.get("additionalProperties") is False:
            fields.add(f"{name}.*")
    return fields


def test_every_schema_field_has_a_mutation():
    covered = {row[0] for row in MUTATIONS}
    missing = sorted(_schema_fields() - covered)
    assert not missing, f"schema fields without a rejection test: {missing}"


def test_exact_message_from_a_file(tmp_path):
    doc = mutate(base_doc(), FO + ("rotation",), [1, 2])
    (tmp_path / "scene.toml").write_text(tomli_w.dumps(doc))
    with pytest.raises(SceneError) as e:
        read_scene(tmp_path / "scene.toml")
    assert str(e.value) == "scene.toml: frames[3].objects.head.rotation: expected 3 or 4 numbers, got 2"


def test_json_file_and_nan_in_toml(tmp_path):
    (tmp_path / "scene.json").write_text(json.dumps(base_doc()))
    assert len(read_scene(tmp_path / "scene.json").frames) == 4
    (tmp_path / "scene.toml").write_text(tomli_w.dumps(mutate(base_doc(), ("ambient",), [0.2, 0.2, math.nan])))
    with pytest.raises(SceneError, match=r"^scene.toml: ambient\[2\]: must be a finite number, got nan$"):
        read_scene(tmp_path / "scene.toml")


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(SceneError, match="^missing.toml: cannot read"):
        read_scene(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("format = \n")
    with pytest.raises(SceneError, match="^bad.toml: not a valid TOML file"):
        read_scene(tmp_path / "bad.toml")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(SceneError, match="^bad.json: not a valid JSON file"):
        read_scene(tmp_path / "bad.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(SceneError, match=r"^list.json: \(top level\): expected a table"):
        read_scene(tmp_path / "list.json")


def test_mesh_file_must_exist_relative_to_the_scene(tmp_path):
    doc = mutate(base_doc(), ("models", "ground"), {"mesh": "meshes/ground.ply"})
    (tmp_path / "scene.toml").write_text(tomli_w.dumps(doc))
    with pytest.raises(SceneError, match=r"^scene.toml: models.ground.mesh: file not found: meshes/ground.ply"):
        read_scene(tmp_path / "scene.toml")
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "ground.ply").write_bytes(b"ply\n")  # existence only; open3d reads it at bake time
    scene = read_scene(tmp_path / "scene.toml")
    assert scene.models["ground"].mesh == tmp_path / "meshes" / "ground.ply"
    assert scene.path == tmp_path / "scene.toml"
    # in memory (no base folder) the disk is not consulted
    assert scene_from_dict(doc).models["ground"].mesh == Path("meshes/ground.ply")


# ---------------------------------------------------------------------------------------
# The golden example and the frozen version-1 file


def test_golden_example_loads():
    scene = read_scene(EXAMPLE)
    assert scene.name == "sphere-on-plane"
    assert set(scene.models) == {"ball", "ground"}
    assert scene.object_models == {"ball": "ball", "floor": "ground"}
    assert scene.models["ground"].bake.diffuse == "normal" and scene.models["ground"].bake.st == (1, 1)
    assert scene.models["ball"].texture.kind == "stripes"
    assert len(scene.frames) == 2
    f0, f1 = scene.frames
    lights0, lights1 = {l.name: l for l in f0.lights}, {l.name: l for l in f1.lights}
    assert lights0["lamp"].kind == "point" and lights0["spot"].kind == "spot"
    assert lights0["lamp"].on and not lights1["lamp"].on
    np.testing.assert_allclose(lights1["spot"].color, [0.2, 0.3, 1.5])
    np.testing.assert_allclose(lights1["spot"].direction, [0, -1, 0])
    assert lights1["spot"].falloff == "inverse-square" and lights1["spot"].inner_deg == 15.0
    # the floor: Euler [-90, 0, 0] turns model +z (the plane's normal) to world +y
    floor = {o.name: o for o in f0.objects}["floor"]
    np.testing.assert_allclose(floor.pose.rotation @ [0, 0, 1], [0, 1, 0], atol=1e-12)
    # the ball in frame 1: quaternion of 45° about +y, moved; the camera moved, its target carried over
    ball1 = {o.name: o for o in f1.objects}["ball"]
    np.testing.assert_allclose(ball1.pose.rotation, rotation_matrix([0, 45, 0]), atol=1e-6)
    np.testing.assert_allclose(ball1.pose.translation, [0.5, 0.5, 0])
    np.testing.assert_allclose(f1.camera.position, [0.5, 1.5, 4.0])
    np.testing.assert_allclose(f1.camera.target, f0.camera.target)
    assert f1.camera.resolution == (320, 240) and f1.camera.fov_deg == 45.0


def test_frozen_version_1_file_still_opens():
    scene = read_scene(FROZEN_V1)
    assert len(scene.frames) == 2 and set(scene.models) == {"ball", "ground"}


def test_write_read_round_trip(tmp_path):
    doc = base_doc()
    write_scene(tmp_path / "scene.toml", doc)
    a, b = scene_from_dict(doc, name="scene.toml"), read_scene(tmp_path / "scene.toml")
    assert a.models == b.models
    for fa, fb in zip(a.frames, b.frames):
        for oa, ob in zip(fa.objects, fb.objects):
            assert oa.name == ob.name and oa.model == ob.model
            np.testing.assert_array_equal(oa.pose.rotation, ob.pose.rotation)
            np.testing.assert_array_equal(oa.pose.translation, ob.pose.translation)
        for la, lb in zip(fa.lights, fb.lights):
            np.testing.assert_array_equal(la.color, lb.color)
            assert la.on == lb.on
    with pytest.raises(SceneError):  # write validates first and writes nothing
        write_scene(tmp_path / "bad.toml", mutate(doc, ("version",), 3))
    assert not (tmp_path / "bad.toml").exists()


# ---------------------------------------------------------------------------------------
# Semantics: carry-over between frames, defaults, integer fields


def test_frames_carry_over_and_override():
    scene = scene_from_dict(base_doc())
    f = scene.frames
    head = lambda i: {o.name: o for o in f[i].objects}["head"].pose
    spot = lambda i: {l.name: l for l in f[i].lights}["spot"]
    np.testing.assert_allclose(head(0).translation, [0, 1, 0])
    np.testing.assert_allclose(head(1).translation, [0.1, 1, 0])
    np.testing.assert_allclose(head(2).translation, [0.1, 1, 0])  # carried over from frame 1
    np.testing.assert_allclose(spot(1).color, [1.5, 1.5, 1.5])
    np.testing.assert_allclose(spot(2).color, [0, 0, 1])
    np.testing.assert_allclose(spot(3).color, [1, 1, 1])
    assert f[2].camera is f[1].camera and f[3].camera.fov_deg == 40
    assert [fr.index for fr in f] == [0, 1, 2, 3]


def test_no_frames_means_one_rest_frame():
    doc = mutate(base_doc(), ("frames",), DELETE)
    assert len(scene_from_dict(doc).frames) == 1
    assert len(scene_from_dict(mutate(base_doc(), ("frames",), [])).frames) == 1


def test_defaults():
    doc = base_doc()
    del doc["models"]["ball"]["bake"], doc["models"]["ball"]["codec"], doc["ambient"]
    del doc["lights"]["spot"]["inner_deg"]
    doc["lights"]["spot"]["outer_deg"] = 12.0  # an unset inner cone follows a narrow outer one
    s = scene_from_dict(doc)
    b, c = s.models["ball"].bake, s.models["ball"].codec
    assert b.slabs == ("+x", "-x", "+y", "-y", "+z", "-z") and b.uv == (32, 32) and b.st == (16, 16)
    assert b.diffuse == "ratio" and b.depth_bits == 8 and b.st_distance == 2.0 and b.boundary_bits == 8
    assert scene_from_dict(base_doc()).models["ball"].bake.boundary_bits == 6
    assert c.block == (2, 2, 2, 2) and c.codewords == 16384
    np.testing.assert_allclose(s.ambient, [0.2, 0.2, 0.2])
    spot = {l.name: l for l in s.frames[0].lights}["spot"]
    assert spot.inner_deg == 12.0 and spot.outer_deg == 12.0
    assert s.models["ground"].color == (0.8, 0.8, 0.8)


def test_integer_fields_are_ints():
    doc = mutate(base_doc(), B + ("uv",), [8.0, 8.0])  # JSON Schema counts 8.0 as an integer
    doc = mutate(doc, CAM + ("resolution",), [32.0, 24.0])
    s = scene_from_dict(doc)
    assert all(type(x) is int for x in s.models["ball"].bake.uv)
    assert all(type(x) is int for x in s.frames[0].camera.resolution)


# ---------------------------------------------------------------------------------------
# Rotations, poses, the camera


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("deg", [90.0, -90.0, 30.0])
def test_euler_and_quaternion_agree(axis, deg):
    euler = [0.0, 0.0, 0.0]
    euler[axis] = deg
    h = math.radians(deg) / 2
    quat = [math.cos(h), 0.0, 0.0, 0.0]
    quat[1 + axis] = math.sin(h)
    np.testing.assert_allclose(rotation_matrix(euler), rotation_matrix(quat), atol=1e-12)


def test_right_handed_90_degree_rotations():
    ex, ey, ez = np.eye(3)
    np.testing.assert_allclose(rotation_matrix([90, 0, 0]) @ ey, ez, atol=1e-12)
    np.testing.assert_allclose(rotation_matrix([0, 90, 0]) @ ez, ex, atol=1e-12)
    np.testing.assert_allclose(rotation_matrix([0, 0, 90]) @ ex, ey, atol=1e-12)


def test_euler_order_is_rz_ry_rx():
    a, b, c = 20.0, -35.0, 50.0
    r = rotation_matrix([a, b, c])
    np.testing.assert_allclose(r, rotation_matrix([0, 0, c]) @ rotation_matrix([0, b, 0]) @ rotation_matrix([a, 0, 0]), atol=1e-12)
    assert not np.allclose(r, rotation_matrix([a, 0, 0]) @ rotation_matrix([0, b, 0]) @ rotation_matrix([0, 0, c]))


def test_quaternion_is_normalised_and_rejects_zero():
    np.testing.assert_allclose(rotation_matrix([2.0, 0, 0, 0]), np.eye(3))
    q = rotation_matrix([3.0, 1.0, -2.0, 0.5])
    np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(q), 1.0)
    with pytest.raises(ValueError, match="zero"):
        rotation_matrix([0, 0, 0, 0])
    with pytest.raises(ValueError, match="expected 3 or 4 numbers, got 2"):
        rotation_matrix([1, 2])


def test_pose_apply_inverse_round_trip():
    rng = np.random.default_rng(7)  # the test's points and poses depend on this seed only
    for _ in range(10):
        pose = Pose(rotation_matrix(rng.normal(size=4)), rng.normal(size=3))
        p = rng.normal(size=(50, 3))
        np.testing.assert_allclose(pose.inverse_apply(pose.apply(p)), p, atol=1e-12)
        np.testing.assert_allclose(pose.apply(pose.inverse_apply(p)), p, atol=1e-12)
        np.testing.assert_allclose(pose.inverse_apply_dir(pose.apply_dir(p)), p, atol=1e-12)
        # a pose maps model to world: x_world = R x_model + t
        np.testing.assert_allclose(pose.apply(p), p @ pose.rotation.T + pose.translation)


def test_camera_pixel_centres_and_vertical_fov():
    doc = mutate(base_doc(), CAM + ("resolution",), [3, 3])
    cam = scene_from_dict(doc).frames[0].camera
    o, d = cam.rays()
    assert o.shape == d.shape == (3, 3, 3)
    np.testing.assert_allclose(d[1, 1], [0, 0, -1], atol=1e-12)  # the centre pixel looks at the target
    # row 0 is the top; its centre is 1/3 of the half height from the edge: tan = (2/3) tan(fov/2)
    up_angle = math.degrees(math.atan2(d[0, 1, 1], -d[0, 1, 2]))
    assert math.isclose(up_angle, math.degrees(math.atan(2 / 3 * math.tan(math.radians(22.5)))), rel_tol=1e-9)
    assert d[1, 2, 0] > 0  # column 2 is on the right (+x, camera looking down -z with +y up)
