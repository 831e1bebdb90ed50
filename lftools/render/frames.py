"""Frames out: EXR (linear RGB) and PNG (8-bit sRGB), and the side-by-side contact sheet.

The frame format is specified in formats/frames.md (version `FRAME_VERSION`).

- EXR: one part, scanline, ZIP, channels R, G, B as float32 (or half with ``half=True``),
  scene-linear RGB, row 0 at the top. Header attributes carry the provenance of a frame
  (`frame_attrs`): camera position/target/up (V3d), vertical fov in degrees, frame index,
  render time in seconds, renderer and scene names. Scalars go in as the EXR types the
  `OpenEXR` package picks: Python floats as 32-bit 'float', ints as 32-bit 'int', strings as
  'string'; 2- and 3-vectors as V2d/V3d (64-bit).
- PNG: 8-bit sRGB (IEC 61966-2-1 OETF on values clipped to [0, 1]), RGB, no alpha.

Every write is atomic (lftools.atomic): a temporary file beside the target, then rename.
The temporary name ends in '.tmp', so formats are always named explicitly, never guessed
from the extension.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lftools.atomic import atomic_path

FRAME_FORMAT = "lftools-frame"
FRAME_VERSION = 1
EXR_STANDARD_ATTRS = frozenset({
    "channels", "compression", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio",
    "screenWindowCenter", "screenWindowWidth", "type", "name", "version", "chunkCount", "tiles"})
"""Header attributes every EXR has; `read_exr` leaves them out of the attrs it returns."""


# ---------------------------------------------------------------------------------------
# EXR


def frame_attrs(frame, *, seconds: float, renderer: str, scene_name: str = "") -> dict:
    """The header attributes written with every rendered frame (both renderers use this)."""
    cam = frame.camera
    return {
        "frame": int(frame.index),
        "camera_position": np.asarray(cam.position, dtype=np.float64),
        "camera_target": np.asarray(cam.target, dtype=np.float64),
        "camera_up": np.asarray(cam.up, dtype=np.float64),
        "camera_fov_deg": float(cam.fov_deg),
        "render_seconds": float(seconds),
        "renderer": str(renderer),
        "scene": str(scene_name),
    }


def _exr_value(key: str, v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (int, np.integer)):
        if not -(2 ** 31) <= int(v) < 2 ** 31:
            raise ValueError(f"EXR attribute {key!r}: integer {v} does not fit in 32 bits")
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, str):
        return v
    arr = np.asarray(v)
    if arr.shape in ((2,), (3,)) and np.issubdtype(arr.dtype, np.number):
        return arr.astype(np.float64)
    raise ValueError(f"EXR attribute {key!r}: unsupported value {v!r} (int, float, str, 2- or 3-vector)")


def write_exr(path, rgb: np.ndarray, attrs: dict | None = None, *, half: bool = False) -> None:
    """Write (H, W, 3) linear RGB as an EXR with `attrs` as header attributes (atomically).

    half: store 16-bit half floats instead of 32-bit floats.
    """
    import OpenEXR

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) RGB, got shape {rgb.shape}")
    pix = np.ascontiguousarray(rgb, dtype=np.float16 if half else np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "lftools_format": FRAME_FORMAT, "lftools_version": FRAME_VERSION}
    for k, v in (attrs or {}).items():
        if k in EXR_STANDARD_ATTRS or k in ("lftools_format", "lftools_version"):
            raise ValueError(f"EXR attribute {k!r} is reserved")
        header[k] = _exr_value(k, v)
    with atomic_path(path) as tmp:
        OpenEXR.File(header, {"RGB": pix}).write(str(tmp))


def read_exr(path) -> tuple[np.ndarray, dict]:
    """(rgb (H, W, 3) float32 linear, attrs) of an EXR written by `write_exr`.

    attrs holds the non-standard header attributes (`lftools_format` and `lftools_version`
    included); vectors come back as float64 arrays. An EXR from elsewhere (no
    `lftools_format`) is read too; a frame of another format or a newer version is refused.
    """
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such EXR file")
    f = OpenEXR.File(str(path), separate_channels=True)
    header = f.header()
    fmt, ver = header.get("lftools_format"), header.get("lftools_version")
    if fmt is not None and fmt != FRAME_FORMAT:
        raise ValueError(f"{path.name}: not an lftools frame (lftools_format = {fmt!r})")
    if isinstance(ver, int) and ver > FRAME_VERSION:
        raise ValueError(f"{path.name}: frame is version {ver}, this lftools reads version {FRAME_VERSION}")
    ch = f.channels()
    missing = [c for c in "RGB" if c not in ch]
    if missing:
        raise ValueError(f"{path.name}: EXR has no channel {missing[0]!r} (channels: {', '.join(sorted(ch))})")
    rgb = np.stack([ch[c].pixels for c in "RGB"], axis=-1).astype(np.float32)
    attrs = {}
    for k, v in header.items():
        if k in EXR_STANDARD_ATTRS:
            continue
        attrs[k] = np.asarray(v, dtype=np.float64) if isinstance(v, np.ndarray) else v
    return rgb, attrs


# ---------------------------------------------------------------------------------------
# sRGB and PNG


def to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB → 8-bit sRGB: clip to [0, 1] (NaN → 0), sRGB OETF, round to nearest.

    Known values: 0 → 0, 1 → 255, 0.5 → 188, 0.0031308 → 10.
    """
    x = np.nan_to_num(np.asarray(rgb, dtype=np.float64), nan=0.0, posinf=1.0, neginf=0.0)
    x = np.clip(x, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.rint(s * 255.0).astype(np.uint8)


def write_png(path, image: np.ndarray) -> None:
    """Write an (H, W, 3) image as an 8-bit sRGB PNG (atomically).

    Float arrays are linear RGB and go through `to_srgb8`; uint8 arrays are taken as already
    sRGB-encoded (e.g. a `contact_sheet`) and written unchanged.
    """
    from PIL import Image

    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) image, got shape {image.shape}")
    u8 = image if image.dtype == np.uint8 else to_srgb8(image)
    with atomic_path(path) as tmp:
        Image.fromarray(np.ascontiguousarray(u8), mode="RGB").save(tmp, format="PNG")


def write_png_u8(path, image: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image that is already sRGB-encoded (e.g. a `contact_sheet`)."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"expected uint8 sRGB pixels, got {image.dtype} (use write_png for linear floats)")
    write_png(path, image)


def read_png(path) -> np.ndarray:
    """(H, W, 3) uint8 sRGB pixels of a PNG."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


# ---------------------------------------------------------------------------------------
# Contact sheet

SHEET_GAP_PX = 4
"""White gap between the panels of a contact sheet, pixels."""
SHEET_LABEL_PX = 14
"""Height of the label strip above the panels, pixels (0: no labels)."""


def contact_sheet(truth_rgb: np.ndarray, lf_rgb: np.ndarray, amplify: float = 4, *, labels: bool = True) -> np.ndarray:
    """Side by side, as (H', W', 3) uint8 sRGB: ground truth | light field | |difference| × amplify.

    Both inputs are (H, W, 3) linear RGB. The difference is taken between the 8-bit sRGB
    images, the same values `metrics.psnr_srgb8` compares, then multiplied by `amplify` and
    clipped to 255 (so with amplify = 4, a difference of 64 levels or more is white).
    """
    a, b = to_srgb8(truth_rgb), to_srgb8(lf_rgb)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} vs {b.shape}")
    diff = np.clip(np.abs(a.astype(np.int16) - b.astype(np.int16)) * float(amplify), 0, 255).astype(np.uint8)
    h, w = a.shape[:2]
    top = SHEET_LABEL_PX if labels else 0
    sheet = np.full((h + top, 3 * w + 2 * SHEET_GAP_PX, 3), 255, np.uint8)
    for i, panel in enumerate((a, b, diff)):
        x0 = i * (w + SHEET_GAP_PX)
        sheet[top:, x0:x0 + w] = panel
    if labels:
        from PIL import Image, ImageDraw

        im = Image.fromarray(sheet)
        draw = ImageDraw.Draw(im)
        amp = f"{amplify:g}"
        for i, text in enumerate(("ground truth", "light field", f"|difference| x{amp}")):
            draw.text((i * (w + SHEET_GAP_PX) + 2, 1), text, fill=(0, 0, 0))
        sheet = np.asarray(im).copy()
    return sheet
