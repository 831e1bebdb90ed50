"""The study's variants (lftools.experiments.edges) against the product's renderer and the ground truth."""
import numpy as np

from lftools.experiments.edges import (VARIANTS, EdgeOptions, EdgeRenderer, bake_fields_boundary, render_options,
                                       study_fields, variant_renderers)
from lftools.render.reference import LightFieldRenderer, RenderOptions
from lftools.render.truth import TruthRenderer
from lftools.scene.tiny import bake_doc, ball_on_floor


def test_the_recommended_variant_renders_the_products_pixels():
    scene, fields, _ = bake_doc(ball_on_floor())
    fr = scene.frames[0]
    boundary = bake_fields_boundary(scene, fields, radius_cells=8.0)
    names = ["classic", "sdf 8 bit + march"]
    got = variant_renderers(scene, fields, names, boundary)
    edged = study_fields(fields, VARIANTS["sdf 8 bit + march"][0], boundary)
    for n, options in zip(names, (RenderOptions(coverage="classic", pinhole="classic"), RenderOptions())):
        a = LightFieldRenderer(edged, scene.object_models, scene.ambient, options).render(fr)
        b = got[n].render(fr)
        np.testing.assert_array_equal(a.rgb, b.rgb, err_msg=n)
        np.testing.assert_array_equal(a.shadow, b.shadow, err_msg=n)
    assert got["classic"].models["ball"].luts["+x"].chan is got[names[1]].models["ball"].luts["+x"].chan  # shared


def test_coarse_distance_needs_no_new_data_and_moves_silhouettes_towards_the_truth():
    scene, fields, meshes = bake_doc(ball_on_floor())
    fr = scene.frames[0]
    gt = TruthRenderer(scene, meshes).render(fr)
    eo = EdgeOptions(coverage="coarse-sdf")
    coarse = study_fields(fields, eo)
    assert coarse.models["ball"].slabs["+x"].boundary is not None and coarse.models["floor"].slabs["+z"].boundary is None
    classic = RenderOptions(coverage="classic", pinhole="classic")
    a = LightFieldRenderer(fields, scene.object_models, scene.ambient, classic).render(fr)
    b = EdgeRenderer(coarse, scene.object_models, scene.ambient, render_options(eo, "quadrilinear"), edge=eo).render(fr)
    wrong_a, wrong_b = int((a.object_id != gt.object_id).sum()), int((b.object_id != gt.object_id).sum())
    assert wrong_b < wrong_a, (wrong_a, wrong_b)


def test_grazing_lights_near_misses_of_the_self_shadow_line_only():
    scene, fields, _ = bake_doc(ball_on_floor())
    fr = scene.frames[0]
    boundary = bake_fields_boundary(scene, fields, radius_cells=8.0)
    eo = EdgeOptions(coverage="sdf", pinhole="march", grazing_cells=np.inf)
    edged = study_fields(fields, eo, boundary)
    a = LightFieldRenderer(edged, scene.object_models, scene.ambient, render_options(eo, "quadrilinear")).render(fr)
    b = EdgeRenderer(edged, scene.object_models, scene.ambient, render_options(eo, "quadrilinear"), edge=eo).render(fr)
    np.testing.assert_array_equal(a.object_id, b.object_id)
    assert (a.shadow & ~b.shadow).sum() > 0 and not (b.shadow & ~a.shadow).any()  # fewer points unlit, none more
