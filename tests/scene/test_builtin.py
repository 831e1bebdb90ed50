"""The benchmark scene (lftools/scene/builtin.py, stage `scene`): the paper's room with a girl.

Generated once into a temporary folder (about a second), then read back with read_scene and
the mesh loader, as `make bake` does.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from lftools.scene import builtin as bm
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, read_scene, rotation_matrix
from pipelines import scene as scene_stage

FIGURE_PARTS = {"head", "upper_body", "lower_body", "upper_arm_l", "upper_arm_r", "forearm_l", "forearm_r",
                "thigh_l", "thigh_r", "crus_l", "crus_r", "foot_l", "foot_r"}
PAIRED_MODELS = ("upper_arm", "forearm", "thigh", "crus", "foot")
LIMB_MODELS = ("upper_arm", "forearm", "thigh", "crus")


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("benchmark")
    assert scene_stage.main(scene_stage.Config(output=out)) == 0
    scene = read_scene(out / "scene.toml")
    meshes = {name: load_mesh(m) for name, m in scene.models.items()}
    return out, scene, meshes


def _objects(frame):
    return {o.name: o for o in frame.objects}


def _lights(frame):
    return {l.name: l for l in frame.lights}


def test_files_written(generated):
    out, scene, meshes = generated
    assert sorted(p.name for p in (out / "meshes").iterdir()) == sorted(f"{m}.ply" for m in bm.MODEL_BUILDERS)
    assert (out / "scene.config.json").is_file()
    for name, mesh in meshes.items():  # the PLY files carry vertex normals and colours
        assert mesh.normals is not None and mesh.colors is not None, name


def test_parts_instances_lights_frames(generated):
    _, scene, _ = generated
    assert set(scene.models) == set(bm.MODEL_BUILDERS) and len(scene.models) == 12
    om = scene.object_models
    assert FIGURE_PARTS <= set(om)
    for model in PAIRED_MODELS:  # left and right share one model (one set of light fields)
        assert om[f"{model}_l"] == om[f"{model}_r"] == model
    assert sorted(k for k, v in om.items() if v == "wall") == ["wall_back", "wall_front", "wall_left", "wall_right"]
    assert sorted(k for k, v in om.items() if v == "ceiling_floor") == ["ceiling", "floor"]
    assert {"lower_column", "upper_column"} <= set(om.values())
    assert len(scene.frames) >= 24
    assert all(f.camera.resolution == (320, 240) for f in scene.frames)
    kinds = {l.name: l.kind for l in scene.frames[0].lights}
    assert sorted(kinds.values()) == ["point", "spot"]


def test_spot_turns_white_to_blue_and_lights_move(generated):
    _, scene, _ = generated
    first, last = _lights(scene.frames[0]), _lights(scene.frames[-1])
    c0, c1 = first["spot"].color, last["spot"].color
    assert np.ptp(c0) < 1e-9 and c0[0] >= 1.0  # white
    assert c1[2] > 5 * c1[0] and c1[2] > 5 * c1[1] and c1[2] >= 1.0  # blue
    for name in ("spot", "lamp"):
        assert np.linalg.norm(first[name].position - last[name].position) > 0.5, name
    assert not np.allclose(first["spot"].direction, last["spot"].direction)


def test_joints_stay_attached(generated):
    """Forward kinematics: each part's joint, carried by its parent's pose, is where the part is."""
    _, scene, _ = generated
    for frame in scene.frames:
        objs = _objects(frame)
        for part in bm.SKELETON.values():
            if part.parent is None:
                continue
            parent = bm.SKELETON[part.parent]
            carried = objs[parent.name].pose.apply(part.joint_in(parent)[None])[0]
            np.testing.assert_allclose(carried, objs[part.name].pose.translation, atol=1e-6,
                                       err_msg=f"frame {frame.index}: {part.name} detached from {parent.name}")


def test_limbs_rotate_about_their_joints(generated):
    _, scene, _ = generated
    def angle(r):
        return math.degrees(math.acos(np.clip((np.trace(r) - 1) / 2, -1, 1)))
    def joint(o, child):  # the joint rotation Q = D_parent^T D_child, D = R rest^T
        part = bm.SKELETON[child]
        d = lambda name: o[name].pose.rotation @ bm.SKELETON[name].rest.T
        return d(part.parent).T @ d(child)
    knee, hip = [], []
    for frame in scene.frames:
        o = _objects(frame)
        hip.append(angle(joint(o, "thigh_l")))
        knee.append(angle(joint(o, "crus_l")))
    assert np.ptp(knee) > 25 and np.ptp(hip) > 15
    xs = [_objects(f)["lower_body"].pose.translation[0] for f in scene.frames]
    assert xs[-1] - xs[0] > 1.5  # the figure crosses the room
    cams = [f.camera.position for f in scene.frames]
    assert 0.1 < np.linalg.norm(cams[-1] - cams[0]) < 1.5  # the camera moves a little


def _world_vertices(frame, meshes, names=None):
    for o in frame.objects:
        if names is None or o.name in names:
            yield o.name, o.pose.apply(meshes[o.model].vertices)


def test_everything_inside_the_room_and_on_the_floor(generated):
    _, scene, meshes = generated
    half, top, eps = bm.ROOM_WIDTH / 2, bm.ROOM_HEIGHT, 1e-6
    for frame in scene.frames:
        for name, v in _world_vertices(frame, meshes):
            assert (np.abs(v[:, [0, 2]]) <= half + eps).all() and (v[:, 1] >= -eps).all() and (v[:, 1] <= top + eps).all(), \
                f"frame {frame.index}: {name} leaves the room"
        feet = min(v[:, 1].min() for _, v in _world_vertices(frame, meshes, {"foot_l", "foot_r"}))
        assert 0 <= feet < 0.01  # the lower foot touches the floor
        for light in frame.lights:
            assert (np.abs(light.position[[0, 2]]) < half).all() and 0 < light.position[1] < top


def _project(cam, pts):
    w, h = cam.resolution
    fwd = (cam.target - cam.position) / np.linalg.norm(cam.target - cam.position)
    right = np.cross(fwd, cam.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = pts - cam.position
    z = rel @ fwd
    t = math.tan(math.radians(cam.fov_deg) / 2)
    px = ((rel @ right) / z / (t * w / h) + 1) / 2 * w
    py = (1 - (rel @ up) / z / t) / 2 * h
    return px, py, z


def test_camera_sees_the_figure_large_and_the_spot_pool(generated):
    _, scene, meshes = generated
    for frame in scene.frames:
        pts = np.concatenate([v for _, v in _world_vertices(frame, meshes, FIGURE_PARTS)])
        px, py, z = _project(frame.camera, pts)
        assert (z > 0).all()
        assert px.min() >= 0 and px.max() <= 320 and py.min() >= 0 and py.max() <= 240, f"frame {frame.index}"
        assert 100 <= py.max() - py.min() <= 200, f"frame {frame.index}: figure {py.max() - py.min():.0f} px tall"
        spot = _lights(frame)["spot"]
        hit = spot.position + spot.direction * (-spot.position[1] / spot.direction[1])  # the pool's centre on the floor
        sx, sy, _ = _project(frame.camera, hit[None])
        assert 0 <= sx[0] <= 320 and 0 <= sy[0] <= 240, f"frame {frame.index}: spot pool out of view"


def test_bake_settings_follow_table_1(generated):
    _, scene, _ = generated
    b = {n: m.bake for n, m in scene.models.items()}
    assert (len(b["head"].slabs), b["head"].uv, b["head"].st) == (5, (64, 64), (32, 32)) and "-y" not in b["head"].slabs
    assert (b["upper_arm"].uv, b["upper_arm"].st) == ((64, 32), (16, 8))
    # the paper's forearm st is 32x16 and its foot uv 16x16: the benchmark trades the forearm's
    # surplus for the foot's 25 dB (lftools/scene/builtin.py, "Foot and forearm")
    assert (b["forearm"].uv, b["forearm"].st, b["thigh"].st, b["crus"].st) == ((64, 32), (24, 12), (32, 16), (16, 8))
    assert (len(b["foot"].slabs), b["foot"].uv, b["foot"].st) == (6, (32, 32), (16, 16))
    for flat, uv in (("wall", (1024, 512)), ("ceiling_floor", (1024, 1024)), ("lower_column", (512, 64))):
        assert b[flat].uv == uv and b[flat].st == (1, 1) and b[flat].diffuse == "normal", flat
    assert scene.models["lower_column"].codec.codewords == 0  # stored raw (the paper's rate 1)
    assert scene.models["head"].codec.block == (2, 2, 2, 2) and scene.models["foot"].codec.block == (2, 2, 1, 1)
    # raw MB, 5 B per ray, MB = 1e6 B; golden numbers from the paper's Table 1 "Raw Data" row
    raw = {n: len(s.slabs) * np.prod(s.uv) * np.prod(s.st) * 5 / 1e6 for n, s in b.items()}
    for name, paper in (("upper_body", 104.86), ("lower_body", 83.89), ("upper_column", 6.55)):
        assert round(raw[name], 2) == paper, name
    assert round(raw["foot"] / 4, 2) == 1.97  # uv 32² against the paper's 16²: 4x its rays
    # stored (normals 6 B a ray, boundary codes 1 B) within +25% of the paper's 376.2 MB raw
    stored = sum(len(s.slabs) * np.prod(s.uv) * np.prod(s.st) * (6 if s.diffuse == "ratio" else 7) / 1e6 for s in b.values())
    assert round(stored, 1) == 458.8 and stored <= 1.25 * 376.2


def test_diffuse_channels_follow_the_planner_rule(generated):
    """Stored normals exactly where `given_diffuse` asks for them at the scene's own
    resolutions: the limbs and foot, and the st 1x1 models; head, bodies and the upper column
    keep the paper's ratio."""
    from lftools.plan.planner import given_diffuse

    _, scene, meshes = generated
    for name, m in scene.models.items():
        b = m.bake
        want, why = given_diffuse(*meshes[name].bounds, {"slabs": list(b.slabs), "st": list(b.st), "st_distance": b.st_distance})
        assert b.diffuse == want, (name, why)
    assert {n for n, m in scene.models.items() if m.bake.diffuse == "ratio"} == {"head", "upper_body", "lower_body",
                                                                                 "upper_column"}


def test_limbs_are_modelled_along_x_with_the_joint_at_the_origin(generated):
    _, scene, meshes = generated
    for name in LIMB_MODELS:
        lo, hi = meshes[name].bounds
        assert np.argmax(hi - lo) == 0, name  # u runs along x on the side slabs: Nu = 64 along the limb
        assert scene.models[name].bake.uv[0] > scene.models[name].bake.uv[1]
        # the distal end (+x) hangs down, seen by neither the camera nor the overhead lights;
        # the joint end (-x) faces up and is where those lights read shadows from
        assert -0.07 < lo[0] < 0 and "+x" not in scene.models[name].bake.slabs and "-x" in scene.models[name].bake.slabs
    for name in ("head", "upper_body", "foot"):
        lo, hi = meshes[name].bounds
        assert (lo <= 0.03).all() and (hi >= -0.03).all(), name  # the joint is at (or near) the origin


def test_normals_point_outward():
    for name, build in bm.MODEL_BUILDERS.items():
        m = build()
        if name in ("wall", "ceiling_floor"):
            assert np.allclose(m.normals, [0, 0, 1])
            continue
        c = m.vertices.mean(axis=0)
        assert np.mean(((m.vertices - c) * m.normals).sum(axis=1) > 0) > 0.95, name


def test_figure_triangle_budget():
    n = {name: len(build().triangles) for name, build in bm.MODEL_BUILDERS.items()}
    figure = sum(n[p.model] for p in bm.SKELETON.values())
    assert 10_000 <= figure <= 50_000, figure


def test_ambient_field_carries_texture(generated):
    """A coarse bake of the shirt shows its stripes; the floor model has its checker."""
    from lftools.fields.bake import bake_model

    _, scene, meshes = generated
    model = scene.models["upper_body"]
    small = replace(model, bake=BakeSettings(slabs=("+z",), uv=(24, 48), st=(1, 1)))
    amb = bake_model(small, meshes["upper_body"]).slabs["+z"].ambient[0, 0].astype(float)  # (Nu, Nv, 3)
    centre = amb[12, :, 0] - amb[12, :, 2]  # red minus blue down the torso's middle column
    hit = amb[12].sum(axis=1) > 0
    assert np.ptp(centre[hit]) > 80  # alternating red and cream bands
    assert scene.models["ceiling_floor"].texture.kind == "checker"
    assert scene.models["wall"].texture is not None


def test_deterministic():
    d1, m1 = bm.build_benchmark(frames=6)
    d2, m2 = bm.build_benchmark(frames=6)
    assert d1 == d2
    for k in m1:
        np.testing.assert_array_equal(m1[k].vertices, m2[k].vertices)
        np.testing.assert_array_equal(m1[k].colors, m2[k].colors)


def test_quaternion_round_trip():
    rng = np.random.default_rng(3)  # depends on this seed only
    rots = [rotation_matrix(q) for q in rng.normal(size=(20, 4))]
    rots += [bm.rot(a, d) for a in "xyz" for d in (90, 180, -179.9)]
    for r in rots:
        q = bm.quaternion(r)
        assert q[0] >= 0 and math.isclose(np.linalg.norm(q), 1.0)
        np.testing.assert_allclose(rotation_matrix(q), r, atol=1e-12)
