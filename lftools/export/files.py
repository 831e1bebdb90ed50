"""Reading and writing exported slabs (formats/export.md): the two layouts, PNG, EXR, PFM,
parameters.cfg and manifest.json.

Every file is written atomically (lftools.atomic). A slab folder is complete when its
manifest.json exists and every file it lists has the listed SHA-256: the manifest is
removed first and written last, so a killed export leaves a folder without one.
"""
from __future__ import annotations

import configparser
import hashlib
import io
import json
from pathlib import Path

import numpy as np

from lftools import __version__
from lftools.atomic import atomic_path, atomic_write_bytes, atomic_write_text
from lftools.errors import ContainerError
from lftools.export.views import SlabViews, ViewGeometry, epi_image, view_geometry, views_sheet
from lftools.fields.slabs import Slab

EXPORT_FORMAT = "lftools-export"
EXPORT_VERSION = 1
VIEW_EXR_FORMAT = "lftools-export-view"
SLAB_DIRS = {"+x": "px", "-x": "nx", "+y": "py", "-y": "ny", "+z": "pz", "-z": "nz"}
"""Folder of each slab: the cube-map names (p = positive, n = negative side), so that no
folder name starts with '-'."""
LAYOUTS = {
    # The HCI 4D light field benchmark's names, every file in one folder; per-view depth and
    # disparity as its renderer writes them with "save depth for all views".
    "hci": {"png": "input_Cam{cam}.png", "exr": "input_Cam{cam}.exr", "disparity": "gt_disp_lowres_Cam{cam}.pfm",
            "depth": "gt_depth_lowres_Cam{cam}.pfm", "coverage": "mask_coverage_Cam{cam}.png"},
    # A view collection: one folder per kind, so that a reader that takes every image of a
    # folder as a view (plenpy's LightField.from_file_collection) finds only views.
    "views": {"png": "views/view_{row}_{col}.png", "exr": "exr/view_{row}_{col}.exr",
              "disparity": "disparity/disp_{row}_{col}.pfm", "depth": "depth/depth_{row}_{col}.pfm",
              "coverage": "coverage/coverage_{row}_{col}.png"},
}
CENTER_FILES = {"hci": {"disparity": "gt_disp_lowres.pfm", "depth": "gt_depth_lowres.pfm"}, "views": {}}
"""Extra copies of the centre view's maps (HCI's single-view ground truth names)."""
PREVIEW_FILES = {"sheet": "preview_views.png", "epi": "preview_epi.png"}
PREVIEW_EPI_SCALE = 4
"""The EPI preview is magnified this many times (nearest neighbour): it has one row per camera."""


def view_names(layout: str, geometry: ViewGeometry, row: int, col: int) -> dict[str, str]:
    """Relative paths of the files of view (row, col) in `layout`."""
    if layout not in LAYOUTS:
        raise ValueError(f"unknown export layout {layout!r} (one of {', '.join(LAYOUTS)})")
    n = geometry.rows * geometry.cols
    cam = f"{row * geometry.cols + col:0{max(3, len(str(n - 1)))}d}"
    w = max(3, len(str(max(geometry.rows, geometry.cols) - 1)))
    keys = {"cam": cam, "row": f"{row:0{w}d}", "col": f"{col:0{w}d}"}
    return {k: v.format(**keys) for k, v in LAYOUTS[layout].items()}


# ---------------------------------------------------------------------------------------
# File formats


def encode_pfm(a: np.ndarray) -> bytes:
    """(H, W) float → grey PFM ('Pf'), little-endian (scale -1), rows bottom to top as the
    format has them (http://netpbm.sourceforge.net/doc/pfm.html)."""
    a = np.asarray(a, np.float32)
    if a.ndim != 2:
        raise ValueError(f"PFM: expected an (H, W) array, got shape {a.shape}")
    h, w = a.shape
    return f"Pf\n{w} {h}\n-1.0\n".encode("ascii") + np.ascontiguousarray(a[::-1]).astype("<f4").tobytes()


def decode_pfm(data: bytes) -> np.ndarray:
    """A grey PFM → (H, W) float32, row 0 at the top."""
    f = io.BytesIO(data)
    magic = f.readline().strip()
    if magic != b"Pf":
        raise ValueError(f"PFM: expected a grey 'Pf' file, got {magic[:8]!r}")
    w, h = (int(x) for x in f.readline().split())
    scale = float(f.readline())
    a = np.frombuffer(f.read(4 * w * h), "<f4" if scale < 0 else ">f4").reshape(h, w)
    return a[::-1].astype(np.float32)


def write_pfm(path, a: np.ndarray) -> None:
    atomic_write_bytes(path, encode_pfm(a))


def read_pfm(path) -> np.ndarray:
    return decode_pfm(Path(path).read_bytes())


def write_png(path, image: np.ndarray) -> None:
    """uint8 (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA → PNG, atomically."""
    from PIL import Image

    image = np.ascontiguousarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"PNG: expected uint8 pixels, got {image.dtype}")
    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")


def read_png(path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im)


def view_rgba8(rgb: np.ndarray, coverage: np.ndarray) -> np.ndarray:
    """(H, W, 4) uint8: sRGB of the linear rgb, alpha 255 on hits and 0 (RGB 0) at MISS."""
    from lftools.render.frames import to_srgb8

    out = np.zeros(rgb.shape[:2] + (4,), np.uint8)
    out[..., :3] = to_srgb8(rgb)
    out[..., 3] = np.where(coverage, 255, 0)
    out[~coverage, :3] = 0
    return out


def write_exr_rgba(path, rgb: np.ndarray, alpha: np.ndarray, attrs: dict) -> None:
    """(H, W, 3) linear RGB + (H, W) alpha → one-part scanline ZIP EXR, float32, atomically."""
    import OpenEXR

    pix = np.concatenate([np.asarray(rgb, np.float32), np.asarray(alpha, np.float32)[..., None]], axis=-1)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "lftools_format": VIEW_EXR_FORMAT, "lftools_version": EXPORT_VERSION, **attrs}
    with atomic_path(path) as tmp:
        OpenEXR.File(header, {"RGBA": np.ascontiguousarray(pix)}).write(str(tmp))


def read_exr_rgba(path) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (H, W, 3), alpha (H, W)) float32 of a view EXR."""
    import OpenEXR

    f = OpenEXR.File(str(path), separate_channels=True)
    ch = f.channels()
    return np.stack([ch[c].pixels for c in "RGB"], axis=-1).astype(np.float32), ch["A"].pixels.astype(np.float32)


def encode_parameters(sections: dict[str, dict[str, object]]) -> str:
    """parameters.cfg text: INI sections of `key = value` lines, floats with repr precision."""
    lines = []
    for name, items in sections.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {_cfg_value(v)}" for k, v in items.items()]
        lines.append("")
    return "\n".join(lines)


def _cfg_value(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v) + 0.0)  # shortest round-trip digits; -0.0 written as 0.0
    return str(v)


def read_parameters(path) -> dict[str, dict[str, str]]:
    """parameters.cfg → {section: {key: value string}}."""
    p = configparser.ConfigParser(interpolation=None)
    p.read_string(Path(path).read_text())
    return {s: dict(p[s]) for s in p.sections()}


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------
# A slab folder


def geometry_doc(g: ViewGeometry) -> dict:
    """The manifest's description of the slab and of its views (formats/export.md)."""
    s = g.slab
    xyz = "xyz"
    b = s.in_plane
    return {
        "slab": {"name": s.name, "axis": s.axis, "sign": s.sign, "center": list(s.center), "half_extents": list(s.half),
                 "distance": s.distance, "uv_res": list(s.uv_res), "st_res": list(s.st_res),
                 "uv_half": [float(x) for x in s.uv_half], "st_half": [float(x) for x in s.st_half]},
        "views": {"rows": g.rows, "cols": g.cols, "height": g.height, "width": g.width,
                  "forward": list(g.forward), "right": list(g.right), "up": list(g.up),
                  "image_x": f"{'+' if g.col_sign > 0 else '-'}{'uv'[g.col_axis]} ({xyz[b[g.col_axis]]})",
                  "image_y": f"{'+' if g.row_sign > 0 else '-'}{'uv'[g.row_axis]} ({xyz[b[g.row_axis]]})",
                  "camera_col": f"{'+' if g.col_sign > 0 else '-'}{'st'[g.col_axis]}",
                  "camera_row": f"{'+' if g.row_sign > 0 else '-'}{'st'[g.row_axis]}",
                  "focus_distance_m": g.focus_distance, "pixel_pitch_m": list(g.pixel_pitch),
                  "camera_pitch_m": list(g.camera_pitch), "center_view": list(g.center_view),
                  "center_camera_m": [float(x) for x in g.center_camera]},
    }


def write_slab_export(folder, views: SlabViews, *, layout: str, parameters: dict, source: dict, model: str,
                      previews: bool = True, progress=None) -> dict:
    """Write one slab's views, maps, parameters.cfg, previews and manifest.json under `folder`.

    source: the manifest's `source` entry (path, format, version, tool, scene, sha256).
    progress(n): called after each view. Returns the manifest written.
    """
    folder = Path(folder)
    g = views.geometry
    manifest_path = folder / "manifest.json"
    old = _old_files(manifest_path)
    manifest_path.unlink(missing_ok=True)  # from here until the end the folder is marked incomplete
    written: list[str] = []
    attrs = {"model": model, "slab": g.slab.name}
    for r in range(g.rows):
        for c in range(g.cols):
            names = view_names(layout, g, r, c)
            cov = views.coverage[r, c]
            write_png(folder / names["png"], view_rgba8(views.rgb[r, c], cov))
            write_exr_rgba(folder / names["exr"], views.rgb[r, c], cov, {**attrs, "camera_row": r, "camera_col": c})
            write_pfm(folder / names["disparity"], views.disparity[r, c])
            write_pfm(folder / names["depth"], views.depth[r, c])
            write_png(folder / names["coverage"], np.where(cov, 255, 0).astype(np.uint8))
            written += names.values()
            if progress is not None:
                progress(1)
    r0, c0 = g.center_view
    for kind, name in CENTER_FILES[layout].items():
        write_pfm(folder / name, getattr(views, kind)[r0, c0])
        written.append(name)
    atomic_write_text(folder / "parameters.cfg", encode_parameters(parameters))
    written.append("parameters.cfg")
    if previews:
        write_png(folder / PREVIEW_FILES["sheet"], views_sheet(views))
        written.append(PREVIEW_FILES["sheet"])
        if g.cols > 1:
            write_png(folder / PREVIEW_FILES["epi"], epi_image(views, scale=PREVIEW_EPI_SCALE))
            written.append(PREVIEW_FILES["epi"])
    for stale in sorted(old - set(written)):  # files of an earlier export of this slab, not rewritten
        (folder / stale).unlink(missing_ok=True)
    lo, hi = views.disparity_range()
    manifest = {
        "format": EXPORT_FORMAT, "version": EXPORT_VERSION, "tool": f"lftools {__version__}", "layout": layout,
        "source": source, "model": model, **geometry_doc(g),
        "disparity": {"units": "pixels per camera step, > 0 in front of the uv plane", "range": [lo, hi],
                      "y_over_x": views.disparity_y_over_x},
        "depth": {"units": "metres from the camera (st) plane along forward",
                  "clipped_rays": int(views.clipped.sum()), "clipped_fraction": float(views.clipped.sum() / max(1, views.coverage.sum()))},
        "miss": {"png": "alpha 0, RGB 0", "exr": "RGBA 0", "pfm": "NaN", "coverage": "0 (hit: 255)"},
        "files": {name: sha256_file(folder / name) for name in written},
    }
    atomic_write_text(manifest_path, json.dumps(manifest, indent=1) + "\n")
    return manifest


def _old_files(manifest_path: Path) -> set[str]:
    try:
        doc = json.loads(manifest_path.read_text())
        return {str(n) for n in doc.get("files", {}) if not Path(str(n)).is_absolute() and ".." not in Path(str(n)).parts}
    except (OSError, ValueError, AttributeError):
        return set()


def read_manifest(folder) -> dict:
    """The manifest of an exported slab folder, its format and version checked."""
    path = Path(folder) / "manifest.json"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ContainerError(f"{path}: no manifest (not an export, or an incomplete one)") from None
    except ValueError as e:
        raise ContainerError(f"{path}: not JSON: {e}") from None
    if doc.get("format") != EXPORT_FORMAT:
        raise ContainerError(f"{path}: not an {EXPORT_FORMAT} manifest (format {doc.get('format')!r})")
    if doc.get("version") != EXPORT_VERSION:
        raise ContainerError(f"{path}: {EXPORT_FORMAT} version {doc.get('version')} is not supported "
                             f"(this lftools reads version {EXPORT_VERSION})")
    return doc


def verify_slab_export(folder) -> list[str]:
    """The files of an exported slab that are missing or differ from their manifest checksum."""
    folder = Path(folder)
    bad = []
    for name, digest in read_manifest(folder)["files"].items():
        p = folder / name
        if not p.is_file() or sha256_file(p) != digest:
            bad.append(name)
    return bad


def read_slab_export(folder) -> tuple[dict, dict[str, np.ndarray]]:
    """(manifest, arrays) of an exported slab; arrays in image order (rows, cols, H, W, ...):
    png (uint8 RGBA), exr_rgb, exr_alpha (float32), disparity, depth (float32), coverage (bool)."""
    folder = Path(folder)
    m = read_manifest(folder)
    s = m["slab"]
    g = view_geometry(Slab(s["name"], tuple(s["center"]), tuple(s["half_extents"]), float(s["distance"]),
                           tuple(s["uv_res"]), tuple(s["st_res"])))
    out: dict[str, list] = {k: [] for k in ("png", "exr_rgb", "exr_alpha", "disparity", "depth", "coverage")}
    for r in range(g.rows):
        for c in range(g.cols):
            names = view_names(m["layout"], g, r, c)
            out["png"].append(read_png(folder / names["png"]))
            rgb, alpha = read_exr_rgba(folder / names["exr"])
            out["exr_rgb"].append(rgb)
            out["exr_alpha"].append(alpha)
            out["disparity"].append(read_pfm(folder / names["disparity"]))
            out["depth"].append(read_pfm(folder / names["depth"]))
            out["coverage"].append(read_png(folder / names["coverage"]) > 0)
    arrays = {k: np.stack(v).reshape((g.rows, g.cols) + v[0].shape) for k, v in out.items()}
    return m, arrays
