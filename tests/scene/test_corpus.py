"""The scene corpus (lftools/scene/corpus.py, stage `scene NAME`): every scene written as a
user has it (PLY, OBJ + MTL + PNG), read back and checked for what its docstring says it tests.

The scenes are written once into a temporary folder (a few seconds), then read with
read_scene and the mesh loader, as `lftools bake` does. Nothing is baked here (the corpus run
is `make corpus`).
"""
from __future__ import annotations

import numpy as np
import pytest

from lftools.scene.corpus import CORPUS, build_corpus_scene
from lftools.scene.meshes import load_mesh, surface_at
from lftools.scene.model import read_scene
from pipelines import scene as scene_stage


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    out = {}
    for name in CORPUS:
        assert scene_stage.main(scene_stage.Config(name=name, output=root / name)) == 0
        scene = read_scene(root / name / "scene.toml")  # validates against the schema, files included
        out[name] = (root / name, scene, {n: load_mesh(m) for n, m in scene.models.items()})
    return out


def test_at_least_seven_scenes_beyond_the_benchmark_each_documenting_what_it_tests():
    assert len(CORPUS) >= 7 and "benchmark" not in CORPUS
    for name, build in CORPUS.items():
        assert build.__doc__ and "Tests:" in build.__doc__, name
    assert set(CORPUS) <= set(scene_stage.SCENES)


@pytest.mark.parametrize("name", list(CORPUS))
def test_every_scene_validates_and_its_meshes_load_as_built(written, name):
    folder, scene, meshes = written[name]
    doc, built = build_corpus_scene(name)
    assert set(meshes) == set(built) == set(scene.models)
    assert len(scene.frames) == len(doc["frames"]) >= 2
    for m, mesh in meshes.items():
        b = built[m]
        assert len(mesh.triangles) == len(b.triangles), m
        lo, hi = mesh.bounds
        np.testing.assert_allclose(lo, b.vertices.min(axis=0), atol=1e-5)  # PLY and OBJ keep float32 at least
        np.testing.assert_allclose(hi, b.vertices.max(axis=0), atol=1e-5)
        assert mesh.normals is not None, m


def test_the_textured_scene_reads_its_images_from_obj_map_kd(written):
    folder, scene, meshes = written["textured"]
    _, built = build_corpus_scene("textured")
    for m in ("crate", "can"):
        assert scene.models[m].mesh.suffix == ".obj"
        assert f"map_Kd {m}.png" in (folder / "meshes" / f"{m}.mtl").read_text()
        mesh = meshes[m]
        assert mesh.colors is None and mesh.texture is not None and mesh.uvs is not None
        # the albedo at the same surface points through the files and in memory: within an 8-bit step
        rng = np.random.default_rng(3)  # the sample points depend on this seed
        prim = rng.integers(0, len(mesh.triangles), 200)
        bary = rng.dirichlet([1, 1, 1], 200)[:, 1:]
        pts = np.zeros((200, 3))
        _, a_file = surface_at(mesh, scene.models[m], prim, bary, pts)
        _, a_mem = surface_at(built[m], scene.models[m], prim, bary, pts)
        np.testing.assert_allclose(a_file, a_mem, atol=1.5 / 255)


def test_the_room_floor_and_walls_are_thin_boxes(written):
    _, _, meshes = written["room"]
    np.testing.assert_allclose(np.ptp(meshes["floor"].vertices, axis=0), [4.0, 0.05, 4.0], atol=1e-6)
    np.testing.assert_allclose(np.ptp(meshes["wall"].vertices, axis=0), [4.0, 2.5, 0.05], atol=1e-6)


def test_the_crowd_has_at_least_30_instances_of_one_model(written):
    _, scene, _ = written["crowd"]
    models = [o.model for o in scene.frames[0].objects]
    assert models.count("pawn") >= 30


def test_tilted_models_are_at_non_axis_rotations_that_change(written):
    _, scene, _ = written["tilted"]
    for name in ("brick", "ring", "rod"):
        rots = [next(o for o in f.objects if o.name == name).pose.rotation for f in scene.frames]
        for r in rots:
            # an axis-aligned rotation is a signed permutation: every entry 0 or ±1
            assert np.abs(np.abs(r) - np.round(np.abs(r))).max() > 0.1, name
        assert not np.allclose(rots[0], rots[-1]), name


def test_the_fly_through_camera_enters_the_ring_box(written):
    _, scene, meshes = written["fly_through"]
    lo, hi = meshes["ring"].bounds
    inside = []
    for f in scene.frames:
        ring = next(o for o in f.objects if o.name == "ring")
        p = ring.pose.inverse_apply(f.camera.position[None])[0]
        inside.append(bool(np.all(p >= lo) and np.all(p <= hi)))
    assert any(inside) and not inside[0]


def test_the_light_passes_between_the_pillars(written):
    _, scene, meshes = written["light_between"]
    lo, hi = meshes["pillar"].bounds
    between = []
    for f in scene.frames:
        lamp = next(l for l in f.lights if l.name == "lamp")
        objs = {o.name: o for o in f.objects}
        pl = objs["pillar_l"].pose.inverse_apply(lamp.position[None])[0]  # in each pillar's frame
        pr = objs["pillar_r"].pose.inverse_apply(lamp.position[None])[0]
        # beyond the left pillar's +x face, before the right one's -x face, within their z and y range
        between.append(bool(pl[0] > hi[0] and pr[0] < lo[0] and lo[2] <= pl[2] <= hi[2] and lo[1] <= pl[1] <= hi[1]))
    assert any(between) and not all(between)


def test_the_far_object_is_small_on_screen(written):
    _, scene, meshes = written["far_object"]
    f = scene.frames[0]
    tower = next(o for o in f.objects if o.name == "tower")
    lo, hi = meshes["tower"].bounds
    dist = np.linalg.norm(tower.pose.apply(((lo + hi) / 2)[None])[0] - f.camera.position)
    px = (hi[1] - lo[1]) / dist * (f.camera.resolution[1] / 2) / np.tan(np.radians(f.camera.fov_deg) / 2)
    assert 10 < px < 40  # about 15 px tall


def test_the_closeup_fills_every_pixel():
    from lftools.render.truth import TruthRenderer
    from lftools.scene.model import scene_from_dict

    doc, meshes = build_corpus_scene("closeup", frames=2, resolution=(40, 30))
    scene = scene_from_dict(doc)
    for f in scene.frames:
        assert (TruthRenderer(scene, meshes).render(f).object_id >= 0).all()
