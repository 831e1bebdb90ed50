"""A slab as a grid of sub-aperture views, HCI style (formats/export.md); compute only.

For each st sample, the rays through every uv sample form one pinhole view: the camera sits
at the st sample, its image plane is the uv plane (distance D), and every view is focused
on that plane (a sheared frustum, like the shifted-sensor cameras of the HCI 4D light field
benchmark). A point at axial offset w from the uv plane (w > 0 on the st side) moves
between neighbouring views by

    disparity = w / (D - w) * (camera pitch / pixel pitch)      pixels per view step,

positive for points in front of the uv plane (HCI's sign: a camera one step to the right
sees such a point `disparity` pixels further left). formats/export.md derives it.

Image orientation: a view looks along ``forward = -σ e_a`` (from the st plane towards the
uv plane) with the model's +y up (the ±y slabs, looking down or up, take ∓σ·z as up);
image x (columns) runs along ``right = forward × up``, image y (rows) down along ``-up``,
so a view reads as a photograph taken from the st plane, not a mirror image. The camera grid
is ordered the same way: column index along `right`, row index along ``-up``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lftools.fields.container import SlabFields
from lftools.fields.slabs import Slab

HCI_DISPARITY_ROUNDING = 0.1
"""disp_min / disp_max in parameters.cfg are the exact range rounded outwards to this step,
then widened by one step: the rule of the HCI benchmark's own renderer (its Blender add-on)."""
HCI_FSTOP = 100.0
"""parameters.cfg `fstop`: the value of the HCI benchmark's all-in-focus renders. The exported
views are exact pinhole views (no depth of field at all)."""
MISS_CHECKER_PX = 4
"""Previews show MISS pixels as a grey checkerboard of this cell size (a transparent background)."""
PREVIEW_MAX_VIEWS = 5
"""Previews show at most this many views per side of the camera grid, evenly spaced."""


@dataclass(frozen=True)
class ViewGeometry:
    """How one slab's (s, t, u, v) grid maps onto a camera grid of images.

    forward, right, up: (3,) model-frame unit vectors (see the module docstring).
    col_axis: the in-plane axis (0 = b0, i.e. u and s; 1 = b1, i.e. v and t) along image x
    and along the camera columns; the other one runs along image y and the camera rows.
    col_sign, row_sign: +1 where the image / grid index grows with the field index, -1
    where it runs the other way.
    """

    slab: Slab
    forward: tuple
    right: tuple
    up: tuple
    col_axis: int
    col_sign: int
    row_sign: int

    @property
    def row_axis(self) -> int:
        return 1 - self.col_axis

    @property
    def width(self) -> int:
        return self.slab.uv_res[self.col_axis]

    @property
    def height(self) -> int:
        return self.slab.uv_res[self.row_axis]

    @property
    def cols(self) -> int:
        return self.slab.st_res[self.col_axis]

    @property
    def rows(self) -> int:
        return self.slab.st_res[self.row_axis]

    @property
    def focus_distance(self) -> float:
        """D, metres: the uv plane's distance from the camera (st) plane, where disparity is 0."""
        return float(self.slab.distance)

    @property
    def pixel_pitch(self) -> tuple[float, float]:
        """(x, y) size of one uv cell, metres: a pixel on the focus plane."""
        h = self.slab.uv_half
        return (2 * h[self.col_axis] / self.width, 2 * h[self.row_axis] / self.height)

    @property
    def camera_pitch(self) -> tuple[float, float]:
        """(x, y) distance between neighbouring cameras (st cells), metres: the baseline."""
        h = self.slab.st_half
        return (2 * h[self.col_axis] / self.cols, 2 * h[self.row_axis] / self.rows)

    @property
    def disparity_scale(self) -> tuple[float, float]:
        """(x, y) camera pitch / pixel pitch: disparity = scale × w / (D - w)."""
        (cx, cy), (px, py) = self.camera_pitch, self.pixel_pitch
        return (cx / px, cy / py)

    @property
    def center_view(self) -> tuple[int, int]:
        """(row, col) of the view written as the centre view (the middle one; for an even
        count the one just right of / below the middle)."""
        return (self.rows // 2, self.cols // 2)

    @property
    def center_camera(self) -> np.ndarray:
        """(3,) model-frame centre of the camera grid (the st plane's centre)."""
        return self.slab.plane_point("st", 0.0, 0.0)

    def disparity_of_offset(self, w) -> np.ndarray:
        """Disparity along image x (pixels per camera column) of points at axial offset `w`
        (metres from the uv plane, > 0 on the camera side; must be < D)."""
        w = np.asarray(w, np.float64)
        return w / (self.focus_distance - w) * self.disparity_scale[0]

    def to_image(self, a: np.ndarray) -> np.ndarray:
        """A field-ordered array (Ns, Nt, Nu, Nv, ...) → (rows, cols, height, width, ...)."""
        if self.col_axis == 0:  # columns along b0 (u, s): swap the two in-plane axes
            a = np.swapaxes(np.swapaxes(a, 0, 1), 2, 3)
        if self.row_sign < 0:
            a = a[::-1, :, ::-1]
        if self.col_sign < 0:
            a = a[:, ::-1, :, ::-1]
        return np.ascontiguousarray(a)

    def to_field(self, a: np.ndarray) -> np.ndarray:
        """The inverse of `to_image`."""
        if self.col_sign < 0:
            a = a[:, ::-1, :, ::-1]
        if self.row_sign < 0:
            a = a[::-1, :, ::-1]
        if self.col_axis == 0:
            a = np.swapaxes(np.swapaxes(a, 0, 1), 2, 3)
        return np.ascontiguousarray(a)

    def rig_rotation(self) -> np.ndarray:
        """(3, 3) rotation whose columns are right, up and -forward: a camera's own frame
        (x right, y up, looking down -z, as in Blender and OpenGL) in the model frame."""
        return np.stack([self.right, self.up, -np.asarray(self.forward)], axis=1)


def view_geometry(slab: Slab) -> ViewGeometry:
    """The camera grid and image orientation of `slab` (see the module docstring)."""
    a, sign = slab.axis, slab.sign
    forward = np.zeros(3)
    forward[a] = -sign
    up = np.zeros(3)
    if a == 1:  # looking down (+y) or up (-y): the far side of the plan is up
        up[2] = -sign
    else:
        up[1] = 1.0
    right = np.cross(forward, up)
    b = slab.in_plane
    col_axis = 0 if right[b[0]] != 0 else 1
    col_sign = int(np.sign(right[b[col_axis]]))
    row_sign = int(np.sign(-up[b[1 - col_axis]]))
    vec = lambda x: tuple(float(c) + 0.0 for c in x)  # noqa: E731  (+ 0.0: no negative zeros)
    return ViewGeometry(slab, vec(forward), vec(right), vec(up), col_axis, col_sign, row_sign)


@dataclass
class SlabViews:
    """One slab as views, every array in image order (rows, cols, height, width, ...).

    rgb: float32 (..., 3) linear albedo (the ambient field / 255), 0 at MISS;
    coverage: bool, the ray hits the model;
    depth: float32 metres, the hit's distance from the camera plane along `forward`
    (HCI's depth: z in the camera's frame), NaN at MISS;
    disparity: float32 pixels per camera column along image x (module docstring), NaN at
    MISS; along image y it is ``disparity × disparity_y_over_x``;
    clipped: bool, hits whose depth may have been clipped at bake time: rays steeper than
    the depth code range covers (formats/fields.md, "Depth") whose code is an end of the
    range. Their depth and disparity are the clipped value's.
    """

    geometry: ViewGeometry
    rgb: np.ndarray
    coverage: np.ndarray
    depth: np.ndarray
    disparity: np.ndarray
    clipped: np.ndarray

    @property
    def disparity_y_over_x(self) -> float:
        sx, sy = self.geometry.disparity_scale
        return sy / sx

    def disparity_range(self) -> tuple[float, float]:
        """(min, max) disparity over the covered pixels of every view; (0, 0) if none."""
        d = self.disparity[self.coverage]
        return (float(d.min()), float(d.max())) if d.size else (0.0, 0.0)


def ray_lengths(slab: Slab) -> np.ndarray:
    """(Ns, Nt, Nu, Nv) distance from each st sample to each uv sample, metres."""
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    du2 = (us[None, :] - ss[:, None]) ** 2  # (Ns, Nu)
    dv2 = (vs[None, :] - ts[:, None]) ** 2  # (Nt, Nv)
    return np.sqrt(slab.distance ** 2 + du2[:, None, :, None] + dv2[None, :, None, :])


def steep_rays(slab: Slab, obliqueness: float) -> np.ndarray:
    """(Ns, Nt, Nu, Nv) bool: rays with max(|u - s|, |v - t|) / D above `obliqueness`."""
    us, vs = slab.sample_coords("uv")
    ss, ts = slab.sample_coords("st")
    lim = obliqueness * slab.distance
    su = np.abs(ss[:, None] - us[None, :]) > lim  # (Ns, Nu)
    tv = np.abs(ts[:, None] - vs[None, :]) > lim  # (Nt, Nv)
    return su[:, None, :, None] | tv[None, :, None, :]


def slab_views(sf: SlabFields) -> SlabViews:
    """The views of one baked (or decoded) slab.

    With d the field's depth (along the unit ray from its uv crossing, negative on the camera
    side) and L the ray's length from st to uv sample, the hit lies w = -d D / L in front of
    the uv plane, at camera depth Z = D + d D / L, and moves by
    ``-d / (L + d) × camera pitch / pixel pitch`` pixels between neighbouring views.
    """
    g = view_geometry(sf.slab)
    hit = sf.hit
    d = sf.depth_m()  # NaN at MISS
    length = ray_lengths(sf.slab)
    depth_z = g.focus_distance * (length + d) / length
    disparity = -d / (length + d) * g.disparity_scale[0]
    rgb = sf.ambient.astype(np.float32) / np.float32(255)
    rgb[~hit] = 0.0
    from lftools.fields.depth import DEPTH_RANGE_OBLIQUENESS

    at_end = (sf.depth == 0) | (sf.depth == sf.depth_miss - 1)
    clipped = hit & at_end & steep_rays(sf.slab, DEPTH_RANGE_OBLIQUENESS)
    return SlabViews(g, g.to_image(rgb), g.to_image(hit), g.to_image(depth_z.astype(np.float32)),
                     g.to_image(disparity.astype(np.float32)), g.to_image(clipped))


def hci_disparity_bounds(lo: float, hi: float, step: float = HCI_DISPARITY_ROUNDING) -> tuple[float, float]:
    """HCI's disp_min / disp_max from an exact range: rounded outwards to `step`, widened by one step."""
    return (round(float(np.floor(lo / step)) * step - step, 6), round(float(np.ceil(hi / step)) * step + step, 6))


def euler_xyz(r: np.ndarray) -> tuple[float, float, float]:
    """Angles (rx, ry, rz), radians, with ``r = Rz(rz) @ Ry(ry) @ Rx(rx)`` (Blender's 'XYZ'
    rotation order, which the HCI benchmark's center_cam_r*_rad use)."""
    ry = float(np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)))
    if abs(r[2, 0]) < 1 - 1e-12:
        rx = float(np.arctan2(r[2, 1], r[2, 2]))
        rz = float(np.arctan2(r[1, 0], r[0, 0]))
    else:  # gimbal lock: rx and rz turn about the same axis; put it all in rx
        rx = float(np.arctan2(-r[1, 2], r[1, 1]))
        rz = 0.0
    return rx, ry, rz


def hci_parameters(views: SlabViews, *, scene: str, model: str, slab: str) -> dict[str, dict[str, object]]:
    """parameters.cfg of one slab in the HCI 4D light field benchmark's keys, as sections.

    The uv plane plays the sensor at the focus distance: focal length D and sensor width
    max(W, H) × pixel pitch (x), so that HCI's conversions (f_px = focal × max(W, H) /
    sensor) give f_px = D / pixel pitch and turn the exported disparity into the exported
    depth. HCI assumes square pixels and one baseline; the [lftools] section carries the y
    pitches and the ratio of the y disparity to the x disparity for slabs where they differ.
    """
    g = views.geometry
    (px, py), (cx, cy) = g.pixel_pitch, g.camera_pitch
    lo, hi = views.disparity_range()
    dmin, dmax = hci_disparity_bounds(lo, hi)
    h_a = float(g.slab.half[g.slab.axis])
    fmin, fmax = (float(x) for x in g.disparity_of_offset([-h_a, h_a]))
    rx, ry, rz = euler_xyz(g.rig_rotation())
    c = g.center_camera
    return {
        "intrinsics": {
            "image_resolution_x_px": g.width, "image_resolution_y_px": g.height,
            "focal_length_mm": 1000 * g.focus_distance, "sensor_size_mm": 1000 * max(g.width, g.height) * px,
            "fstop": HCI_FSTOP,
        },
        "extrinsics": {
            "num_cams_x": g.cols, "num_cams_y": g.rows, "baseline_mm": 1000 * cx, "focus_distance_m": g.focus_distance,
            "center_cam_x_m": float(c[0]), "center_cam_y_m": float(c[1]), "center_cam_z_m": float(c[2]),
            "center_cam_rx_rad": rx, "center_cam_ry_rad": ry, "center_cam_rz_rad": rz,
        },
        "meta": {
            "disp_min": dmin, "disp_max": dmax, "frustum_disp_min": fmin, "frustum_disp_max": fmax,
            "depth_map_scale": 1, "scene": f"{model} {slab}", "category": "lftools", "date": "",
            "version": "lftools-export 1", "authors": "lftools", "contact": "",
        },
        "lftools": {
            "source_scene": scene, "model": model, "slab": slab,
            "disp_min_exact": lo, "disp_max_exact": hi,
            "baseline_y_mm": 1000 * cy, "pixel_pitch_x_mm": 1000 * px, "pixel_pitch_y_mm": 1000 * py,
            "disparity_y_over_x": views.disparity_y_over_x,
            "center_view_row": g.center_view[0], "center_view_col": g.center_view[1],
        },
    }


# ---------------------------------------------------------------------------------------
# Previews (8-bit sRGB pictures for people; not part of the data)


def _srgb_on_checker(rgb: np.ndarray, coverage: np.ndarray) -> np.ndarray:
    from lftools.render.frames import to_srgb8

    img = to_srgb8(rgb)
    h, w = coverage.shape
    yy, xx = np.mgrid[0:h, 0:w]
    checker = np.where(((yy // MISS_CHECKER_PX + xx // MISS_CHECKER_PX) & 1)[..., None] == 1, 200, 150).astype(np.uint8)
    return np.where(coverage[..., None], img, checker)


def preview_indices(n: int, k: int = PREVIEW_MAX_VIEWS) -> np.ndarray:
    """At most `k` evenly spaced indices of 0..n-1, the ends included."""
    return np.unique(np.rint(np.linspace(0, n - 1, min(n, k))).astype(int))


def views_sheet(views: SlabViews, *, max_views: int = PREVIEW_MAX_VIEWS, gap: int = 2) -> np.ndarray:
    """(H', W', 3) uint8 sRGB: an evenly spaced subset of the views in their grid positions,
    MISS as a checkerboard, white gaps of `gap` pixels."""
    g = views.geometry
    rows, cols = preview_indices(g.rows, max_views), preview_indices(g.cols, max_views)
    h, w = g.height, g.width
    sheet = np.full((len(rows) * (h + gap) - gap, len(cols) * (w + gap) - gap, 3), 255, np.uint8)
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            sheet[i * (h + gap):i * (h + gap) + h, j * (w + gap):j * (w + gap) + w] = \
                _srgb_on_checker(views.rgb[r, c], views.coverage[r, c])
    return sheet


def textured_row(views: SlabViews) -> int:
    """The image row of the centre view with the most texture (sum of squared horizontal
    differences of the sRGB grey between covered neighbours): where an EPI shows most."""
    from lftools.render.frames import to_srgb8

    r, c = views.geometry.center_view
    grey = to_srgb8(views.rgb[r, c]).astype(np.float64).mean(axis=-1)
    cov = views.coverage[r, c]
    both = cov[:, 1:] & cov[:, :-1]
    energy = np.where(both, np.diff(grey, axis=1) ** 2, 0.0).sum(axis=1)
    return int(np.argmax(energy))


def epi_image(views: SlabViews, *, camera_row: int | None = None, image_row: int | None = None,
              scale: int = 1) -> np.ndarray:
    """(cols × scale, width × scale, 3) uint8 sRGB: the horizontal epipolar image of one image
    row across one row of cameras (default: the centre camera row and `textured_row`).
    A point at disparity δ draws a line that moves δ pixels left per camera (row) downwards."""
    g = views.geometry
    r = g.center_view[0] if camera_row is None else camera_row
    y = textured_row(views) if image_row is None else image_row
    img = _srgb_on_checker(views.rgb[r, :, y], views.coverage[r, :, y])  # (cols, width, 3)
    return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
