"""The shading math of lftools.shading against closed forms, through every path that uses it.

Each function is checked as the numba kernels call it (the compiled scalar function) and as
the numpy code calls it (the array forms, `lftools.render.shading`, `slabs.oct_encode`,
`meshes.texture_factor` / `surface_at`); both light field engines are checked to apply S · F
as the closed form says. The expected values are written out here, not imported, so that a
second copy of a formula that drifts from the first makes one of these fail.
"""
import math

import numpy as np
import pytest

from lftools.scene.tiny import bake_doc
from lftools import shading as sh
from lftools.fields.slabs import oct_decode, oct_encode
from lftools.render import shading as light_shading
from lftools.render.reference import RenderOptions, make_renderer
from lftools.scene.meshes import MeshData, surface_at, texture_factor
from lftools.scene.model import Light, Model, Texture, scene_from_dict


def spot_light(inner=20.0, outer=30.0, falloff="none", position=(0.0, 0.0, 0.0), direction=(0.0, -1.0, 0.0)):
    return Light("s", kind="spot", position=np.asarray(position, float), direction=np.asarray(direction, float),
                 inner_deg=inner, outer_deg=outer, falloff=falloff)


def at_angle(deg, dist=1.0):
    """A world point `deg` degrees off the -y axis, `dist` metres from the origin (in the x-y plane)."""
    a = math.radians(deg)
    return np.array([dist * math.sin(a), -dist * math.cos(a), 0.0])


# ---------------------------------------------------------------------------------------
# Spot factor and falloff


def test_spot_factor_closed_form_scalar():
    ci, co = 0.9, 0.7
    assert sh.spot_factor(1.0, ci, co) == 1.0  # on the axis
    assert sh.spot_factor(0.95, ci, co) == 1.0  # inside the inner cone
    assert sh.spot_factor(co, ci, co) == 0.0  # at the outer cone
    assert sh.spot_factor(0.2, ci, co) == 0.0  # outside
    assert sh.spot_factor(0.8, ci, co) == pytest.approx(0.5, abs=1e-12)  # half way: 3/4 - 2/8
    assert sh.spot_factor(0.75, ci, co) == pytest.approx(3 / 16 - 2 / 64, abs=1e-12)  # t = 1/4: 3t² - 2t³
    assert sh.spot_factor(0.71, 0.7, 0.7) == 1.0 and sh.spot_factor(0.69, 0.7, 0.7) == 0.0  # a hard cone
    assert sh.cone_cosines(60.0, 90.0) == pytest.approx((0.5, 0.0), abs=1e-15)


@pytest.mark.parametrize("path", ["scalar", "array", "light"])
def test_spot_cone_and_inverse_square_closed_form(path):
    inner, outer = 40.0, 50.0
    pts = np.array([[0.0, -2.0, 0.0], [3.0, -4.0, 0.0], at_angle(outer, 2.0), at_angle(60.0, 2.0), at_angle(45.0, 1.0)])
    if path == "scalar":  # as the numba render kernel calls it
        ci, co = sh.cone_cosines(inner, outer)
        got = np.array([sh.light_factor(*p, 0.0, -1.0, 0.0, True, ci, co, True) for p in pts])
    elif path == "array":
        ci, co = sh.cone_cosines(inner, outer)
        got = sh.light_factor_array(pts, np.zeros(3), np.array([0.0, -1.0, 0.0]), True, ci, co, True)
    else:  # as the numpy reference renderer and the ground truth call it
        got = light_shading.light_scale(spot_light(inner, outer, "inverse-square"), pts)
    # on the axis at distance 2: 1/4; inside the inner cone (cos 0.8 = 36.9°) at distance 5: 1/25
    assert got[0] == 0.25 and got[1] == 1 / 25
    assert abs(got[2]) < 1e-12 and got[3] == 0.0  # at and beyond the outer cone
    # half way in angle is not half way in cosine: the smoothstep of the cosine, at distance 1
    ci, co = math.cos(math.radians(inner)), math.cos(math.radians(outer))
    t = (math.cos(math.radians(45.0)) - co) / (ci - co)
    assert got[4] == pytest.approx(t * t * (3 - 2 * t), rel=1e-12)


def test_point_light_falloff_and_off():
    pts = np.array([[0.0, 2.0, 0.0], [3.0, 0.0, 4.0]])
    sq = Light("p", position=np.zeros(3), falloff="inverse-square")
    assert light_shading.light_scale(sq, pts).tolist() == [0.25, 1 / 25]
    assert light_shading.falloff(sq, pts).tolist() == [0.25, 1 / 25]
    assert light_shading.spot_factor(sq, pts).tolist() == [1.0, 1.0]
    assert light_shading.light_scale(Light("p", position=np.zeros(3)), pts).tolist() == [1.0, 1.0]
    assert light_shading.light_scale(Light("p", position=np.zeros(3), on=False), pts).tolist() == [0.0, 0.0]
    assert sh.falloff(4.0, True) == 0.25 and sh.falloff(4.0, False) == 1.0


def test_lambert_closed_form():
    assert sh.lambert(0.0, 1.0, 0.0, 0.6, -0.8, 0.0) == 0.8  # light from above at cos 0.8
    assert sh.lambert(0.0, 1.0, 0.0, 0.6, 0.8, 0.0) == 0.0  # from below: facing away
    got = sh.lambert_array(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), np.array([[0.0, -1.0, 0.0], [0.0, 0.6, -0.8]]))
    assert got.tolist() == [1.0, 0.8]


# ---------------------------------------------------------------------------------------
# Both light field engines apply S · F as the closed form says

FLOOR = {"procedural": {"kind": "plane", "size": [4.0, 4.0], "resolution": 3}, "color": [0.8, 0.8, 0.8],
         "bake": {"slabs": ["+z"], "uv": [128, 128], "st": [1, 1], "diffuse": "normal"}}
SPOT_AT = [0.3, 2.0, -0.2]
SPOT_AXIS = np.array([0.2, -1.0, 0.1]) / np.linalg.norm([0.2, -1.0, 0.1])


def _floor_scene(light: dict):
    return {"format": "lftools-scene", "version": 1, "ambient": [0.1, 0.1, 0.1],
            "camera": {"position": [0.0, 3.0, 3.0], "target": [0.0, 0.0, 0.0], "fov_deg": 50, "resolution": [96, 72]},
            "models": {"floor": FLOOR}, "objects": {"floor": {"model": "floor", "rotation": [-90, 0, 0]}},
            "lights": {"l": light}}


@pytest.fixture(scope="module")
def floor_fields():
    spot = {"type": "spot", "position": SPOT_AT, "direction": SPOT_AXIS.tolist(), "color": [1.0, 1.0, 1.0],
            "inner_deg": 15, "outer_deg": 35, "falloff": "inverse-square"}
    point = {"type": "point", "position": SPOT_AT, "color": [1.0, 1.0, 1.0]}
    scene_spot, fields, _ = bake_doc(_floor_scene(spot))
    return scene_spot, scene_from_dict(_floor_scene(point)), fields


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_engines_apply_spot_factor_and_falloff_as_the_closed_form(floor_fields, engine):
    """The lit term of a spot light with inverse-square falloff over that of a point light at
    the same place (same P, n, albedo, visibility) is S · F at P."""
    scene_spot, scene_point, fields = floor_fields
    out = {}
    for key, sc in (("spot", scene_spot), ("point", scene_point)):
        r = make_renderer(fields, sc.object_models, sc.ambient, RenderOptions(), engine=engine)
        out[key] = r.render(sc.frames[0])
    fr = scene_spot.frames[0]
    hit = out["point"].object_id == 0
    assert np.array_equal(hit, out["spot"].object_id == 0)
    albedo = 204 / 255  # 0.8 stored in 8 bits
    ambient = 0.1 * albedo
    lit_spot = out["spot"].rgb[..., 0].astype(np.float64) - ambient
    lit_point = out["point"].rgb[..., 0].astype(np.float64) - ambient
    use = hit & (lit_point > 0.05)
    o, d = fr.camera.rays()
    p = o[use] + out["point"].extra["t"][use][:, None] * d[use]
    w = p - np.array(SPOT_AT)
    dist = np.linalg.norm(w, axis=-1)
    c = (w @ SPOT_AXIS) / dist
    t = np.clip((c - math.cos(math.radians(35))) / (math.cos(math.radians(15)) - math.cos(math.radians(35))), 0, 1)
    want = t * t * (3 - 2 * t) / dist ** 2
    assert use.sum() > 2000 and (want == 0).any() and (t == 1).any() and ((t > 0) & (t < 1)).sum() > 500
    # float32 rgb: about 1e-7 relative on each term
    np.testing.assert_allclose(lit_spot[use] / lit_point[use], want, atol=2e-5)


# ---------------------------------------------------------------------------------------
# Solid textures


def test_texture_closed_form():
    stripes = Texture(kind="stripes", scale=0.4, axis=1, colors=((0.9, 0.8, 0.2), (0.2, 0.5, 0.9)))
    checker = Texture(kind="checker", scale=0.5, colors=((1.0, 1.0, 1.0), (0.3, 0.2, 0.1)))
    pts = np.array([[5.0, 0.0, 7.0], [0.0, 0.1, 0.0], [0.0, 0.3, 0.0], [0.25, 0.25, 0.25], [0.75, 0.25, 0.25],
                    [-0.25, 0.25, 0.25]])
    # stripes along y: 0.5 + 0.5 sin(2π y / 0.4) = 1/2 at y = 0, 1 at y = 0.1, 0 at y = 0.3
    wants = [0.5, 1.0, 0.0]
    for p, w in zip(pts[:3], wants):
        assert sh.texture_weight(2, 0.4, 1, *p) == pytest.approx(w, abs=1e-15)
    f = texture_factor(stripes, pts[:3])
    c0, c1 = np.array(stripes.colors[0]), np.array(stripes.colors[1])
    np.testing.assert_allclose(f, [(c0 + c1) / 2, c1, c0], atol=1e-15)
    # checker cells of 0.5: the parity of floor(x/0.5) + floor(y/0.5) + floor(z/0.5)
    assert [sh.texture_weight(1, 0.5, 0, *p) for p in pts[3:]] == [0.0, 1.0, 1.0]
    assert texture_factor(checker, pts[3:]).tolist() == [[1.0, 1.0, 1.0], [0.3, 0.2, 0.1], [0.3, 0.2, 0.1]]
    assert texture_factor(None, pts).tolist() == np.ones((6, 3)).tolist()


# ---------------------------------------------------------------------------------------
# Normals


def test_octahedral_code_closed_form_and_8_bit_bound():
    axes = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0]], float)
    assert oct_encode(axes).tolist() == [[0, 0], [1, 1], [1, 0], [0, -1]]
    assert [sh.oct_encode(*n) for n in axes] == [(0, 0), (1, 1), (1, 0), (0, -1)]
    np.testing.assert_allclose(oct_decode(np.array([[0.5, 0.5], [1.0, 1.0]])), [[0.5 ** 0.5, 0.5 ** 0.5, 0], [0, 0, -1]],
                               atol=1e-15)
    rng = np.random.default_rng(3)  # the random normals depend on this seed; the bound does not
    n = rng.normal(size=(4000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    o = oct_encode(n)
    assert np.array_equal(o, np.array([sh.oct_encode(*v) for v in n]))
    np.testing.assert_allclose(oct_decode(o), n, atol=1e-12)
    np.testing.assert_allclose(np.array([sh.oct_decode(*v) for v in o]), n, atol=1e-12)
    # 8 bits per coordinate (formats/fields.md): |o' - o| <= 1/255 per coordinate. The
    # unnormalised decode is piecewise linear with |dv| <= sqrt(6)|do|_inf and lies on the
    # octahedron (|v| >= 1/sqrt(3)), so the angle error is at most arcsin(sqrt(18) / 255).
    q = np.rint((o + 1) * 127.5) / 127.5 - 1
    err = np.arccos(np.clip((oct_decode(q) * n).sum(1), -1, 1))
    assert err.max() <= math.asin(math.sqrt(18) / 255) + 1e-9


def test_shading_normal_and_face_normal_closed_form():
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    tris = np.array([[0, 1, 2]])
    s = 0.5 ** 0.5
    normals = np.array([[0, 0, 1], [s, 0, s], [-s, 0, -s]], float)  # corners 1 and 2 cancel out
    assert sh.face_normal(verts, tris, 0) == (0.0, 0.0, 1.0)
    mesh = MeshData(verts, tris, normals=normals)
    model = Model("t", color=(0.5, 0.5, 0.5))
    prim = np.zeros(3, np.int64)
    bary = np.array([[1.0, 0.0], [0.0, 0.0], [0.5, 0.5]])  # at corner 1, corner 0, between 1 and 2
    n, albedo = surface_at(mesh, model, prim, bary, np.zeros((3, 3)))
    np.testing.assert_allclose(n, [[s, 0, s], [0, 0, 1], [0, 0, 1]], atol=1e-15)  # the last: face normal
    np.testing.assert_allclose(albedo, 0.5)
    # a quarter of the way to corner 1: 0.75 (0, 0, 1) + 0.25 (s, 0, s), normalised
    v = np.array([0.25 * s, 0.0, 0.75 + 0.25 * s])
    np.testing.assert_allclose(sh.shading_normal(verts, tris, normals, True, 0, 0.25, 0.0), v / np.linalg.norm(v), atol=1e-15)
    colors = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    _, albedo = surface_at(MeshData(verts, tris, colors=colors), model, prim[:1], np.array([[0.25, 0.5]]), np.zeros((1, 3)))
    np.testing.assert_allclose(albedo, [[0.25, 0.25, 0.5]], atol=1e-15)
