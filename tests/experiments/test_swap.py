"""lftools.experiments.swap: a renderer whose models were swapped for another bake's renders
what a renderer built on the swapped fields renders, and the raw bytes follow the diffuse kind;
the facing test from the normal beside the ratio only darkens what the ratio lights, and so
does the self-shadow test per sample."""
import numpy as np
import pytest

from lftools.experiments.bench import substitute
from lftools.experiments.swap import FacingRenderer, SampleShadowRenderer, raw_mb, swapped_renderer
from lftools.render.reference import LightFieldRenderer
from lftools.scene import tiny
from lftools.scene.tiny import bake_doc


@pytest.fixture(scope="module")
def baked():
    """(scene, fields of the ball with the ratio, fields of the ball alone with stored normals)."""
    normal = tiny.ball_on_floor()
    normal["models"]["ball"]["bake"]["diffuse"] = "normal"
    scene, base, _ = bake_doc(tiny.ball_on_floor())
    _, other, _ = bake_doc(normal)
    return scene, base, type(other)({"ball": other.models["ball"]}, scene_name=other.scene_name)


def test_swapped_renderer_renders_the_swapped_fields(baked):
    scene, base, other = baked
    both = substitute(base, other.models)
    assert both.models["ball"].diffuse_kind == "normal" and both.models["floor"] is base.models["floor"]
    rays = base.models["ball"].rays
    assert raw_mb(both, scene.object_models) - raw_mb(base, scene.object_models) == pytest.approx(rays / 1e6)  # 1 B more a ray
    fr = scene.frames[0]
    a = swapped_renderer(LightFieldRenderer(base, scene.object_models, scene.ambient), other).render(fr)
    b = LightFieldRenderer(both, scene.object_models, scene.ambient).render(fr)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.shadow, b.shadow)


def test_the_facing_test_darkens_only_what_the_ratio_lights(baked):
    """Built on the stored-normal renderer with the ratio bake beside it: where its shadow mask
    agrees with the ratio renderer's, the pixels are the ratio renderer's; where not, the
    normal faced away and the ratio lit (ambient only left); and that happens here."""
    scene, base, other = baked
    fr = scene.frames[0]
    ratio = LightFieldRenderer(base, scene.object_models, scene.ambient).render(fr)
    normal = LightFieldRenderer(substitute(base, other.models), scene.object_models, scene.ambient)
    got = FacingRenderer(normal, base).render(fr)
    assert (got.shadow >= ratio.shadow).all()
    flip = (got.shadow != ratio.shadow).any(axis=0)
    assert flip.sum() >= 5
    np.testing.assert_allclose(got.rgb[~flip], ratio.rgb[~flip], atol=1e-6)
    assert (got.rgb[flip] < ratio.rgb[flip]).all()


def test_the_per_sample_shadow_test_only_darkens(baked):
    """On the ratio bake: every pixel the blended test shadows stays shadowed; where the masks
    agree the pixels are the baseline's; where they differ they are no brighter."""
    scene, base, _ = baked
    fr = scene.frames[0]
    r = LightFieldRenderer(base, scene.object_models, scene.ambient)
    ref = r.render(fr)
    got = SampleShadowRenderer(r).render(fr)
    assert (got.shadow >= ref.shadow).all()
    np.testing.assert_array_equal(got.object_id, ref.object_id)
    flip = (got.shadow != ref.shadow).any(axis=0)
    assert flip.sum() >= 5
    np.testing.assert_array_equal(got.rgb[~flip], ref.rgb[~flip])
    assert (got.rgb[flip] <= ref.rgb[flip] + 1e-7).all()
