"""Print the figures that test_interop_plenpy.py's docstring and the README quote (not a test):

    PYTHONPATH=. .venv/bin/python tests/export/interop_figures.py

The same object, export and plenpy calls as the test; it prints what the test only bounds.
"""
import contextlib
import io
import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
from scipy.ndimage import binary_erosion, laplace

sys.path.insert(0, str(Path(__file__).parent))
import test_interop_plenpy as T  # noqa: E402


class _TmpFactory:
    def __init__(self, root):
        self.root = Path(root)

    def mktemp(self, name):
        return Path(tempfile.mkdtemp(prefix=name, dir=self.root))


def plenpy_on_exact_shifts(shifts=(0.8, 1.5), n=9, size=64, seed=0):
    """plenpy's estimate on a light field whose views are one noise image shifted by exactly
    `shift` px per view (scipy.ndimage.shift, cubic): the estimator's own bias."""
    from scipy.ndimage import gaussian_filter, shift as nd_shift

    base = gaussian_filter(np.random.default_rng(seed).random((size + 40, size + 40)), 1.5)
    out = {}
    for d in shifts:
        views = np.empty((n, n, size, size, 1), np.float32)
        for r in range(n):
            for c in range(n):
                views[r, c, :, :, 0] = nd_shift(base, (d * (r - n // 2), d * (c - n // 2)), order=3)[20:-20, 20:-20]
        with warnings.catch_warnings(), np.errstate(invalid="ignore"):
            warnings.simplefilter("ignore")
            est, _ = T.plenpy_lf.LightField(views).get_disparity(method="structure_tensor", fusion_method="average")
        out[d] = round(float(-np.median(est[10:-10, 10:-10])), 4)  # views move +d: HCI / plenpy disparity -d
    return out


def main():
    with tempfile.TemporaryDirectory() as root, contextlib.redirect_stdout(io.StringIO()):
        folder, manifest, arrays, sf = T.exported.__wrapped__(_TmpFactory(root))
        slab, c = sf.slab, T.VIEWS // 2
        gt, cov = arrays["disparity"][c, c], arrays["coverage"][c, c]
        with warnings.catch_warnings(), np.errstate(invalid="ignore"):
            warnings.simplefilter("ignore")
            lf = T.plenpy_lf.LightField.from_file_collection(folder / "views", u_max=T.VIEWS, v_max=T.VIEWS)
            disp, _ = T.plenpy_lf.LightField(np.asarray(lf)[..., :3]).get_disparity(
                method="structure_tensor", fusion_method="average")
        masks = T.plate_masks(arrays, slab)
        inner = np.logical_or.reduce(list(masks.values()))
        grey = np.asarray(lf)[..., :3].mean(axis=-1, keepdims=True)
        pre = np.empty((T.VIEWS, T.VIEWS, 1), dtype=object)
        for u in range(T.VIEWS):
            for v in range(T.VIEWS):
                pre[v, u, 0] = T.LinearInterp2d(grey[u, v, :, :, 0])
        ds = {w: T.analytic_disparity(slab, w) for w in (T.A, 0.0, -T.A)}
        slopes = [d * (T.VIEWS - 1) / T.VIEWS for d in ds.values()]
        ref = T.plenpy_lf.LightField(grey).get_refocus(slopes, pre_interpolation=pre)
        margin = int(np.ceil(T.VIEWS / 2 * max(abs(s) for s in slopes))) + 2
        sharp = {}
        for w, d in ds.items():
            region = binary_erosion(cov & (np.abs(gt - d) < 0.05), iterations=margin)
            sharp[f"{w:+.2f}"] = [float(np.var(laplace(ref[:, :, i])[region])) for i in range(len(slopes))]
    print(json.dumps({
        "analytic_disparity_px": {f"{w:+.2f}": round(d, 4) for w, d in ds.items()},
        "exported_median_px": {f"{w:+.2f}": round(float(np.median(gt[m])), 4) for w, m in masks.items()},
        "plenpy_median_px": {f"{w:+.2f}": round(float(np.median(disp[m])), 4) for w, m in masks.items()},
        "plenpy_vs_exported_median_abs_err_px": {
            "away_from_edges": round(float(np.median(np.abs(disp - gt)[inner])), 4), "pixels": int(inner.sum()),
            "all_covered": round(float(np.nanmedian(np.abs(disp - gt)[cov])), 4), "covered": int(cov.sum())},
        "exported_vs_analytic_max_abs_px": round(max(float(np.abs(gt[m] - ds[w]).max()) for w, m in masks.items()), 4),
        "refocus_var_laplacian": {"at_disparities": [round(d, 3) for d in ds.values()], "per_plate": sharp},
        "clipped_rays": manifest["depth"]["clipped_rays"],
        "plenpy_on_exact_shifts_px": plenpy_on_exact_shifts(),
    }, indent=1))


if __name__ == "__main__":
    main()
