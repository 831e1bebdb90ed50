"""The verification report as one self-contained HTML page (out/verify/index.html).

`report_page(report, frames, charts=...)` turns a report of `lftools.eval.verify` and the
encoded images of its frames into one HTML string: the summary, the error split (when the
summary has an ``error_share``), a frame scrubber (an ``<input type=range>``) that shows the
ground truth, each light field render, its difference and its shadow masks for every frame,
every rendered variant side by side (the fields and the compressed container), the
per-model PSNR and the benchmark charts. Every image is embedded as a data URI and the page
loads nothing else: no network, no file beside it is needed (it links report.json and
report.md, which the verify stage writes next to it).

`frame_panels` makes the images of one frame from its RenderResults; `encode_image` encodes
one in memory. Nothing here reads or writes a file.
"""
from __future__ import annotations

import base64
import html
import io
import json
import math

import numpy as np

DIFF_AMPLIFY = 4.0
"""The difference panel is |truth - render| on 8-bit sRGB times this, clipped to 255 (the
contact sheet's factor, lftools.render.frames.contact_sheet): 64 levels or more is white."""

SHADOW_COLORS = {
    "both": (90, 90, 90),
    "missed": (230, 60, 50),
    "false": (40, 120, 240),
    "lit": (228, 228, 228),
    "none": (0, 0, 0),
}
"""Shadow panel colours (8-bit sRGB): in both shadows; in the truth's only (a shadow the
light field misses); in the light field's only (a false shadow); lit in both; no object."""

VARIANT_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e")
"""Line colours of the variants in the per-frame PSNR chart, in report order."""

PLAY_FPS = 4
"""Frames per second of the page's play button (slow enough to read the panels)."""


# ---------------------------------------------------------------------------------------
# Images


def frame_panels(truth, renders: dict, frame) -> dict:
    """The images of one frame, panel key → (H, W, 3) uint8 sRGB.

    truth: the ground truth's RenderResult; renders: variant label → the light field's
    RenderResult of the same frame; frame: the lftools.scene.model.Frame (it names the
    lights). Keys: ``truth`` and ``truth/shadow/LIGHT`` (the truth's mask against itself);
    per variant ``LABEL`` (the render), ``LABEL/diff``
    (|difference| × `DIFF_AMPLIFY`) and ``LABEL/shadow/LIGHT`` per light of the frame (colours:
    `SHADOW_COLORS`).
    """
    from lftools.render.frames import to_srgb8

    t8 = to_srgb8(truth.rgb)
    panels = {"truth": t8}
    for li, light in enumerate(frame.lights):
        panels[f"truth/shadow/{light.name}"] = shadow_panel(truth.shadow[li], truth.shadow[li], truth.object_id >= 0)
    for label, r in renders.items():
        r8 = to_srgb8(r.rgb)
        panels[label] = r8
        diff = np.abs(t8.astype(np.int16) - r8.astype(np.int16)) * DIFF_AMPLIFY
        panels[f"{label}/diff"] = np.clip(diff, 0, 255).astype(np.uint8)
        hit = (truth.object_id >= 0) | (r.object_id >= 0)
        for li, light in enumerate(frame.lights):
            panels[f"{label}/shadow/{light.name}"] = shadow_panel(truth.shadow[li], r.shadow[li], hit)
    return panels


def shadow_panel(truth_mask: np.ndarray, lf_mask: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: one light's shadow masks compared pixel by pixel (`SHADOW_COLORS`).

    truth_mask, lf_mask: (H, W) bool shadow masks (RenderResult.shadow of one light); hit:
    (H, W) bool, the pixels where either renderer sees an object."""
    a, b, hit = np.asarray(truth_mask, bool), np.asarray(lf_mask, bool), np.asarray(hit, bool)
    out = np.empty(a.shape + (3,), np.uint8)
    out[...] = SHADOW_COLORS["none"]
    for key, m in (("lit", ~a & ~b), ("both", a & b), ("missed", a & ~b), ("false", ~a & b)):
        out[hit & m] = SHADOW_COLORS[key]
    return out


def encode_image(image: np.ndarray, fmt: str = "png") -> bytes:
    """An (H, W, 3) uint8 sRGB image encoded in memory: 'png' or 'webp' (lossless)."""
    from PIL import Image

    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) uint8 sRGB, got {image.dtype} {image.shape}")
    buf = io.BytesIO()
    if fmt == "png":
        Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG")
    elif fmt == "webp":
        Image.fromarray(np.ascontiguousarray(image)).save(buf, format="WEBP", lossless=True)
    else:
        raise ValueError(f"unknown image format {fmt!r} (png or webp)")
    return buf.getvalue()


def data_uri(data: bytes) -> str:
    """A data URI of encoded image bytes; the type is read from the bytes (PNG, WebP, JPEG, GIF, SVG)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        mime = "image/png"
    elif data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        mime = "image/webp"
    elif data[:3] == b"\xff\xd8\xff":
        mime = "image/jpeg"
    elif data[:6] in (b"GIF87a", b"GIF89a"):
        mime = "image/gif"
    elif data.lstrip()[:4] in (b"<svg", b"<?xm"):
        mime = "image/svg+xml"
    else:
        raise ValueError("not an image this page can embed (PNG, WebP, JPEG, GIF or SVG)")
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


# ---------------------------------------------------------------------------------------
# The page


def variants(report: dict, main_label: str = "fields") -> list:
    """[(label, block)] of a verification report: its main block (the report itself, named
    `main_label`) and every other rendered variant (report[label] with a summary)."""
    out = [(main_label, report)]
    out += [(k, v) for k, v in report.items() if isinstance(v, dict) and isinstance(v.get("summary"), dict)]
    return out


def report_page(report: dict, frames: list, *, charts: dict | None = None, main_label: str = "fields",
                title: str | None = None) -> str:
    """The verification page as an HTML string (module docstring).

    report: a report of `lftools.eval.verify.verification_report` (JSON-ready dict).
    frames: one dict per entry of report["frames"], in that order: panel key (as
    `frame_panels` names them) → encoded image bytes (`encode_image`); a frame may lack
    panels (they show nothing). charts: caption → encoded image bytes (e.g. bench/*.png).
    main_label: the name of the report's main block (the variants `frame_panels` was given
    are the report's labels).
    """
    blocks = variants(report, main_label)
    rows = report.get("frames", [])
    if len(frames) != len(rows):
        raise ValueError(f"{len(frames)} frames of images for {len(rows)} frames in the report")
    esc = html.escape
    heading = title or f"Verification: {report.get('scene', '')}"
    parts = [_HEAD.replace("{title}", esc(heading)).replace("{css}", _CSS),
             f"<header><h1>{esc(heading)}</h1>",
             f"<p class=note>Interpolation <code>{esc(str(report.get('interp', '')))}</code>. "
             f"PSNR: {esc(str(report.get('psnr', '')))}. Shadow mask: {esc(str(report.get('shadow_mask', '')))}.</p>",
             "<p class=note>Beside this page: <a href=\"report.json\">report.json</a>, <a href=\"report.md\">report.md</a>.</p>"
             "</header>",
             _summary_section(blocks)]
    split = _error_split_section(blocks)
    if split:
        parts.append(split)
    if rows:
        parts.append(_frames_section(blocks, rows))
    parts.append(_models_section(blocks))
    if charts:
        parts.append(_charts_section(charts))
    data = {"frames": [{"frame": r.get("frame"), "stats": _frame_stats(blocks, k),
                        "images": {key: data_uri(b) for key, b in frames[k].items()}} for k, r in enumerate(rows)],
            "fps": PLAY_FPS}
    # "</" cannot appear inside a script element; "<\/" is the same JSON string.
    parts.append('<script type="application/json" id="frame-data">' + json.dumps(data).replace("</", "<\\/") + "</script>")
    parts.append("<script>" + _JS + "</script>")
    parts.append("</body>\n</html>\n")
    return "\n".join(parts)


def _fmt(v, spec: str = ".2f", unit: str = "") -> str:
    if v is None:
        return "–"
    if isinstance(v, float) and math.isinf(v):
        return "∞" + unit
    if isinstance(v, (int, float)):
        return format(v, spec) + unit
    return html.escape(str(v))


def _lights(blocks) -> list:
    """Light names of the report, in order of first appearance."""
    names = []
    for _, b in blocks:
        for k in (b["summary"].get("shadow_iou") or {}):
            if k not in names:
                names.append(k)
        for f in b.get("frames", []):
            for k in f.get("shadow", {}):
                if k not in names:
                    names.append(k)
    return names


def _summary_section(blocks) -> str:
    esc = html.escape
    lights = _lights(blocks)
    spec = [("mean PSNR", "mean_psnr_db", None, ".2f", " dB"), ("worst frame PSNR", "min_psnr_db", None, ".2f", " dB")]
    spec += [(f"shadow IoU, {l} (pooled)", "shadow_iou", l, ".3f", "") for l in lights]
    spec += [(f"cast-shadow IoU, {l}", "cast_shadow_iou", l, ".3f", "") for l in lights]
    spec += [(f"shadow IoU outside the edge band, {l}", "shadow_iou_outside_edge_band", l, ".3f", "") for l in lights]
    spec += [("worst single-frame shadow IoU", "min_shadow_iou_per_frame", None, ".3f", ""),
             ("silhouette error per frame (mean)", "coverage_diff_px_mean", None, ".0f", " px"),
             ("light field ms per frame (median)", "lf_ms_per_frame", None, ".0f", " ms"),
             ("ground truth ms per frame (median)", "gt_ms_per_frame", None, ".0f", " ms"),
             ("frames", "frames", None, "d", "")]
    head = "".join(f"<th>{esc(label)}</th>" for label, _ in blocks)
    body = []
    for name, key, sub, fmt, unit in spec:
        cells = []
        for _, b in blocks:
            v = b["summary"].get(key)
            if sub is not None:
                v = (v or {}).get(sub)
            cells.append(f"<td>{_fmt(v, fmt, unit)}</td>")
        body.append(f"<tr><th scope=row>{esc(name)}</th>{''.join(cells)}</tr>")
    return (f"<section id=summary><h2>Summary</h2><table class=summary><thead><tr><th></th>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table></section>")


def _flatten(d, prefix="") -> list:
    """[(key path, value)] of a nested dict (paths joined by ' / ')."""
    out = []
    for k, v in d.items():
        path = f"{prefix} / {k}" if prefix else str(k)
        if isinstance(v, dict):
            out += _flatten(v, path)
        else:
            out.append((path, v))
    return out


def _error_split_section(blocks) -> str:
    """The summary's error_share (how the error divides, e.g. by cause), when a variant has one.

    Any nesting of dicts is shown, one row per leaf; numbers in [0, 1] are shares (shown as
    percentages, with a bar), other values as they are."""
    esc = html.escape
    shares = [(label, b["summary"].get("error_share")) for label, b in blocks]
    shares = [(label, s) for label, s in shares if s is not None]
    if not shares:
        return ""
    keys, flat = [], {}
    for label, s in shares:
        items = _flatten(s) if isinstance(s, dict) else [("", s)]
        flat[label] = dict(items)
        for k, _ in items:
            if k not in keys:
                keys.append(k)
    body = []
    for k in keys:
        cells = []
        for label, _ in shares:
            v = flat[label].get(k)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1:
                cells.append(f"<td><span class=bar style=\"width:{100 * v:.1f}%\"></span><span class=val>{100 * v:.1f}%</span></td>")
            elif isinstance(v, (int, float, str)) or v is None:
                cells.append(f"<td>{_fmt(v, '.3g')}</td>")
            else:
                cells.append(f"<td><code>{esc(json.dumps(v, default=str))}</code></td>")
        body.append(f"<tr><th scope=row>{esc(k) or 'share'}</th>{''.join(cells)}</tr>")
    head = "".join(f"<th>{esc(label)}</th>" for label, _ in shares)
    return (f"<section id=error-split><h2>Error split</h2><table class=split><thead><tr><th></th>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table></section>")


def _frame_stats(blocks, k) -> dict:
    """Per variant, the k-th frame's figures as display strings (the scrubber shows them)."""
    out = {}
    for label, b in blocks:
        rows = b.get("frames", [])
        if k >= len(rows):
            continue
        f = rows[k]
        s = {"psnr": _fmt(f.get("psnr_db"), ".2f", " dB"), "coverage": _fmt(f.get("coverage_diff_px"), "d", " px")}
        for light in _lights(blocks):
            sh = f.get("shadow", {}).get(light)
            s[f"shadow.{light}"] = "off" if sh is None else _fmt(sh.get("iou"), ".3f")
        out[label] = s
    return out


def _psnr_chart(blocks, n) -> str:
    """An inline SVG of every variant's per-frame PSNR, with the scrubber's cursor."""
    w, h, pad, legend = 640, 150, 34, 96
    series = [(label, [f.get("psnr_db") for f in b.get("frames", [])]) for label, b in blocks]
    vals = [v for _, s in series for v in s if isinstance(v, (int, float)) and math.isfinite(v)]
    if not vals:
        return ""
    lo, hi = math.floor(min(vals)), math.ceil(max(vals))
    hi = hi if hi > lo else lo + 1

    def x(k):
        return pad + (w - pad - legend) * (k / (n - 1) if n > 1 else 0.5)

    def y(v):
        return h - pad + 10 - (h - pad) * (v - lo) / (hi - lo)

    out = [f'<svg id=psnr-chart viewBox="0 0 {w} {h}" role=img aria-label="PSNR per frame">',
           f"<text x=4 y={y(hi) + 4:.1f} class=axis>{hi} dB</text><text x=4 y={y(lo) + 4:.1f} class=axis>{lo} dB</text>",
           f'<line x1={pad} x2={w - legend} y1={y(lo):.1f} y2={y(lo):.1f} class=grid />',
           f'<line x1={pad} x2={w - legend} y1={y(hi):.1f} y2={y(hi):.1f} class=grid />',
           f'<text x={pad} y={h - 2} class=axis>PSNR per frame; dashed: the frame shown</text>']
    for i, (label, s) in enumerate(series):
        pts = " ".join(f"{x(k):.1f},{y(v):.1f}" for k, v in enumerate(s) if isinstance(v, (int, float)) and math.isfinite(v))
        color = VARIANT_COLORS[i % len(VARIANT_COLORS)]
        out.append(f'<polyline points="{pts}" fill=none stroke="{color}" stroke-width=2><title>{html.escape(label)}</title></polyline>')
        out.append(f'<text x={w - legend + 8} y={16 + 14 * i} class=axis style="fill:{color}">{html.escape(label)}</text>')
    out.append(f'<line id=psnr-cursor x1={x(0):.1f} x2={x(0):.1f} y1=8 y2={h - pad + 10} class=cursor '
               f'data-x0="{pad}" data-x1="{w - legend}" data-n="{n}" />')
    out.append("</svg>")
    return "".join(out)


def _frames_section(blocks, rows) -> str:
    """The scrubber, the per-frame PSNR chart and figures, and the panels: one row per kind
    (render, difference, one shadow comparison per light), one column per variant, the
    ground truth in the first column."""
    esc = html.escape
    n = len(rows)
    lights = _lights(blocks)
    stat_head = "<th></th><th>PSNR</th><th>silhouette</th>" + "".join(f"<th>shadow IoU {esc(l)}</th>" for l in lights)
    stat_rows = []
    for label, _ in blocks:
        cells = [f'<td data-stat="{esc(label)}|psnr"></td>', f'<td data-stat="{esc(label)}|coverage"></td>']
        cells += [f'<td data-stat="{esc(label)}|shadow.{esc(l)}"></td>' for l in lights]
        stat_rows.append(f"<tr><th scope=row>{esc(label)}</th>{''.join(cells)}</tr>")

    def fig(key, caption):
        if key is None:
            return "<div></div>"
        return f'<figure><img data-panel="{esc(key)}" alt="{esc(caption)}"><figcaption>{esc(caption)}</figcaption></figure>'

    labels = [label for label, _ in blocks]
    grid = ["<div></div>", "<div class=colhead>ground truth</div>"] + [f"<div class=colhead>{esc(l)}</div>" for l in labels]
    grid += ["<div class=rowhead>render</div>", fig("truth", "ground truth")]
    grid += [fig(l, f"light field: {l}") for l in labels]
    grid += [f"<div class=rowhead>|difference| ×{DIFF_AMPLIFY:g}</div>", fig(None, "")]
    grid += [fig(f"{l}/diff", f"{l}: |difference| ×{DIFF_AMPLIFY:g}") for l in labels]
    for light in lights:
        grid += [f"<div class=rowhead>shadow of {esc(light)}</div>", fig(f"truth/shadow/{light}", f"ground truth: {light}")]
        grid += [fig(f"{l}/shadow/{light}", f"{l}: shadow of {light}") for l in labels]
    legend = "".join(f'<span class=swatch style="background:rgb{SHADOW_COLORS[k]}"></span>{esc(t)} '
                     for k, t in (("both", "in both shadows"), ("missed", "truth only (missed)"),
                                  ("false", "light field only (false shadow)"), ("lit", "lit in both")))
    return (f"<section id=frames><h2>Frames</h2>"
            f'<div class=controls><button id=play type=button aria-label="play">▶</button>'
            f'<input type=range id=scrubber min=0 max={n - 1} value=0 step=1 aria-label="frame">'
            f"<output id=frame-label for=scrubber></output></div>"
            f"<div class=framehead>{_psnr_chart(blocks, n)}"
            f"<table class=framestats><thead><tr>{stat_head}</tr></thead><tbody>{''.join(stat_rows)}</tbody></table></div>"
            f"<p class=legend>Shadow masks: {legend}</p>"
            f'<div class=panels style="grid-template-columns: auto repeat({1 + len(labels)}, minmax(0, 320px))">'
            f"{''.join(grid)}</div></section>")


def _models_section(blocks) -> str:
    esc = html.escape
    models = []
    for _, b in blocks:
        for m in b.get("per_model_psnr_db", {}):
            if m not in models:
                models.append(m)
    first = blocks[0][1].get("per_model_psnr_db", {})
    models.sort(key=lambda m: (first.get(m) is None, first.get(m, 0.0), m))  # worst first
    vals = [v for _, b in blocks for v in b.get("per_model_psnr_db", {}).values() if math.isfinite(v)]
    top = max(vals) if vals else 1.0
    head = "".join(f"<th>{esc(label)}</th>" for label, _ in blocks)
    body = []
    for m in models:
        cells = []
        for _, b in blocks:
            v = b.get("per_model_psnr_db", {}).get(m)
            bar = f'<span class=bar style="width:{100 * min(v, top) / top:.1f}%"></span>' if v is not None and top > 0 else ""
            share = b.get("per_model_error_share", {}).get(m)
            split = (" <span class=note>" + " · ".join(f"{esc(k)} {100 * x['se']:.0f}%" for k, x in share.items()) + "</span>"
                     if share else "")
            cells.append(f"<td>{bar}<span class=val>{_fmt(v, '.2f', ' dB')}</span>{split}</td>")
        body.append(f"<tr><th scope=row>{esc(m)}</th>{''.join(cells)}</tr>")
    return (f"<section id=models><h2>Per model</h2><p class=note>PSNR over the pixels whose ground-truth object is an "
            f"instance of the model, all frames, and where its squared error is (error split); worst first.</p><table class=models><thead><tr><th>model</th>{head}</tr>"
            f"</thead><tbody>{''.join(body)}</tbody></table></section>")


def _charts_section(charts: dict) -> str:
    esc = html.escape
    figs = "".join(f'<figure class=chart><img src="{data_uri(b)}" alt="{esc(name)}"><figcaption>{esc(name)}</figcaption></figure>'
                   for name, b in charts.items())
    return f"<section id=charts><h2>Benchmark charts</h2><div class=charts>{figs}</div></section>"


_HEAD = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>{css}</style>
</head>
<body>"""

_CSS = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 16px 24px; color: #222; background: #fafafa; }
h1 { font-size: 20px; margin: 0 0 4px; } h2 { font-size: 17px; margin: 22px 0 8px; } h3 { font-size: 15px; }
.note { color: #555; margin: 2px 0; max-width: 1100px; }
table { border-collapse: collapse; background: #fff; }
th, td { padding: 3px 10px; border-bottom: 1px solid #e4e4e4; text-align: right; white-space: nowrap; }
th[scope=row], thead th:first-child { text-align: left; }
td { position: relative; min-width: 70px; }
.bar { position: absolute; left: 0; top: 3px; bottom: 3px; background: #cfe0f3; z-index: 0; }
.val { position: relative; }
.controls { display: flex; align-items: center; gap: 12px; margin: 6px 0; }
#scrubber { width: 480px; }
#play { width: 36px; height: 28px; }
#frame-label { font-weight: 600; min-width: 140px; }
#psnr-chart { width: 640px; height: 150px; display: block; background: #fff; margin: 6px 0; }
#psnr-chart .axis { font-size: 11px; fill: #555; } #psnr-chart .grid { stroke: #ddd; }
#psnr-chart .cursor { stroke: #222; stroke-dasharray: 3 3; }
.framehead { display: flex; flex-wrap: wrap; align-items: center; gap: 16px; }
.panels { display: grid; gap: 6px 8px; margin: 8px 0; align-items: start; }
.colhead { font-weight: 600; } .rowhead { font-size: 12px; color: #444; align-self: center; text-align: right; }
figure { margin: 0; } figure img { display: block; width: 100%; height: auto; image-rendering: pixelated; background: #000; }
figcaption { font-size: 12px; color: #444; }
.legend { font-size: 12px; } .swatch { display: inline-block; width: 12px; height: 12px; margin: 0 4px 0 10px;
  vertical-align: -2px; border: 1px solid #999; }
.charts { display: flex; flex-wrap: wrap; gap: 12px; } .chart img { width: 480px; image-rendering: auto; background: #fff; }
"""

_JS = r"""
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("frame-data").textContent);
  var scrub = document.getElementById("scrubber");
  if (!scrub || !data.frames.length) { return; }
  var label = document.getElementById("frame-label");
  var cursor = document.getElementById("psnr-cursor");
  var imgs = document.querySelectorAll("img[data-panel]");
  var stats = document.querySelectorAll("[data-stat]");
  var play = document.getElementById("play");
  var timer = null;
  function show(k) {
    var f = data.frames[k];
    imgs.forEach(function (img) {
      var src = f.images[img.dataset.panel];
      if (src) { img.src = src; img.style.visibility = "visible"; } else { img.removeAttribute("src"); img.style.visibility = "hidden"; }
    });
    stats.forEach(function (el) {
      var parts = el.dataset.stat.split("|"), s = f.stats[parts[0]];
      el.textContent = s && s[parts[1]] !== undefined ? s[parts[1]] : "\u2013";
    });
    label.textContent = "frame " + f.frame + " (" + (k + 1) + " of " + data.frames.length + ")";
    document.body.dataset.frame = String(f.frame);
    if (cursor) {
      var x0 = +cursor.dataset.x0, x1 = +cursor.dataset.x1, n = +cursor.dataset.n;
      var x = n > 1 ? x0 + (x1 - x0) * k / (n - 1) : (x0 + x1) / 2;
      cursor.setAttribute("x1", x); cursor.setAttribute("x2", x);
    }
  }
  scrub.addEventListener("input", function () { show(+scrub.value); });
  play.addEventListener("click", function () {
    if (timer !== null) { clearInterval(timer); timer = null; play.textContent = "\u25B6"; return; }
    play.textContent = "\u275A\u275A";
    timer = setInterval(function () {
      scrub.value = (+scrub.value + 1) % data.frames.length;
      show(+scrub.value);
    }, 1000 / data.fps);
  });
  show(+scrub.value);
})();
"""
