"""Benchmark measurements as library functions (the `bench` stage, pipelines/bench.py, runs
and charts them). Nothing here prints or touches files; every function returns plain dicts
of numbers (JSON-ready) and, where a later step needs it, the decoded fields.

Conventions shared by every measurement:

- Times are wall-clock seconds from ``time.perf_counter``; a timing repeated ``repeat``
  times reports the median (`median_seconds`). The machine is shared: compare the two
  things measured in the same run (ratios), never a time from another run.
- Bits per ray = stored bits / rays of the model (every slab, hit or MISS). A ray holds
  5 bytes raw (R, G, B, ratio, depth): 40 bits; 6 bytes (48 bits) with a 2-byte normal.
- Field PSNR: `lftools.codec.container.field_psnr` (decoded 8-bit codes over the hit rays, all
  channels pooled; depth on the same 8-bit peak). Lossless codecs report ``None`` (infinite).
- Rendered PSNR: `lftools.eval.compare.compare_frame` (8-bit sRGB, peak 255) of the light
  field frame against the ground truth (`lftools.render.truth.TruthRenderer`); ``psnr_db`` is the
  mean over frames of the whole-frame PSNR, ``model_psnr_db[m]`` pools the squared error
  over the pixels whose ground-truth object is an instance of model m (a model's share of a
  frame is small, so its own pixels are what its compression changes).
"""
from __future__ import annotations

import io
import math
import os
import time
from dataclasses import replace

import numpy as np

from lftools.fields.container import Fields, ModelFields, SlabFields

RAW_BITS_PER_BYTE = 8


# ---------------------------------------------------------------------------------------
# Machine and timing


def machine_info() -> dict:
    """Core count, load average, time and versions: what a later run needs to compare."""
    import platform

    info = {"cpu_count": os.cpu_count(), "loadavg": [round(x, 2) for x in os.getloadavg()],
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "python": platform.python_version(),
            "platform": platform.platform(), "machine": platform.machine()}
    try:
        import numba

        info["numba"] = numba.__version__
        info["numba_threads"] = int(numba.get_num_threads())
    except ImportError:  # pragma: no cover - numba is a dependency
        pass
    try:
        import open3d

        info["open3d"] = open3d.__version__
    except ImportError:  # pragma: no cover
        pass
    info["numpy"] = np.__version__
    return info


def median_seconds(fn, *, repeat: int = 3, warmup: int = 0):
    """Run ``fn()`` warmup + repeat times; returns (median seconds of the timed runs, their
    seconds (list), the last result)."""
    out = None
    for _ in range(warmup):
        out = fn()
    times = []
    for _ in range(max(1, repeat)):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), times, out


# ---------------------------------------------------------------------------------------
# Rate and distortion of one model


def raw_bits_per_ray(mf: ModelFields) -> float:
    return RAW_BITS_PER_BYTE * mf.bytes_per_ray


def _rays(mf: ModelFields) -> int:
    return int(sum(sf.slab.rays for sf in mf.slabs.values()))


def vq_point(mf: ModelFields, *, block="80", codewords: int = 1024, search: str = "tree", coder: str = "ans",
             train_size: int = 65536, seed: int = 0, fitted=None, params: dict | None = None):
    """Compress one model with the tree VQ (lftools.codec.container.compress_model) and account it.

    Returns (row, decoded ModelFields, CompressedModel). row: block, dim, codewords (as
    trained), search, bits_per_ray_fixed (the paper's fixed-length accounting,
    lftools.codec.table.model_row: codebook K·dim B + ceil(log2 K) bits per coded vector + the
    1-bit skip map [+ raw side depth for preset '16']), bits_per_ray_coded (every byte the
    container stores for the model: coded codebook, tree, frequency table, skip maps,
    entropy-coded indices, side depth), field PSNRs, entropy and bits per index, train /
    encode / decode seconds. `fitted` reuses a trained quantizer (then train_s is 0).
    """
    from lftools.codec.container import Codec, compress_model, decode_model
    from lftools.codec.table import MB, model_row

    codec = Codec(block=block, codewords=int(codewords), search=search, coder=coder, seed=seed,
                  params={"train_size": int(train_size), **(params or {})})
    cm = compress_model(mf, codec, fitted=fitted)
    t = time.perf_counter()
    dec = decode_model(cm)
    decode_s = time.perf_counter() - t
    r = model_row(cm)
    rays = _rays(mf)
    st = cm.stats
    row = {"codec": "vq", "source": "sweep", "model": mf.name, "block": str(block), "block_shape": list(cm.codec.block.shape),
           "block_depth": cm.codec.block.depth, "dim": int(cm.dim), "codewords_requested": int(codewords),
           "codewords": int(cm.codewords), "search": search, "coder": coder, "train_size": int(train_size),
           "bits_per_ray_fixed": r["total_mb"] * MB * 8 / rays, "bits_per_ray_coded": r["total_coded_mb"] * MB * 8 / rays,
           "bits_per_index": r["bits_per_index"], "entropy_bits": r["entropy_bits"],
           "coded_vectors": int(st.get("coded_vectors", 0)), "vectors": int(st.get("vectors", 0)),
           "psnr_field": _finite(st.get("psnr_field")), "psnr_rgb": _finite(st.get("psnr_rgb")),
           "psnr_diffuse": _finite(st.get("psnr_diffuse")), "psnr_depth": _finite(st.get("psnr_depth")),
           "train_s": float(st.get("train_s", 0.0)), "encode_s": float(st.get("encode_s", 0.0)), "decode_s": decode_s}
    return row, dec, cm


def _finite(x):
    return None if x is None or not math.isfinite(float(x)) else float(x)


def raw_bytes(mf: ModelFields) -> bytes:
    """The model's raw 8-bit fields as they sit in the container, slab after slab: ambient
    (s,t,u,v,c), diffuse, depth (planar by channel group)."""
    return b"".join(np.ascontiguousarray(a).tobytes() for sf in mf.slabs.values()
                    for a in (sf.ambient, sf.diffuse, sf.depth))


def zstd_points(mf: ModelFields, levels=(1, 3, 9, 19), *, threads: int = -1, repeat: int = 1) -> list[dict]:
    """Lossless zstd on the raw fields (`raw_bytes`) at each level: bits per ray, compress and
    decompress seconds (median of `repeat`). threads: zstd worker threads (-1: all cores)."""
    import zstandard

    data = raw_bytes(mf)
    rays = _rays(mf)
    rows = []
    for lvl in levels:
        cctx = zstandard.ZstdCompressor(level=int(lvl), threads=int(threads))
        c_s, _, blob = median_seconds(lambda: cctx.compress(data), repeat=repeat)
        d_s, _, back = median_seconds(lambda: zstandard.ZstdDecompressor().decompress(blob), repeat=repeat)
        if back != data:  # pragma: no cover - zstd is lossless
            raise AssertionError("zstd round trip changed the data")
        rows.append({"codec": "zstd", "model": mf.name, "level": int(lvl), "threads": int(threads), "lossless": True,
                     "bits_per_ray_coded": 8 * len(blob) / rays, "bytes": len(blob), "psnr_field": None,
                     "encode_s": c_s, "decode_s": d_s})
    return rows


def _drop_low_bits(a: np.ndarray, k: int) -> np.ndarray:
    """Keep the top 8-k bits of uint8 codes, reconstructed at the middle of their bin."""
    if k <= 0:
        return a.copy()
    v = (a.astype(np.int32) >> k << k) + (1 << (k - 1))
    return np.minimum(v, 255).astype(np.uint8)


def zstd_lossy_points(mf: ModelFields, drop_bits=(1, 2, 3, 4), *, level: int = 9, threads: int = -1):
    """A lossy zstd curve: the low `k` bits of the colour and diffuse codes dropped (the depth
    codes kept exactly, so coverage and shadows are untouched), then zstd at `level`.
    Returns [(row, decoded ModelFields)]."""
    import zstandard

    from lftools.codec.container import field_psnr

    rays = _rays(mf)
    out = []
    for k in drop_bits:
        slabs = {}
        for n, sf in mf.slabs.items():
            amb, dif = _drop_low_bits(sf.ambient, k), _drop_low_bits(sf.diffuse, k)
            miss = ~sf.hit
            amb[miss] = 0  # MISS rays keep the bake's zeros (don't-care for the renderer)
            dif[miss] = 0
            slabs[n] = SlabFields(sf.slab, amb, dif, sf.depth, sf.depth_offset, sf.depth_scale, sf.depth_bits)
        dec = replace(mf, slabs=slabs)
        t = time.perf_counter()
        blob = zstandard.ZstdCompressor(level=int(level), threads=int(threads)).compress(raw_bytes(dec))
        enc_s = time.perf_counter() - t
        row = {"codec": "zstd-lsb", "model": mf.name, "drop_bits": int(k), "level": int(level), "lossless": False,
               "bits_per_ray_coded": 8 * len(blob) / rays, "bytes": len(blob), "encode_s": enc_s,
               **{key: _finite(v) for key, v in field_psnr(mf, dec).items()}}
        out.append((row, dec))
    return out


IMAGE_CODECS = {"webp": ("WEBP", "method"), "avif": ("AVIF", "speed")}
"""Image codecs of the baseline: Pillow format name and its effort option (WebP `method` 0–6,
higher = slower and smaller; AVIF `speed` 0–10, higher = faster and larger)."""


def image_codec_available(codec: str) -> bool:
    """Whether this Pillow can write `codec` ('webp', 'avif')."""
    from PIL import features

    return bool(features.check(codec))


def image_points(mf: ModelFields, qualities=(50, 75, 90, 98), *, codec: str = "webp", effort: int = 4, side_level: int = 9,
                 threads: int = -1):
    """An image codec on the ambient field: every st view (the Nu × Nv RGB image of one
    (s, t)) of every slab is one lossy image (Pillow; `codec` 'webp' or 'avif', `effort` its
    IMAGE_CODECS option) at `quality`; the diffuse and depth codes are kept lossless, zstd at
    `side_level` (depth carries coverage: a lossy depth would move silhouettes). MISS pixels
    are don't-care: they are filled with the view's mean hit colour before encoding (so the
    codec spends nothing on the jump to the bake's zero) and set back to 0 on decode; a view
    without any hit is not stored. Bits = image bytes (each image's container header
    included) + the zstd side stream. Returns [(row, decoded ModelFields)]."""
    import zstandard
    from PIL import Image

    from lftools.codec.container import field_psnr

    fmt, effort_key = IMAGE_CODECS[codec]
    rays = _rays(mf)
    side = b"".join(np.ascontiguousarray(a).tobytes() for sf in mf.slabs.values() for a in (sf.diffuse, sf.depth))
    side_bytes = len(zstandard.ZstdCompressor(level=int(side_level), threads=int(threads)).compress(side))
    out = []
    for q in qualities:
        t = time.perf_counter()
        image_bytes, images = 0, 0
        slabs = {}
        for n, sf in mf.slabs.items():
            amb = np.zeros_like(sf.ambient)
            hit = sf.hit
            ns, nt = sf.ambient.shape[:2]
            for i in range(ns):
                for j in range(nt):
                    h = hit[i, j]
                    if not h.any():
                        continue
                    img = sf.ambient[i, j].copy()
                    img[~h] = img[h].mean(axis=0).astype(np.uint8)
                    buf = io.BytesIO()
                    Image.fromarray(img).save(buf, format=fmt, quality=int(q), **{effort_key: int(effort)})
                    image_bytes += buf.tell()
                    images += 1
                    buf.seek(0)
                    back = np.asarray(Image.open(buf).convert("RGB"))
                    amb[i, j] = np.where(h[..., None], back, 0)
            slabs[n] = SlabFields(sf.slab, amb, sf.diffuse, sf.depth, sf.depth_offset, sf.depth_scale, sf.depth_bits)
        seconds = time.perf_counter() - t
        dec = replace(mf, slabs=slabs)
        row = {"codec": codec, "model": mf.name, "quality": int(q), effort_key: int(effort), "images": images,
               "image_bytes": image_bytes, "side_bytes": side_bytes, "side": f"diffuse + depth lossless, zstd level {side_level}",
               "bits_per_ray_coded": 8 * (image_bytes + side_bytes) / rays, "lossless": False, "codec_s": seconds,
               **{key: _finite(v) for key, v in field_psnr(mf, dec).items()}}
        out.append((row, dec))
    return out


def pareto(points: list[dict], x: str, y: str) -> list[dict]:
    """The points no other point beats (lower x and higher y), sorted by x."""
    pts = sorted((p for p in points if p.get(x) is not None and p.get(y) is not None), key=lambda p: (p[x], -p[y]))
    front, best = [], -math.inf
    for p in pts:
        if p[y] > best:
            front.append(p)
            best = p[y]
    return front


PSNR_TOLERANCE_DB = 0.1
"""PSNRs this close count as equal when a codec's best point is compared with another's: a
lossy decode can land a few hundredths of a dB above the raw fields by chance (noise that
happens to cancel an interpolation error), which must not read as 'the lossless codec never
gets there'."""


def bits_needed(front: list[dict], psnr: float, *, x: str, y: str, tol_db: float = PSNR_TOLERANCE_DB):
    """Bits per ray a codec needs to reach `psnr`, linearly interpolated along its Pareto
    front (time-sharing two operating points). None when `psnr` lies below the front's first
    point (the sweep does not say how few bits would do) and inf above its last point by more
    than `tol_db`."""
    if not front:
        return None
    if psnr < front[0][y]:
        return None
    if front[-1][y] < psnr <= front[-1][y] + tol_db:
        return front[-1][x]
    for a, b in zip(front, front[1:]):
        if a[y] <= psnr <= b[y]:
            f = 0.0 if b[y] == a[y] else (psnr - a[y]) / (b[y] - a[y])
            return a[x] + f * (b[x] - a[x])
    return front[-1][x] if psnr <= front[-1][y] else math.inf


def compare_at_equal_psnr(vq: list[dict], baseline: list[dict], *, x: str = "bits_per_ray_coded",
                          y: str = "rendered_psnr_db") -> list[dict]:
    """For each point of the VQ's Pareto front: the baseline's bits per ray at the same PSNR
    (`bits_needed`) and whether the VQ needs fewer. ``beats`` is None where the PSNR lies
    below the baseline's sweep (not comparable); ``baseline_bits`` is None where the
    baseline never reaches that PSNR in its sweep (then the VQ beats it)."""
    fb = pareto(baseline, x, y)
    out = []
    for p in pareto(vq, x, y):
        need = bits_needed(fb, p[y], x=x, y=y)
        reaches = need is not None and math.isfinite(need)
        out.append({"psnr_db": p[y], "vq_bits": p[x], "codewords": p.get("codewords"), "block": p.get("block"),
                    "baseline_bits": need if reaches else None,
                    "beats": None if need is None else (bool(p[x] < need) if reaches else True),
                    "note": "below the baseline's sweep" if need is None else ("" if reaches else "the baseline never reaches this PSNR"),
                    "baseline_over_vq_bits": need / p[x] if reaches and p[x] > 0 else None})
    return out


def index_stream(cm) -> np.ndarray:
    """Every slab's decoded VQ indices of a CompressedModel, concatenated (int64)."""
    from lftools.codec.container import decode_streams

    parts = [p[0] for p in decode_streams(cm).values()]
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, np.int64)


def summarize_comparison(rows: list[dict]) -> dict:
    """Where along the VQ's front it beats a baseline at equal PSNR: the VQ bits-per-ray
    range, the PSNR range and the baseline's bits there; `never` when it beats nowhere."""
    win = [r for r in rows if r["beats"]]
    lose = [r for r in rows if r["beats"] is False]
    na = [r for r in rows if r["beats"] is None]
    out = {"points": len(rows), "beats": len(win), "loses": len(lose), "not_comparable": len(na), "never": not win}
    if win:
        out.update(vq_bits_min=min(r["vq_bits"] for r in win), vq_bits_max=max(r["vq_bits"] for r in win),
                   psnr_min=min(r["psnr_db"] for r in win), psnr_max=max(r["psnr_db"] for r in win),
                   baseline_bits=[r["baseline_bits"] for r in win])
    if lose:
        out.update(loses_at_vq_bits=[r["vq_bits"] for r in lose], loses_at_psnr=[r["psnr_db"] for r in lose])
    return out


def _run(variant: dict, interp: str, engine: str = "numba"):
    """The variant's run of `interp` on `engine` in the paper's modes (`PAPER_MODES`), or None."""
    for r in variant.get("runs", []):
        if r["interp"] == interp and r["engine"] == engine and r.get("coverage", "classic") == "classic":
            return r
    return None


def headlines(sections: dict) -> dict:
    """The figures the closing note quotes, from the sections' results (see pipelines/bench.py)."""
    h = {}
    r = sections.get("render")
    if r:
        base = next((v for v in r["variants"] if v["source"] == "fields" and v["uv_scale"] == 1 and v["st_scale"] == 1), None)
        comp = next((v for v in r["variants"] if v["source"] == "compressed"), None)
        ref_ms = r.get("ref_ms")
        if base:
            q = _run(base, "quadrilinear")
            if q:
                h["default"] = {"interp": "quadrilinear", "engine": "numba", "rendered_psnr_db": q["psnr_db"],
                                "ms_per_frame": ref_ms, "ms_per_frame_note": "median of every render of the default "
                                "configuration in the render section (it is timed alongside each point)",
                                "gt_ms_per_frame": r["lf_vs_gt"]["gt"]["ms"], "lf_ms_alongside_gt": r["lf_vs_gt"]["lf"]["ms"],
                                "gt_over_lf": r["gt_over_lf"]}
            e = next((x for x in base["runs"] if x["engine"] == "numba" and x.get("coverage", "classic") != "classic"), None)
            if e:
                h["default_options"] = {"coverage": e["coverage"], "pinhole": e["pinhole"], "interp": e["interp"], "engine": "numba",
                                        "rendered_psnr_db": e["psnr_db"], "ms_per_frame": e["ms"],
                                        "over_paper_modes": e.get("ratio_to_ref")}
            h["numba_over_numpy_speed"] = {i: _run(base, i, "numpy")["ratio_to_ref"] / _run(base, i)["ratio_to_ref"]
                                           for i in INTERP_ORDER if _run(base, i, "numpy") and _run(base, i)}
        if comp:
            q = _run(comp, "quadrilinear")
            h["compressed"] = {"path": comp["path"], "how": comp["how"], "load_s": comp["load_s"],
                               "fields_load_s": comp["fields_load_s"], "bytes": comp["bytes"],
                               "rendered_psnr_db": q["psnr_db"] if q else None, "ms_per_frame": q["ms"] if q else None,
                               "over_fields": q["ratio_to_ref"] if q else None,
                               "meets_33ms": bool(q and q["ms"] <= 1000 / 30),
                               "ms_per_frame_by_interp": {x["interp"]: x["ms"] for x in comp["runs"]},
                               "interps_meeting_33ms": [x["interp"] for x in comp["runs"] if x["ms"] <= 1000 / 30]}
        if "profile" in r:
            h["profile_ms"] = {k: v for k, v in r["profile"].items() if k not in ("frame", "interp", "baseline", "ratio",
                                                                                  "cpu_ratio", "baseline_engine")}
            if r["profile"].get("baseline"):
                h["profile_ms_old_kernel"] = r["profile"]["baseline"]
                h["profile_new_over_old"] = r["profile"]["ratio"]
        sp = r.get("old_vs_new")
        if sp:
            h["speed"] = {"threads": sp["threads"], "frames": sp["frames"],
                          "note": "numba engine against its frozen pre-[speed] version, paired in one loop; ms are medians "
                                  "over frames of per-frame medians; new_over_old is the median of per-frame ratios",
                          **{res: {k: v[k] for k in ("new_ms", "old_ms", "new_over_old", "new_cpu_ms", "old_cpu_ms",
                                                     "new_over_old_cpu", "identical_pixels", "loadavg")}
                             for res, v in sp.items() if isinstance(v, dict)}}
    c = sections.get("complexity")
    if c and c["levels"]:
        big = max(c["levels"], key=lambda l: l["triangles"])
        lv0 = next((l for l in c["levels"] if l["level"] == 0), None)
        h["complexity"] = {"largest_triangles": big["triangles"], "largest_gt_over_lf": big["gt_over_lf"],
                           "largest_lf_ms": big["lf_ms"], "largest_gt_ms": big["gt_ms"],
                           "base_triangles": lv0["triangles"] if lv0 else None,
                           "base_gt_over_lf": lv0["gt_over_lf"] if lv0 else None,
                           "crossing_triangles": c.get("crossing_triangles")}
    d = sections.get("rd")
    if d:
        h["rd"] = {}
        for name, res in d["models"].items():
            h["rd"][name] = {"raw_rendered_psnr_db": res["raw_rendered_psnr_db"],
                             "vs_zstd": summarize_comparison(res["tree_vs_zstd"]),
                             **{f"vs_{c}": summarize_comparison(res[f"tree_vs_{c}"]) for c in ("webp", "avif")
                                if f"tree_vs_{c}" in res},
                             "zstd_lossless_bits": {p["level"]: p["bits_per_ray_coded"] for p in res["points"] if p["codec"] == "zstd"}}
    t = sections.get("throughput")
    if t:
        b = t["bake"]
        h["bake"] = {"cast_rays_per_s": b["cast_rays"]["rays_per_s"],
                     **{f"{k}_rays_per_s": b[k]["rays_per_s"] for k in b if k.startswith("bake_")},
                     **{f"{k}_fraction_of_cast": b[k]["fraction_of_cast"] for k in b if k.startswith("bake_")}}
        h["coders_msym_per_s"] = {n: {"encode": t["coders"][n]["encode_symbols_per_s"] / 1e6,
                                      "decode": t["coders"][n]["decode_symbols_per_s"] / 1e6}
                                  for n in ("ans", "range") if n in t["coders"]}
    w = (sections.get("container") or {}).get("warm_start")
    if w:
        h["warm_start"] = {"new_s": w["new"]["warm_start_s"], "old_s": w["old"]["warm_start_s"],
                           "new_cpu_s": w["new"]["warm_start_cpu_s"], "old_cpu_s": w["old"]["warm_start_cpu_s"],
                           "ratio": w["ratio"], "cpu_ratio": w["cpu_ratio"],
                           **{f"new_{k}_s": w["new"][f"{k}_s"] for k in ("load", "build", "first_frame", "warm_frame")},
                           **{f"old_{k}_s": w["old"][f"{k}_s"] for k in ("load", "build", "first_frame", "warm_frame")},
                           "loadavg": w["loadavg_before"]}
    return h


INTERP_ORDER = ("nearest", "bilinear-uv", "quadrilinear", "depth-corrected")
PAPER_MODES = {"coverage": "classic", "pinhole": "classic"}
"""RenderOptions of the paper's coverage and pinhole lookups: every numba-engine measurement
here renders them (make_renderer would hand other modes to the numpy reference, if the numba
engine lacks them); the [edges] modes are measured as their own runs (`render_eval` options)."""


# ---------------------------------------------------------------------------------------
# Rendering against the ground truth


def substitute(fields: Fields, models: dict) -> Fields:
    """The fields with some models' ModelFields replaced (shallow: arrays are shared)."""
    return Fields(models={**fields.models, **models}, scene_name=fields.scene_name, attrs=dict(fields.attrs))


def truth_frames(scene, meshes: dict, frame_ids, *, repeat: int = 1) -> tuple[dict, dict]:
    """Ground-truth RenderResult per frame id, and the median ms per frame id over `repeat`."""
    from lftools.render.truth import TruthRenderer

    tr = TruthRenderer(scene, meshes)
    out, ms = {}, {}
    for i in frame_ids:
        s, _, res = median_seconds(lambda: tr.render(scene.frames[i]), repeat=repeat)
        out[i] = res
        ms[i] = 1000 * s
    return out, ms


def paired_ms(renderers: dict, scene, frame_ids, *, repeat: int = 3, warmup: bool = True) -> dict:
    """Time several renderers (anything with ``render(frame)``) on the same frames,
    interleaved: per frame, `repeat` rounds, each round rendering once with every renderer
    (in an order that rotates), so that a change of the machine's load hits all of them
    alike. Returns {name: {"ms": median over frames of the per-frame medians, "ms_frames",
    "cpu_ms", "cpu_ms_frames": the same for the CPU time of the process (every thread) per
    render, "last": {frame id: last result}}}, "ratio" and "cpu_ratio": {name: median over
    frames of ms(name) / ms(first name)} (paired ratios: the figures to compare across runs)
    and "loadavg" before and after. On a loaded machine the CPU time is the steadier
    measure of work; the wall time is what a viewer waits."""
    names = list(renderers)
    ids = list(frame_ids)
    load0 = [round(x, 2) for x in os.getloadavg()]
    if warmup and ids:
        for n in names:
            renderers[n].render(scene.frames[ids[0]])  # numba loads its cached kernels on the first call
    per = {n: [] for n in names}
    per_cpu = {n: [] for n in names}
    last = {n: {} for n in names}
    for i in ids:
        fr = scene.frames[i]
        times = {n: [] for n in names}
        cpus = {n: [] for n in names}
        for k in range(max(1, repeat)):
            for n in names[k % len(names):] + names[:k % len(names)]:
                c, t = time.process_time(), time.perf_counter()
                last[n][i] = renderers[n].render(fr)
                times[n].append(time.perf_counter() - t)
                cpus[n].append(time.process_time() - c)
        for n in names:
            per[n].append(1000 * float(np.median(times[n])))
            per_cpu[n].append(1000 * float(np.median(cpus[n])))
    out = {n: {"ms": float(np.median(per[n])) if per[n] else None, "ms_frames": per[n],
               "cpu_ms": float(np.median(per_cpu[n])) if per_cpu[n] else None, "cpu_ms_frames": per_cpu[n],
               "last": last[n]} for n in names}
    ref = per[names[0]] if names else []
    out["ratio"] = {n: float(np.median([a / b for a, b in zip(per[n], ref)])) if ref else None for n in names}
    ref = per_cpu[names[0]] if names else []
    out["cpu_ratio"] = {n: float(np.median([a / b for a, b in zip(per_cpu[n], ref) if b > 0] or [math.nan])) if ref else None
                        for n in names}
    out["loadavg"] = {"before": load0, "after": [round(x, 2) for x in os.getloadavg()]}
    return out


def old_engine():
    """The numba engine as it was before issue 13 ([speed]), frozen in
    lftools/experiments/numba_engine_v0.py so that the bench can time it beside the current
    one (same constructor and `render`)."""
    from lftools.experiments.numba_engine_v0 import FastRenderer

    return FastRenderer


class _Frames:
    """A stand-in for a Scene in `paired_ms`: only its frames."""

    def __init__(self, frames):
        self.frames = list(frames)


def at_resolution(frame, resolution):
    """The frame seen by the same camera at another (width, height) in pixels."""
    return replace(frame, camera=replace(frame.camera, resolution=tuple(int(x) for x in resolution)))


def old_vs_new(new, old, scene, frame_ids, *, resolutions=((320, 240), (640, 480)), repeat: int = 3) -> dict:
    """The current numba engine (`new`) against the frozen old one (`old_engine`) on the
    same frames at each resolution, paired (`paired_ms`): medians of wall and CPU ms per
    frame, the paired ratios new / old, and whether the two rendered the same pixels (RGB,
    object ids, shadow and cast-shadow masks, bit for bit) on every frame."""
    out = {"frames": list(frame_ids), "repeat": repeat, "threads": _threads()}
    for res in resolutions:
        frames = _Frames(at_resolution(scene.frames[i], res) for i in frame_ids)
        p = paired_ms({"old": old, "new": new}, frames, range(len(frames.frames)), repeat=repeat)
        same = all(_same_pixels(p["new"]["last"][k], p["old"]["last"][k]) for k in p["new"]["last"])
        out[f"{res[0]}x{res[1]}"] = {
            "new_ms": p["new"]["ms"], "old_ms": p["old"]["ms"], "new_over_old": p["ratio"]["new"],
            "new_cpu_ms": p["new"]["cpu_ms"], "old_cpu_ms": p["old"]["cpu_ms"], "new_over_old_cpu": p["cpu_ratio"]["new"],
            "new_ms_frames": p["new"]["ms_frames"], "old_ms_frames": p["old"]["ms_frames"],
            "new_cpu_ms_frames": p["new"]["cpu_ms_frames"], "old_cpu_ms_frames": p["old"]["cpu_ms_frames"],
            "identical_pixels": bool(same), "loadavg": p["loadavg"]}
    return out


def _same_pixels(a, b) -> bool:
    return (np.array_equal(a.rgb, b.rgb) and np.array_equal(a.object_id, b.object_id) and np.array_equal(a.shadow, b.shadow)
            and np.array_equal(a.extra.get("cast_shadow"), b.extra.get("cast_shadow")))


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def render_eval(fields: Fields | None, scene, frame_ids, truths: dict, *, interp: str = "quadrilinear", engine: str = "numba",
                repeat: int = 3, models=(), options=None, renderer=None, reference=None) -> dict:
    """Render `frame_ids` from `fields` and compare with `truths` (frame id → ground truth).

    Returns init_s (renderer construction; 0 when a built `renderer` is passed instead of
    fields), ms (median over frames of the per-frame median of `repeat` renders, after one
    untimed warm-up render), ms_frames, psnr_db (mean whole-frame PSNR), model_psnr_db
    {model: PSNR pooled over that model's ground-truth pixels} for `models`, the options'
    coverage and pinhole (default: `PAPER_MODES`),
    coverage_diff_px (mean pixels whose hit/miss differs from the truth). With a
    `reference` renderer (e.g. the default configuration) it is timed alongside
    (`paired_ms`): ref_ms and ratio_to_ref = median per-frame ms / ref ms."""
    from lftools.eval.compare import compare_frame, pool_frames
    from lftools.render.reference import RenderOptions, make_renderer

    opts = options or RenderOptions(interp=interp, **PAPER_MODES)
    if options is not None and options.interp != interp:
        opts = replace(options, interp=interp)
    t = time.perf_counter()
    r = renderer if renderer is not None else make_renderer(fields, scene.object_models, scene.ambient, opts, engine=engine)
    init_s = 0.0 if renderer is not None else time.perf_counter() - t
    ids = list(frame_ids)
    timing = paired_ms({"x": r, **({"ref": reference} if reference is not None else {})}, scene, ids, repeat=repeat)
    pooled = pool_frames(compare_frame(truths[i], timing["x"]["last"][i], scene.frames[i]) for i in ids)
    out = {"interp": opts.interp, "engine": engine, "coverage": opts.coverage, "pinhole": opts.pinhole, "init_s": init_s, "ms": timing["x"]["ms"],
           "ms_frames": timing["x"]["ms_frames"], "psnr_db": pooled.mean_psnr_db, "psnr_frames": pooled.psnr_frames,
           "coverage_diff_px": pooled.hit_diff_px_mean,
           "model_psnr_db": {m: pooled.model_psnr_db.get(m) for m in models}, "frames": ids}
    if reference is not None:
        ratios = [a / b for a, b in zip(timing["x"]["ms_frames"], timing["ref"]["ms_frames"])]
        out.update(ref_ms=timing["ref"]["ms"], ref_ms_frames=timing["ref"]["ms_frames"],
                   ratio_to_ref=float(np.median(ratios)) if ratios else None)
    return out


def swap_model(renderer, mf: ModelFields) -> bool:
    """Write `mf` in place of the same-named model inside a built numba renderer
    (`lftools.render.numba_engine.FastRenderer.replace_model`), so that a sweep over one
    model's decoded fields does not rebuild the whole scene's arrays for every point (about
    1.5 s each here). Returns False (nothing changed) for another engine, an unknown model
    or other slab shapes; the caller then builds a renderer."""
    try:
        from lftools.render.numba_engine import FastRenderer
    except ImportError:  # pragma: no cover
        return False
    if not isinstance(renderer, FastRenderer):
        return False
    return renderer.replace_model(mf)


# ---------------------------------------------------------------------------------------
# Resolution variants (re-baked)


def _scaled(res, f: float) -> tuple:
    return tuple(max(1, int(round(n * f))) for n in res)


def scaled_scene(scene, *, uv_scale: float = 1.0, st_scale: float = 1.0, models=None):
    """The scene with every model's (or only `models`') uv and st resolutions scaled.

    A 1×1 st grid (the flat models: walls, floor, lower column) stays 1×1: it is a single
    perspective image by design (lftools.render.reference.is_pinhole), not a resolution to scale."""
    new = {}
    for name, m in scene.models.items():
        if models is not None and name not in models:
            new[name] = m
            continue
        b = m.bake
        st = tuple(b.st) if tuple(b.st) == (1, 1) else _scaled(b.st, st_scale)
        new[name] = replace(m, bake=replace(b, uv=_scaled(b.uv, uv_scale), st=st))
    return replace(scene, models=new)


def scene_rays(scene) -> int:
    """Rays a bake of `scene` casts (every model, every slab), without baking."""
    n = 0
    for m in scene.models.values():
        b = m.bake
        n += len(b.slabs) * int(np.prod(b.uv)) * int(np.prod(b.st))
    return n


def bake_scene(scene, meshes: dict, *, progress=None) -> tuple[Fields, dict]:
    """Bake every model of `scene` (lftools.fields.bake.bake_model). Returns (Fields, stats:
    seconds, rays, rays_per_s, bytes)."""
    from lftools.fields.bake import bake_model

    t = time.perf_counter()
    models = {n: bake_model(m, meshes[n], progress=progress) for n, m in scene.models.items()}
    seconds = time.perf_counter() - t
    fields = Fields(models=models, scene_name=scene.name, attrs={"ambient": np.asarray(scene.ambient)})
    rays = sum(mf.rays for mf in models.values())
    return fields, {"seconds": seconds, "rays": rays, "rays_per_s": rays / max(seconds, 1e-9),
                    "bytes": int(sum(mf.raw_bytes for mf in models.values()))}


# ---------------------------------------------------------------------------------------
# Scene complexity


def subdivide_midpoint(mesh, iterations: int = 1):
    """Split every triangle into four at its edge midpoints, `iterations` times.

    The surface does not move (every new vertex lies on an old flat triangle), so the light
    fields baked from the original mesh stay valid; vertex colours are averaged and vertex
    normals averaged then normalised (the interpolated shading normal changes by the
    normalisation only); per-corner uvs are interpolated. Triangles grow 4× per iteration."""
    from lftools.scene.meshes import MeshData

    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.triangles, np.int64)
    nrm = None if mesh.normals is None else np.asarray(mesh.normals, np.float64)
    col = None if mesh.colors is None else np.asarray(mesh.colors, np.float64)
    uvs = None if mesh.uvs is None else np.asarray(mesh.uvs, np.float64)
    for _ in range(int(iterations)):
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])  # (3F, 2): edges 01, 12, 20
        key = np.sort(e, axis=1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        nv = len(v)
        v = np.concatenate([v, (v[uniq[:, 0]] + v[uniq[:, 1]]) / 2])
        if nrm is not None:
            m = nrm[uniq[:, 0]] + nrm[uniq[:, 1]]
            m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
            nrm = np.concatenate([nrm, m])
        if col is not None:
            col = np.concatenate([col, (col[uniq[:, 0]] + col[uniq[:, 1]]) / 2])
        nf = len(f)
        m01, m12, m20 = (nv + inv[:nf], nv + inv[nf:2 * nf], nv + inv[2 * nf:])
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        f = np.concatenate([np.stack([a, m01, m20], 1), np.stack([m01, b, m12], 1), np.stack([m20, m12, c], 1),
                            np.stack([m01, m12, m20], 1)])
        if uvs is not None:
            ua, ub, uc = uvs[:, 0], uvs[:, 1], uvs[:, 2]
            u01, u12, u20 = (ua + ub) / 2, (ub + uc) / 2, (uc + ua) / 2
            uvs = np.concatenate([np.stack([ua, u01, u20], 1), np.stack([u01, ub, u12], 1), np.stack([u20, u12, uc], 1),
                                  np.stack([u01, u12, u20], 1)])
    return MeshData(v, f, nrm, col, uvs, mesh.texture)


def decimate(mesh, target_triangles: int):
    """open3d quadric decimation to about `target_triangles` (the surface moves: fields baked
    from the original no longer match it exactly). Vertex colours are kept, normals recomputed."""
    import open3d as o3d

    from lftools.scene.meshes import MeshData

    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.triangles))
    if mesh.colors is not None:
        m.vertex_colors = o3d.utility.Vector3dVector(np.clip(mesh.colors, 0, 1))
    d = m.simplify_quadric_decimation(int(max(target_triangles, 4)))
    d.compute_vertex_normals()
    v, f = np.asarray(d.vertices, np.float64), np.asarray(d.triangles, np.int64)
    col = np.asarray(d.vertex_colors, np.float64) if mesh.colors is not None and d.has_vertex_colors() else None
    return MeshData(v, f, np.asarray(d.vertex_normals, np.float64) if mesh.normals is not None else None, col)


def frame_triangles(scene, meshes: dict, models=None) -> int:
    """Triangles of frame 0's objects (instances counted), optionally only of `models`."""
    return int(sum(len(meshes[o.model].triangles) for o in scene.frames[0].objects if models is None or o.model in models))


def crossing(x, y1, y2):
    """Where two curves sampled at the same x cross (linear in log x), or None.

    Returns the x of the first sign change of y1 − y2 between neighbouring samples."""
    x, d = np.asarray(x, float), np.asarray(y1, float) - np.asarray(y2, float)
    for i in range(len(x) - 1):
        if d[i] == 0:
            return float(x[i])
        if d[i] * d[i + 1] < 0:
            lx = np.log(x[i]) + (np.log(x[i + 1]) - np.log(x[i])) * d[i] / (d[i] - d[i + 1])
            return float(np.exp(lx))
    return float(x[-1]) if len(x) and d[-1] == 0 else None


# ---------------------------------------------------------------------------------------
# Throughput


def bake_throughput(model, mesh, *, slab: str | None = None, repeat: int = 3, engines=("numba", "numpy")) -> dict:
    """Bake rays per second of one slab of `model` with each engine against bare
    ``RaycastingScene.cast_rays`` on the same rays (generated beforehand, in the bake's
    batches of BATCH_RAYS, not timed), all in this call: medians of `repeat`."""
    import open3d as o3d

    from lftools.fields.bake import BATCH_RAYS, bake_slab, raycasting_scene
    from lftools.fields.slabs import make_slabs, model_box

    b = model.bake
    center, half = model_box(*mesh.bounds)
    slabs = make_slabs(center, half, b.slabs, b.uv, b.st, b.st_distance)
    name = slab or next(iter(slabs))
    sl = slabs[name]
    scene = raycasting_scene(mesh)
    ns, nt, nu, nv = sl.shape
    rows = max(1, BATCH_RAYS // (nt * nu * nv))
    batches = []
    for s0 in range(0, ns, rows):
        o, d, _ = sl.grid_rays(slice(s0, min(ns, s0 + rows)))
        batches.append(o3d.core.Tensor(np.ascontiguousarray(np.concatenate([o, d], axis=-1).reshape(-1, 6), np.float32)))

    def bare():
        for rays in batches:
            scene.cast_rays(rays)["t_hit"].numpy()

    out = {"model": model.name, "slab": name, "rays": int(sl.rays), "triangles": int(len(mesh.triangles)), "repeat": repeat}
    cast_s, cast_all, _ = median_seconds(bare, repeat=repeat, warmup=1)
    out["cast_rays"] = {"seconds": cast_s, "rays_per_s": sl.rays / cast_s, "all_s": cast_all}
    for eng in engines:
        s, all_s, _ = median_seconds(lambda: bake_slab(scene, mesh, model, sl, depth_bits=b.depth_bits, diffuse=b.diffuse,
                                                         engine=eng), repeat=repeat, warmup=1)
        out[f"bake_{eng}"] = {"seconds": s, "rays_per_s": sl.rays / s, "all_s": all_s, "fraction_of_cast": cast_s / s}
    return out


def model_vectors(mf: ModelFields, block="80") -> np.ndarray:
    """The non-empty block vectors of a model (what the quantizer trains on and encodes)."""
    from lftools.codec.blocks import block_spec, slab_to_blocks
    from lftools.codec.container import Codec, clamp_block

    spec = clamp_block(Codec(block=block_spec(block)), mf).block
    blocks = [slab_to_blocks(sf, spec) for sf in mf.slabs.values()]
    return np.concatenate([b.vectors[~b.empty] for b in blocks])


def vq_train_seconds(mf: ModelFields, *, block="80", codewords: int = 1024, train_size: int = 65536, seed: int = 0,
                     repeat: int = 2, X: np.ndarray | None = None) -> list[float]:
    """Seconds of `repeat` trainings of the tree VQ on the model's vectors, exactly as
    lftools.codec.container.compress_model trains it (registry 'tree', the block's channel
    weights, `train_size`, `seed`): one list entry per run."""
    from lftools.codec.blocks import block_spec, channel_weights
    from lftools.codec.container import Codec, clamp_block
    from lftools.registry import make_quantizer

    spec = clamp_block(Codec(block=block_spec(block)), mf).block
    X = model_vectors(mf, block) if X is None else X
    w = channel_weights(spec, mf.diffuse_kind, {})
    out = []
    for _ in range(max(1, repeat)):
        t = time.perf_counter()
        make_quantizer("tree", int(codewords), weights=w, random_state=int(seed), train_size=int(train_size)).fit(X)
        out.append(time.perf_counter() - t)
    return out


def vq_encode_throughput(vq, X: np.ndarray, *, searches=("tree", "full"), sample: int = 32768, repeat: int = 3,
                         seed: int = 0) -> dict:
    """Encode seconds and vectors per second of a fitted quantizer on a seeded sample of X
    (results depend on `seed`), for each search; medians of `repeat`."""
    rng = np.random.default_rng(seed)
    Xs = X if len(X) <= sample else X[np.sort(rng.choice(len(X), size=sample, replace=False))]
    out = {"vectors": int(len(Xs))}
    ref = None
    for s in searches:
        sec, _, idx = median_seconds(lambda: vq.transform(Xs, search=s), repeat=repeat, warmup=0)
        out[s] = {"seconds": sec, "vectors_per_s": len(Xs) / sec}
        if s == "full":
            ref = idx
        else:
            out[s]["_idx"] = idx
    if ref is not None and "tree" in out:
        tree_idx = out["tree"].pop("_idx")
        out["tree"]["agrees_with_full"] = float(np.mean(tree_idx == ref))
        dt, df = vq.distortion(Xs, tree_idx).mean(), vq.distortion(Xs, ref).mean()
        out["tree"]["distortion_over_full"] = float(dt / df) if df > 0 else 1.0
    for s in searches:
        out[s].pop("_idx", None)
    return out


def coder_throughput(symbols: np.ndarray, alphabet: int, *, coders=("ans", "range"), repeat: int = 3) -> dict:
    """Encode and decode symbols per second of each entropy coder (lftools.codec.entropy.CODERS)
    on one index stream with its own static model; bits per symbol against the entropy."""
    from lftools.codec.entropy import entropy_bits, get_coder, symbol_counts

    counts = symbol_counts(symbols, alphabet)
    out = {"symbols": int(len(symbols)), "alphabet": int(alphabet), "entropy_bits": float(entropy_bits(counts))}
    for name in coders:
        c = get_coder(name)
        es, _, blob = median_seconds(lambda: c.encode(symbols, counts), repeat=repeat, warmup=1)
        ds, _, back = median_seconds(lambda: c.decode(blob, len(symbols), counts), repeat=repeat, warmup=1)
        if not np.array_equal(back, symbols):  # pragma: no cover - coders are lossless
            raise AssertionError(f"coder {name} round trip changed the symbols")
        out[name] = {"encode_s": es, "decode_s": ds, "encode_symbols_per_s": len(symbols) / es,
                     "decode_symbols_per_s": len(symbols) / ds, "bits_per_symbol": 8 * len(blob) / max(len(symbols), 1)}
    return out


# ---------------------------------------------------------------------------------------
# Where a frame's time goes


def parallel_probe(n: int = 76800, work: int = 400) -> dict:
    """How much a trivially parallel numba loop (no memory traffic) gains from all threads
    over one, right now: on a shared machine a busy core shows as a speed-up below the
    thread count, which is what any parallel timing here has to be read against."""
    import math as _m

    import numba
    from numba import njit, prange

    # The portable layer, as the bake's kernels use (the TBB on these machines is older than
    # numba wants); the render engine no longer starts numba's threads.
    numba.config.THREADING_LAYER = "workqueue"

    @njit(parallel=True, cache=False)
    def spin(a, out):  # pragma: no cover - compiled
        for i in prange(a.shape[0]):
            s = 0.0
            for j in range(work):
                s += _m.sin(a[i] + j)
            out[i] = s

    a = np.linspace(0, 1, n)
    o = np.empty_like(a)
    spin(a, o)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = median_seconds(lambda: spin(a, o), repeat=5)[0]
    finally:
        numba.set_num_threads(threads)
    alls = median_seconds(lambda: spin(a, o), repeat=5)[0]
    return {"threads": int(threads), "one_thread_ms": 1000 * one, "all_threads_ms": 1000 * alls, "speedup": one / alls,
            "loadavg": [round(x, 2) for x in os.getloadavg()]}


def profile_render(renderer, frame, *, repeat: int = 5, groups: dict | None = None, baseline=None) -> dict:
    """Split the light field renderer's time on one frame by ablation (medians of `repeat`,
    each after a warm-up; milliseconds): the full frame; primary visibility only (every light
    off); each light alone; the frame at half width and height (a quarter of the pixels: how
    much is per pixel); only the objects of each group of models in `groups` (name → model
    names); `setup_ms`, the frame at 1×1 pixel (what a frame costs besides its pixels: the
    set-up in Python, the sorts, the kernel calls); `camera_rays_ms`, `Camera.rays()` at the
    frame's resolution timed alone (the old engine's per-pixel set-up in Python; the current
    one generates its rays in the kernel); for a numba engine, the full frame on one thread
    (parallel speed-up = one thread / all threads: read it against `parallel_probe`).

    With a `baseline` renderer (`old_engine()`), every variant is timed for both in the same
    loop (`paired_ms`): the keys are the renderer's, "baseline" holds the baseline's, "ratio"
    renderer / baseline per variant in wall time and "cpu_ratio" in CPU time."""
    import numba

    dark = tuple(replace(l, on=False) for l in frame.lights)
    w, h = frame.camera.resolution
    variants = {"full": frame, "no_lights": replace(frame, lights=dark)}
    for li, l in enumerate(frame.lights):
        if l.on:
            variants[f"light_{l.name}"] = replace(frame, lights=tuple(x if k == li else replace(x, on=False)
                                                                      for k, x in enumerate(frame.lights)))
    variants["quarter_pixels"] = at_resolution(frame, (max(1, w // 2), max(1, h // 2)))
    for g, names in (groups or {}).items():
        objs = tuple(o for o in frame.objects if o.model in names)
        if objs:
            variants[f"only_{g}"] = replace(frame, objects=objs)
    variants["setup"] = at_resolution(frame, (1, 1))
    engines = {**({"b": baseline} if baseline is not None else {}), "x": renderer}
    numba_engines = all(type(r).__module__.rsplit(".", 1)[-1].startswith("numba_engine") for r in engines.values())
    runs = {}
    for name, fr in variants.items():
        runs[name] = paired_ms(engines, _Frames([fr]), [0], repeat=repeat)
    if numba_engines:
        n = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            runs["one_thread"] = paired_ms(engines, _Frames([frame]), [0], repeat=repeat)
        finally:
            numba.set_num_threads(n)

    def ms(key):
        out = {f"{name}_ms": p[key]["ms"] for name, p in runs.items()}
        out.update({f"{name}_cpu_ms": p[key]["cpu_ms"] for name, p in runs.items()})
        out["shadows_and_lights_ms"] = out["full_ms"] - out["no_lights_ms"]
        if "one_thread_ms" in out:
            out["threads"] = numba.get_num_threads()
            out["parallel_speedup"] = out["one_thread_ms"] / out["full_ms"]
        return out

    out = ms("x")
    out["camera_rays_ms"] = 1000 * median_seconds(frame.camera.rays, repeat=repeat, warmup=1)[0]
    if baseline is not None:
        out["baseline"] = ms("b")
        out["ratio"] = {name: p["ratio"]["x"] for name, p in runs.items()}
        out["cpu_ratio"] = {name: p["cpu_ratio"]["x"] for name, p in runs.items()}
    return out


def container_point(path, name: str, fields_model: ModelFields):
    """The row of one model of a compressed container written by the compress stage (its own
    training set and codec), accounted like `vq_point`. Returns (row, decoded ModelFields) or
    None when the container has no such model or stores it raw. The train and encode seconds
    are the stage's (its ``*.config.json`` beside the container, or version 1's stats; None
    without either); the decode seconds are timed here."""
    from lftools.codec.container import decode_model, read_compressed, stage_seconds
    from lftools.codec.table import MB, model_row

    cf = read_compressed(path)
    cm = cf.models.get(name)
    if cm is None or cm.raw:
        return None
    t = time.perf_counter()
    dec = decode_model(cm)
    decode_s = time.perf_counter() - t
    r = model_row(cm)
    rays = _rays(fields_model)
    st = {**cm.stats, **stage_seconds(path).get(name, {})}
    row = {"codec": "vq", "source": "compress stage", "container": str(path), "model": name,
           "block": next((k for k, v in _presets().items() if v == cm.codec.block), "x".join(map(str, cm.codec.block.shape))),
           "block_shape": list(cm.codec.block.shape), "block_depth": cm.codec.block.depth, "dim": int(cm.dim),
           "codewords_requested": int(cm.codec.codewords), "codewords": int(cm.codewords), "search": cm.codec.search,
           "coder": cm.codec.coder, "train_size": int(cm.codec.params.get("train_size", 0)), "params": dict(cm.codec.params),
           "bits_per_ray_fixed": r["total_mb"] * MB * 8 / rays, "bits_per_ray_coded": r["total_coded_mb"] * MB * 8 / rays,
           "bits_per_index": r["bits_per_index"], "entropy_bits": r["entropy_bits"],
           "coded_vectors": int(st.get("coded_vectors", 0)), "vectors": int(st.get("vectors", 0)),
           **{k: _finite(st.get(k)) for k in ("psnr_field", "psnr_rgb", "psnr_diffuse", "psnr_depth")},
           "train_s": _finite(st.get("train_s")), "encode_s": _finite(st.get("encode_s")), "decode_s": decode_s,
           "stage_decode_s": _finite(st.get("decode_s"))}
    return row, dec


def _presets():
    from lftools.codec.blocks import BLOCK_PRESETS

    return BLOCK_PRESETS


# ---------------------------------------------------------------------------------------
# Random access to the compressed container (docs/design.md §6.7)


def rechunk(cf, chunk_blocks: int):
    """The CompressedFields `cf` with every vq slab's streams re-coded in chunks of
    `chunk_blocks` st blocks (lftools.codec.container.fit_chunk): same codebooks and indices,
    index and coverage models fitted again on the new chunks (a static frequency table is
    unchanged), the hit depth codes filled in: what the compress stage writes with that chunk
    size, without training again."""
    from lftools.codec.container import code_streams, decode_model, decode_streams, fit_chunk

    out = replace(cf, models={})
    for name, cm in cf.models.items():
        if cm.raw:
            out.models[name] = cm
            continue
        dec, streams = decode_model(cm), decode_streams(cm)
        cm2 = replace(cm, codec=replace(cm.codec, chunk_blocks=chunk_blocks),
                      slabs={n: replace(cs, chunk_blocks=fit_chunk(chunk_blocks, cs.grid), chunks=None,
                                            hit_codes=dec.slabs[n].hit_codes()) for n, cs in cm.slabs.items()})
        code_streams(cm2, {n: (p[0], p[1].reshape(cm.slabs[n].grid)) for n, p in streams.items()},
                     {n: p[2] for n, p in streams.items()})
        out.models[name] = cm2
    return out


def chunk_shapes(cf, model: str, sizes) -> list[dict]:
    """Per chunk size in `sizes` (st blocks): model `model` of the CompressedFields `cf`
    re-chunked (`rechunk`), its stored bytes per stream and the seconds of decoding each of its
    chunks to codes (lftools.codec.container.decode_chunk_codes): median per chunk and per
    1000 rays (docs/design.md §6.7)."""
    from lftools.codec.container import check_slab, chunk_decoders, decode_chunk_codes, slab_skip

    one = replace(cf, models={model: cf.models[model]})
    out = []
    for cb in sizes:
        cm = rechunk(one, cb).models[model]
        size = {k: sum(len(getattr(cs, k)) for cs in cm.slabs.values()) for k in ("index", "coverage", "boundary")}
        size["table"] = sum(4 * cs.chunks.size for cs in cm.slabs.values())
        dec, times, rays = chunk_decoders(cm), [], []
        for n, cs in cm.slabs.items():
            check_slab(cm, n)
            skip = slab_skip(cm, n) if dec[1] is None else None
            for c in range(len(cs.chunks)):
                t = time.perf_counter()
                ch = decode_chunk_codes(cm, n, c, dec, skip)
                times.append(time.perf_counter() - t)
                rays.append((ch.span[1] - ch.span[0]) * (ch.span[3] - ch.span[2]) * int(np.prod(cs.fields.slab.shape[2:])))
        out.append({"model": model, "chunk_blocks": int(cb), "chunks": len(times), "bytes": size,
                    "chunk_ms_median": 1e3 * float(np.median(times)), "us_per_kray": 1e9 * float(np.sum(times) / np.sum(rays))})
    return out


def _warm_numba() -> None:
    """Load numba (LLVM) and the numba engine's and random access's kernels from their cache,
    on a tiny scene and empty arrays: what every render holds whatever it renders from."""
    from lftools.render.access import _footprint, _unpack
    from lftools.render.numba_engine import FastRenderer
    from lftools.scene import tiny

    doc = tiny.scene_doc({"ball": tiny.ball(0.5, uv=8, st=4, texture=None)}, {"ball": {"model": "ball"}},
                         {"lamp": tiny.point_light([1.0, 2.0, 2.0])}, tiny.camera([0.0, 0.0, 3.0]))
    scene, fields, _ = tiny.bake_doc(doc)
    FastRenderer(fields, scene.object_models, scene.ambient).render(scene.frames[0])
    z = np.zeros
    _unpack(z((1, 5), np.uint8), z(0, np.int64), z(0, bool), z(0, np.uint8), 0, 0, 0, 0, 1, 1, 1, 1, 5, 1, 0, 0, 0, 0, 1, 1, 1, 0, 255, 1.0,
            223, z((1, 5), np.uint8), z(1, np.uint16))
    _footprint(z((1, 25)), z((1, 6), np.int64), z((1, 6)), z(0, np.int64), z((0, 3, 3)), z((0, 3)), z((1, 3)), 0.1, 4.0,
               z(2, np.int64), z(1, bool))


def memory_probe(container, scene_path, frames, cache_mb=None) -> dict:
    """In this process, as `lftools render` does it: load `container` (a compressed one of
    version 4 chunked, lftools.codec.access), build the numba renderer and render `frames`.
    Returns the resident memory (MB = 1e6 B, /proc/self/statm) before loading (every module imported,
    numba and the kernels loaded: `_warm_numba`), after building the renderer and after the
    frames, the growth over the first, and the load and build seconds."""
    from lftools.fields.load import load_light_fields
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.scene.model import read_scene

    scene = read_scene(scene_path, check_meshes=False)
    rss_start = _rss()
    _warm_numba()
    rss0 = _rss()
    t = time.perf_counter()
    fields = load_light_fields(container, chunked=True, cache_mb=cache_mb)
    load_s = time.perf_counter() - t
    t = time.perf_counter()
    r = make_renderer(fields, scene.object_models, scene.ambient, RenderOptions(), engine="numba")
    build_s = time.perf_counter() - t
    rss1 = _rss()
    for i in frames:
        r.render(scene.frames[i])
    rss2 = _rss()
    cache = getattr(r, "cache", None)
    return {"container": str(container), "load_s": load_s, "build_s": build_s, "rss_start_mb": rss_start / 1e6,
            "rss_base_mb": rss0 / 1e6,
            "rss_built_mb": rss1 / 1e6, "rss_frames_mb": rss2 / 1e6, "growth_mb": (rss2 - rss0) / 1e6,
            "cache_resident_mb": cache.stats["resident_bytes"] / 1e6 if cache is not None else None,
            "cache_bound_mb": cache.budget / 1e6 if cache is not None else None, "frames": len(list(frames))}


def _rss() -> int:
    """This process's resident memory, bytes (Linux)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def memory_point(container, scene_path, frames, cache_mb=None) -> dict:
    """`memory_probe` in a fresh Python process (nothing else allocated before it)."""
    from pathlib import Path

    import json
    import subprocess
    import sys

    import lftools

    code = ("import json; from lftools.experiments.bench import memory_probe; "
            f"print(json.dumps(memory_probe({str(container)!r}, {str(scene_path)!r}, {list(frames)!r}, {cache_mb!r})))")
    env = {**os.environ, "PYTHONPATH": str(Path(lftools.__file__).resolve().parents[1])}  # this lftools, not another checkout's
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def access_timing(fields: Fields, chunked, scene, frame_ids, *, repeat: int = 3) -> dict:
    """Frame times of the numba engine from the fields and from a chunked compressed container
    (lftools.codec.access), paired (`paired_ms`): "animation" renders each frame once, in
    order, the chunk cache cold at the first (what `lftools render` does: the chunks that
    come into view are decoded inside the frame that reads them; the kernels loaded before),
    with `total_ratio` the animation's time from the container over its time from the fields;
    "resident" then renders them `repeat` times each (the chunks already decoded). Plus the
    cache's counts (chunks decoded, dropped, resident bytes) after each."""
    from lftools.render.numba_engine import FastRenderer

    rf = FastRenderer(fields, scene.object_models, scene.ambient)
    rc = FastRenderer(chunked, scene.object_models, scene.ambient)
    rf.render(scene.frames[list(frame_ids)[0]])  # the kernels both renderers run
    _warm_numba()  # and random access's own
    pair = {"fields": rf, "compressed": rc}
    anim = strip_last(paired_ms(pair, scene, frame_ids, repeat=1, warmup=False))
    anim["total_ratio"] = sum(anim["compressed"]["ms_frames"]) / sum(anim["fields"]["ms_frames"])
    anim["cache"] = dict(rc.cache.stats, total=len(rc.cache.chunks))
    res = strip_last(paired_ms(pair, scene, frame_ids, repeat=repeat, warmup=False))
    res["cache"] = dict(rc.cache.stats, total=len(rc.cache.chunks))
    return {"animation": anim, "resident": res}


def strip_last(t: dict) -> dict:
    """`paired_ms` output without the rendered images (JSON-ready)."""
    return {k: ({kk: vv for kk, vv in v.items() if kk != "last"} if isinstance(v, dict) and "last" in v else v)
            for k, v in t.items()}


# ---------------------------------------------------------------------------------------
# Warm start (issue #13): from opening the fields container to the first frame's pixels


def _load_as_before(path) -> Fields:
    """The fields load as `lftools render` did it before the packed read, kept here alone to
    be timed beside it: the format read after one checksum pass, then read_fields after a
    second, both with zlib's CRC-32, and every slab's arrays its own (the renderer then packs
    them into its layout)."""
    import zlib

    import lftools.containers as C
    from lftools.fields.container import read_fields

    saved = C.crc32
    C.crc32 = zlib.crc32
    try:
        C.container_format(path)
        return read_fields(path)
    finally:
        C.crc32 = saved


def warm_start_probe(fields_path, scene_path, frame: int = 0, *, old: bool = False) -> dict:
    """In this process, as `lftools render` does it with the numba engine (numba's on-disk
    cache warm): load the fields container (`load_light_fields(packed=True)`, or
    `_load_as_before` when `old`), build the renderer, render frame `frame` (which loads the
    kernels from the cache) and the next one (a warm frame). Seconds and CPU seconds
    (time.process_time, every thread) of each step, `warm_start_s` = load + build + first
    frame (and its CPU), resident memory (MB = 1e6 B) after the load and after the build,
    over the process's before the load (modules imported)."""
    from lftools.fields.load import load_light_fields
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.scene.model import read_scene

    import lftools.render.numba_engine  # noqa: F401 - imported by the render stage before it loads

    scene = read_scene(scene_path, check_meshes=False)
    frames = [scene.frames[frame], scene.frames[(frame + 1) % len(scene.frames)]]
    rss0 = _rss()
    out = {"old": bool(old)}
    steps = [("load", lambda: _load_as_before(fields_path) if old else load_light_fields(fields_path, packed=True)),
             ("build", lambda f: make_renderer(f, scene.object_models, scene.ambient, RenderOptions(), engine="numba")),
             ("first_frame", lambda r: (r.render(frames[0]), r)[1]),
             ("warm_frame", lambda r: (r.render(frames[1]), r)[1])]
    val = None
    for name, fn in steps:
        t, c = time.perf_counter(), time.process_time()
        val = fn() if val is None else fn(val)
        out[f"{name}_s"], out[f"{name}_cpu_s"] = time.perf_counter() - t, time.process_time() - c
        if name in ("load", "build"):
            out[f"rss_{name}_mb"] = (_rss() - rss0) / 1e6
    out["adopted"] = bool(getattr(val, "adopted", False))
    out["warm_start_s"] = out["load_s"] + out["build_s"] + out["first_frame_s"]
    out["warm_start_cpu_s"] = out["load_cpu_s"] + out["build_cpu_s"] + out["first_frame_cpu_s"]
    return out


def warm_start(fields_path, scene_path, frame: int = 0, *, repeat: int = 3) -> dict:
    """`warm_start_probe` in fresh processes, the load before the packed read ("old") and
    today's ("new") alternating, `repeat` of each (the first process of all only warms
    numba's cache and the page cache, untimed). Per variant the medians of every figure;
    `ratio` and `cpu_ratio`: the median of the per-pair new / old warm-start ratios; the
    load average before and after."""
    load0 = [round(x, 2) for x in os.getloadavg()]
    _probe_process(fields_path, scene_path, frame, False)
    runs = {"old": [], "new": []}
    for i in range(max(1, repeat)):
        for old in ((True, False) if i % 2 == 0 else (False, True)):
            runs["old" if old else "new"].append(_probe_process(fields_path, scene_path, frame, old))
    out = {"frame": frame, "repeat": max(1, repeat), "loadavg_before": load0}
    for k, rs in runs.items():
        out[k] = {key: float(np.median([r[key] for r in rs])) for key in rs[0] if key not in ("old", "adopted")}
        out[k]["adopted"] = all(r["adopted"] for r in rs)
        out[k]["warm_start_s_runs"] = [r["warm_start_s"] for r in rs]
    out["ratio"] = float(np.median([n["warm_start_s"] / o["warm_start_s"] for o, n in zip(runs["old"], runs["new"])]))
    out["cpu_ratio"] = float(np.median([n["warm_start_cpu_s"] / o["warm_start_cpu_s"] for o, n in zip(runs["old"], runs["new"])]))
    out["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    return out


def _probe_process(fields_path, scene_path, frame: int, old: bool) -> dict:
    """`warm_start_probe` in a fresh Python process (this lftools)."""
    from pathlib import Path

    import json
    import subprocess
    import sys

    import lftools

    code = ("import json; from lftools.experiments.bench import warm_start_probe; "
            f"print(json.dumps(warm_start_probe({str(fields_path)!r}, {str(scene_path)!r}, {int(frame)}, old={bool(old)})))")
    env = {**os.environ, "PYTHONPATH": str(Path(lftools.__file__).resolve().parents[1])}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    return json.loads(res.stdout.strip().splitlines()[-1])
