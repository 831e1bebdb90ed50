"""Interop: plenpy (PyPI, a light field library written elsewhere) reads an exported slab as a
view collection, and its own disparity estimate and refocus agree with the export.

The test object is baked here: three textured plates facing +x, side by side in y, at
x = +A (in front of the uv plane, on the camera side), x = 0 (on it) and x = -A (behind it);
the model box is symmetric, so the uv plane x = 0 holds the middle plate. Their disparity has
an analytic answer from the slab geometry alone (formats/export.md):
w / (D - w) × camera pitch / pixel pitch for a plate at axial offset w.

Texture: seeded Gaussian-filtered noise (numpy default_rng(TEXTURE_SEED)); the figures below
depend on the seed only through the texture, and were measured with seed 0 (printed by
`python tests/export/interop_figures.py`; only the tolerances are asserted):

- plenpy's structure-tensor disparity (fusion 'average') against the exported disparity on
  the centre view: median absolute error 0.071 px over the 3852 covered pixels away from
  edges (0.072 px over all 7608 covered pixels). Per plate plenpy's median is 7-8 % smaller
  in magnitude (+1.151 for +1.248, -1.075 for -1.153, 0.000 for 0.001). A 9×9 light field
  of one noise image shifted by scipy.ndimage.shift gives a like shortfall (0.75 for 0.8,
  1.42 for 1.5), so it is the estimator's bias, not the export's. Tolerances: 0.15 px
  median, 12 % per plate.
- The exported disparity against the analytic one: 0.0099 px at most (depth quantisation).
- plenpy's refocus at the uv plane's disparity (0): the middle plate's variance of the
  Laplacian is 54-66× that at the other plates' disparities; each outer plate is 27-29×
  sharper at its own disparity than at 0. Tolerance: 5×.

plenpy 0.9.2 calls scipy.interpolate.interp2d in get_refocus, removed in SciPy 1.14; its
documented `pre_interpolation` argument takes the per-view interpolators instead, and
`LinearInterp2d` below gives it interp2d's linear calling convention over scipy's
RectBivariateSpline (kx = ky = 1). plenpy's own shift-and-sum does the refocusing.
"""
import warnings

import numpy as np
import pytest
from scipy.interpolate import RectBivariateSpline
from scipy.ndimage import binary_erosion, gaussian_filter, laplace, maximum_filter, minimum_filter

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    import plenpy.lightfields as plenpy_lf

from lftools.cli import main as cli
from lftools.export.files import read_slab_export
from lftools.fields.bake import bake_model
from lftools.fields.container import Fields, write_fields
from lftools.scene.meshes import MeshData
from lftools.scene.model import BakeSettings, Model

A = 0.08
"""Axial offset of the front and back plates, metres: disparities of about ±1.2 px, inside
the range where a structure-tensor estimate is reliable on 9 views (HCI's scenes: ±1.5 to ±3)."""
TEXTURE_SEED = 0
TEXTURE_PX = 256
"""Texels across the 2 m texture square (one plate is a third of it in y)."""
TEXTURE_BLUR_M = 0.05
"""Gaussian blur of the noise, metres on the plate: about 2 px of the uv grid, so the bake's
point samples do not alias."""
VIEWS = 9
UV = 96
EDGE_MARGIN_PX = 6
"""Disparity estimates are compared this far from any MISS pixel and from a change of disparity
(plenpy's structure tensor smooths over 2 px, and its EPIs reach 4 views each way)."""


def plates() -> MeshData:
    rng = np.random.default_rng(TEXTURE_SEED)
    sigma = TEXTURE_BLUR_M / (2 / TEXTURE_PX)
    tex = gaussian_filter(rng.standard_normal((TEXTURE_PX, TEXTURE_PX, 3)), (sigma, sigma, 0), mode="wrap")
    tex = np.clip(0.5 + 0.2 * tex / tex.std(), 0.02, 0.98)
    verts, tris, uvs = [], [], []
    for k, (x, y0, y1) in enumerate([(A, 1 / 3, 1.0), (0.0, -1 / 3, 1 / 3), (-A, -1.0, -1 / 3)]):
        b = len(verts)
        verts += [(x, y0, -1.0), (x, y0, 1.0), (x, y1, 1.0), (x, y1, -1.0)]
        tris += [(b, b + 2, b + 1), (b, b + 3, b + 2)]  # counter-clockwise seen from +x
        v0, v1 = k / 3, (k + 1) / 3
        uvs += [[(0, v0), (1, v1), (1, v0)], [(0, v0), (0, v1), (1, v1)]]
    return MeshData(np.array(verts), np.array(tris, np.int64), uvs=np.array(uvs, np.float64), texture=tex)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("plates")
    m = Model("plates", color=(1.0, 1.0, 1.0), bake=BakeSettings(slabs=("+x",), uv=(UV, UV), st=(VIEWS, VIEWS)))
    mf = bake_model(m, plates())
    write_fields(d / "fields.h5", Fields({"plates": mf}, scene_name="plates"))
    assert cli(["export", str(d / "fields.h5"), "--output", str(d / "export"), "--format", "views"]) == 0
    folder = d / "export" / "plates" / "px"
    manifest, arrays = read_slab_export(folder)
    return folder, manifest, arrays, mf.slabs["+x"]


def pitch_ratio(slab):
    """Camera pitch (st cell) / pixel pitch (uv cell) along image x, which for slab +x is z (v, t)."""
    return (2 * slab.st_half[1] / slab.st_res[1]) / (2 * slab.uv_half[1] / slab.uv_res[1])


def analytic_disparity(slab, w):
    """From the slab geometry alone: each view is a pinhole at an st sample with the uv plane
    (distance D) as its image plane, so a point w in front of the uv plane moves
    w / (D - w) camera pitches, in uv cells, between neighbouring views."""
    return w / (slab.distance - w) * pitch_ratio(slab)


def clipped_rays(sf):
    """Image-ordered hits that the export flags as possibly clipped."""
    from lftools.export.views import slab_views

    return slab_views(sf).clipped


def plate_masks(arrays, slab):
    """Centre-view pixels of each plate (by its analytic disparity), away from edges."""
    r = c = VIEWS // 2
    disp, cov = arrays["disparity"][r, c], arrays["coverage"][r, c]
    filled = np.where(cov, disp, 0.0)
    flat = (maximum_filter(filled, 2 * EDGE_MARGIN_PX + 1) - minimum_filter(filled, 2 * EDGE_MARGIN_PX + 1)) < 0.05
    inner = binary_erosion(cov, iterations=EDGE_MARGIN_PX) & flat
    return {w: inner & (np.abs(disp - analytic_disparity(slab, w)) < 0.05) for w in (A, 0.0, -A)}


def test_exported_disparity_and_depth_match_the_analytic_plates(exported):
    _, manifest, arrays, sf = exported
    slab = sf.slab
    assert manifest["slab"]["distance"] == slab.distance
    d_front, d_back = analytic_disparity(slab, A), analytic_disparity(slab, -A)
    assert d_front > 1.0 and d_back < -1.0  # the sign and size are really tested
    masks = plate_masks(arrays, slab)
    assert all(m.sum() > 500 for m in masks.values()), {w: int(m.sum()) for w, m in masks.items()}
    # Depth codes step sf.depth_scale metres along the ray (length L >= D); the disparity
    # -d / (L + d) × pitch ratio then changes by at most pitch ratio × D / (D - A)^2 per metre
    # on these plates, the depth by D / L <= 1 per metre: half a step bounds each error.
    step = sf.depth_scale
    tol_disp = 0.5 * step * pitch_ratio(slab) * slab.distance / (slab.distance - A) ** 2 + 1e-5
    tol_depth = 0.5 * step + 1e-5
    centre = VIEWS // 2
    for w, m in masks.items():
        err = np.abs(arrays["disparity"][centre, centre][m] - analytic_disparity(slab, w)).max()
        assert err <= tol_disp, (w, err, tol_disp)
        err = np.abs(arrays["depth"][centre, centre][m] - (slab.distance - w)).max()
        assert err <= tol_depth, (w, err, tol_depth)
    # In every view, every hit is on one of the plates, except rays too steep for the bake's
    # depth range whose depth was clipped (flagged in the manifest's count).
    hits = arrays["coverage"] & ~clipped_rays(sf)
    err = np.min([np.abs(arrays["disparity"][hits] - analytic_disparity(slab, w)) for w in (A, 0.0, -A)], axis=0)
    assert err.max() <= tol_disp, err.max()
    assert manifest["depth"]["clipped_rays"] == int(clipped_rays(sf).sum())


def test_plenpy_disparity_estimate_agrees_with_the_exported_disparity(exported):
    folder, _, arrays, sf = exported
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # imageio's v2 imread, which plenpy calls, is deprecated
        lf = plenpy_lf.LightField.from_file_collection(folder / "views", u_max=VIEWS, v_max=VIEWS)
    assert lf.shape == (VIEWS, VIEWS, UV, UV, 4)  # RGBA: MISS is transparent
    rgb = plenpy_lf.LightField(np.asarray(lf)[..., :3])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # MISS is flat black: 0 / 0 in its structure tensor
        disp, _ = rgb.get_disparity(method="structure_tensor", fusion_method="average")
    gt = arrays["disparity"][VIEWS // 2, VIEWS // 2]  # plenpy estimates the centre view's
    masks = plate_masks(arrays, sf.slab)
    everywhere = np.logical_or.reduce(list(masks.values()))
    assert np.median(np.abs(disp - gt)[everywhere]) <= 0.15
    for w, m in masks.items():
        want, got = np.median(gt[m]), np.median(disp[m])
        assert abs(got - want) <= 0.12 * abs(want) + 0.02, (w, got, want)


class LinearInterp2d:
    """scipy's removed ``interp2d(x, y, z, kind='linear')`` over an (x, y)-indexed image:
    ``f(xs, ys)`` returns the (len(ys), len(xs)) grid of values, as interp2d did."""

    def __init__(self, image: np.ndarray):
        self.spline = RectBivariateSpline(np.arange(image.shape[0]), np.arange(image.shape[1]), image, kx=1, ky=1)

    def __call__(self, xs, ys):
        return self.spline(xs, ys).T


def test_plenpy_refocus_is_sharp_on_the_plate_in_the_uv_plane(exported):
    folder, _, arrays, sf = exported
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lf = plenpy_lf.LightField.from_file_collection(folder / "views", u_max=VIEWS, v_max=VIEWS)
    grey = np.asarray(lf)[..., :3].mean(axis=-1, keepdims=True)
    pre = np.empty((VIEWS, VIEWS, 1), dtype=object)  # plenpy indexes it [v, u, channel]
    for u in range(VIEWS):
        for v in range(VIEWS):
            pre[v, u, 0] = LinearInterp2d(grey[u, v, :, :, 0])
    disparities = {w: analytic_disparity(sf.slab, w) for w in (A, 0.0, -A)}
    # plenpy shifts view i by linspace(-n/2, n/2, n)[i] × slope: n/(n-1) pixels per view and
    # slope, so the slope that aligns disparity δ is δ (n - 1) / n.
    slopes = [d * (VIEWS - 1) / VIEWS for d in disparities.values()]
    refocused = plenpy_lf.LightField(grey).get_refocus(slopes, pre_interpolation=pre)  # (H, W, 3 slopes)
    # Compare away from a plate's edge by more than a view moves between the two focus settings
    # compared (0 and a plate's): no edge of another plate or of the MISS enters. (A front plate
    # refocused on the back one's disparity is left out: 2 px of misfocus per view stack its
    # edges into steps whose Laplacian is as large as texture's.)
    margin = int(np.ceil(VIEWS / 2 * max(abs(s) for s in slopes))) + 2
    cov = arrays["coverage"][VIEWS // 2, VIEWS // 2]
    gt = arrays["disparity"][VIEWS // 2, VIEWS // 2]
    sharp = {}
    for w, d in disparities.items():
        region = binary_erosion(cov & (np.abs(gt - d) < 0.05), iterations=margin)
        assert region.sum() > 200, (w, int(region.sum()))
        sharp[w] = [float(np.var(laplace(refocused[:, :, i])[region])) for i in range(len(slopes))]
    ws = list(disparities)
    mid = ws.index(0.0)
    # Refocused on the uv plane (disparity 0), the plate that lies there is sharp and the
    # refocus on the other plates' disparities blurs it.
    assert all(sharp[0.0][mid] >= 5 * sharp[0.0][i] for i in range(len(ws)) if i != mid), sharp[0.0]
    # And the other way round: each outer plate is sharper at its own disparity than at 0.
    for w in (A, -A):
        assert sharp[w][ws.index(w)] >= 5 * sharp[w][mid], (w, sharp[w])
