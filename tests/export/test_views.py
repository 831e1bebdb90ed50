"""Slab → views geometry against independent answers: a pinhole projection of points gives the
disparity (sign and size) and the image orientation; HCI's own depth/disparity conversion
(evaluation-toolkit, toolkit/scenes/base_scene.py) turns the exported disparity into the
exported depth; the rig's Euler angles rebuild its rotation.

No randomness except the seeded point sets (results depend on the seed only through the
points drawn; every seed must pass).
"""
import numpy as np
import pytest

from lftools.export.views import (euler_xyz, hci_disparity_bounds, hci_parameters, ray_lengths, slab_views,
                                  view_geometry)
from lftools.fields.container import SlabFields
from lftools.fields.slabs import SLAB_AXES, make_slabs

ALL = tuple(SLAB_AXES)


def slabs(st=(5, 3), uv=(12, 7)):
    # Unequal extents, resolutions and grid sizes, so that no axis can be mistaken for another.
    return make_slabs((0.3, -0.2, 0.5), (0.4, 0.7, 0.25), ALL, uv, st, 2.5)


@pytest.mark.parametrize("name", ALL)
def test_views_are_photographs_from_the_st_plane_not_mirror_images(name):
    s = slabs()[name]
    g = view_geometry(s)
    fwd, right, up = (np.asarray(v) for v in (g.forward, g.right, g.up))
    want_fwd = np.zeros(3)
    want_fwd[s.axis] = -s.sign  # from the st plane towards the uv plane
    np.testing.assert_array_equal(fwd, want_fwd)
    np.testing.assert_allclose(np.cross(right, up), -fwd)  # right-handed camera: x right, y up, looking down -z
    if s.axis != 1:
        np.testing.assert_array_equal(up, [0, 1, 0])  # the model's up is the picture's up
    # The uv samples in image order: x grows along `right` across columns, y down the rows.
    us, vs = s.sample_coords("uv")
    pts = s.plane_point("uv", us[:, None], vs[None, :])[None, None]  # (1, 1, Nu, Nv, 3)
    img = g.to_image(pts)[0, 0]  # (H, W, 3)
    assert img.shape[:2] == (g.height, g.width)
    assert (np.diff(img @ right, axis=1) > 0).all() and np.allclose(np.diff(img @ right, axis=0), 0)
    assert (np.diff(img @ up, axis=0) < 0).all() and np.allclose(np.diff(img @ up, axis=1), 0)
    # The cameras (st samples) in grid order, the same way.
    ss, ts = s.sample_coords("st")
    cams = g.to_image(s.plane_point("st", ss[:, None], ts[None, :])[:, :, None, None])[:, :, 0, 0]
    assert cams.shape[:2] == (g.rows, g.cols)
    assert (np.diff(cams @ right, axis=1) > 0).all() and (np.diff(cams @ up, axis=0) < 0).all()


def test_to_field_inverts_to_image():
    rng = np.random.default_rng(0)
    for s in slabs().values():
        g = view_geometry(s)
        a = rng.normal(size=s.shape + (2,))
        np.testing.assert_array_equal(g.to_field(g.to_image(a)), a)


def project(g, cam, p):
    """Continuous image coordinates (x right, y down, pixel centres at integers) of point p
    seen from camera `cam` through the uv plane: an independent pinhole model."""
    s = g.slab
    fwd, right, up = (np.asarray(v) for v in (g.forward, g.right, g.up))
    uv_centre = s.plane_point("uv", 0.0, 0.0)
    lam = ((uv_centre - cam) @ fwd) / ((p - cam) @ fwd)  # the ray cam → p meets the uv plane
    q = cam + lam * (p - cam)
    px, py = g.pixel_pitch
    return (q - uv_centre) @ right / px + (g.width - 1) / 2, -((q - uv_centre) @ up) / py + (g.height - 1) / 2


@pytest.mark.parametrize("name", ALL)
def test_disparity_is_the_shift_of_a_point_between_neighbouring_views(name):
    s = slabs()[name]
    g = view_geometry(s)
    fwd = np.asarray(g.forward)
    ss, ts = s.sample_coords("st")
    cams = g.to_image(s.plane_point("st", ss[:, None], ts[None, :])[:, :, None, None])[:, :, 0, 0]
    rng = np.random.default_rng(1)
    centre = np.asarray(s.center)
    for _ in range(20):
        p = centre + rng.uniform(-1, 1, 3) * np.asarray(s.half)  # a point in the model box
        w = (centre - p) @ fwd  # axial offset from the uv plane, > 0 on the camera side
        r, c = rng.integers(0, g.rows - 1), rng.integers(0, g.cols - 1)
        x0, y0 = project(g, cams[r, c], p)
        x1, _ = project(g, cams[r, c + 1], p)
        _, y1 = project(g, cams[r + 1, c], p)
        want = float(g.disparity_of_offset(w))
        # HCI's sign: one camera to the right (or down), a point in front of the focus plane
        # moves `disparity` pixels to the left (or up).
        assert x1 - x0 == pytest.approx(-want, abs=1e-9)
        sx, sy = g.disparity_scale
        assert y1 - y0 == pytest.approx(-want * sy / sx, abs=1e-9)
        if w > 1e-3:
            assert want > 0


def plane_fields(s, w, bits=16):
    """SlabFields of an infinite plane at axial offset w from the uv plane (every ray hits),
    depth along the ray d = -w L / D, quantised with `bits` bits over the plane's range."""
    length = ray_lengths(s)
    d = -w * length / s.distance
    lo, hi = float(d.min()), float(d.max())
    miss = (1 << bits) - 1
    scale = max((hi - lo) / (miss - 1), 1e-12)
    q = np.rint((d - lo) / scale).astype(np.uint16 if bits > 8 else np.uint8)
    amb = np.full(s.shape + (3,), 128, np.uint8)
    return SlabFields(s, amb, np.zeros(s.shape, np.uint8), q, lo, scale, bits)


@pytest.mark.parametrize("w", [0.2, 0.0, -0.3])
def test_views_of_a_plane_have_its_disparity_and_depth_everywhere(w):
    s = slabs()["-y"]
    sf = plane_fields(s, w)
    v = slab_views(sf)
    g = v.geometry
    assert v.coverage.all()
    step = sf.depth_scale  # depth quantisation: a plane's disparity and depth are exact up to it
    assert np.abs(v.disparity - g.disparity_of_offset(w)).max() <= step * g.disparity_scale[0] + 1e-6
    assert np.abs(v.depth - (s.distance - w)).max() <= step + 1e-6


def hci_disp2depth(disp, p):
    # HCI 4D light field benchmark, evaluation-toolkit toolkit/scenes/base_scene.py, disp2depth.
    q = p["baseline_mm"] * p["focal_length_mm"] * max(p["image_resolution_x_px"], p["image_resolution_y_px"])
    return 1.0 / ((1000.0 * p["sensor_size_mm"]) * disp / q + (1.0 / p["focus_distance_m"]))


def hci_depth2disp(depth, p):
    # ibid., depth2disp.
    f = (p["baseline_mm"] / 1000.0) * p["focal_length_mm"] * max(p["image_resolution_x_px"], p["image_resolution_y_px"])
    return (f * p["focus_distance_m"] / depth - f) / p["focus_distance_m"] / p["sensor_size_mm"]


@pytest.mark.parametrize("name", ALL)
def test_hci_conversions_turn_the_exported_disparity_into_the_exported_depth(name):
    s = slabs()[name]
    views = slab_views(plane_fields(s, 0.15))
    sections = hci_parameters(views, scene="t", model="m", slab=name)
    p = {**sections["intrinsics"], **sections["extrinsics"]}
    np.testing.assert_allclose(hci_disp2depth(views.disparity, p), views.depth, rtol=1e-5)
    np.testing.assert_allclose(hci_depth2disp(views.depth, p), views.disparity, rtol=1e-4, atol=1e-6)
    g = views.geometry
    assert (p["image_resolution_x_px"], p["image_resolution_y_px"]) == (g.width, g.height)
    assert (p["num_cams_x"], p["num_cams_y"]) == (g.cols, g.rows)


def rot(axis, angle):
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j], r[j, i] = -s, s
    return r


@pytest.mark.parametrize("name", ALL)
def test_rig_euler_angles_rebuild_the_rig_rotation(name):
    r = view_geometry(slabs()[name]).rig_rotation()
    rx, ry, rz = euler_xyz(r)
    np.testing.assert_allclose(rot(2, rz) @ rot(1, ry) @ rot(0, rx), r, atol=1e-12)


def test_hci_disparity_bounds_follow_the_benchmarks_rounding_rule():
    # HCI's Blender add-on: min_disp = floor(min * 10) / 10 - 0.1, max_disp = ceil(max * 10) / 10 + 0.1.
    assert hci_disparity_bounds(-1.1226, 2.6847) == (-1.3, 2.8)
    assert hci_disparity_bounds(0.0, 0.0) == (-0.1, 0.1)
