"""Some models baked otherwise, against the baseline: the stored-normal and resolution studies
of issue [edges] (docs/edges-study.md §7).

A variant is the baseline fields container with the models of another container (a bake of
the same scene with those models' settings changed: ``diffuse = "normal"``, more uv or st;
a compressed container is decoded) put in their place; every other model's prepared arrays are shared with the baseline's
renderer. Every variant renders the same frames with the numpy reference at the default
RenderOptions, the order rotating per frame (`lftools.experiments.edges.evaluate`), against
the ground truth cached in --work. ``--per-sample NAME`` adds the baseline with the
self-shadow test per sample (`SampleShadowRenderer`).

    PYTHONPATH=. .venv/bin/python -m lftools.experiments.swap \\
        --variant normals=out/limbsn.h5 --fields out/fields3.h5 --work /tmp/swap
"""
from __future__ import annotations

import argparse
import json
import time
from copy import copy
from dataclasses import replace
from pathlib import Path

import numpy as np

from lftools.experiments.bench import substitute
from lftools.experiments.edges import FIELDS, SCENE, evaluate, markdown_table, truth_frames
from lftools.fields.container import Fields
from lftools.fields.slabs import choose_slab
from lftools.render.reference import (LightFieldRenderer, RenderOptions, _axis_corners, _combine, _uv_corners,
                                      prepare_model)
from lftools.shading import lambert_array


def raw_mb(fields: Fields, object_models: dict) -> float:
    """Raw MB of the models the scene's objects use (`ModelFields.raw_bytes`: 5 or 6 B per ray
    by diffuse kind, boundary codes bits / 8)."""
    return sum(fields.models[m].raw_bytes for m in set(object_models.values())) / 1e6


def swapped_renderer(base: LightFieldRenderer, other: Fields) -> LightFieldRenderer:
    """A copy of `base` whose models named in `other` are prepared from `other` (the others'
    arrays shared, not copied)."""
    r = copy(base)
    r.models = {**base.models, **{n: prepare_model(mf, base.options) for n, mf in other.models.items()
                                  if n in base.models}}
    return r


class FacingRenderer(LightFieldRenderer):
    """The normal beside the ratio (docs/edges-study.md §7): `base`'s renderer, whose models
    named in `ratio` store normals, reading for those models cos θ and the self-shadow from
    their ratio bakes in `ratio` along the light's line (the paper's), and the stored normal
    from the view lookup for the facing test alone: cos θ = 0 where n·ω <= 0."""

    def __init__(self, base: LightFieldRenderer, ratio: Fields):
        self.__dict__.update(base.__dict__)
        self.ratio_models = {n: prepare_model(mf, base.options) for n, mf in ratio.models.items()
                             if n in base.models and base.models[n].kind == "normal" and mf.diffuse_kind == "ratio"}

    def _light_lookup(self, m, lm, pm, normals):
        rm = self.ratio_models.get(m.name)
        if rm is None:
            return super()._light_lookup(m, lm, pm, normals)
        cos, vis = super()._light_lookup(rm, lm, pm, None)
        wd = pm - lm[None]
        wd = wd / np.maximum(np.linalg.norm(wd, axis=1), 1e-12)[:, None]
        return np.where(lambert_array(normals, wd) > 0, cos, 0.0), vis


class SampleShadowRenderer(LightFieldRenderer):
    """The self-shadow test per sample (docs/edges-study.md §7, the upper column): `base`'s
    renderer, where a 'ratio' model's point that the blended depth leaves lit from a light
    (cos θ > 0 and visible) is shadowed when the samples of the lamp's line (the quadrilinear
    corners in the slab `choose_slab` picks; pinhole slabs keep the blended test) whose own
    first hit lies before P by more than the same bias weigh at least half of the samples
    that hit (percentage-closer rather than a test of the blended depth). It only darkens."""

    def __init__(self, base: LightFieldRenderer):
        self.__dict__.update(base.__dict__)

    def _light_lookup(self, m, lm, pm, normals):
        cos, vis = super()._light_lookup(m, lm, pm, normals)
        if normals is not None or self.options.interp != "quadrilinear":
            return cos, vis
        wv = pm - lm[None]
        dist = np.linalg.norm(wv, axis=1)
        wd = wv / np.maximum(dist, 1e-12)[:, None]
        idx, names = choose_slab(wd, m.slabs)
        for k, name in enumerate(names):
            lut = m.luts[name]
            sel = np.flatnonzero((idx == k) & (cos > 0) & vis)
            if sel.size == 0 or lut.pinhole:
                continue
            s = lut.slab
            u, v, ss, tt, lam = s.intersect(np.broadcast_to(lm, (sel.size, 3)), wd[sel])
            gu, gv, gs, gt = s.to_grid(u, v, ss, tt)
            i_s, w_s = _axis_corners(gs, s.st_res[0], "linear")
            i_t, w_t = _axis_corners(gt, s.st_res[1], "linear")
            st_idx, st_w = _combine(i_s, w_s, i_t, w_t, s.st_res[1])
            uv_idx, uv_w, inside = _uv_corners(lut, gu, gv, "quadrilinear")
            nuv = s.uv_res[0] * s.uv_res[1]
            flat = (st_idx[:, :, None] * nuv + uv_idx[:, None, :]).reshape(sel.size, -1)
            w = (st_w[:, :, None] * uv_w[:, None, :]).reshape(sel.size, -1)
            h = lut.hit[flat] & inside[:, None]
            first = lam[:, None] + np.where(h, lut.depth[flat], 0.0)
            c = np.clip(cos[sel], 1e-3, 1.0)
            tan = np.minimum(np.sqrt(1 - c * c) / c, self.options.shadow_slope_max)
            bias = self.options.shadow_bias_steps * lut.step + self.options.shadow_bias_cells * lut.cell * tan
            front = h & (first < (dist[sel] - bias)[:, None])
            occluded = np.where(front, w, 0.0).sum(axis=1) >= 0.5 * np.where(h, w, 0.0).sum(axis=1)
            vis[sel[occluded & h.any(axis=1)]] = False
        return cos, vis


def main(argv=None) -> int:
    from lftools.fields.load import load_light_fields
    from lftools.scene.model import read_scene

    p = argparse.ArgumentParser(prog="python -m lftools.experiments.swap", description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, nargs="+", default=list(range(24)))
    p.add_argument("--variant", action="append", default=[], metavar="NAME=FILE[:M1,M2]",
                   help="a fields or compressed container whose models (or only M1, M2, ...) replace the "
                        "baseline's (repeatable)")
    p.add_argument("--facing", action="append", default=[], metavar="NAME=FILE[:M1,M2]",
                   help="ratio bakes of models that store normals in the baseline: cos θ from their ratio, "
                        "the facing test from the normal (`FacingRenderer`; repeatable)")
    p.add_argument("--per-sample", action="append", default=[], metavar="NAME",
                   help="the baseline with the self-shadow test per sample (`SampleShadowRenderer`; repeatable)")
    p.add_argument("--scene", type=Path, default=SCENE)
    p.add_argument("--fields", type=Path, default=FIELDS, help="the baseline fields (or compressed) container")
    p.add_argument("--work", type=Path, default=Path("/tmp/swap"), help="cache of ground truth, results.json")
    ns = p.parse_args(argv)
    np.random.seed(0)  # nothing here draws random numbers; seeded so that it stays so
    t0 = time.perf_counter()
    ns.work.mkdir(parents=True, exist_ok=True)
    scene = read_scene(ns.scene)
    base = load_light_fields(ns.fields)
    truths = truth_frames(scene, ns.frames, ns.work)
    renderers = {"baseline": LightFieldRenderer(base, scene.object_models, scene.ambient, RenderOptions())}
    mb = {"baseline": raw_mb(base, scene.object_models)}
    for kind, spec in [("variant", v) for v in ns.variant] + [("facing", v) for v in ns.facing]:
        name, path = spec.split("=", 1)
        path, _, only = path.partition(":")
        other = load_light_fields(Path(path))
        if only:
            other = replace(other, models={m: other.models[m] for m in only.split(",")})
        if kind == "variant":
            renderers[name] = swapped_renderer(renderers["baseline"], other)
            mb[name] = raw_mb(substitute(base, other.models), scene.object_models)
        else:
            renderers[name] = FacingRenderer(renderers["baseline"], other)
            mb[name] = mb["baseline"] + sum(other.models[m].rays for m in renderers[name].ratio_models) / 1e6  # +1 B a ray
    for name in ns.per_sample:
        renderers[name] = SampleShadowRenderer(renderers["baseline"])
        mb[name] = mb["baseline"]
    for r in renderers.values():  # untimed warm-up
        r.render(scene.frames[ns.frames[0]])
    results = evaluate(renderers, scene, truths, ns.frames)
    (ns.work / "results.json").write_text(json.dumps({"frames": ns.frames, "raw_mb": mb, "fields": results},
                                                     indent=1, default=float) + "\n")
    print(f"frames {ns.frames} ({time.perf_counter() - t0:.0f} s)\n")
    print(markdown_table(results, mb))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
