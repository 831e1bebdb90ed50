"""Ground truth against analytic answers: Lambert on a sphere, a box's shadow outline, a
spot's cone, lights switched off, coloured lights. Tiny scenes, no randomness."""
from __future__ import annotations

import numpy as np
import pytest

from lftools.scene.meshes import load_mesh
from lftools.eval.metrics import mask_iou
from lftools.scene.model import Camera, Frame, Light, Model, ObjectState, Pose, Scene, Texture, rotation_matrix
from lftools.render.truth import TruthRenderer, render_truth

PLANE_UP = rotation_matrix([-90, 0, 0])  # the procedural plane faces +z; this turns it to +y


def make(models: dict, objects: list, lights: list, camera: Camera, ambient=(0.2, 0.2, 0.2)):
    frame = Frame(0, tuple(ObjectState(n, m, p) for n, m, p in objects), tuple(lights), camera)
    scene = Scene("test", None, np.asarray(ambient, float), models, (frame,))
    return scene, frame, {k: load_mesh(m) for k, m in models.items()}


def point(name, pos, color=(1, 1, 1), **kw):
    return Light(name, position=np.asarray(pos, float), color=np.asarray(color, float), **kw)


def spot(name, pos, direction, color=(1, 1, 1), **kw):
    d = np.asarray(direction, float)
    return Light(name, kind="spot", position=np.asarray(pos, float), color=np.asarray(color, float),
                 direction=d / np.linalg.norm(d), **kw)


def smoothstep(e0, e1, x):  # written out again here, not imported: the test must not share the code
    t = np.clip((x - e0) / (e1 - e0), 0, 1)
    return t * t * (3 - 2 * t)


# ---------------------------------------------------------------------------------------
# Lit sphere vs Lambert

SPHERE_RES = 96
"""open3d sphere resolution: latitude step Δ = π/96 = 1.9°."""
LAMBERT_TOL = 2.5e-3
"""Max |rendered - analytic| per channel where the view ray meets the sphere at cos > 0.2 and
the pixel is lit. Source: the tessellation. The flat triangles sit up to r(1 - cos(Δ/2)) =
1.3e-4 r inside the sphere, and a ray at incidence cos θ_v lands that sagitta / cos θ_v away
along the surface from the analytic hit, so the interpolated normal is compared with the true
normal of a nearby point; measured max 2.5e-3 at (96 px, res 96), 8e-4 at res 192."""
GRAZING_TOL = 1e-2
"""The same on every pixel both hit, grazing ones included (measured 4e-3)."""
TERMINATOR_COS = np.sin(np.pi / SPHERE_RES / 2)
"""Shading and geometric normals differ by up to Δ/2, so a pixel may be darkened by its own
triangle facing away from the light (see lftools/render/truth.py) only where the true cos θ is
below sin(Δ/2) = 0.016; its error there is at most c·A·0.016."""


def _sphere_analytic(cam, center, radius, light, albedo, ambient):
    o, d = cam.rays()
    oc = o - center
    b = (oc * d).sum(-1)
    disc = b * b - ((oc * oc).sum(-1) - radius ** 2)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0))
    P = o + t[..., None] * d
    n = (P - center) / radius
    to_l = light.position - P
    dist2 = (to_l ** 2).sum(-1)
    cos = np.maximum(0, (n * to_l).sum(-1) / np.sqrt(dist2))
    F = 1 / dist2 if light.falloff == "inverse-square" else 1.0
    rgb = ambient * albedo + light.color * albedo * (cos * F)[..., None]
    return hit, t, rgb


@pytest.mark.parametrize("falloff,light_pos", [("none", (40.0, 30.0, 50.0)), ("inverse-square", (1.5, 1.2, 2.5))])
def test_lit_sphere_matches_lambert(falloff, light_pos):
    center, radius, albedo = np.array([0.1, -0.05, 0.0]), 0.8, np.array([0.8, 0.6, 0.4])
    models = {"ball": Model("ball", procedural={"kind": "sphere", "radius": radius, "resolution": SPHERE_RES}, color=tuple(albedo))}
    cam = Camera(position=np.array([0.0, 0.3, 3.5]), target=np.array([0.0, 0.0, 0.0]), fov_deg=35, resolution=(96, 72))
    color = (1.0, 1.0, 1.0) if falloff == "none" else (4.0, 4.0, 4.0)
    light = point("key", light_pos, color, falloff=falloff)
    # A rotated pose: the normal must be rotated into world along with the mesh.
    scene, frame, meshes = make(models, [("ball", "ball", Pose(rotation_matrix([30, -50, 10]), center))], [light], cam)
    res = render_truth(scene, frame, meshes)
    hit, t, rgb = _sphere_analytic(cam, center, radius, light, albedo, scene.ambient)
    both = hit & (res.object_id == 0)
    # Coverage differs only on the silhouette (the tessellated sphere is inscribed).
    assert np.count_nonzero(hit != (res.object_id == 0)) < 0.01 * hit.size
    o, d = cam.rays()
    n_true = (o + t[..., None] * d - center) / radius
    facing = both & (-(n_true * d).sum(-1) > 0.2)
    err = np.abs(res.rgb - rgb).max(-1)
    assert err[both].max() < GRAZING_TOL, f"max error {err[both].max():.2e}"
    to_l = light.position - (o + t[..., None] * d)
    cos_true = (n_true * to_l).sum(-1) / np.linalg.norm(to_l, axis=-1)
    lit = facing & (cos_true > TERMINATOR_COS)
    assert err[lit].max() < LAMBERT_TOL, f"max error {err[lit].max():.2e}"
    # Depth: a triangle of the lat-long grid is at most r(1 - cos(Δ/√2)) inside the sphere (the
    # middle of its long edge), seen along the ray over the incidence cosine (20% margin).
    sagitta = radius * (1 - np.cos(np.pi / SPHERE_RES / np.sqrt(2)))
    assert np.abs(res.extra["depth"] - t)[facing].max() < 1.2 * sagitta / 0.2
    assert np.all(res.rgb[res.object_id < 0] == 0) and res.object_id.min() == -1
    assert res.rgb.dtype == np.float32 and res.rgb.shape == (72, 96, 3) and res.object_id.dtype == np.int16
    # A lone convex sphere casts no shadow on anything; it shadows itself only in the
    # terminator band (shading vs geometric normal), reported as self shadow.
    assert not res.extra["cast_shadow"].any()
    assert np.all(cos_true[res.extra["self_shadow"][0] & both] < TERMINATOR_COS)
    assert np.count_nonzero(res.extra["self_shadow"][0]) < 0.01 * np.count_nonzero(both)
    assert res.shadow.shape == (1, 72, 96)


# ---------------------------------------------------------------------------------------
# Box shadow on a plane vs the projected outline


def _plane_hits(cam):
    o, d = cam.rays()
    t = -o[..., 1] / d[..., 1]
    return o + t[..., None] * d, t > 0


def _in_convex_hull(points2, hull_pts2):
    from scipy.spatial import Delaunay

    return Delaunay(hull_pts2).find_simplex(points2) >= 0


def test_box_shadow_outline_on_plane():
    size, center, rot = 0.6, np.array([0.1, 0.8, -0.2]), rotation_matrix([0, 30, 0])
    L = np.array([0.5, 3.0, 0.3])
    models = {"floor": Model("floor", procedural={"kind": "plane", "size": [6, 6], "resolution": 1}),
              "cube": Model("cube", procedural={"kind": "box", "size": [size] * 3})}
    cam = Camera(position=np.array([0.0, 5.0, 2.5]), target=np.array([0.0, 0.0, 0.0]), fov_deg=40, resolution=(160, 120))
    light = point("bulb", L)
    scene, frame, meshes = make(models, [("floor", "floor", Pose(PLANE_UP, np.zeros(3))), ("box", "cube", Pose(rot, center))],
                                [light], cam)
    res = render_truth(scene, frame, meshes)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size / 2 @ rot.T + center
    proj = L + (corners - L) * (L[1] / (L[1] - corners[:, 1]))[:, None]  # onto y = 0 from the light
    P, ok = _plane_hits(cam)
    on_floor = res.object_id == 0
    assert np.count_nonzero(on_floor) > 0.5 * on_floor.size
    analytic = _in_convex_hull(P[..., [0, 2]].reshape(-1, 2), proj[:, [0, 2]]).reshape(on_floor.shape) & on_floor & ok
    rendered = res.extra["cast_shadow"][0] & on_floor
    assert np.count_nonzero(analytic) > 200
    assert mask_iou(rendered, analytic) >= 0.98, mask_iou(rendered, analytic)
    # Radiance: shadowed floor is ambient only, lit floor adds the cosine term (n = +y).
    A = np.array(models["floor"].color)
    cos = (L[1] - P[..., 1]) / np.linalg.norm(L - P, axis=-1)
    expect = scene.ambient * A + A * np.where(rendered, 0, cos)[..., None]
    assert np.abs(res.rgb[on_floor] - expect[on_floor]).max() < 1e-5
    # A flat-shaded box faces turned away from the light have n·ω ≤ 0: unlit, neither shadow.
    assert not res.extra["cast_shadow"][0][res.object_id == 1].any() and not res.extra["self_shadow"].any()


def test_self_cast_shadow_is_not_a_cast_shadow():
    """One model made of a floor and a cube above it shadows itself (self_shadow); a second,
    separate cube shadows that floor too (shadow, the cast shadow of lftools/render/result.py)."""
    from lftools.scene.meshes import MeshData

    floor_m = Model("f", procedural={"kind": "plane", "size": [6, 6], "resolution": 1})
    cube_m = Model("cube", procedural={"kind": "box", "size": [0.5, 0.5, 0.5]})
    f, c = load_mesh(floor_m), load_mesh(cube_m)
    fv = f.vertices @ PLANE_UP.T  # the floor part faces +y; the cube part sits at (-1, 0.6, 0)
    cv = c.vertices + [-1.0, 0.6, 0.0]
    combo = MeshData(np.concatenate([fv, cv]), np.concatenate([f.triangles, c.triangles + len(fv)]),
                     np.concatenate([f.normals @ PLANE_UP.T, c.normals]))
    models = {"table": Model("table", color=(0.8, 0.8, 0.8)), "cube": cube_m}
    cam = Camera(position=np.array([0.0, 5.0, 2.0]), target=np.zeros(3), fov_deg=50, resolution=(96, 72))
    frame = Frame(0, (ObjectState("table", "table", Pose()), ObjectState("other", "cube", Pose(np.eye(3), np.array([1.0, 0.6, 0.0])))),
                  (point("bulb", (0.0, 3.0, 0.0)),), cam)
    scene = Scene("t", None, np.array([0.2, 0.2, 0.2]), models, (frame,))
    res = TruthRenderer(scene, {"table": combo, "cube": c}).render(frame)
    o, d = cam.rays()
    P = o + np.where(np.isfinite(res.extra["depth"]), res.extra["depth"], 0)[..., None] * d
    floor = (res.object_id == 0) & (np.abs(P[..., 1]) < 1e-4)  # the table's floor part, not its cube
    left, right = floor & (P[..., 0] < -0.5), floor & (P[..., 0] > 0.5)
    assert res.extra["self_shadow"][0][left].sum() > 20 and not res.extra["cast_shadow"][0][left].any()
    assert res.extra["cast_shadow"][0][right].sum() > 20 and not res.extra["self_shadow"][0][right].any()
    dark = np.abs(res.rgb - 0.2 * 0.8).max(-1) < 1e-6
    assert dark[res.extra["cast_shadow"][0] | res.extra["self_shadow"][0]].all()


def test_no_shadow_acne_under_grazing_light():
    models = {"floor": Model("floor", procedural={"kind": "plane", "size": [8, 8], "resolution": 16})}
    cam = Camera(position=np.array([0.0, 3.0, 4.0]), target=np.zeros(3), resolution=(120, 90))
    # 3° above the horizon, 40 m away: shadow rays almost parallel to the floor.
    light = point("sun", (40 * np.cos(np.radians(3)), 40 * np.sin(np.radians(3)), 0.0))
    scene, frame, meshes = make(models, [("floor", "floor", Pose(PLANE_UP, np.zeros(3)))], [light], cam)
    res = render_truth(scene, frame, meshes)
    assert np.count_nonzero(res.object_id == 0) > 1000
    assert not res.extra["cast_shadow"].any()
    assert (res.rgb[res.object_id == 0] > scene.ambient * 0.8 + 1e-4).all()


def test_light_behind_a_surface_does_not_leak():
    """A light under an open floor, seen from above: nothing reaches the top side."""
    models = {"floor": Model("floor", procedural={"kind": "plane", "size": [4, 4], "resolution": 2})}
    cam = Camera(position=np.array([0.0, 3.0, 3.0]), target=np.zeros(3), resolution=(64, 48))
    scene, frame, meshes = make(models, [("floor", "floor", Pose(PLANE_UP, np.zeros(3)))], [point("under", (0, -1, 0))], cam)
    res = render_truth(scene, frame, meshes)
    floor = res.object_id == 0
    np.testing.assert_allclose(res.rgb[floor], np.broadcast_to(scene.ambient * 0.8, res.rgb[floor].shape), atol=1e-6)
    assert not res.extra["cast_shadow"].any()  # n·ω < 0: it would not receive light anyway
    # Seen from below, the one-sided normal (+y) faces the light above, the triangle does not:
    # dark, and a self shadow, not a cast one (see lftools/render/truth.py).
    cam_below = Camera(position=np.array([0.0, -3.0, 3.0]), target=np.zeros(3), resolution=(64, 48))
    scene, frame, meshes = make(models, [("floor", "floor", Pose(PLANE_UP, np.zeros(3)))], [point("over", (0, 1, 0))], cam_below)
    res = render_truth(scene, frame, meshes)
    floor = res.object_id == 0
    np.testing.assert_allclose(res.rgb[floor], np.broadcast_to(scene.ambient * 0.8, res.rgb[floor].shape), atol=1e-6)
    assert not res.extra["cast_shadow"].any() and res.extra["self_shadow"][0][floor].all()


# ---------------------------------------------------------------------------------------
# Spot cone


@pytest.mark.parametrize("direction", [(0.0, -1.0, 0.0), (0.3, -1.0, 0.15)])
def test_spot_cone_on_plane(direction):
    L = np.array([0.2, 2.0, -0.1])
    inner, outer = 15.0, 25.0
    models = {"floor": Model("floor", procedural={"kind": "plane", "size": [6, 6], "resolution": 3}, color=(0.7, 0.7, 0.7))}
    cam = Camera(position=np.array([0.0, 4.0, 2.0]), target=np.zeros(3), fov_deg=50, resolution=(128, 96))
    light = spot("search", L, direction, (0.3, 0.4, 1.0), inner_deg=inner, outer_deg=outer, falloff="inverse-square")
    scene, frame, meshes = make(models, [("floor", "floor", Pose(PLANE_UP, np.zeros(3)))], [light], cam)
    res = render_truth(scene, frame, meshes)
    floor = res.object_id == 0
    P, _ = _plane_hits(cam)
    w = P - L
    dist = np.linalg.norm(w, axis=-1)
    S = smoothstep(np.cos(np.radians(outer)), np.cos(np.radians(inner)), (w @ light.direction) / dist)
    A = np.array(models["floor"].color)
    expect = scene.ambient * A + light.color * A * (L[1] / dist * S / dist ** 2)[..., None]
    assert np.abs(res.rgb[floor] - expect[floor]).max() < 1e-5
    if direction == (0.0, -1.0, 0.0):  # straight down: the lit footprint is a circle
        r_outer = L[1] * np.tan(np.radians(outer))
        circle = (np.hypot(P[..., 0] - L[0], P[..., 2] - L[2]) < r_outer) & floor
        lit = (res.rgb - scene.ambient * A).max(-1) > 1e-6
        assert np.count_nonzero(circle) > 300
        assert mask_iou(lit & floor, circle) >= 0.98
    assert not res.extra["cast_shadow"].any()


# ---------------------------------------------------------------------------------------
# Lights on/off, colour


def _two_light_scene(on1=True, on2=True):
    models = {"floor": Model("floor", procedural={"kind": "plane", "size": [5, 5], "resolution": 2}),
              "ball": Model("ball", procedural={"kind": "sphere", "radius": 0.4, "resolution": 32}, color=(0.9, 0.5, 0.3))}
    cam = Camera(position=np.array([0.0, 2.5, 3.5]), target=np.array([0.0, 0.3, 0.0]), resolution=(80, 60))
    lights = [point("a", (1.5, 3.0, 1.0), (0.9, 0.8, 0.7), on=on1),
              spot("b", (-1.0, 2.5, 0.5), (0.4, -1.0, -0.2), (0.2, 0.3, 1.5), inner_deg=20, outer_deg=35, on=on2)]
    objs = [("floor", "floor", Pose(PLANE_UP, np.zeros(3))), ("ball", "ball", Pose(np.eye(3), np.array([0.0, 0.6, 0.0])))]
    return make(models, objs, lights, cam)


def test_switching_a_light_off_removes_exactly_its_term():
    out = {}
    for key in [(True, True), (True, False), (False, True), (False, False)]:
        scene, frame, meshes = _two_light_scene(*key)
        out[key] = render_truth(scene, frame, meshes)
    both, a_only, b_only, none = out[True, True], out[True, False], out[False, True], out[False, False]
    np.testing.assert_allclose(both.rgb - a_only.rgb, b_only.rgb - none.rgb, atol=1e-6)
    assert (both.rgb - a_only.rgb).max() > 0.05  # light b does contribute
    assert not a_only.shadow[1].any() and not b_only.shadow[0].any() and not none.shadow.any()
    np.testing.assert_array_equal(both.shadow[0], a_only.shadow[0])
    np.testing.assert_array_equal(both.shadow[1], b_only.shadow[1])
    assert both.shadow[0].any() and both.shadow[1].any()  # the ball shadows the floor for each


def test_coloured_light_gives_the_right_hue():
    color, light_c = np.array([0.9, 0.6, 0.3]), np.array([0.2, 0.5, 1.0])
    tex = Texture("checker", scale=0.25, colors=((1.0, 1.0, 1.0), (0.5, 0.8, 0.2)))
    models = {"ball": Model("ball", procedural={"kind": "sphere", "radius": 0.6, "resolution": 32}, color=tuple(color), texture=tex)}
    cam = Camera(position=np.array([0.0, 0.0, 3.0]), target=np.zeros(3), resolution=(64, 48))
    scene, frame, meshes = make(models, [("ball", "ball", Pose())], [point("blue", (1.0, 1.0, 3.0), light_c)], cam, ambient=(0, 0, 0))
    res = render_truth(scene, frame, meshes)
    lit = (res.object_id == 0) & (res.rgb.max(-1) > 1e-3)
    assert np.count_nonzero(lit) > 200
    # rgb = cosθ · c ⊙ color ⊙ checker: divided by c ⊙ color, each pixel's chromaticity is a checker colour.
    q = res.rgb[lit] / (light_c * color)
    q /= q.max(-1, keepdims=True)
    cands = np.array(tex.colors) / np.max(tex.colors, axis=1, keepdims=True)
    err = np.abs(q[:, None, :] - cands[None]).max(-1)
    assert err.min(axis=1).max() < 1e-4
    assert np.all(np.bincount(err.argmin(axis=1), minlength=2) > 20)  # both checker colours seen
    # A grey diffuse term would make blue ≈ red; the blue light makes blue/red = (1.0·0.3)/(0.2·0.9) on white cells.
    white = err.argmin(axis=1) == 0
    ratio = res.rgb[lit][white][:, 2] / res.rgb[lit][white][:, 0]
    np.testing.assert_allclose(ratio, (1.0 * 0.3) / (0.2 * 0.9), rtol=1e-4)


# ---------------------------------------------------------------------------------------
# Bookkeeping


def test_instances_object_ids_and_reuse():
    models = {"ball": Model("ball", procedural={"kind": "sphere", "radius": 0.5, "resolution": 16})}
    cam = Camera(position=np.array([0.0, 0.0, 4.0]), target=np.zeros(3), resolution=(64, 32))
    objs = [("left", "ball", Pose(np.eye(3), np.array([-1.0, 0, 0]))), ("right", "ball", Pose(np.eye(3), np.array([1.0, 0, 0])))]
    scene, frame, meshes = make(models, objs, [point("l", (0, 3, 3))], cam)
    r = TruthRenderer(scene, meshes)
    res, again = r.render(frame), r.render(frame)
    assert set(np.unique(res.object_id[:, :32])) == {-1, 0} and set(np.unique(res.object_id[:, 32:])) == {-1, 1}
    np.testing.assert_array_equal(res.rgb, again.rgb)
    assert res.seconds > 0 and np.isinf(res.extra["depth"][res.object_id < 0]).all()
    with pytest.raises(ValueError, match="ball"):
        TruthRenderer(scene, {}).render(frame)


def test_shadow_mask_is_unlit_inside_the_cone():
    """RenderResult.shadow: inside the light's cone and unlit (facing away or occluded);
    it contains the cast shadow and the self shadow, and nothing that is lit."""
    doc = {"format": "lftools-scene", "version": 1, "ambient": [0.1, 0.1, 0.1],
           "models": {"ball": {"procedural": {"kind": "sphere", "radius": 0.5, "resolution": 48}}},
           "objects": {"ball": {"model": "ball"}},
           "lights": {"key": {"type": "point", "position": [3.0, 0.5, 0.0], "color": [1, 1, 1]}},
           "camera": {"position": [0, 0, 3], "target": [0, 0, 0], "resolution": [64, 48]}}
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import scene_from_dict
    from lftools.render.truth import TruthRenderer

    scene = scene_from_dict(doc)
    res = TruthRenderer(scene, {"ball": load_mesh(scene.models["ball"])}).render(scene.frames[0])
    hit = res.object_id >= 0
    dark = np.isclose(res.rgb[..., 0], 0.1 * 0.8, atol=1e-6)  # ambient × default albedo only
    assert res.shadow[0].sum() > 100
    assert np.array_equal(res.shadow[0], hit & dark)
    assert not (res.extra["cast_shadow"][0] & ~res.shadow[0]).any()
