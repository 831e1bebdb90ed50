"""Frames out: EXR (linear RGB plus data layers), PNG (8-bit sRGB), animated WebP, and the
side-by-side contact sheet.

The frame format is specified in formats/frames.md (version `FRAME_VERSION`).

- EXR: one part, scanline, ZIP, channels R, G, B as float32 (or half with ``half=True``),
  scene-linear RGB, row 0 at the top; from version 2 also the data layers of
  `frame_layers`: ``Z`` (float32, metres along the pixel's view ray, inf on the
  background), ``id`` (uint32, 1 + the object's index in the frame, 0 on the background) and
  one ``shadow.<light>`` (half, 1 in the light's shadow) per light. Header attributes carry
  the provenance of a frame (`frame_attrs`): camera position/target/up (V3d), vertical fov
  in degrees, frame index, render time in seconds, renderer and scene names, the object
  names in ``id`` order. Scalars go in as the EXR types the `OpenEXR` package picks: Python
  floats as 32-bit 'float', ints as 32-bit 'int', strings as 'string'; 2- and 3-vectors as
  V2d/V3d (64-bit).
- PNG: 8-bit sRGB (IEC 61966-2-1 OETF on values clipped to [0, 1]), RGB, no alpha.
- Animation: the frames of a render as one animated WebP (`write_animation`), sRGB.

Every write is atomic (lftools.atomic): a temporary file beside the target, then rename.
The temporary name ends in '.tmp', so formats are always named explicitly, never guessed
from the extension.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lftools.atomic import atomic_path

FRAME_FORMAT = "lftools-frame"
FRAME_VERSION = 2
"""Version 2 added the data layers (Z, id, shadow.<light>) and the object_names attribute;
version 1 frames (RGB only) are still read."""
RGB_CHANNELS = ("R", "G", "B")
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
        "object_names": ",".join(o.name for o in frame.objects),
    }


def frame_layers(result, frame) -> dict:
    """The data layers of a rendered frame (formats/frames.md, version 2), channel name →
    (H, W) array, from a RenderResult of either renderer:

    - ``Z``: float32, metres from the camera along the pixel's unit view ray to the surface
      seen (both renderers report it: the ground truth as ``extra["depth"]``, the light
      field renderers as the ray parameter ``extra["t"]``); inf on the background.
    - ``id``: uint32, 1 + the index in `frame.objects` of the object seen (so the
      `object_names` attribute, in that order, names it); 0 on the background.
    - ``shadow.<light>``: half, 1 where the pixel is in that light's shadow
      (RenderResult.shadow: inside its cone, not reached), else 0; one per `frame.lights`,
      off lights included (all 0).
    """
    oid = np.asarray(result.object_id)
    z = result.extra.get("depth", result.extra.get("t"))
    if z is None:
        raise ValueError("the render has no per-pixel depth (extra['depth'] or extra['t'])")
    z = np.where(oid >= 0, np.asarray(z, np.float32), np.float32(np.inf)).astype(np.float32)
    layers = {"Z": z, "id": (oid.astype(np.int64) + 1).astype(np.uint32)}
    if len(result.shadow) != len(frame.lights):
        raise ValueError(f"{len(result.shadow)} shadow masks for {len(frame.lights)} lights")
    for light, mask in zip(frame.lights, result.shadow):
        layers[f"shadow.{light.name}"] = np.asarray(mask, bool).astype(np.float16)
    return layers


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


LAYER_DTYPES = (np.float16, np.float32, np.uint32)
"""Pixel types of EXR channels (half, float, uint)."""


def write_exr(path, rgb: np.ndarray, attrs: dict | None = None, *, half: bool = False, layers: dict | None = None) -> None:
    """Write (H, W, 3) linear RGB as an EXR with `attrs` as header attributes (atomically).

    half: store the RGB channels as 16-bit half floats instead of 32-bit floats.
    layers: more channels, name → (H, W) array of float16, float32 or uint32, stored as
    given (e.g. `frame_layers`: Z and id stay 32-bit with ``half``).
    """
    import OpenEXR

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) RGB, got shape {rgb.shape}")
    pix = np.ascontiguousarray(rgb, dtype=np.float16 if half else np.float32)
    channels = {c: np.ascontiguousarray(pix[..., i]) for i, c in enumerate(RGB_CHANNELS)}
    for name, a in (layers or {}).items():
        a = np.asarray(a)
        if name in RGB_CHANNELS or not name or name.startswith(".") or name.endswith("."):
            raise ValueError(f"EXR layer name {name!r} is not allowed")
        if a.shape != rgb.shape[:2]:
            raise ValueError(f"EXR layer {name!r}: shape {a.shape}, expected {rgb.shape[:2]}")
        if a.dtype.type not in LAYER_DTYPES:
            raise ValueError(f"EXR layer {name!r}: dtype {a.dtype}, expected float16, float32 or uint32")
        channels[name] = np.ascontiguousarray(a)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "lftools_format": FRAME_FORMAT, "lftools_version": FRAME_VERSION}
    for k, v in (attrs or {}).items():
        if k in EXR_STANDARD_ATTRS or k in ("lftools_format", "lftools_version"):
            raise ValueError(f"EXR attribute {k!r} is reserved")
        header[k] = _exr_value(k, v)
    with atomic_path(path) as tmp:
        OpenEXR.File(header, channels).write(str(tmp))


def read_exr(path) -> tuple[np.ndarray, dict]:
    """(rgb (H, W, 3) float32 linear, attrs) of an EXR written by `write_exr`.

    attrs holds the non-standard header attributes (`lftools_format` and `lftools_version`
    included); vectors come back as float64 arrays. An EXR from elsewhere (no
    `lftools_format`) is read too; a frame of another format or a newer version is refused.
    Versions 1 and 2 are read; the data layers of version 2 are `read_exr_layers`'.
    """
    path = Path(path)
    header, ch = _open_exr(path)
    missing = [c for c in RGB_CHANNELS if c not in ch]
    if missing:
        raise ValueError(f"{path.name}: EXR has no channel {missing[0]!r} (channels: {', '.join(sorted(ch))})")
    rgb = np.stack([ch[c].pixels for c in RGB_CHANNELS], axis=-1).astype(np.float32)
    attrs = {}
    for k, v in header.items():
        if k in EXR_STANDARD_ATTRS:
            continue
        attrs[k] = np.asarray(v, dtype=np.float64) if isinstance(v, np.ndarray) else v
    return rgb, attrs


def read_exr_layers(path) -> dict:
    """The channels of an EXR beyond R, G, B, name → (H, W) array as stored (a version 2
    frame: Z float32, id uint32, shadow.<light> float16; a version 1 frame: none). The same
    checks as `read_exr`."""
    _, ch = _open_exr(path)
    return {name: c.pixels for name, c in sorted(ch.items()) if name not in RGB_CHANNELS}


def _open_exr(path) -> tuple[dict, dict]:
    """(header, channels) of an EXR, refusing another lftools format or a newer version."""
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
        raise ValueError(f"{path.name}: frame is version {ver}, this lftools reads versions 1 to {FRAME_VERSION}")
    return header, f.channels()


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
# Animation

ANIMATION_FPS = 12.0
"""Default frame rate of an animation: the benchmark's 24 frames play in 2 s."""
ANIMATION_QUALITY = 80
"""WebP quality (lossy, 0–100) of an animation. On the benchmark's 24 light field frames at
320×240, 80 gives 174 kB in all (7 kB a frame) and 38.0 dB PSNR of frame 12 against its PNG,
no visible blocking (`lftools render out/fields.h5 SCENE -o out/frames --animation ...`)."""


def check_animation_options(*, fps: float, width: int | None) -> None:
    """Raise ConfigError for a frame rate or width `write_animation` cannot use."""
    from lftools.errors import ConfigError

    if not fps > 0:
        raise ConfigError(f"animation frame rate must be > 0, got {fps}")
    if width is not None and width < 1:
        raise ConfigError(f"animation width must be >= 1 pixel, got {width}")


def write_animation(path, frames, *, fps: float = ANIMATION_FPS, width: int | None = None,
                    quality: int = ANIMATION_QUALITY) -> None:
    """Write frames as one looping animated WebP (atomically), through Pillow.

    frames: sequence of (H, W, 3) images, linear float RGB (through `to_srgb8`) or uint8 sRGB;
    fps: frames per second; width: scale every frame to this width in pixels (Lanczos,
    aspect kept; None: as given); quality: WebP quality, 0–100 (lossy).
    """
    from PIL import Image

    check_animation_options(fps=fps, width=width)
    images = []
    for f in frames:
        f = np.asarray(f)
        if f.ndim != 3 or f.shape[2] != 3:
            raise ValueError(f"expected (H, W, 3) frames, got shape {f.shape}")
        im = Image.fromarray(np.ascontiguousarray(f if f.dtype == np.uint8 else to_srgb8(f)))
        if width is not None and width != im.width:
            im = im.resize((width, max(1, round(im.height * width / im.width))), Image.Resampling.LANCZOS)
        images.append(im)
    if not images:
        raise ValueError("no frames to animate")
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="WEBP", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0,
                       quality=int(quality), method=4)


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
