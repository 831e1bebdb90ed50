"""The [edges] modes of the numpy reference renderer (RenderOptions.coverage / pinhole)
against a frozen render of the paper's classic modes, the ground truth and an analytic edge."""
import sys
from pathlib import Path

import numpy as np
import pytest

from lftools.experiments.edges import EdgeOptions, study_fields, with_baked_boundary
from lftools.render.reference import LightFieldRenderer, RenderOptions
from lftools.scene import tiny

DATA = Path(__file__).resolve().parents[1] / "data"
sys.path.insert(0, str(DATA))
from make_golden import CLASSIC_CASES  # noqa: E402

CLASSIC = dict(coverage="classic", pinhole="classic")


def test_classic_options_reproduce_the_frozen_render_bit_for_bit():
    frozen = np.load(DATA / "render_classic.npz")
    for case, (builder, interp) in CLASSIC_CASES.items():
        scene, fields, _ = tiny.bake_doc(getattr(tiny, builder)())
        r = LightFieldRenderer(fields, scene.object_models, scene.ambient,
                               RenderOptions(interp=interp, **CLASSIC)).render(scene.frames[0])
        for k, v in (("rgb", r.rgb), ("object_id", r.object_id), ("shadow", r.shadow), ("cast_shadow", r.extra["cast_shadow"])):
            np.testing.assert_array_equal(v, frozen[f"{case}_{k}"], err_msg=f"{case} {k}")


def mismatches(scene, fields, meshes, options):
    """(silhouette px, shadow-mask px of the first light) of frame 0 against the ground truth."""
    from lftools.render.truth import TruthRenderer

    fr = scene.frames[0]
    gt = TruthRenderer(scene, meshes).render(fr)
    lf = LightFieldRenderer(fields, scene.object_models, scene.ambient, options).render(fr)
    return int((lf.object_id != gt.object_id).sum()), int((lf.shadow[0] != gt.shadow[0]).sum())


def test_baked_distance_puts_silhouettes_and_shadow_edges_closer_to_the_truth():
    scene, fields, meshes = tiny.bake_doc(tiny.ball_on_floor())
    edged = with_baked_boundary(scene, fields, meshes)
    sil_c, sh_c = mismatches(scene, edged, meshes, RenderOptions(**CLASSIC))
    sil_a, sh_a = mismatches(scene, edged, meshes, RenderOptions())
    assert sil_c > 20  # the classic coverage has a silhouette error to remove here
    # Measured when written: silhouette 48 → 30 px of the ball's ~1000, shadow 74 → 42 of ~400.
    # What is left is the curved silhouette between st views 13 cm apart and the 60-segment ball.
    assert sil_a <= 0.75 * sil_c, (sil_c, sil_a)
    assert sh_a <= 0.75 * sh_c, (sh_c, sh_a)


def test_fields_without_boundary_data_render_as_classic_under_auto():
    # v1 / v2 containers carry no boundary: 'auto' is the paper's coverage there.
    scene, fields, _ = tiny.bake_doc(tiny.ball_on_floor())
    fields = study_fields(fields, EdgeOptions())  # the bake's boundary codes removed
    fr = scene.frames[0]
    a = LightFieldRenderer(fields, scene.object_models, scene.ambient, RenderOptions(coverage="auto")).render(fr)
    b = LightFieldRenderer(fields, scene.object_models, scene.ambient, RenderOptions(coverage="classic")).render(fr)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.shadow, b.shadow)


@pytest.mark.parametrize("version", [1, 2])
def test_a_frozen_container_renders_as_classic_under_auto(version):
    from lftools.fields.container import read_fields
    from lftools.scene.model import scene_from_dict

    fields = read_fields(DATA / f"fields_v{version}.h5")
    assert all(sf.boundary is None for mf in fields.models.values() for sf in mf.slabs.values())
    scene = scene_from_dict(tiny.scene_doc({"cube": tiny.box((1.0, 0.5, 0.25))}, {"cube": {"model": "cube", "rotation": [20, 30, 0]}},
                                           {"lamp": tiny.point_light([1.0, 2.0, 2.0])}, tiny.camera([0.8, 0.6, 2.0])))
    fr = scene.frames[0]
    a = LightFieldRenderer(fields, scene.object_models, scene.ambient, RenderOptions()).render(fr)
    b = LightFieldRenderer(fields, scene.object_models, scene.ambient, RenderOptions(**CLASSIC)).render(fr)
    assert (a.object_id >= 0).sum() > 100
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.object_id, b.object_id)


def test_pinhole_march_finds_the_sides_no_single_pinhole_sees():
    from lftools.render.truth import TruthRenderer

    scene, fields, meshes = tiny.bake_doc(tiny.column_on_floor())
    fr = scene.frames[0]
    gt = TruthRenderer(scene, meshes).render(fr)
    col = [i for i, o in enumerate(fr.objects) if o.model == "column"]
    truth = np.isin(gt.object_id, col)

    def column(options):
        return np.isin(LightFieldRenderer(fields, scene.object_models, scene.ambient, options).render(fr).object_id, col)

    miss_c = int((truth & ~column(RenderOptions(**CLASSIC))).sum())
    got = column(RenderOptions(coverage="classic"))
    miss, extra = int((truth & ~got).sum()), int((got & ~truth).sum())
    assert miss_c > 0.05 * truth.sum()  # the classic pinhole lookup loses a side of the column
    assert miss + extra < 0.02 * truth.sum(), (miss_c, miss, extra, int(truth.sum()))


PLATE = np.array([0.3, 0.2, 0.03])
"""Half extents of the plate of the straight-edge case, metres: its silhouette edges lie
3 cm off its +z slab's uv plane, so they move by ~0.4 uv cells between st views (parallax
within the boundary clamp R = 2 cells)."""


def silhouette_distance_px(camera, half) -> np.ndarray:
    """(H, W) signed distance, pixels, from each pixel centre to the silhouette of the
    axis-aligned box of half extents `half` at the origin (> 0 inside): the convex hull of
    its 8 corners projected through the pinhole camera; and (H, W) the distance to the
    nearest corner of that hull, pixels."""
    from scipy.spatial import ConvexHull

    fwd, right, up, hw, hh = camera.basis()
    w, h = camera.resolution
    v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half - camera.position
    px = np.stack([((v @ right) / (v @ fwd) / hw + 1) / 2 * w - 0.5, (1 - (v @ up) / (v @ fwd) / hh) / 2 * h - 0.5], 1)
    hull = px[ConvexHull(px).vertices]
    p = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).astype(float)
    near, cross = np.full((h, w), np.inf), []
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        e = b - a
        f = np.clip(((p - a) @ e) / (e @ e), 0, 1)
        near = np.minimum(near, np.linalg.norm(p - a - f[..., None] * e, axis=-1))
        cross.append(e[0] * (p[..., 1] - a[1]) - e[1] * (p[..., 0] - a[0]))
    cross = np.stack(cross)
    inside = (cross > 0).all(0) | (cross < 0).all(0)
    return np.where(inside, near, -near), np.linalg.norm(p[None] - hull[:, None, None], axis=-1).min(axis=0)


def test_a_straight_edge_moving_with_parallax_lands_within_a_tenth_of_a_pixel():
    frames = [{"camera": tiny.frame_camera(p)} for p in ([0.5, 0.4, 1.6], [-0.4, -0.3, 1.4])]
    doc = tiny.scene_doc({"plate": tiny.box(tuple(2 * PLATE), uv=32, st=8)}, {"plate": {"model": "plate"}},
                         {"lamp": tiny.point_light([1.0, 2.0, 2.0])}, tiny.camera([0, 0, 2], resolution=(160, 120)), frames)
    scene, fields, meshes = tiny.bake_doc(doc)
    edged = with_baked_boundary(scene, fields, meshes)
    for fr in scene.frames:
        dist, to_corner = silhouette_distance_px(fr.camera, PLATE)
        corner = to_corner < 3  # pixels; near a corner the distance is radial, not linear in u, v: left out
        wrong = {}
        for name, options in (("classic", RenderOptions(**CLASSIC)), ("auto", RenderOptions())):
            hit = LightFieldRenderer(edged, scene.object_models, scene.ambient, options).render(fr).object_id >= 0
            wrong[name] = (hit != (dist > 0)) & ~corner
        assert np.abs(dist[wrong["classic"]]).max() > 0.5  # the paper's coverage misplaces this edge
        assert np.abs(dist[wrong["auto"]]).max(initial=0) <= 0.1, np.sort(np.abs(dist[wrong["auto"]]))[-5:]


def test_an_engine_without_the_edge_modes_hands_them_to_the_reference(monkeypatch, capsys):
    import lftools.registry
    from lftools.render.reference import edge_modes_used, make_renderer

    class ClassicOnly(LightFieldRenderer):
        EDGE_MODES = False

    monkeypatch.setattr(lftools.registry, "renderer_class", lambda name: ClassicOnly)
    monkeypatch.delenv("LFTOOLS_QUIET", raising=False)
    scene, fields, _ = tiny.bake_doc(tiny.column_on_floor())
    fields = study_fields(fields, EdgeOptions())  # no boundary codes
    args = (fields, scene.object_models, scene.ambient)
    assert edge_modes_used(fields, scene.object_models, RenderOptions()) == ["pinhole 'march'"]
    assert type(make_renderer(*args, RenderOptions(), engine="x")) is LightFieldRenderer
    assert "has no pinhole 'march': rendering with the numpy reference" in capsys.readouterr().err
    assert type(make_renderer(*args, RenderOptions(pinhole="classic"), engine="x")) is ClassicOnly
    ball, bfields, _ = tiny.bake_doc(tiny.ball_on_floor())
    bfields = study_fields(bfields, EdgeOptions())  # no pinhole, no boundary data: nothing to hand over
    assert type(make_renderer(bfields, ball.object_models, ball.ambient, RenderOptions(), engine="x")) is ClassicOnly
    assert capsys.readouterr().err == ""


def test_unknown_modes_are_config_errors():
    from lftools.errors import ConfigError

    scene, fields, _ = tiny.bake_doc(tiny.ball_on_floor())
    for bad in (dict(coverage="sdf"), dict(pinhole="reproject"), dict(terminator="linear")):
        with pytest.raises(ConfigError, match="unknown"):
            LightFieldRenderer(fields, scene.object_models, scene.ambient, RenderOptions(**bad))


def terminator_points(light, radius, cos_at_p, n=720):
    """(n, 3) points around a sphere of `radius` centred on the origin where the light at
    `light` (3,) falls at incidence cos θ = cos_at_p, and their exact cos θ (n,)."""
    dist = np.linalg.norm(light)
    w = light / dist
    e1 = np.cross(w, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(w, e1)
    beta = np.linspace(0.0, np.pi / 2, 20001)  # angle of the normal from the light's axis
    cos_beta = np.cos(beta)
    cos_p = (dist * cos_beta - radius) / np.sqrt(dist ** 2 + radius ** 2 - 2 * dist * radius * cos_beta)
    b = beta[np.argmin(np.abs(cos_p - cos_at_p))]
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    normals = np.cos(b) * w + np.sin(b) * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    p = radius * normals
    to_l = light - p
    return p, np.einsum("ij,ij->i", normals, to_l / np.linalg.norm(to_l, axis=1)[:, None])


def test_the_terminator_ratio_follows_the_analytic_cosine_at_the_lights_silhouette():
    # Points of the ball near the terminator of a point light: the light's lines straddle the
    # ball's silhouette seen from the light, where the hit samples' blend reads cos θ of points
    # farther inside (a light leak); 'sqrt' scales it to the line's own distance.
    scene, fields, _ = tiny.bake_doc(tiny.ball_on_floor())
    light = np.array([0.9, 2.3, 1.1])  # ball model frame; the sphere has radius 0.5 at the origin

    def cosines(terminator, cos_at_p):
        r = LightFieldRenderer(fields, scene.object_models, scene.ambient, RenderOptions(terminator=terminator))
        p, exact = terminator_points(light, 0.5, cos_at_p)
        return r._light_lookup(r.models["ball"], light, p, None)[0], exact

    for cos_at_p in (0.02, 0.05, 0.1, 0.6):
        (sqrt, exact), (blend, _) = cosines("sqrt", cos_at_p), cosines("blend", cos_at_p)
        assert (sqrt <= blend + 1e-7).all()  # the factor only ever lowers the blend
        if cos_at_p <= 0.1:
            e_sqrt, e_blend = np.abs(sqrt - exact).mean(), np.abs(blend - exact).mean()
            assert e_sqrt < 0.7 * e_blend, (cos_at_p, e_sqrt, e_blend)
