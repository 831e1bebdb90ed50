"""The bench stage (pipelines/bench.py over lftools/experiments/bench.py) on a tiny scene: every section
runs, results.json holds finite numbers where numbers are promised, and the charts are
written. No timing is asserted (the machine is shared); only that times are positive.

The tiny scene: a sphere over a plane (the golden scene of formats/scene.md, shrunk),
baked at a few thousand rays; k-means seeds are fixed by the codecs, so the numbers depend
on nothing else.
"""
import json
import math

import numpy as np
import pytest

from lftools.experiments import bench as B
from lftools.fields.bake import bake_model
from lftools.fields.container import Fields, write_fields
from lftools.scene.meshes import load_mesh
from lftools.render.reference import make_renderer
from lftools.scene.model import read_scene, write_scene

DOC = {
    "format": "lftools-scene", "version": 1, "name": "tiny", "ambient": [0.2, 0.2, 0.2],
    "models": {
        "ball": {"procedural": {"kind": "sphere", "radius": 0.5, "resolution": 16}, "color": [0.9, 0.6, 0.3],
                 "texture": {"kind": "stripes", "scale": 0.25, "axis": 1, "colors": [[1, 1, 1], [0.4, 0.4, 0.8]]},
                 "bake": {"slabs": ["+x", "-x", "+y", "-y", "+z", "-z"], "uv": [8, 8], "st": [4, 4]},
                 "codec": {"block": [2, 2, 2, 2], "codewords": 32}},
        "ground": {"procedural": {"kind": "plane", "size": [4.0, 4.0]}, "color": [0.8, 0.8, 0.8],
                   "texture": {"kind": "checker", "scale": 0.5},
                   "bake": {"slabs": ["+z"], "uv": [32, 32], "st": [1, 1], "diffuse": "normal"},
                   "codec": {"block": [2, 2, 1, 1], "codewords": 16}},
    },
    "objects": {"ball": {"model": "ball", "translation": [0.0, 0.5, 0.0]},
                "floor": {"model": "ground", "rotation": [-90.0, 0.0, 0.0], "translation": [0.0, 0.0, 0.0]}},
    "lights": {"lamp": {"type": "point", "position": [1.5, 2.5, 1.0], "color": [0.8, 0.8, 0.8]}},
    "camera": {"position": [0.0, 1.5, 4.0], "target": [0.0, 0.5, 0.0], "up": [0.0, 1.0, 0.0], "fov_deg": 45.0,
               "resolution": [48, 36]},
    "frames": [{}, {"objects": {"ball": {"translation": [0.3, 0.5, 0.0]}}}],
}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    write_scene(d / "scene.toml", DOC)
    scene = read_scene(d / "scene.toml")
    meshes = {n: load_mesh(m) for n, m in scene.models.items()}
    fields = Fields({n: bake_model(m, meshes[n]) for n, m in scene.models.items()}, scene_name=scene.name,
                    attrs={"ambient": np.asarray(scene.ambient), "scene_file": str(d / "scene.toml")})
    write_fields(d / "fields.h5", fields)
    return d, scene, meshes, fields


def _numbers(o, path=""):
    if isinstance(o, dict):
        for k, v in o.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from _numbers(v, f"{path}[{i}]")
    elif isinstance(o, (int, float)) and not isinstance(o, bool):
        yield path, o


def test_bench_stage_on_a_tiny_scene(tiny):
    from pipelines import bench

    d, *_ = tiny
    out = d / "out"
    cfg = bench.Config(output=out, scene=d / "scene.toml", fields=d / "fields.h5", compressed=d / "missing.h5",
                       work=d / "work", frames=[0, 1], repeat=1, rd_sweep=["ball:80,16"], rd_codewords=[8, 16],
                       train_size=4096, zstd_levels=[1], zstd_drop_bits=[2], webp_qualities=[50], avif_qualities=[50],
                       scales=["0.5,0.5", "1,1"], interps=["nearest", "quadrilinear"], numpy_interps=["quadrilinear"],
                       complexity_levels=[0, 1], complexity_frames=[0], complexity_models=["ball"],
                       quick_train_size=4096, vq_time_sample=256, chunk_sizes=[1])
    assert bench.main(cfg) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["machine"]["cpu_count"] >= 1 and len(res["machine"]["loadavg"]) == 3 and res["machine"]["time"]
    for path, v in _numbers(res):
        assert math.isfinite(v), path
    s = res["sections"]
    assert set(s) == {"rd", "render", "complexity", "throughput", "container"}
    (pt,) = s["container"]["points"]
    assert pt["chunk_blocks"] == 1 and pt["load_s"] > 0 and pt["memory"]["rss_frames_mb"] > 0
    assert pt["animation"]["ratio"]["compressed"] > 0 and pt["resident"]["cache"]["decoded"] > 0
    assert s["container"]["fields_memory"]["growth_mb"] > 0
    ws = s["container"]["warm_start"]
    assert ws["new"]["adopted"] and not ws["old"]["adopted"] and ws["ratio"] > 0 and ws["cpu_ratio"] > 0
    for k in ("old", "new"):
        assert ws[k]["warm_start_s"] > 0 and ws[k]["build_s"] >= 0 and len(ws[k]["warm_start_s_runs"]) == 1
    assert res["headline"]["warm_start"]["new_s"] == ws["new"]["warm_start_s"]
    pts = s["rd"]["models"]["ball"]["points"]
    vq = [p for p in pts if p["codec"] == "vq"]
    assert {p["search"] for p in vq} == {"tree", "full"} and {p["block"] for p in vq} == {"80", "16"}
    for p in pts:
        assert p["bits_per_ray_coded"] > 0 and p["rendered_psnr_db"] is not None and p["rendered_psnr_db"] > 0
    for p in vq:
        assert 0 < p["bits_per_ray_coded"] and 0 < p["bits_per_ray_fixed"] and p["psnr_field"] > 0
    assert {p["codec"] for p in pts} == {"vq", "zstd", "zstd-lsb", "webp", "avif"}  # this Pillow writes AVIF
    runs = [r for v in s["render"]["variants"] for r in v["runs"]]
    assert runs and all(r["ms"] > 0 and r["psnr_db"] > 0 for r in runs)
    assert {v["source"] for v in s["render"]["variants"]} == {"fields", "compressed"}
    assert s["render"]["profile"]["full_ms"] > 0
    lv = s["complexity"]["levels"]
    assert [l["triangles"] for l in lv] == sorted(l["triangles"] for l in lv) and lv[1]["triangles"] > lv[0]["triangles"]
    assert all(l["gt_ms"] > 0 and l["lf_ms"] > 0 for l in lv)
    tp = s["throughput"]
    assert tp["bake"]["cast_rays"]["rays_per_s"] > 0 and tp["bake"]["bake_numba"]["rays_per_s"] > 0
    assert tp["coders"]["ans"]["encode_symbols_per_s"] > 0
    h = res["headline"]
    assert h["default"]["ms_per_frame"] > 0 and "meets_33ms" in h["compressed"]
    # the numba engine in its default options (coverage auto, pinhole march), beside the paper's modes
    assert h["default_options"]["coverage"] == "auto" and h["default_options"]["pinhole"] == "march"
    assert h["default_options"]["ms_per_frame"] > 0 and h["default_options"]["over_paper_modes"] > 0
    for name in ("rd_field.png", "rd_rendered.png", "rd_rendered_ball.png", "vq_time.png", "render_time.png", "complexity.png",
                 "throughput.png"):
        assert (out / name).stat().st_size > 1000, name
    assert (out / "bench.config.json").is_file()
    (out / "complexity.png").unlink()
    assert bench.main(bench.Config(output=out, charts_only=True)) == 0  # redraws from results.json alone
    assert (out / "complexity.png").stat().st_size > 1000


@pytest.mark.parametrize("doc, why", [({"format": "lftools-stability", "version": 1}, "lftools-stability"),
                                       ({"format": "lftools-bench", "version": 2}, "2"), ([1, 2], "list")])
def test_charts_only_refuses_a_results_file_it_does_not_know(tmp_path, doc, why):
    """--charts-only reads results.json's format and version first (formats/reports.md)."""
    from lftools.errors import ConfigError
    from pipelines import bench

    (tmp_path / "results.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=why):
        bench.main(bench.Config(output=tmp_path, charts_only=True))
    (tmp_path / "results.json").write_text("{not json")
    with pytest.raises(ConfigError, match="not JSON"):
        bench.main(bench.Config(output=tmp_path, charts_only=True))


def test_swapped_renderer_renders_what_a_fresh_one_does(tiny):
    """swap_model writes a model into a built numba renderer: same image as building anew."""
    _, scene, _, fields = tiny
    mf = fields.models["ball"]
    row, dec, _ = B.vq_point(mf, block="80", codewords=8, train_size=4096)
    base = make_renderer(fields, scene.object_models, scene.ambient, engine="numba")
    assert B.swap_model(base, dec)
    fresh = make_renderer(B.substitute(fields, {"ball": dec}), scene.object_models, scene.ambient, engine="numba")
    for fr in scene.frames:
        np.testing.assert_array_equal(base.render(fr).rgb, fresh.render(fr).rgb)
    assert B.swap_model(base, mf)  # and back
    again = make_renderer(fields, scene.object_models, scene.ambient, engine="numba")
    np.testing.assert_array_equal(base.render(scene.frames[0]).rgb, again.render(scene.frames[0]).rgb)


def test_subdivision_keeps_the_surface_and_quadruples_triangles(tiny):
    _, _, meshes, _ = tiny
    m = meshes["ball"]
    s = B.subdivide_midpoint(m, 2)
    assert len(s.triangles) == 16 * len(m.triangles)
    np.testing.assert_allclose(s.vertices.min(axis=0), m.vertices.min(axis=0))
    np.testing.assert_allclose(s.vertices.max(axis=0), m.vertices.max(axis=0))
    if s.normals is not None:
        np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-9)


def test_equal_psnr_comparison():
    vq = [{"bits_per_ray_coded": 0.5, "rendered_psnr_db": 30.0}, {"bits_per_ray_coded": 1.0, "rendered_psnr_db": 34.0}]
    base = [{"bits_per_ray_coded": 2.0, "rendered_psnr_db": 28.0}, {"bits_per_ray_coded": 4.0, "rendered_psnr_db": 32.0}]
    rows = B.compare_at_equal_psnr(vq, base)
    assert rows[0]["baseline_bits"] == pytest.approx(3.0) and rows[0]["beats"]
    assert rows[1]["baseline_bits"] is None and rows[1]["beats"]  # the baseline never reaches 34 dB
    assert B.compare_at_equal_psnr([{"bits_per_ray_coded": 0.1, "rendered_psnr_db": 20.0}], base)[0]["beats"] is None
    assert B.crossing([1, 10, 100], [5, 5, 5], [1, 4, 9]) == pytest.approx(math.exp(math.log(10) + math.log(10) * 1 / 5))
    assert B.crossing([1, 10], [5, 5], [1, 2]) is None
