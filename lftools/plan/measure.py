"""Measuring a plan: bake models, render frames from their fields and from the meshes, compare.

The planner's closed loop (lftools/plan/loop.py) and the corpus stage (pipelines/corpus.py)
both measure here, with the lowest-level functions of the library only: the bake
(`lftools.fields.bake.bake_model`), the ground truth (`lftools.render.truth.TruthRenderer`),
the light field renderer (`lftools.render.reference.make_renderer`) and PSNR on 8-bit sRGB
(`lftools.eval.metrics.psnr_srgb8`, as `lftools verify` measures).

Error attribution: a pixel's squared error (8-bit sRGB, summed over R, G, B) belongs to
the model of the object the ground truth sees there. Where the two renderers see different
objects (a silhouette that spills or falls short), it belongs to the nearer of the two: the
front object's silhouette is what is wrong (a pawn drawn over the floor is the pawn's
error, not the floor's). Both empty: no error. The sums over a model's pixels give its
PSNR and its share of the frame's error, which is what the loop weighs.

Compute only: no file I/O.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from lftools.scene.model import BakeSettings, Model, Scene


def bake_settings(bake: dict) -> BakeSettings:
    """A plan's (or a scene's) `bake` object as BakeSettings."""
    return BakeSettings(slabs=tuple(bake["slabs"]), uv=tuple(int(x) for x in bake["uv"]), st=tuple(int(x) for x in bake["st"]),
                        diffuse=bake.get("diffuse", "ratio"), depth_bits=int(bake.get("depth_bits", 8)),
                        st_distance=float(bake.get("st_distance", 2.0)))


def with_bake(model: Model, bake: dict) -> Model:
    """The model with its bake settings replaced by `bake` (a plan's bake object)."""
    return replace(model, bake=bake_settings(bake))


def bake_models(scene: Scene, meshes: dict, bakes: dict, *, fields: dict | None = None) -> tuple[dict, dict]:
    """Bake the models named in `bakes` (name → bake object) into `fields` (name →
    ModelFields, updated in place; a new dict when None). Returns (fields, seconds per model)."""
    from lftools.fields.bake import bake_model

    fields = {} if fields is None else fields
    seconds = {}
    for name, bake in bakes.items():
        t = time.perf_counter()
        fields[name] = bake_model(with_bake(scene.models[name], bake), meshes[name])
        seconds[name] = time.perf_counter() - t
    return fields, seconds


def attributed_errors(truth, lf, frame) -> dict:
    """Per model: [squared error sum, channel samples] over the pixels attributed to it (module
    docstring), 8-bit sRGB. truth, lf: RenderResult of the same frame."""
    from lftools.render.frames import to_srgb8

    x, y = to_srgb8(truth.rgb).astype(np.float64), to_srgb8(lf.rgb).astype(np.float64)
    se = ((x - y) ** 2).sum(axis=-1)
    a, b = truth.object_id, lf.object_id
    da = truth.extra.get("depth") if truth.extra else None
    tb = lf.extra.get("t") if lf.extra else None
    owner = np.where(a >= 0, a, b)
    if da is not None and tb is not None:
        # rays are unit: the truth's distance and the light field's ray parameter compare
        front_b = (a >= 0) & (b >= 0) & (a != b) & (np.asarray(tb) < np.asarray(da))
        owner = np.where(front_b, b, owner)
    out = {}
    for i, ob in enumerate(frame.objects):
        m = owner == i
        if m.any():
            acc = out.setdefault(ob.model, [0.0, 0])
            acc[0] += float(se[m].sum())
            acc[1] += int(m.sum()) * 3
    return out


def psnr_from(se: float, n: int) -> float:
    """PSNR (dB, peak 255) of a squared error sum over n samples; capped like psnr_srgb8."""
    from lftools.eval.metrics import PSNR_CAP_DB

    if n == 0 or se <= 0:
        return PSNR_CAP_DB
    return min(10 * math.log10(255.0 ** 2 / (se / n)), PSNR_CAP_DB)


@dataclass
class Measurement:
    """Rendered from fields against the ground truth over some frames.

    frames: indices; psnr_db: (per frame) PSNR of the whole frame (psnr_srgb8); models:
    name → {'se', 'n', 'psnr_db', 'share'} (share: its part of the frames' squared error);
    pixels: total channel samples of all frames; render_ms: median light field ms a frame.
    """

    frames: list
    psnr_db: list
    models: dict
    pixels: int
    render_ms: float
    truth_ms: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def mean_psnr_db(self) -> float:
        return float(np.mean(self.psnr_db))

    @property
    def min_psnr_db(self) -> float:
        return float(np.min(self.psnr_db))

    def as_dict(self) -> dict:
        return {"frames": list(self.frames), "mean_psnr_db": round(self.mean_psnr_db, 3), "min_psnr_db": round(self.min_psnr_db, 3),
                "psnr_db": [round(x, 3) for x in self.psnr_db], "render_ms": round(self.render_ms, 2),
                "models": {m: {"psnr_db": round(v["psnr_db"], 3), "share": round(v["share"], 4)} for m, v in self.models.items()}}


class Measurer:
    """Renders frames of a scene from light fields and compares them with the ground truth,
    which is rendered once per frame and kept (it does not depend on the fields).

    meshes: model name → MeshData (model frame); options: lftools.render.reference.RenderOptions
    (default: quadrilinear with the paper's coverage and pinhole lookups, the renderer the
    planner's quality model was fitted to; the [edges] modes are not planned for yet);
    engine: 'numba' (default) or 'numpy'.
    """

    def __init__(self, scene: Scene, meshes: dict, *, options=None, engine: str = "numba"):
        from lftools.render.reference import RenderOptions
        from lftools.render.truth import TruthRenderer

        self.scene = scene
        self.options = options or RenderOptions(coverage="classic", pinhole="classic")
        self.engine = engine
        self._truth_renderer = TruthRenderer(scene, meshes)
        self._truth = {}
        self.truth_ms = {}

    def truth(self, i: int):
        if i not in self._truth:
            r = self._truth_renderer.render(self.scene.frames[i])
            self._truth[i] = r
            self.truth_ms[i] = 1000 * r.seconds
        return self._truth[i]

    def measure(self, model_fields: dict, frames) -> Measurement:
        """Render `frames` (indices) from `model_fields` (name → ModelFields, every model the
        frames show) and compare with the ground truth."""
        from lftools.eval.metrics import psnr_srgb8
        from lftools.fields.container import Fields
        from lftools.render.reference import make_renderer

        sc = self.scene
        fields = Fields(models=model_fields, scene_name=sc.name, attrs={"ambient": sc.ambient})
        renderer = make_renderer(fields, sc.object_models, sc.ambient, self.options, engine=self.engine)
        psnr, acc, ms, pixels = [], {}, [], 0
        for i in frames:
            fr = sc.frames[i]
            truth = self.truth(i)
            lf = renderer.render(fr)
            ms.append(1000 * lf.seconds)
            psnr.append(float(psnr_srgb8(truth.rgb, lf.rgb)))
            pixels += truth.rgb.shape[0] * truth.rgb.shape[1] * 3
            for m, (se, n) in attributed_errors(truth, lf, fr).items():
                a = acc.setdefault(m, [0.0, 0])
                a[0] += se
                a[1] += n
        total = sum(a[0] for a in acc.values()) or 1.0
        models = {m: {"se": se, "n": n, "psnr_db": psnr_from(se, n), "share": se / total} for m, (se, n) in acc.items()}
        return Measurement(list(frames), psnr, models, pixels, float(np.median(ms)) if ms else 0.0,
                           float(np.median([self.truth_ms[i] for i in frames])) if frames else 0.0)

