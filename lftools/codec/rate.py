"""Rate control by rendered quality (issue 12 [codec], item 2): for every model, the block
shape and codebook size K, or raw storage, of the lowest coded size whose rendered loss
stays under a bound.

**Loss of a model** (`loss_db`): the frames where the model covers the most pixels in the
ground truth (`RateOptions.frames`, lftools.scene.selection.largest_frames) are rendered by
the numba engine from the fields, once as they are and once with only this model's fields
replaced by the decoded ones; over the truth's pixels of the model's instances, pooled over
those frames, ``loss = 10 log10(SE_compressed / SE_fields)`` dB (8-bit sRGB squared errors
against the ground truth, lftools.eval.compare.model_errors): the PSNR of the model's own
pixels with its fields minus the same with its compressed fields. It can be slightly
negative (an error that happens to cancel an interpolation error). A model no frame shows
has no pixels: loss 0 whatever the codec.

**Search** (`search_model`, a generator that yields the (block, K) to try and is sent each
trial's coded bytes and loss): raw storage (loss 0, its bytes known without a trial) is the
first bound. The block shapes (`candidate_shapes`: the scene's, the other of (2, 2, 2, 2) and
(2, 2, 1, 1), each with depth in the vector, in the near-lossless stream at each of
`RateOptions.near_deltas` (largest first) and in the lossless side stream, clamped to the
model's grids) are first each tried at the scene's K0, so that a passing codec bounds the
rest early; a shape whose lower bound (the depth stream of a depth-beside shape, which that
codec stores whatever K) is not below the best size found is skipped. Then per shape, smallest
first: if K0 passes, a binary search over K = K0·2^j downwards (to `k_min`) finds the
smallest passing whole step; if it fails, K doubles until it passes, the coded size is no
longer below the best found (a larger K only adds codebook), or `k_max` (or a quarter of
the model's coded vectors) is reached; then `bisect_steps` bisections on log K between the
last failing and the first passing K. The trials train on a sample of at most
`RateOptions.train_size` vectors; the choice is trained once more on the codec's own sample
and kept if it passes too. Each trial trains, encodes and decodes the model
(lftools.codec.container.compress_model) in one of at most two worker processes, and is
rendered in this one. The choice is the passing trial of the fewest coded bytes (ties: the
first tried), raw when none passes; at most `max_trials` trials a model before the last one.

Everything recorded is deterministic (bytes, dB rounded to 1e-4, frame indices; no seconds):
each model's decision goes into its ``stats["rate_control"]``, the scene's into the root
attribute ``rate_control`` of the compressed container (formats/compressed.md).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace

import numpy as np

from lftools.codec.blocks import BlockSpec, empty_blocks
from lftools.codec.container import (Codec, CompressedFields, CompressedModel, clamp_block, compress_model, coverage_for,
                                     decode_model)
from lftools.codec.entropy import zstd_compress

DB_DIGITS = 4
"""Losses are recorded rounded to 1e-4 dB."""
VECTORS_PER_CODEWORD = 4
"""K is at most a model's coded vectors / this: a codebook nearly as large as its data costs
about what raw storage does."""
TRAIN_PER_CODEWORD = 8
"""A trial trains on at least this many vectors a codeword (within the codec's own sample):
on the benchmark head, K = 32768 trained on 32768 vectors rendered 0.3 dB worse than
K = 16384 on the same sample."""


@dataclass(frozen=True)
class RateOptions:
    """How the rate control searches (module docstring)."""

    max_loss_db: float = 0.5
    """Largest rendered loss of a model over its own pixels, dB."""
    frames: int = 3
    """Sample frames a model: those where it covers the most pixels."""
    k_min: int = 64
    """Smallest codebook size tried."""
    k_max: int = 65536
    """Largest codebook size tried."""
    bisect_steps: int = 1
    """Bisections on log K between the last failing and the first passing K."""
    max_trials: int = 12
    """Trials (trainings) a model at most, not counting the final one."""
    train_size: int = 131072
    """Training sample of the search's trials (at most the codec's own); the choice is then
    trained once more on the codec's own sample and kept if it still passes."""
    near_deltas: tuple = (4, 2, 1)
    """The deltas of the near-lossless depth stream (block depth 'near') among the candidates."""


@dataclass(frozen=True)
class Trial:
    """One codec tried on one model: its coded size and its rendered loss."""

    block: BlockSpec | None
    """The (clamped) block; None for raw storage."""
    codewords: int
    """Requested K; 0 = raw."""
    coded_bytes: int
    """Every byte the container stores for the model (lftools.codec.container.CompressedModel.stored_bytes)."""
    loss_db: float
    """Rendered loss over the model's pixels on its sample frames, dB."""
    train_size: int | None = None
    """Training sample cap of the quantizer (None: raw, or a quantizer without one)."""

    def to_dict(self) -> dict:
        return {"block": None if self.block is None else self.block.to_dict(), "codewords": int(self.codewords),
                "train_size": self.train_size, "coded_bytes": int(self.coded_bytes),
                "loss_db": round(float(self.loss_db), DB_DIGITS)}


def coded_bytes(cm: CompressedModel) -> int:
    """Bytes the container stores for a model (every part)."""
    return int(sum(cm.stored_bytes().values()))


def candidate_shapes(given: BlockSpec, mf, near_deltas=()) -> list[BlockSpec]:
    """Block shapes to try on model `mf`: the given one first, then (2, 2, 2, 2) and (2, 2, 1, 1),
    each with depth in the vector, in the near-lossless stream at each of `near_deltas` (in
    that order) and in the lossless side stream; clamped to the model's grids (a 1×1 st grid
    makes the two the same), without repeats."""
    out = []
    depths = [("vector", 0)] + [("near", int(d)) for d in near_deltas] + [("side", 0)]
    for spec in [given] + [BlockSpec(s, d, delta) for s in ((2, 2, 2, 2), (2, 2, 1, 1)) for d, delta in depths]:
        c = clamp_block(Codec(block=spec, coverage=coverage_for(spec, "vq")), mf).block
        if c not in out:
            out.append(c)
    return out


class ShapeFacts:
    """What a block shape costs a model whatever K, computed when first asked (the side
    stream takes seconds on a large model): ``coded_vectors(spec)`` (its non-empty blocks,
    the most codewords worth training) and ``bound_bytes(spec)`` (the depth streams of a
    depth-beside shape, exactly as the container stores them: zstd for 'side', the
    near-lossless stream at the shape's delta for 'near'; 0 for depth in the vector)."""

    def __init__(self, mf):
        self.mf, self._coded, self._side, self._near = mf, {}, None, {}

    def coded_vectors(self, spec: BlockSpec) -> int:
        if spec not in self._coded:
            self._coded[spec] = int(sum((~empty_blocks(sf.depth, sf.depth_miss, spec)).sum() for sf in self.mf.slabs.values()))
        return self._coded[spec]

    def bound_bytes(self, spec: BlockSpec) -> int:
        if spec.depth == "near":
            if spec.delta not in self._near:
                from lftools.codec.depthcode import encode_near

                self._near[spec.delta] = sum(len(encode_near(sf.depth, sf.hit, spec.delta, sf.depth_miss)[0])
                                             for sf in self.mf.slabs.values())
            return self._near[spec.delta]
        if spec.depth != "side":
            return 0
        if self._side is None:
            self._side = sum(len(zstd_compress(np.ascontiguousarray(sf.depth).tobytes())) for sf in self.mf.slabs.values())
        return self._side


def search_model(shapes: list, facts, start_k: int, raw: Trial, opts: RateOptions, train_size=None):
    """Generator of the search of one model (module docstring): yields (BlockSpec, K, training
    sample cap) and is sent the Trial of each; returns (the chosen Trial, every Trial in the
    order tried). shapes: candidate_shapes; facts: the model's ShapeFacts; train_size: the
    trials' training sample cap (None: the codec's)."""
    best, trials, seen = raw, [raw], {}

    def passes(t):
        return t.loss_db <= opts.max_loss_db

    def k_range(spec):
        k_hi = max(2, min(opts.k_max, facts.coded_vectors(spec) // VECTORS_PER_CODEWORD))
        return int(min(max(start_k, opts.k_min), k_hi)), k_hi

    def k_at(spec, e):
        k0, k_hi = k_range(spec)
        return int(min(max(round(k0 * 2.0 ** e), 2), k_hi))

    def trial(spec, e):
        """The Trial of `spec` at K = K0·2^e (asked once), or None past the trial budget."""
        k = k_at(spec, e)
        if (spec, k) not in seen:
            if len(trials) - 1 >= opts.max_trials:
                return None
            t = yield spec, k, train_size and max(train_size, TRAIN_PER_CODEWORD * k)
            seen[spec, k] = t
            trials.append(t)
        return seen[spec, k]

    def useful(spec):
        return facts.coded_vectors(spec) > 0 and facts.bound_bytes(spec) < best.coded_bytes

    first = {}
    for spec in shapes:  # every shape at the start K, to bound the rest early
        if useful(spec):
            first[spec] = yield from trial(spec, 0)
            if first[spec] is None:
                break
            if passes(first[spec]) and first[spec].coded_bytes < best.coded_bytes:
                best = first[spec]
    for spec in sorted((s for s in first if first[s] is not None), key=lambda s: first[s].coded_bytes):
        t = first[spec]
        if not useful(spec) or (not passes(t) and t.coded_bytes >= best.coded_bytes):
            continue
        e_pass = None
        if passes(t):  # binary search downwards over whole steps: e_fail < e_pass
            e_fail, e_pass = math.floor(math.log2(opts.k_min / k_range(spec)[0])) - 1, 0
            while e_pass - e_fail > 1 and t is not None:
                e = (e_fail + e_pass) // 2
                if k_at(spec, e) < opts.k_min:
                    e_fail = e
                    continue
                t = yield from trial(spec, e)
                if t is not None:
                    e_pass, e_fail = (e, e_fail) if passes(t) else (e_pass, e)
        else:  # doubling upwards while the size is below the best
            e_fail = 0
            while t is not None and not passes(t) and t.coded_bytes < best.coded_bytes \
                    and k_at(spec, e_fail) < k_range(spec)[1]:
                t = yield from trial(spec, e_fail + 1)
                if t is not None:
                    e_fail, e_pass = (e_fail, e_fail + 1) if passes(t) else (e_fail + 1, None)
        if e_pass is not None and k_at(spec, e_fail) >= opts.k_min and seen[spec, k_at(spec, e_fail)].coded_bytes < best.coded_bytes:
            for _ in range(opts.bisect_steps):
                e = (e_fail + e_pass) / 2
                if k_at(spec, e) in (k_at(spec, e_fail), k_at(spec, e_pass)):
                    break
                t = yield from trial(spec, e)
                if t is None:
                    break
                e_pass, e_fail = (e, e_fail) if passes(t) else (e_pass, e)
        for tt in trials:
            if passes(tt) and tt.coded_bytes < best.coded_bytes:
                best = tt
        if len(trials) - 1 >= opts.max_trials:
            break
    return best, trials


def loss_db(se_compressed: float, se_fields: float) -> float:
    """10 log10(SE_compressed / SE_fields), dB: 0 when both are 0, inf when only the fields'
    error is 0."""
    if se_fields <= 0:
        return 0.0 if se_compressed <= 0 else math.inf
    if se_compressed <= 0:
        return -math.inf
    return 10.0 * math.log10(se_compressed / se_fields)


class Judge:
    """Renders a model's sample frames with its fields replaced and measures its loss.

    Built on the whole scene: the ground truth of every frame (to find where each model is
    large on screen), the numba renderer of the fields, and per model its frames and its
    squared error there with the fields as they are."""

    def __init__(self, fields, scene, meshes, frames_per_model: int):
        from lftools.eval.compare import model_errors
        from lftools.render.reference import RenderOptions, make_renderer
        from lftools.render.truth import TruthRenderer
        from lftools.scene.selection import largest_frames

        self.fields, self.scene = fields, scene
        truth = TruthRenderer(scene, meshes)
        self.truth = {i: truth.render(fr) for i, fr in enumerate(scene.frames)}
        self.renderer = make_renderer(fields, scene.object_models, scene.ambient, RenderOptions(), engine="numba")
        self.plain = {i: self.renderer.render(fr) for i, fr in enumerate(scene.frames)}
        per = {i: model_errors(self.truth[i], self.plain[i], fr) for i, fr in enumerate(scene.frames)}
        self.frames = {m: largest_frames({i: px.get(m, 0) for i, (_, px) in per.items()}, frames_per_model)
                       for m in fields.models}
        self.se_fields = {m: sum(per[i][0][m] for i in fs) for m, fs in self.frames.items()}

    def _swap(self, mf) -> None:
        if not self.renderer.replace_model(mf):  # pragma: no cover - same slabs and shapes by construction
            raise RuntimeError(f"{mf.name}: the decoded fields do not fit the renderer's slabs")

    def loss(self, name: str, decoded) -> float:
        """Rendered loss (dB) of model `name` with `decoded` (its ModelFields) in place of its fields."""
        from lftools.eval.compare import model_errors

        fs = self.frames[name]
        if not fs:
            return 0.0
        self._swap(decoded)
        try:
            se = sum(model_errors(self.truth[i], self.renderer.render(self.scene.frames[i]), self.scene.frames[i])[0][name]
                     for i in fs)
        finally:
            self._swap(self.fields.models[name])
        return loss_db(se, self.se_fields[name])

    def scene_loss(self, decoded) -> dict:
        """Every model replaced by its `decoded` fields (an iterable of ModelFields, one model at
        a time: the renderer keeps them): per frame the whole-frame PSNR from the fields and from the compressed fields;
        loss_db = the mean of their difference over every frame of the scene."""
        from lftools.eval.metrics import psnr_srgb8

        for mf in decoded:
            self._swap(mf)
        drops = []
        for i, fr in enumerate(self.scene.frames):
            a = psnr_srgb8(self.truth[i].rgb, self.plain[i].rgb)
            b = psnr_srgb8(self.truth[i].rgb, self.renderer.render(fr).rgb)
            drops.append(a - b)
        return {"loss_db": round(float(np.mean(drops)), DB_DIGITS) if drops else 0.0, "frames": len(drops),
                "worst_frame_loss_db": round(float(np.max(drops)), DB_DIGITS) if drops else 0.0}


class _Inline:
    """An executor that runs each job at submit (workers = 1)."""

    def submit(self, fn, *args):
        from concurrent.futures import Future

        f = Future()
        f.set_result(fn(*args))
        return f


def rate_control(fields, codecs: dict, scene, meshes, *, options: RateOptions = RateOptions(), fixed=(), workers: int = 2,
                 progress=None, scene_fields=None) -> tuple[CompressedFields, dict]:
    """Compress every model of `fields` at the lowest coded size whose rendered loss stays
    under options.max_loss_db (module docstring). codecs: model name → Codec, the scene's
    settings (start K, first shape, and every other codec setting); `fixed`: models whose
    codec is kept as given (their loss is still measured). workers: processes training at
    once (forked; 1 = in this process). progress(name, status) as in
    lftools.codec.compress.compress_models. Returns the CompressedFields (each model's
    decision in stats["rate_control"], the scene's in attrs["rate_control"], JSON) and the
    report (the same, as dicts). scene_fields: the fields of every model of the scene, which
    the frames are rendered from (default `fields`; needed when `fields` holds only some)."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from lftools.codec.compress import _compress_one, model_compressor, worker_pool

    say = progress or (lambda n, s: None)
    plans = {n: _plan(mf, codecs[n], n in fixed, options) for n, mf in fields.models.items()}
    order = sorted(fields.models, key=lambda n: -fields.models[n].rays)
    ctx = worker_pool(model_compressor(fields), workers) if workers > 1 and len(order) > 1 else None
    pool = ctx.__enter__() if ctx else _Inline()
    running = {}

    def step(n, sent=None):
        """Send the search of `n` its last trial; submit the next, or close the model."""
        p = plans[n]
        try:
            spec, k, ts = p["gen"].send(sent)
        except StopIteration as stop:
            p["result"] = stop.value
            say(n, None)
            return
        full = p["codec"].params.get("train_size")
        params = {**p["codec"].params, **({"train_size": int(min(ts, full) if full else ts)} if ts else {})}
        trial = replace(p["codec"], block=spec, codewords=int(k), params=params, coverage=coverage_for(spec, p["codec"].coverage))
        running[pool.submit(_compress_one, n, trial)] = n

    try:
        judge = Judge(scene_fields or fields, scene, meshes, options.frames)
        for n in order:
            step(n)
        while running:
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for f in sorted(done, key=lambda f: order.index(running[f])):
                n = running.pop(f)
                _, cm = f.result()
                t = Trial(cm.codec.block, int(cm.codec.codewords), coded_bytes(cm), judge.loss(n, decode_model(cm)),
                          cm.codec.params.get("train_size"))
                say(n, f"{t.block.label()} K {t.codewords}: "
                       f"{t.coded_bytes / 1e6:.3f} MB, loss {t.loss_db:.2f} dB")
                if t.loss_db <= plans[n]["max_loss"]:
                    plans[n]["kept"][t] = cm
                step(n, t)
        models, report = {}, {"max_loss_db": float(options.max_loss_db), "models": {}}
        for n in fields.models:
            best, trials = plans[n]["result"]
            cm = plans[n]["raw_cm"] if best.codewords == 0 else plans[n]["kept"][best]
            dec = {"max_loss_db": None if n in fixed else float(options.max_loss_db), "fixed": n in fixed,
                   "frames": judge.frames[n], "chosen": best.to_dict(), "loss_db": round(float(best.loss_db), DB_DIGITS),
                   "trials": [t.to_dict() for t in trials]}
            cm.stats = {**cm.stats, "rate_control": dec}
            models[n] = cm
            report["models"][n] = dec
        report["scene"] = judge.scene_loss(decode_model(cm) for cm in models.values())
    finally:
        if ctx:
            ctx.__exit__(None, None, None)
    attrs = {k: v for k, v in fields.attrs.items() if k not in ("format", "version", "tool")}
    attrs["rate_control"] = json.dumps({"max_loss_db": report["max_loss_db"], "scene": report["scene"]})
    return CompressedFields(models, fields.scene_name, attrs), report


def _plan(mf, codec: Codec, fixed: bool, options: RateOptions) -> dict:
    """One model's search (a fixed model: its codec, one trial; raw: none), its raw storage,
    the loss it must stay under and the CompressedModel of every passing trial."""
    raw_cm = compress_model(mf, replace(codec, codewords=0))
    raw = Trial(None, 0, coded_bytes(raw_cm), 0.0)
    full = codec.params.get("train_size")
    if fixed:
        gen = _given(clamp_block(codec, mf).block, codec.codewords, raw, full)
    else:
        shapes = candidate_shapes(codec.block, mf, options.near_deltas)
        facts = ShapeFacts(mf)
        gen = search_model(shapes, facts, codec.codewords or Codec().codewords, raw, options,
                           min(full, options.train_size) if full else None)
        gen = _polished(gen, facts, full, options.max_loss_db)
    return {"gen": gen, "raw_cm": raw_cm, "codec": codec, "max_loss": math.inf if fixed else options.max_loss_db,
            "kept": {}}


def _polished(search, facts: dict, train_size, max_loss_db: float):
    """The search, then its choice trained once more on the codec's own training sample
    (`train_size`), which is chosen instead when it passes too (skipped when the search's
    sample already held every vector)."""
    best, trials = yield from search
    if best.codewords and train_size and best.train_size and train_size > best.train_size \
            and facts.coded_vectors(best.block) > best.train_size:
        t = yield best.block, best.codewords, train_size
        trials = trials + [t]
        if t.loss_db <= max_loss_db:
            best = t
    return best, trials


def _given(spec: BlockSpec, k: int, raw: Trial, train_size):
    """The search of a fixed model: its own codec, tried once (raw: not at all)."""
    if not k:
        return raw, [raw]
    t = yield spec, k, train_size
    return t, [t]
