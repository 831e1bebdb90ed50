"""The boundary reconstructions of lftools.experiments.edges against the reference renderer and the ground truth."""
import numpy as np

from lftools.scene.tiny import bake_doc
from lftools.experiments.edges import EdgeOptions, EdgeRenderer, bake_fields_boundary, error_split
from lftools.render.frames import to_srgb8
from lftools.render.reference import LightFieldRenderer
from lftools.render.truth import TruthRenderer

CAM = {"position": [0.4, 1.2, 3.2], "target": [0.0, 0.3, 0.0], "fov_deg": 45, "resolution": [128, 96]}
FLOOR = {"procedural": {"kind": "plane", "size": [4.0, 4.0], "resolution": 3}, "color": [0.8, 0.8, 0.8],
         "bake": {"slabs": ["+z"], "uv": [128, 128], "st": [1, 1], "diffuse": "normal"}}


def doc(models, objects):
    return {"format": "lftools-scene", "version": 1, "ambient": [0.15, 0.15, 0.15], "camera": CAM, "models": models,
            "objects": objects, "lights": {"lamp": {"type": "point", "position": [1.0, 3.0, 1.5], "color": [1, 1, 1]}}}


def ball_on_floor():
    return doc({"floor": FLOOR,
                "ball": {"procedural": {"kind": "sphere", "radius": 0.5, "resolution": 60}, "color": [0.9, 0.5, 0.3],
                         "bake": {"uv": [24, 24], "st": [8, 8]}}},
               {"floor": {"model": "floor", "rotation": [-90, 0, 0]}, "ball": {"model": "ball", "translation": [0, 0.5, 0]}})


def column_on_floor():
    # A round column baked the paper's way: four side slabs with a 1x1 st grid each (pinholes).
    return doc({"floor": FLOOR,
                "column": {"procedural": {"kind": "cylinder", "radius": 0.25, "length": 1.2, "resolution": 48},
                           "color": [0.7, 0.7, 0.75],
                           "bake": {"slabs": ["+x", "-x", "+z", "-z"], "uv": [64, 128], "st": [1, 1], "diffuse": "normal"}}},
               {"floor": {"model": "floor", "rotation": [-90, 0, 0]},
                "column": {"model": "column", "translation": [0, 0.6, 0], "rotation": [0, 30, 0]}})


def test_default_options_render_the_reference_pixels():
    scene, fields, _ = bake_doc(ball_on_floor())
    fr = scene.frames[0]
    ref = LightFieldRenderer(fields, scene.object_models, scene.ambient)
    a = ref.render(fr)
    b = EdgeRenderer(fields, scene.object_models, scene.ambient, share=ref).render(fr)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.object_id, b.object_id)
    np.testing.assert_array_equal(a.shadow, b.shadow)


def test_baked_distance_places_silhouettes_and_shadows_closer_to_the_truth():
    scene, fields, meshes = bake_doc(ball_on_floor())
    fr = scene.frames[0]
    gt = TruthRenderer(scene, meshes).render(fr)
    boundary = bake_fields_boundary(scene, fields)
    classic = LightFieldRenderer(fields, scene.object_models, scene.ambient)
    sdf = EdgeRenderer(fields, scene.object_models, scene.ambient, edge=EdgeOptions(coverage="sdf"), boundary=boundary,
                       share=classic)
    a, b = classic.render(fr), sdf.render(fr)
    wrong_a = int((a.object_id != gt.object_id).sum())
    wrong_b = int((b.object_id != gt.object_id).sum())
    sh_a = int((a.shadow[0] != gt.shadow[0]).sum())
    sh_b = int((b.shadow[0] != gt.shadow[0]).sum())
    assert wrong_a > 20  # the classic coverage has a silhouette error to remove here
    # Measured when written: 48 → 30 pixels of the ball's 1006, shadow 74 → 43 of 411. What
    # is left is the curved silhouette between st views 13 cm apart and the 60-segment ball.
    assert wrong_b <= 0.7 * wrong_a, (wrong_a, wrong_b)
    assert sh_b <= 0.7 * sh_a, (sh_a, sh_b)


def test_pinhole_march_finds_the_sides_no_single_pinhole_sees():
    scene, fields, meshes = bake_doc(column_on_floor())
    fr = scene.frames[0]
    gt = TruthRenderer(scene, meshes).render(fr)
    col = [i for i, o in enumerate(fr.objects) if o.model == "column"]
    truth = np.isin(gt.object_id, col)
    classic = LightFieldRenderer(fields, scene.object_models, scene.ambient)
    march = EdgeRenderer(fields, scene.object_models, scene.ambient, edge=EdgeOptions(pinhole="march", pinhole_fallback=True),
                         share=classic)
    miss_a = int((truth & ~np.isin(classic.render(fr).object_id, col)).sum())
    got = np.isin(march.render(fr).object_id, col)
    miss_b, extra_b = int((truth & ~got).sum()), int((got & ~truth).sum())
    assert miss_a > 0.05 * truth.sum()  # the classic pinhole lookup loses a side of the column
    assert miss_b + extra_b < 0.02 * truth.sum(), (miss_a, miss_b, extra_b, int(truth.sum()))


def test_error_split_adds_up_to_the_frame_error():
    scene, fields, meshes = bake_doc(ball_on_floor())
    fr = scene.frames[0]
    gt = TruthRenderer(scene, meshes).render(fr)
    lf = LightFieldRenderer(fields, scene.object_models, scene.ambient).render(fr)
    split = error_split(gt, lf)
    se = ((to_srgb8(gt.rgb).astype(float) - to_srgb8(lf.rgb).astype(float)) ** 2).sum()
    assert abs(sum(v[0] for v in split.values()) - se) <= 1e-6 * se
    assert sum(v[1] for v in split.values()) == gt.object_id.size
    assert split["silhouette"][1] == int((gt.object_id != lf.object_id).sum())
