"""The numba engine's outer structure (lftools.render.numba_engine): its rays are the camera's,
its culling never changes a pixel, and neither do the tile size nor the thread count.

The per-pixel agreement with the numpy reference on a general scene is
tests/render/test_render.py::test_numba_engine_matches_the_numpy_reference; the scene here is
built to put the culling tests at their edges: the camera stands inside a room of flat
single-slab models (walls and floor whose boxes reach behind the camera and across every
tile), a ball is cut by the image border, a box sits partly behind the camera, and the
point light hangs inside the ball's bounding box; a moved copy of frame 0 puts the ball wholly
behind the camera and the block wholly off screen, both shadowing the view. Randomness: the
cameras of the ray test come from a seeded generator (numpy default_rng(13)); the results
depend on that seed only.
"""
from dataclasses import replace

import numba
import numpy as np
import pytest

from lftools.render.numba_engine import FastRenderer, _pixel_dir
from lftools.render.reference import LightFieldRenderer, RenderOptions
from lftools.scene import tiny
from lftools.scene.model import Camera, Pose
from lftools.scene.tiny import bake_doc


def test_kernel_rays_are_camera_rays_bit_for_bit():
    """`_pixel_dir` repeats `Camera.rays`' arithmetic in its order: the same bits for every
    pixel (a ray one ulp off can flip a silhouette pixel against the numpy reference)."""
    rng = np.random.default_rng(13)
    for _ in range(6):
        w, h = (int(x) for x in rng.integers(3, 41, size=2))
        cam = Camera(position=rng.normal(size=3) * 3, target=rng.normal(size=3), fov_deg=float(rng.uniform(20, 100)),
                     resolution=(w, h))
        _, want = cam.rays()
        forward, right, up, half_w, half_h = cam.basis()
        view = np.array([*forward, *right, *up, half_w, half_h])
        got = np.array([[_pixel_dir(view, w, h, i, j) for i in range(w)] for j in range(h)])
        np.testing.assert_array_equal(got, want)


def room_doc(res=(61, 43)):
    """Camera inside a room (floor and two walls: flat 1x1-st models), a ball cut by the image
    border with the lamp inside its bounding box (frame 0: its shadow covers much of the
    room), a box partly behind the camera and cut by the image border, a spot light."""
    floor = tiny.floor(4.0, uv=96, texture=None)
    wall = tiny.floor(4.0, uv=96, texture=None, color=(0.6, 0.7, 0.8))
    models = {"floor": floor, "wall": wall, "ball": tiny.ball(0.5, uv=24, st=8, texture=None),
              "block": tiny.box((0.6, 0.8, 0.6), uv=24, st=8)}
    objects = {"floor": {"model": "floor", **tiny.FLOOR_POSE},
               "back": {"model": "wall", "translation": [0.0, 2.0, -2.0]},
               "side": {"model": "wall", "rotation": [0.0, 90.0, 0.0], "translation": [-2.0, 2.0, 0.0]},
               "ball": {"model": "ball", "translation": [1.3, 1.0, -0.6]},
               "block": {"model": "block", "translation": [0.75, 0.9, 1.6]}}
    # the lamp: inside the ball's bounding box, outside the ball
    lights = {"lamp": tiny.point_light([1.7, 1.4, -0.2]),
              "spot": tiny.spot_light([-1.0, 3.0, 1.0], [0.3, -1.0, -0.4], [0.4, 0.5, 1.2], inner_deg=20, outer_deg=35)}
    cam = tiny.camera([0.2, 1.4, 1.8], [0.1, 0.9, -1.0], fov_deg=70, resolution=res)
    frames = [{}, {"objects": {"ball": {"translation": [-1.2, 0.7, -1.4]}},
                   "camera": tiny.frame_camera([1.5, 1.8, 1.5], [-0.5, 0.5, -1.0], fov_deg=60)}]
    return tiny.scene_doc(models, objects, lights, cam, frames)


@pytest.fixture(scope="module")
def room():
    return bake_doc(room_doc())


def _assert_same(a, b):
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.object_id, b.object_id)
    np.testing.assert_array_equal(a.shadow, b.shadow)
    np.testing.assert_array_equal(a.extra["cast_shadow"], b.extra["cast_shadow"])
    np.testing.assert_array_equal(a.extra["t"], b.extra["t"])


def test_culling_matches_the_numpy_reference_at_its_edges(room):
    """The engine (culling objects per tile and occluders per tile and light) renders what the
    reference (which culls nothing but per-ray boxes) renders, on the room."""
    scene, fields, _ = room
    for fr in scene.frames:
        a = LightFieldRenderer(fields, scene.object_models, scene.ambient).render(fr)
        assert (a.object_id >= 0).mean() > 0.8  # the room fills most of the view
        assert set(np.unique(a.object_id[a.object_id >= 0])) == set(range(5))  # block and ball cut by the borders
        assert a.extra["cast_shadow"].any(axis=(1, 2)).all()  # both lights cast shadows on the room
        for tile in (1, 5, 16):  # smaller tiles: more of them, more culling tests at their edges
            b = FastRenderer(fields, scene.object_models, scene.ambient, tile_px=tile).render(fr)
            np.testing.assert_array_equal(a.object_id, b.object_id)
            np.testing.assert_array_equal(a.shadow, b.shadow)
            np.testing.assert_array_equal(a.extra["cast_shadow"], b.extra["cast_shadow"])
            assert np.abs(a.rgb - b.rgb).max() < 1e-4  # the bound of test_numba_engine_matches_the_numpy_reference


def _moved(fr, objects: dict, lights: dict):
    """Frame fr with the named objects and lights at other positions (world, m)."""
    objs = tuple(replace(o, pose=Pose(o.pose.rotation, np.asarray(objects[o.name], float))) if o.name in objects else o
                 for o in fr.objects)
    return replace(fr, objects=objs, lights=tuple(replace(l, position=np.asarray(lights[l.name], float))
                                                  if l.name in lights else l for l in fr.lights))


def test_culling_keeps_shadows_of_objects_out_of_view(room):
    """Objects that no tile's pyramid holds still shadow what the view sees: frame 0 with the
    ball wholly behind the camera and the lamp behind the ball, the block wholly off screen
    to the left, both between the lamp and the floor. Neither object shows, each casts
    shadows into the view (the reference's shadows change without it), and the engine renders
    what the reference renders at every tile size."""
    scene, fields, _ = room
    fr = _moved(scene.frames[0], {"ball": [0.2, 2.0, 2.9], "block": [-1.0, 1.2, 1.4]},
                {"lamp": [0.2, 2.6, 4.0], "spot": [-1.4, 2.8, 1.6]})
    ref = LightFieldRenderer(fields, scene.object_models, scene.ambient)
    a = ref.render(fr)
    names = [o.name for o in fr.objects]
    assert {names[i] for i in np.unique(a.object_id[a.object_id >= 0])} == {"floor", "back", "side"}
    for gone in ("ball", "block"):
        without = ref.render(replace(fr, objects=tuple(o for o in fr.objects if o.name != gone)))
        assert (without.extra["cast_shadow"] != a.extra["cast_shadow"]).sum() > 20
    for tile in (1, 5, 16, 1000):
        b = FastRenderer(fields, scene.object_models, scene.ambient, tile_px=tile).render(fr)
        np.testing.assert_array_equal(a.object_id, b.object_id)
        np.testing.assert_array_equal(a.shadow, b.shadow)
        np.testing.assert_array_equal(a.extra["cast_shadow"], b.extra["cast_shadow"])
        assert np.abs(a.rgb - b.rgb).max() < 1e-4  # the bound of test_numba_engine_matches_the_numpy_reference


@pytest.mark.parametrize("interp", ["nearest", "quadrilinear"])
def test_tile_size_does_not_change_a_pixel(room, interp):
    """One-pixel tiles cull per ray, one tile for the whole image culls nothing but the view:
    every tile size gives the same bits (61 x 43 leaves partial tiles at both edges)."""
    scene, fields, _ = room
    opts = RenderOptions(interp=interp)
    for fr in scene.frames:
        ref = FastRenderer(fields, scene.object_models, scene.ambient, opts, tile_px=1000).render(fr)
        for tile in (1, 5, 16):
            _assert_same(FastRenderer(fields, scene.object_models, scene.ambient, opts, tile_px=tile).render(fr), ref)


def test_threads_do_not_change_a_pixel(room):
    """Tiles go to whichever thread asks first: one thread or all give the same bits."""
    scene, fields, _ = room
    r = FastRenderer(fields, scene.object_models, scene.ambient)
    n = numba.get_num_threads()
    many = [r.render(fr) for fr in scene.frames]
    numba.set_num_threads(1)
    try:
        one = [r.render(fr) for fr in scene.frames]
    finally:
        numba.set_num_threads(n)
    for a, b in zip(many, one):
        _assert_same(a, b)
