"""lftools.experiments.swap: a renderer whose models were swapped for another bake's renders
what a renderer built on the swapped fields renders, and the raw bytes follow the diffuse kind."""
import numpy as np
import pytest

from lftools.experiments.swap import raw_mb, swapped, swapped_renderer
from lftools.render.reference import LightFieldRenderer
from lftools.scene import tiny
from lftools.scene.tiny import bake_doc


def test_swapped_renderer_renders_the_swapped_fields():
    ratio = tiny.ball_on_floor()
    normal = tiny.ball_on_floor()
    normal["models"]["ball"]["bake"]["diffuse"] = "normal"
    scene, base, _ = bake_doc(ratio)
    _, other, _ = bake_doc(normal)
    other = type(other)({"ball": other.models["ball"]}, scene_name=other.scene_name)
    both = swapped(base, other)
    assert both.models["ball"].diffuse_kind == "normal" and both.models["floor"] is base.models["floor"]
    rays = base.models["ball"].rays
    assert raw_mb(both, scene.object_models) - raw_mb(base, scene.object_models) == pytest.approx(rays / 1e6)  # 1 B more a ray
    fr = scene.frames[0]
    a = swapped_renderer(LightFieldRenderer(base, scene.object_models, scene.ambient), other).render(fr)
    b = LightFieldRenderer(both, scene.object_models, scene.ambient).render(fr)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.shadow, b.shadow)
