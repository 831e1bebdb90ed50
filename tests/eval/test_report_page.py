"""The verification page (lftools.eval.report_html and index.html of the `verify` stage).

The page is checked twice: as text (every figure of the report is on it, every image is the
panel it names, nothing points outside the file) and in a real browser: Debian's chromium
driven by Playwright opens the page written by `lftools verify` for a tiny scene rendered
from a fields and a compressed container, moves the frame scrubber and checks that the
frame shown changes, that every image decodes, that no console error occurs and that no
request leaves the file. The browser is part of the suite (`make setup` installs it); a
missing browser is a failure, never a skip.

Deterministic: the tiny scene has no random numbers; the compressed container's VQ is
seeded by its Codec (seed 0).
"""
from __future__ import annotations

import base64
import io
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from lftools.scene import tiny

CHROMIUM = Path(os.environ.get("LFTOOLS_CHROMIUM", "/usr/bin/chromium"))
"""The browser the test drives: Debian's chromium (installed by `make setup`), never one
that Playwright downloads."""
LIGHTS = ("lamp", "spot")


def doc():
    """A ball over a floor, three frames: the ball moves, then the spot light goes off."""
    return tiny.scene_doc({"floor": tiny.floor(uv=32), "ball": tiny.ball(0.3, uv=16, st=4)},
                          {"floor": {"model": "floor", **tiny.FLOOR_POSE}, "ball": {"model": "ball", "translation": [0, 0.3, 0]}},
                          {"lamp": tiny.point_light([0.6, 2.0, 0.8]),
                           "spot": tiny.spot_light([-1.0, 1.5, 1.0], [1.0, -1.2, -1.0], inner_deg=20, outer_deg=35)},
                          tiny.camera([0.0, 1.6, 2.4], target=(0.0, 0.2, 0.0), resolution=(48, 36)),
                          frames=[{}, {"objects": {"ball": {"translation": [0.35, 0.3, 0]}}},
                                  {"objects": {"ball": {"translation": [-0.3, 0.3, 0.2]}}, "lights": {"spot": {"on": False}}}])


@pytest.fixture(scope="module")
def baked():
    return tiny.bake_doc(doc())


@pytest.fixture(scope="module")
def rendered(baked):
    """The report of two variants (the fields and the decoded compressed container) and the
    panels of every frame, as the verify stage makes them."""
    from lftools.codec.container import Codec, compress_fields, decode_fields
    from lftools.eval.report_html import frame_panels
    from lftools.eval.verify import verify_scene

    scene, fields, meshes = baked
    decoded = decode_fields(compress_fields(fields, {n: Codec("80", 32) for n in fields.models}))
    panels = []
    report = verify_scene(scene, meshes, {"fields": fields, "compressed": decoded}, engine="numpy", scene_label="tiny.toml",
                          on_frame=lambda i, truth, renders: panels.append(frame_panels(truth, renders, scene.frames[i])))
    return report, panels


def page_of(report, panels, **kw):
    from lftools.eval.report_html import encode_image, report_page

    return report_page(report, [{k: encode_image(v) for k, v in p.items()} for p in panels], **kw)


def frame_data(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="frame-data">(.*?)</script>', page, re.S)
    return json.loads(m.group(1))


def decode_uri(uri: str) -> np.ndarray:
    from PIL import Image

    head, b64 = uri.split(",", 1)
    assert head == "data:image/png;base64"
    with Image.open(io.BytesIO(base64.b64decode(b64))) as im:
        return np.asarray(im.convert("RGB"))


# ---------------------------------------------------------------------------------------
# The page as text


def test_panels_are_the_renders_and_their_masks(baked):
    from lftools.eval.report_html import DIFF_AMPLIFY, SHADOW_COLORS, frame_panels
    from lftools.render.frames import to_srgb8
    from lftools.render.reference import LightFieldRenderer
    from lftools.render.truth import TruthRenderer

    scene, fields, meshes = baked
    fr = scene.frames[0]
    gt = TruthRenderer(scene, meshes).render(fr)
    lf = LightFieldRenderer(fields, scene.object_models, scene.ambient).render(fr)
    p = frame_panels(gt, {"fields": lf}, fr)
    assert set(p) == {"truth", "fields", "fields/diff"} | {f"{w}/shadow/{l}" for w in ("truth", "fields") for l in LIGHTS}
    np.testing.assert_array_equal(p["truth"], to_srgb8(gt.rgb))
    np.testing.assert_array_equal(p["fields"], to_srgb8(lf.rgb))
    diff = np.abs(to_srgb8(gt.rgb).astype(int) - to_srgb8(lf.rgb).astype(int)) * DIFF_AMPLIFY
    np.testing.assert_array_equal(p["fields/diff"], np.minimum(diff, 255))
    hit = (gt.object_id >= 0) | (lf.object_id >= 0)
    for li, light in enumerate(LIGHTS):
        a, b = gt.shadow[li], lf.shadow[li]
        shown = p[f"fields/shadow/{light}"]
        for key, mask in (("both", a & b), ("missed", a & ~b), ("false", ~a & b), ("lit", ~a & ~b)):
            assert np.all(shown[hit & mask] == SHADOW_COLORS[key]), (light, key)
        assert np.all(shown[~hit] == SHADOW_COLORS["none"])
        assert (a & b).sum() > 10 and (a ^ b).sum() > 0  # the comparison shows something on this scene


def test_page_holds_every_figure_and_every_panel(rendered):
    report, panels = rendered
    page = page_of(report, panels)
    for label, block in (("fields", report), ("compressed", report["compressed"])):
        s = block["summary"]
        assert f"{s['mean_psnr_db']:.2f} dB" in page and f"{s['min_psnr_db']:.2f} dB" in page
        for light in LIGHTS:
            assert f"{s['shadow_iou'][light]:.3f}" in page
        for model, psnr in block["per_model_psnr_db"].items():
            assert re.search(rf"<th scope=row>{model}</th>.*?{psnr:.2f} dB", page, re.S), (label, model)
    assert page.count("<input type=range") == 1 and 'id=scrubber min=0 max=2 ' in page
    data = frame_data(page)
    assert [f["frame"] for f in data["frames"]] == [0, 1, 2]
    for f, p, row, crow in zip(data["frames"], panels, report["frames"], report["compressed"]["frames"]):
        assert set(f["images"]) == set(p)
        for key, uri in f["images"].items():
            np.testing.assert_array_equal(decode_uri(uri), p[key])  # lossless, and the panel it names
        assert f["stats"]["fields"]["psnr"] == f"{row['psnr_db']:.2f} dB"
        assert f["stats"]["compressed"]["psnr"] == f"{crow['psnr_db']:.2f} dB"
    assert data["frames"][2]["stats"]["fields"]["shadow.spot"] == "off"
    # Every panel the page shows has an image in every frame.
    assert set(re.findall(r'data-panel="([^"]+)"', page)) == set(panels[0])
    # Self-contained: no URL with a scheme other than data:, nothing fetched from elsewhere.
    assert not re.search(r"(?:src|href)=\"(?!data:|report\.json|report\.md)", page)
    assert "http://" not in page and "https://" not in page and "//cdn" not in page
    split = page[page.index("<section id=error-split>"):]
    split = split[:split.index("</section>")]
    se = report["summary"]["error_share"]["silhouette"]["se"]
    assert re.search(rf"<th scope=row>silhouette / se</th><td>.*?{100 * se:.1f}%", split)
    for model, share in report["per_model_error_share"].items():
        assert re.search(rf"<th scope=row>{model}</th><td>.*?silhouette {100 * share['silhouette']['se']:.0f}%", page), model


def test_error_split_is_shown_when_the_summary_has_one(rendered):
    report, panels = rendered
    report = json.loads(json.dumps(report))
    report["summary"]["error_share"] = {"silhouette": 0.625, "shading": 0.25, "shadow": {"lamp": 0.1, "spot": 0.025}}
    del report["compressed"]["summary"]["error_share"]
    page = page_of(report, panels)
    section = page[page.index("<section id=error-split>"):]
    section = section[:section.index("</section>")]
    for name, pct in (("silhouette", "62.5%"), ("shading", "25.0%"), ("shadow / lamp", "10.0%"), ("shadow / spot", "2.5%")):
        assert re.search(rf"<th scope=row>{re.escape(name)}</th><td>.*?{re.escape(pct)}", section), name
    assert "<th>compressed</th>" not in section  # only the variant that has one


def test_charts_are_embedded(rendered):
    from lftools.eval.report_html import encode_image

    report, panels = rendered
    chart = np.zeros((4, 6, 3), np.uint8)
    chart[1, 2] = (255, 0, 0)
    page = page_of(report, panels, charts={"throughput.png": encode_image(chart)})
    m = re.search(r'<figure class=chart><img src="([^"]+)" alt="throughput.png">', page)
    np.testing.assert_array_equal(decode_uri(m.group(1)), chart)


def test_page_refuses_images_that_do_not_match_the_report(rendered):
    report, panels = rendered
    with pytest.raises(ValueError, match="2 frames of images for 3 frames"):
        page_of(report, panels[:2])


# ---------------------------------------------------------------------------------------
# The page in a real browser


def sync_playwright():
    """Playwright's sync API, or a failure that says what to install (never a skip)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("playwright is not installed: `make setup` installs the dev extra (pip install -e '.[dev]')")
    if not CHROMIUM.is_file():
        pytest.fail(f"no browser at {CHROMIUM}: `make setup` installs Debian's chromium (apt-get install -y chromium)")
    return sync_playwright


@pytest.fixture(scope="module")
def verify_page(baked, tmp_path_factory):
    """index.html written by `lftools verify` from a fields and a compressed container."""
    from lftools.cli import main
    from lftools.codec.container import Codec, compress_fields, write_compressed
    from lftools.fields.container import write_fields
    from lftools.scene.model import write_scene

    scene, fields, meshes = baked
    d = tmp_path_factory.mktemp("verify")
    write_scene(d / "scene.toml", doc())
    write_fields(d / "fields.h5", fields)
    write_compressed(d / "compressed.h5", compress_fields(fields, {n: Codec("80", 32) for n in fields.models}))
    assert main(["verify", str(d / "scene.toml"), "--fields", str(d / "fields.h5"), "--compressed", str(d / "compressed.h5"),
                 "-o", str(d / "out"), "--engine", "numpy", "--charts", "", "--no-sheets"]) == 0
    return d / "out"


def test_verify_writes_the_page_of_its_report(verify_page):
    page = (verify_page / "index.html").read_text()
    report = json.loads((verify_page / "report.json").read_text())
    assert f"{report['summary']['mean_psnr_db']:.2f} dB" in page
    assert f"{report['compressed']['summary']['mean_psnr_db']:.2f} dB" in page
    assert [f["frame"] for f in frame_data(page)["frames"]] == [0, 1, 2]
    assert "<div class=colhead>fields</div><div class=colhead>compressed</div>" in page  # side by side


def test_page_in_a_real_browser(verify_page, tmp_path):
    """Chromium opens the page, the scrubber moves, the frame shown changes, no console error."""
    index = verify_page / "index.html"
    problems, requests = [], []
    with sync_playwright()() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM))
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type in ("error", "warning") else None)
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(index.as_uri())
            page.wait_for_load_state("load")

            def shown():
                return page.evaluate("""() => ({
                    label: document.getElementById('frame-label').textContent,
                    frame: document.body.dataset.frame,
                    truth: document.querySelector('img[data-panel="truth"]').src,
                    psnr: document.querySelector('[data-stat="fields|psnr"]').textContent,
                    broken: [...document.querySelectorAll('img[data-panel]')]
                        .filter(i => !(i.complete && i.naturalWidth === 48 && i.naturalHeight === 36))
                        .map(i => i.dataset.panel),
                })""")

            truth_panel = page.locator('img[data-panel="truth"]')
            first, first_pixels = shown(), truth_panel.screenshot()
            assert first["label"] == "frame 0 (1 of 3)" and first["frame"] == "0" and first["broken"] == []
            page.locator("#scrubber").fill("2")  # moves the slider and fires its input event
            page.wait_for_function("document.body.dataset.frame === '2'", timeout=10_000)
            last = shown()
            assert last["label"] == "frame 2 (3 of 3)" and last["broken"] == []
            assert last["truth"] != first["truth"] and last["psnr"] != first["psnr"]
            assert truth_panel.screenshot() != first_pixels  # what the browser draws changed, not just the src
            page.locator("#scrubber").press("ArrowLeft")  # the keyboard moves it too
            page.wait_for_function("document.body.dataset.frame === '1'", timeout=10_000)
            assert shown()["broken"] == []
            page.screenshot(path=str(tmp_path / "page.png"), full_page=True)
        finally:
            browser.close()
    assert problems == []
    assert {u.split(":", 1)[0] for u in requests} <= {"file", "data"}, requests  # nothing from the network
    from PIL import Image

    with Image.open(tmp_path / "page.png") as im:
        assert im.width == 1280 and im.height > 900
