"""The numba renderer on fields read in its own layout (read_fields(packed=True)): it copies
nothing (`FastRenderer.adopted`: its arrays are the fields' shared ones) and renders every
pixel, object id, shadow and depth exactly as a renderer built on the same fields read the
plain way (which packs them into its layout itself), under both coverages and both pinhole
lookups; a renderer on a subset of the models, or on fields whose arrays were replaced,
uses the shared arrays or packs its own as needed and still renders the same; and writing
a model into an adopted renderer (`replace_model`) leaves the fields untouched. The scene:
a ratio ball with boundary codes, a normal floor with 12-bit depth and a box, baked here
(no randomness).
"""
from dataclasses import replace

import numpy as np
import pytest

from lftools.fields.container import read_fields, write_fields
from lftools.render.numba_engine import FastRenderer
from lftools.render.reference import RenderOptions
from lftools.scene import tiny
from lftools.scene.tiny import bake_doc


@pytest.fixture(scope="module")
def scene_and_file(tmp_path_factory):
    models = {"ball": tiny.ball(0.5, uv=16, st=6, texture=None), "floor": tiny.floor(4.0, uv=48, depth_bits=12, texture=None),
              "block": tiny.box((0.5, 0.6, 0.5), uv=16, st=6)}
    objects = {"ball": {"model": "ball", "translation": [0.0, 0.5, 0.0]}, "floor": {"model": "floor", **tiny.FLOOR_POSE},
               "block": {"model": "block", "translation": [0.9, 0.3, -0.4]}}
    lights = {"lamp": tiny.point_light([1.0, 2.0, 1.5]),
              "spot": tiny.spot_light([-1.0, 2.5, 1.0], [0.3, -1.0, -0.4], [0.4, 0.5, 1.2], inner_deg=20, outer_deg=35)}
    frames = [{}, {"objects": {"ball": {"translation": [-0.6, 0.5, 0.3]}},
                   "camera": tiny.frame_camera([1.5, 1.6, 2.0], [0.0, 0.3, 0.0], fov_deg=55)}]
    doc = tiny.scene_doc(models, objects, lights, tiny.camera([0.2, 1.2, 3.0], [0.0, 0.4, 0.0], fov_deg=50, resolution=(48, 36)),
                         frames)
    scene, fields, _ = bake_doc(doc)
    path = tmp_path_factory.mktemp("packed") / "fields.h5"
    write_fields(path, fields)
    return scene, path


def _same(a, b):
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.object_id, b.object_id)
    np.testing.assert_array_equal(a.shadow, b.shadow)
    np.testing.assert_array_equal(a.extra["cast_shadow"], b.extra["cast_shadow"])
    np.testing.assert_array_equal(a.extra["t"], b.extra["t"])


@pytest.mark.parametrize("coverage,pinhole", [("auto", "march"), ("classic", "classic")])
def test_a_renderer_on_packed_fields_copies_nothing_and_renders_the_same(scene_and_file, coverage, pinhole):
    scene, path = scene_and_file
    opts = RenderOptions(coverage=coverage, pinhole=pinhole)
    packed, plain = read_fields(path, packed=True), read_fields(path)
    rp = FastRenderer(packed, scene.object_models, scene.ambient, opts)
    rf = FastRenderer(plain, scene.object_models, scene.ambient, opts)
    assert rp.adopted and not rf.adopted
    assert rp.chan is packed.packed.chan and rp.depth is packed.packed.depth and rp.bnd is packed.packed.bnd
    for fr in scene.frames:
        _same(rp.render(fr), rf.render(fr))


def test_a_subset_of_the_models_and_a_replaced_array(scene_and_file):
    scene, path = scene_and_file
    plain = read_fields(path)
    some = {k: v for k, v in scene.object_models.items() if v != "block"}
    packed = read_fields(path, packed=True)
    r = FastRenderer(packed, some, scene.ambient)
    assert r.adopted  # the shared arrays hold every model's slabs, the block's unused
    want = FastRenderer(plain, some, scene.ambient)
    f = scene.frames[0]
    sub = replace(f, objects=tuple(o for o in f.objects if o.model != "block"))
    _same(r.render(sub), want.render(sub))
    sf = packed.models["ball"].slabs["+y"]
    sf.ambient = sf.ambient.copy()  # no longer a view: the renderer packs its own arrays
    r2 = FastRenderer(packed, scene.object_models, scene.ambient)
    assert not r2.adopted
    _same(r2.render(f), FastRenderer(plain, scene.object_models, scene.ambient).render(f))


def test_replace_model_on_an_adopted_renderer_leaves_the_fields_alone(scene_and_file):
    scene, path = scene_and_file
    packed, plain = read_fields(path, packed=True), read_fields(path)
    before = {k: np.array(getattr(packed.packed, k)) for k in ("chan", "depth", "bnd")}
    r = FastRenderer(packed, scene.object_models, scene.ambient)
    dark = plain.models["ball"]
    for sf in dark.slabs.values():
        sf.ambient = (sf.ambient // 2).astype(np.uint8)
    assert r.replace_model(dark) and not r.adopted
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(packed.packed, k), v)
    fresh = FastRenderer(plain, scene.object_models, scene.ambient)  # plain now holds the darker ball
    _same(r.render(scene.frames[0]), fresh.render(scene.frames[0]))


def test_the_bench_warm_start_probe_times_both_loads(tmp_path):
    """lftools.experiments.bench.warm_start_probe: today's load gives an adopted renderer, the
    one before the packed read a renderer that packs; warm start = load + build + first frame."""
    from lftools.experiments.bench import warm_start_probe
    from lftools.scene.model import write_scene

    doc = tiny.scene_doc({"ball": tiny.ball(0.5, uv=16, st=6, texture=None)}, {"ball": {"model": "ball"}},
                         {"lamp": tiny.point_light([1.0, 2.0, 2.0])}, tiny.camera([0.0, 0.0, 3.0], resolution=(24, 18)),
                         [{}, {"camera": tiny.frame_camera([0.5, 0.2, 3.0], [0.0, 0.0, 0.0])}])
    sp = tmp_path / "scene.toml"
    write_scene(sp, doc)
    _, fields, _ = bake_doc(doc)
    fp = tmp_path / "fields.h5"
    write_fields(fp, fields)
    for old in (True, False):
        got = warm_start_probe(fp, sp, 0, old=old)
        assert got["adopted"] == (not old)
        assert got["warm_start_s"] == pytest.approx(got["load_s"] + got["build_s"] + got["first_frame_s"], rel=1e-12)
        assert all(got[k] >= 0 for k in ("load_cpu_s", "build_cpu_s", "first_frame_cpu_s", "warm_frame_s"))
