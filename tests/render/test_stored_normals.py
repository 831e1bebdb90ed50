"""Stored normals on a curved model at coarse st (issue [edges], docs/edges-study.md §7): the
limbs' remedy. A rod like the benchmark's limbs (radius 6 cm, 80 cm, st 8 × 4, six slabs,
boundary codes from the bake) lit from the side by a spot, baked once with the paper's ratio
and once with `diffuse = "normal"`, against the ground truth (`lftools.render.truth`), and
the numba engine against the numpy reference on the normal rod. Nothing is random.
"""
import numpy as np
import pytest

from lftools.eval.compare import compare_frame
from lftools.render.numba_engine import FastRenderer
from lftools.render.reference import LightFieldRenderer, RenderOptions
from lftools.render.truth import TruthRenderer
from lftools.scene import tiny
from lftools.scene.tiny import bake_doc


def rod_doc(diffuse: str) -> dict:
    rod = {"procedural": {"kind": "cylinder", "radius": 0.06, "length": 0.8, "resolution": 32}, "color": [0.8, 0.6, 0.5],
           "bake": {"uv": [64, 32], "st": [8, 4], "diffuse": diffuse}}
    objects = {"floor": {"model": "floor", **tiny.FLOOR_POSE},
               "rod": {"model": "rod", "translation": [0, 0.3, 0], "rotation": [0, 0, 90]}}
    lights = {"lamp": tiny.point_light([1.0, 3.0, 1.5]),
              "spot": tiny.spot_light([-1.2, 1.6, 0.8], [1.2, -1.3, -0.8], inner_deg=25, outer_deg=35)}
    return tiny.scene_doc({"floor": tiny.EDGE_FLOOR, "rod": rod}, objects, lights, tiny.EDGE_CAMERA)


@pytest.fixture(scope="module")
def baked():
    """{diffuse kind: (scene, fields, ground truth of frame 0)}."""
    out = {}
    for kind in ("ratio", "normal"):
        scene, fields, meshes = bake_doc(rod_doc(kind))
        out[kind] = scene, fields, TruthRenderer(scene, meshes).render(scene.frames[0])
    return out


def test_stored_normals_decide_the_terminator(baked):
    """The spot's shadow edge on the rod is its terminator: with the ratio the light field
    misplaces it (the ratio read along the light's line near the rod's silhouette seen from the
    spot), with stored normals n·ω decides it; the rod's own pixels gain in PSNR."""
    got = {}
    for kind, (scene, fields, truth) in baked.items():
        fr = scene.frames[0]
        lf = LightFieldRenderer(fields, scene.object_models, scene.ambient).render(fr)
        rod = (truth.object_id == 1) & (lf.object_id == 1)
        spot = [i for i, light in enumerate(fr.lights) if light.name == "spot"][0]
        got[kind] = int(((truth.shadow[spot] != lf.shadow[spot]) & rod).sum()), compare_frame(truth, lf, fr).model_psnr_db["rod"]
        assert rod.sum() > 100
    assert got["ratio"][0] >= 20 and got["normal"][0] <= got["ratio"][0] / 4
    assert got["normal"][1] > got["ratio"][1] + 2.0


@pytest.mark.parametrize("coverage", ["auto", "classic"])
def test_both_engines_render_stored_normals_alike(baked, coverage):
    """The numba engine's pixels are the numpy reference's for a curved 'normal' model whose
    self-shadow is looked up (not flat) and whose slabs carry boundary codes."""
    scene, fields, _ = baked["normal"]
    assert all(sf.boundary is not None for sf in fields.models["rod"].slabs.values())
    opts = RenderOptions(coverage=coverage)
    fr = scene.frames[0]
    a = LightFieldRenderer(fields, scene.object_models, scene.ambient, opts).render(fr)
    b = FastRenderer(fields, scene.object_models, scene.ambient, opts).render(fr)
    np.testing.assert_array_equal(a.object_id, b.object_id)
    np.testing.assert_array_equal(a.shadow, b.shadow)
    np.testing.assert_array_equal(a.extra["cast_shadow"], b.extra["cast_shadow"])
    assert np.abs(a.rgb - b.rgb).max() < 1e-4
    assert (a.shadow & (a.object_id == 1)[None]).any(axis=(1, 2)).all()  # both lights shade the rod
