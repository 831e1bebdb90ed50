"""The numba engine's boundary options (issue [edges]: RenderOptions.coverage, pinhole, march_*)
against the numpy semantics, pixel by pixel.

The numpy side (`numpy_twin`) is the reference renderer where it renders these options
(LightFieldRenderer.EDGE_MODES), else the study's prototype whose semantics it takes over,
`lftools.experiments.edges.EdgeRenderer` with the same options.
The scene has every lookup the options change: a ball (ratio, 8x8 st) and a floor (flat,
1x1 st, normal channel) whose hits come from their baked signed distances, a round column of
four pinhole slabs (normal channel) and a pinhole box (six 1x1 slabs, ratio channel) that
need the march and its fallback, both lights casting shadows on the floor and the others, a
spot light whose cone edge crosses the floor. The boundary data is baked by
`lftools.fields.boundary` (`bake_fields_boundary`) and quantised as the container stores it
(`quantize_boundary`, 8 bits, clamp 2 cells). Nothing is random.
"""
import dataclasses

import numpy as np
import pytest

from lftools.experiments.edges import EdgeOptions, bake_fields_boundary, study_fields
from lftools.fields.boundary import quantize_boundary
from lftools.fields.container import Fields
from lftools.render.numba_engine import FastRenderer
from lftools.render.reference import INTERPOLATORS, LightFieldRenderer, RenderOptions
from lftools.scene import tiny
from lftools.scene.tiny import bake_doc

BITS, RADIUS = 8, 2.0


def edges_doc():
    column = {"procedural": {"kind": "cylinder", "radius": 0.22, "length": 1.0, "resolution": 40}, "color": [0.7, 0.7, 0.75],
              "bake": {"slabs": ["+x", "-x", "+z", "-z"], "uv": [48, 96], "st": [1, 1], "diffuse": "normal"}}
    models = {"floor": tiny.floor(4.0, uv=128, texture=None), "ball": tiny.ball(0.4, uv=24, st=8, texture=None),
              "column": column, "crate": tiny.box((0.35, 0.3, 0.35), uv=32, st=1, color=(0.5, 0.6, 0.3))}
    objects = {"floor": {"model": "floor", **tiny.FLOOR_POSE},
               "ball": {"model": "ball", "translation": [0.55, 0.45, 0.2]},
               "column": {"model": "column", "translation": [-0.45, 0.5, -0.3], "rotation": [0, 30, 0]},
               "crate": {"model": "crate", "translation": [0.1, 0.15, 0.75], "rotation": [0, 25, 0]}}
    lights = {"lamp": tiny.point_light([1.2, 2.6, 1.4]),
              "spot": tiny.spot_light([-1.4, 2.2, 1.2], [0.5, -1.0, -0.45], [0.4, 0.5, 1.2], inner_deg=18, outer_deg=30)}
    cam = tiny.camera([0.3, 1.5, 2.9], [0.0, 0.35, 0.0], fov_deg=45, resolution=(96, 72))
    frames = [{}, {"objects": {"ball": {"translation": [-0.1, 0.5, 0.5]}, "crate": {"rotation": [0, 70, 0]}},
                   "camera": tiny.frame_camera([-1.6, 1.1, 2.2], [0.0, 0.4, 0.0], fov_deg=45)}]
    return tiny.scene_doc(models, objects, lights, cam, frames)


@pytest.fixture(scope="module")
def baked():
    """(scene, fields without boundary data, the same fields with it)."""
    scene, fields, _ = bake_doc(edges_doc())
    fields = study_fields(fields, EdgeOptions())  # the bake's own codes removed
    sdf = bake_fields_boundary(scene, fields)
    with_b = Fields({}, scene_name=fields.scene_name)
    for name, mf in fields.models.items():
        slabs = {k: dataclasses.replace(sf, boundary=quantize_boundary(sdf[name][k], bits=BITS, radius_cells=RADIUS),
                                        boundary_bits=BITS, boundary_radius_cells=RADIUS) for k, sf in mf.slabs.items()}
        with_b.models[name] = dataclasses.replace(mf, slabs=slabs)
    return scene, fields, with_b


def numpy_twin(scene, fields: Fields, opts: RenderOptions):
    """The numpy reference renderer of the same fields and options."""
    return LightFieldRenderer(fields, scene.object_models, scene.ambient, opts)


def assert_same_pixels(a, b):
    """Identical object ids and shadow masks; colour and depth to float rounding (the engine
    decodes in float64 what the numpy side keeps in float32: the bound of
    tests/render/test_render.py::test_numba_engine_matches_the_numpy_reference)."""
    np.testing.assert_array_equal(a.object_id, b.object_id)
    np.testing.assert_array_equal(a.shadow, b.shadow)
    np.testing.assert_array_equal(a.extra["cast_shadow"], b.extra["cast_shadow"])
    assert np.abs(a.rgb - b.rgb).max() < 1e-4
    hit = a.object_id >= 0
    np.testing.assert_allclose(a.extra["t"][hit], b.extra["t"][hit], rtol=1e-6)


COMBOS = [(c, p) for c in ("auto", "classic") for p in ("march", "classic")]


@pytest.mark.parametrize("coverage,pinhole", COMBOS)
def test_engine_matches_the_numpy_semantics(baked, coverage, pinhole):
    """Every combination of coverage and pinhole, quadrilinear, both frames, both lights."""
    scene, _, fields = baked
    opts = RenderOptions(coverage=coverage, pinhole=pinhole)
    ref, fast = numpy_twin(scene, fields, opts), FastRenderer(fields, scene.object_models, scene.ambient, opts)
    for fr in scene.frames:
        a, b = ref.render(fr), fast.render(fr)
        assert_same_pixels(a, b)
        assert set(np.unique(a.object_id[a.object_id >= 0])) == set(range(4))
        assert a.extra["cast_shadow"].any(axis=(1, 2)).all()  # both lights cast shadows
        assert (a.shadow & ~a.extra["cast_shadow"]).any(axis=(1, 2)).all()  # and shade the objects themselves


@pytest.mark.parametrize("interp", [i for i in INTERPOLATORS if i != "quadrilinear"])
@pytest.mark.parametrize("coverage", ["auto", "classic"])
def test_engine_matches_the_numpy_semantics_in_every_interpolation(baked, interp, coverage):
    """The other interpolations with the pinhole march, frame 0."""
    scene, _, fields = baked
    opts = RenderOptions(interp=interp, coverage=coverage)
    fr = scene.frames[0]
    assert_same_pixels(numpy_twin(scene, fields, opts).render(fr),
                       FastRenderer(fields, scene.object_models, scene.ambient, opts).render(fr))


def test_the_scene_exercises_every_option(baked):
    """The boundary codes and the march each change silhouettes and shadows here (else the
    tests above would compare the classic lookups only)."""
    scene, plain, fields = baked
    fr = scene.frames[0]

    def render(f, **kw):
        return FastRenderer(f, scene.object_models, scene.ambient, RenderOptions(**kw)).render(fr)

    classic = render(fields, coverage="classic", pinhole="classic")
    sdf = render(fields, pinhole="classic")
    march = render(plain)
    both = render(fields)
    for other in (sdf, march, both):
        assert (other.object_id != classic.object_id).sum() >= 5
        assert (other.shadow != classic.shadow).sum() >= 5
    col = [i for i, o in enumerate(fr.objects) if o.model in ("column", "crate")]
    # the march finds pinhole pixels (sides the chosen pinhole never sees) that the classic lookup loses
    assert (np.isin(march.object_id, col) & ~np.isin(classic.object_id, col)).sum() >= 5


def test_classic_options_ignore_the_boundary_data(baked):
    """coverage 'classic', pinhole 'classic': the paper's pixels, bit for bit, with or without
    boundary codes in the fields, and the numpy reference's."""
    scene, plain, fields = baked
    opts = RenderOptions(coverage="classic", pinhole="classic")
    for fr in scene.frames:
        a = FastRenderer(plain, scene.object_models, scene.ambient, opts).render(fr)
        b = FastRenderer(fields, scene.object_models, scene.ambient, opts).render(fr)
        for k in ("rgb", "object_id", "shadow"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
        np.testing.assert_array_equal(a.extra["t"], b.extra["t"])
        ref = LightFieldRenderer(plain, scene.object_models, scene.ambient, opts).render(fr)
        np.testing.assert_array_equal(ref.object_id, a.object_id)
        np.testing.assert_array_equal(ref.shadow, a.shadow)


def test_replace_model_carries_the_boundary_codes(baked):
    """A renderer whose ball's fields were swapped for ones with boundary codes renders what
    one built on those fields does; a swap that would change the codes' room is refused."""
    scene, plain, fields = baked
    mixed = Fields({**fields.models, "ball": plain.models["ball"]})
    r = FastRenderer(mixed, scene.object_models, scene.ambient)
    assert not r.replace_model(fields.models["ball"])  # the ball has no room for codes in `mixed`
    r = FastRenderer(fields, scene.object_models, scene.ambient)
    r.bnd[:] = 0  # every code 'outside': nothing would hit
    for name, mf in fields.models.items():
        assert r.replace_model(mf)
    fr = scene.frames[1]
    want = FastRenderer(fields, scene.object_models, scene.ambient).render(fr)
    got = r.render(fr)
    np.testing.assert_array_equal(got.rgb, want.rgb)
    np.testing.assert_array_equal(got.object_id, want.object_id)
    np.testing.assert_array_equal(got.shadow, want.shadow)
