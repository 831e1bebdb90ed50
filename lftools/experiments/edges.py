"""Silhouettes and shadow edges below one sample: the study of boundary reconstructions (issue [edges]).

The reconstruction the study recommends is the product (lftools.render.reference:
RenderOptions.coverage 'auto' with SlabFields.boundary, pinhole 'march'; docs/edges-study.md
§5); what is here renders the study's other variants with it:

- ``EdgeOptions.coverage``: which boundary data the fields carry (`study_fields`):
  ``classic`` none (the paper's coverage); ``sdf`` the baked per-ray signed distance to the
  silhouette (`lftools.fields.boundary`), quantised at `bits` / `radius_cells`;
  ``coarse-sdf`` a distance computed from the baked hit flags alone (no new data; isolates
  interpolating a distance from knowing where the edge is), every slab but the 1x1 ones.
- ``EdgeOptions.pinhole``: RenderOptions.pinhole ('classic' | 'march', with the slab fallback).
- ``EdgeOptions.grazing_cells``: a self-shadow reading of 'ratio' models left out of the
  product (`EdgeRenderer`).

`main()` (``python -m lftools.experiments.edges``) bakes the boundary data of the benchmark
into /tmp/edges/ (once), renders every variant against cached ground-truth frames and
prints the table of docs/edges-study.md.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lftools.fields.boundary import BOUNDARY_BITS, BOUNDARY_RADIUS_CELLS, band_cells, quantize_boundary
from lftools.fields.container import Fields
from lftools.render.reference import (LightFieldRenderer, RenderOptions, check_render_inputs, is_flat, is_pinhole,
                                      with_boundary)

COVERAGES = ("classic", "sdf", "coarse-sdf")


@dataclass(frozen=True)
class EdgeOptions:
    coverage: str = "classic"
    """classic | sdf | coarse-sdf (see the module docstring)."""
    bits: int = BOUNDARY_BITS
    """Bits per ray of the quantised signed distance."""
    radius_cells: float = BOUNDARY_RADIUS_CELLS
    """Clamp of the signed distance, uv cells."""
    pinhole: str = "classic"
    """RenderOptions.pinhole: 'classic' (depth-corrected, agreement coverage) or 'march'
    (`lftools.render.reference.pinhole_march` and the fallback to the other pinhole slabs)."""
    grazing_cells: float = 0.0
    """Self-shadow lookups of 'ratio' models: where the line from the light misses the model
    by less than this many uv cells (interpolated distance; classic: 2 × (coverage - 1/2)),
    P is taken as lit at grazing incidence, cos θ = `grazing_cos`, instead of unlit (the
    classic reading, cos θ = 0). P lies on the model, so a near miss is the light's
    silhouette (the terminator) placed a little off. 0: off."""
    terminator: str = "sqrt"
    """RenderOptions.terminator: the ratio where the light's line straddles the silhouette
    ('sqrt', the product's, or 'blend', the hit samples' blend as before)."""
    grazing_cos: float = 1e-3
    """cos θ of a grazing point (see grazing_cells): lit for the shadow mask, dark in colour.
    Not the samples' ratio: near a curved silhouette cos θ rises like the square root of the
    distance from it, so the samples inside read far more than P gets (a light leak)."""


def coarse_boundary(hit: np.ndarray, *, radius_cells: float = BOUNDARY_RADIUS_CELLS, cell_uv=(1.0, 1.0)) -> np.ndarray:
    """Signed distance from the baked hit flags alone: (Ns, Nt, Nu, Nv) float32 cells, the
    boundary half-way between a hit and a miss sample."""
    from scipy.ndimage import distance_transform_edt

    out = np.where(hit, radius_cells, -radius_cells).astype(np.float32)
    band = band_cells(hit)
    samp = (cell_uv[0] / max(cell_uv), cell_uv[1] / max(cell_uv))
    for s, t in zip(*np.nonzero(band.any(axis=(2, 3)))):
        h = hit[s, t]
        val = np.where(h, distance_transform_edt(h, sampling=samp), -distance_transform_edt(~h, sampling=samp))
        val = val - np.sign(val) * 0.5 * min(samp)
        out[s, t] = np.clip(val, -radius_cells, radius_cells)
    return out


def study_fields(fields: Fields, edge: EdgeOptions, boundary: dict | None = None) -> Fields:
    """`fields` with the boundary codes of variant `edge` in SlabFields.boundary (no other
    array copied): coverage 'sdf' quantises `boundary` ({model: {slab: float32 signed
    distance, cells}}; slabs without one get none), 'coarse-sdf' derives it from the hit
    flags of every slab but the 1x1 ones, 'classic' removes any."""
    def codes(mname, sname, sf):
        if edge.coverage == "sdf":
            sdf = (boundary or {}).get(mname, {}).get(sname)
        elif edge.coverage == "coarse-sdf" and not (is_pinhole(sf, 0.0, None) or is_flat(sf, 0.0, None)):
            s = sf.slab
            cell_uv = (2 * s.uv_half[0] / s.uv_res[0], 2 * s.uv_half[1] / s.uv_res[1])
            sdf = coarse_boundary(sf.hit, radius_cells=edge.radius_cells, cell_uv=cell_uv)
        else:
            sdf = None
        if sdf is None:
            return replace(sf, boundary=None, boundary_bits=0)
        return replace(sf, boundary=quantize_boundary(sdf, bits=edge.bits, radius_cells=edge.radius_cells),
                       boundary_bits=edge.bits, boundary_radius_cells=edge.radius_cells)

    models = {n: replace(mf, slabs={k: codes(n, k, sf) for k, sf in mf.slabs.items()}) for n, mf in fields.models.items()}
    return replace(fields, models=models)


def with_baked_boundary(scene, fields: Fields, meshes: dict | None = None, edge: EdgeOptions = EdgeOptions(coverage="sdf")) -> Fields:
    """`fields` with every slab's boundary codes baked from the meshes (`bake_fields_boundary`,
    clamped at edge.radius_cells) and quantised at edge.bits: the product's recommended data
    at the defaults (8 bits, R 2)."""
    return study_fields(fields, edge, bake_fields_boundary(scene, fields, radius_cells=edge.radius_cells, meshes=meshes))


def render_options(edge: EdgeOptions, interp: str) -> RenderOptions:
    """The RenderOptions that render variant `edge` from its `study_fields`."""
    return RenderOptions(interp=interp, coverage="classic" if edge.coverage == "classic" else "auto", pinhole=edge.pinhole,
                         terminator=edge.terminator)


class EdgeRenderer(LightFieldRenderer):
    """The reference renderer with the study-only grazing reading (EdgeOptions.grazing_cells).

    share: another LightFieldRenderer of the same fields (but for their boundary codes) whose
    prepared arrays are reused (~25 B/ray; one copy serves every variant).
    """

    def __init__(self, fields, object_models, ambient, options: RenderOptions | None = None, *,
                 edge: EdgeOptions = EdgeOptions(), share: LightFieldRenderer | None = None):
        if share is None:
            super().__init__(fields, object_models, ambient, options)
        else:
            self.options = options or share.options
            check_render_inputs(fields, object_models, self.options)
            self.models = {n: replace(m, luts={k: with_boundary(lut, fields.models[n].slabs[k], self.options)
                                               for k, lut in m.luts.items()}) for n, m in share.models.items()}
            self.object_models, self.ambient = share.object_models, share.ambient
        if edge.coverage not in COVERAGES:
            raise ValueError(f"unknown coverage {edge.coverage!r}; choose from {', '.join(COVERAGES)}")
        self.edge = edge

    def _ratio_cos(self, hit, chan, used, margin):
        if self.edge.grazing_cells <= 0:
            return super()._ratio_cos(hit, chan, used, margin)
        graze = ~hit & (used >= 0) & (margin > -self.edge.grazing_cells)
        return np.where(hit, chan[:, 3], np.where(graze, self.edge.grazing_cos, 0.0))


# ---------------------------------------------------------------------------------------
# Boundary data of a whole fields container (prototype storage: one HDF5 file beside it)


def bake_fields_boundary(scene, fields, *, radius_cells: float = 8.0, progress=None,
                         models=None, meshes=None) -> dict:
    """{model: {slab: sdf}} for every slab of `fields` (of `models`, default all), re-casting
    (radius_cells: the clamp of what is kept, wider than any the study quantises with, so
    that one bake serves the sweep over clamps)
    the models' meshes (`meshes`: model name → MeshData, default loaded from `scene`). A flat 1x1 slab's silhouette is the same from every
    viewpoint, so its one view's distance serves every lookup; a pinhole's (1x1, not flat)
    is its single viewpoint's only, which is what its ray-march reads (`pinhole_march`)."""
    from lftools.fields.bake import raycasting_scene
    from lftools.fields.boundary import bake_boundary
    from lftools.scene.meshes import load_mesh

    out = {}
    for mname, mf in fields.models.items():
        if models is not None and mname not in models:
            continue
        rscene = None
        for sname, sf in mf.slabs.items():
            s = sf.slab
            if rscene is None:
                rscene = raycasting_scene(meshes[mname] if meshes is not None else load_mesh(scene.models[mname]))
            t0 = time.perf_counter()
            out.setdefault(mname, {})[sname] = bake_boundary(rscene, s, sf.hit, radius_cells=radius_cells)
            if progress is not None:
                progress(f"{mname} {sname}: {s.rays} rays, {time.perf_counter() - t0:.1f} s")
    return out


def write_boundary(path, boundary: dict, attrs: dict) -> None:
    import h5py

    from lftools.atomic import atomic_path

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for k, v in attrs.items():
                f.attrs[k] = v
            for mname, slabs in boundary.items():
                for sname, sdf in slabs.items():
                    ds = f.create_dataset(f"models/{mname}/slabs/{sname}/sdf", data=sdf.astype(np.float16), track_times=False)
                    ds.attrs["axes"] = "s,t,u,v"
                    ds.attrs["units"] = "uv cells, > 0 where the ray hits"


def read_boundary(path) -> dict:
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        for mname, g in f["models"].items():
            for sname, h in g["slabs"].items():
                out.setdefault(mname, {})[sname] = h["sdf"][()].astype(np.float32)
    return out


# ---------------------------------------------------------------------------------------
# The study: every variant against the ground truth, paired timings, one table

SCENE = Path("out/scenes/benchmark/scene.toml")
FIELDS = Path("out/fields.h5")
COMPRESSED = Path("out/compressed.h5")
WORK = Path("/tmp/edges")
MARCH = dict(pinhole="march")

VARIANTS = {
    # name: (EdgeOptions, interp, needs baked boundary data)
    "classic": (EdgeOptions(), "quadrilinear", False),
    "depth-corrected": (EdgeOptions(), "depth-corrected", False),
    "pinhole march": (EdgeOptions(**MARCH), "quadrilinear", False),
    "coarse sdf + march": (EdgeOptions(coverage="coarse-sdf", **MARCH), "quadrilinear", False),
    "sdf 4 bit + march": (EdgeOptions(coverage="sdf", bits=4, radius_cells=2.0, **MARCH), "quadrilinear", True),
    "sdf 6 bit + march": (EdgeOptions(coverage="sdf", bits=6, radius_cells=2.0, **MARCH), "quadrilinear", True),
    "sdf 8 bit + march, blended ratio": (EdgeOptions(coverage="sdf", bits=8, radius_cells=2.0, terminator="blend", **MARCH),
                                         "quadrilinear", True),
    "sdf 8 bit + march": (EdgeOptions(coverage="sdf", bits=8, radius_cells=2.0, **MARCH), "quadrilinear", True),
    "sdf 8 bit + march + grazing": (EdgeOptions(coverage="sdf", bits=8, radius_cells=2.0, grazing_cells=np.inf, **MARCH),
                                    "quadrilinear", True),
}


@dataclass
class StudyConfig:
    frames: list = field(default_factory=lambda: list(range(24)))
    """Frame indices of the benchmark animation."""
    variants: list = field(default_factory=lambda: list(VARIANTS))
    """Names from VARIANTS; the first is the timing reference."""
    compressed: bool = False
    """Also render the compressed container (classic and the last variant), boundary data lossless."""
    scene: Path = SCENE
    """The benchmark's scene file (`lftools scene benchmark`)."""
    fields: Path = FIELDS
    """Its fields container (`lftools bake`)."""
    compressed_file: Path = COMPRESSED
    """Its compressed container (`lftools compress`)."""
    work: Path = WORK
    """Scratch folder: cached ground truth, boundary data, results.json."""


def truth_frames(scene, frame_ids, work: Path) -> dict:
    """Ground-truth RenderResults of `frame_ids`, rendered once and cached in `work`."""
    from lftools.render.result import RenderResult
    from lftools.render.truth import TruthRenderer
    from lftools.scene.meshes import load_mesh

    out, tr = {}, None
    for i in frame_ids:
        p = work / f"truth_{i:04d}.npz"
        if not p.exists():
            if tr is None:
                tr = TruthRenderer(scene, {n: load_mesh(m) for n, m in scene.models.items()})
            r = tr.render(scene.frames[i])
            np.savez_compressed(p, rgb=r.rgb, object_id=r.object_id, shadow=r.shadow, cast_shadow=r.extra["cast_shadow"],
                                seconds=r.seconds)
        z = np.load(p)
        out[i] = RenderResult(rgb=z["rgb"], object_id=z["object_id"], shadow=z["shadow"], seconds=float(z["seconds"]),
                              extra={"cast_shadow": z["cast_shadow"]})
    return out


def boundary_bytes(fields, variant: EdgeOptions) -> int:
    """Bytes of the new per-ray data: bits/8 per ray of every slab that carries it."""
    if variant.coverage != "sdf":
        return 0
    return int(np.ceil(sum(mf.rays for mf in fields.models.values()) * variant.bits / 8))


def boundary_stream_bytes(boundary: dict, variant: EdgeOptions, level: int = 9) -> dict:
    """Lossless size of the quantised boundary codes: zstd at `level` per slab, and their
    order-0 entropy; {"zstd": bytes, "entropy": bytes, "rays": n}."""
    import zstandard

    z = e = n = 0
    cctx = zstandard.ZstdCompressor(level=level)
    for slabs in boundary.values():
        for sdf in slabs.values():
            q = quantize_boundary(sdf, bits=variant.bits, radius_cells=variant.radius_cells)
            z += len(cctx.compress(np.ascontiguousarray(q).tobytes()))
            p = np.bincount(q.ravel(), minlength=1 << variant.bits) / q.size
            p = p[p > 0]
            e += float(-(p * np.log2(p)).sum()) * q.size / 8
            n += q.size
    return {"zstd": z, "entropy": e, "rays": n}


def evaluate(renderers: dict, scene, truths: dict, frame_ids) -> dict:
    """Render every frame with every renderer, the order rotating per frame (a change of the
    machine's load hits all alike); the figures of `lftools verify` (lftools.eval.compare and
    lftools.eval.verify.summary, error_share included)."""
    from lftools.eval.compare import compare_frame, pool_frames
    from lftools.eval.verify import frame_row, summary

    names = list(renderers)
    comps = {n: [] for n in names}
    for j, i in enumerate(frame_ids):
        fr, truth = scene.frames[i], truths[i]
        for n in names[j % len(names):] + names[:j % len(names)]:
            comps[n].append(compare_frame(truth, renderers[n].render(fr), fr))
    ref = [c.lf_ms for c in comps[names[0]]]
    out = {}
    for n in names:
        pooled = pool_frames(comps[n])
        s = summary(pooled)
        s["ms_ratio"] = float(np.median([c.lf_ms / b for c, b in zip(comps[n], ref)]))
        out[n] = {"summary": s, "frames": [frame_row(c) for c in comps[n]], "per_model_psnr_db": pooled.model_psnr_db,
                  "error_share": s["error_share"], "per_model_error_share": pooled.model_error_share}
    return out


def markdown_table(results: dict, raw_mb: dict) -> str:
    lines = ["| variant | mean dB | worst dB | IoU lamp | IoU spot | silhouette px | raw MB | ms ratio |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for n, r in results.items():
        s = r["summary"]
        lines.append(f"| {n} | {s['mean_psnr_db']:.2f} | {s['min_psnr_db']:.2f} | {s['shadow_iou'].get('lamp', 1):.3f} | "
                     f"{s['shadow_iou'].get('spot', 1):.3f} | {s['coverage_diff_px_mean']:.0f} | {raw_mb[n]:.1f} | {s['ms_ratio']:.2f} |")
    lines += ["", "| variant | silhouette: px / SE | shadow: px / SE | rest: px / SE |", "|---|---:|---:|---:|"]
    for n, r in results.items():
        e = r["error_share"]
        lines.append(f"| {n} | " + " | ".join(f"{100 * e[k]['px']:.2f}% / {100 * e[k]['se']:.1f}%"
                                              for k in ("silhouette", "shadow", "rest")) + " |")
    models = sorted(next(iter(results.values()))["per_model_psnr_db"])
    lines += ["", "| model | " + " | ".join(results) + " |", "|---|" + "---:|" * len(results)]
    for m in models:
        lines.append(f"| {m} | " + " | ".join(f"{r['per_model_psnr_db'].get(m, float('nan')):.1f}" for r in results.values()) + " |")
    return "\n".join(lines)


def variant_renderers(scene, fields, names, boundary) -> dict:
    """{name: EdgeRenderer} of VARIANTS `names` over `fields` with the boundary data
    `boundary` (`read_boundary`), all sharing the first one's prepared arrays."""
    out, base = {}, None
    for n in names:
        eo, interp, _ = VARIANTS[n]
        out[n] = base = EdgeRenderer(study_fields(fields, eo, boundary), scene.object_models, scene.ambient,
                                     render_options(eo, interp), edge=eo, share=base)
    return out


def run_study(cfg: StudyConfig, progress=print) -> dict:
    from lftools.fields.container import read_fields
    from lftools.scene.model import read_scene

    cfg.work.mkdir(parents=True, exist_ok=True)
    scene = read_scene(cfg.scene)
    fields = read_fields(cfg.fields)
    truths = truth_frames(scene, cfg.frames, cfg.work)
    bpath = cfg.work / "boundary.h5"  # the product's bake (the prototype's, 5 x 5 sub-rays, was boundary_f5.h5)
    boundary = None
    if any(VARIANTS[n][2] for n in cfg.variants):
        if not bpath.exists():
            t0 = time.perf_counter()
            b = bake_fields_boundary(scene, fields, radius_cells=8.0)
            write_boundary(bpath, b, {"radius_cells": 8.0})
            progress(f"boundary bake: {time.perf_counter() - t0:.1f} s")
        boundary = read_boundary(bpath)
    renderers = variant_renderers(scene, fields, cfg.variants, boundary)
    base_bytes = 5 * sum(mf.rays for mf in fields.models.values())
    raw_mb = {n: (base_bytes + boundary_bytes(fields, VARIANTS[n][0])) / 1e6 for n in cfg.variants}
    for r in renderers.values():  # untimed warm-up
        r.render(scene.frames[cfg.frames[0]])
    results = evaluate(renderers, scene, truths, cfg.frames)
    out = {"frames": cfg.frames, "raw_mb": raw_mb, "fields": results}
    if boundary is not None:
        last = VARIANTS[cfg.variants[-1]][0]
        out["boundary_stream"] = boundary_stream_bytes(boundary, last) if last.coverage == "sdf" else None
    if cfg.compressed and cfg.compressed_file.exists():
        from lftools.codec.container import decode_compressed

        dec = decode_compressed(cfg.compressed_file)
        cr = variant_renderers(scene, dec, [cfg.variants[0], cfg.variants[-1]], boundary)
        out["compressed"] = evaluate(cr, scene, truths, cfg.frames)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m lftools.experiments.edges", description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, nargs="+", default=StudyConfig().frames)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--compressed", action="store_true", help="also render the compressed container")
    p.add_argument("--scene", type=Path, default=SCENE)
    p.add_argument("--fields", type=Path, default=FIELDS)
    p.add_argument("--compressed-file", type=Path, default=COMPRESSED)
    p.add_argument("--work", type=Path, default=WORK, help="cache of ground truth and boundary data, results.json")
    ns = p.parse_args(argv)
    cfg = StudyConfig(frames=ns.frames, variants=ns.variants, compressed=ns.compressed, scene=ns.scene,
                      fields=ns.fields, compressed_file=ns.compressed_file, work=ns.work)
    np.random.seed(0)  # nothing here draws random numbers; seeded so that it stays so
    t0 = time.perf_counter()
    out = run_study(cfg)
    (cfg.work / "results.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    print(f"frames {cfg.frames} ({time.perf_counter() - t0:.0f} s)\n")
    print(markdown_table(out["fields"], out["raw_mb"]))
    if out.get("boundary_stream"):
        b = out["boundary_stream"]
        print(f"\nboundary codes of '{cfg.variants[-1]}': {b['rays']} rays, zstd-9 {b['zstd'] / 1e6:.2f} MB "
              f"({8 * b['zstd'] / b['rays']:.3f} bits/ray), order-0 entropy {b['entropy'] / 1e6:.2f} MB")
    if "compressed" in out:
        print("\nFrom the compressed container (boundary data lossless):\n")
        print(markdown_table(out["compressed"], {n: float("nan") for n in out["compressed"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
