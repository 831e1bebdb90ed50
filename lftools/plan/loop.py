"""The planner's closed loop: propose by rule, measure, refine the models that miss or overshoot.

`refine_plan(scene, meshes, options=...)` (issue 14 [scenes]):

1. **Propose** by rule (`lftools.plan.planner.plan_scene`) at the target. A proposal above
   `options.max_mb` is brought under the cap first: one common dB offset on every model's
   budgets, the largest that fits (`offset_at_cap`).
2. **Measure**: bake every model (`lftools.fields.bake.bake_model`), render `loop_frames`
   frames chosen so that each model is seen near its largest (`sample_frames`), from the
   fields and from the meshes, and compare (lftools/plan/measure.py): the mean PSNR of those
   frames and, per model, the squared error over its pixels.
3. **Refine**: if the mean is within `loop_tolerance_db` of the target, stop. Otherwise the
   error the target allows is set against what the models make now (`allocate`): below the
   target, models are raised (their budgets' dB offset, 1 dB at a time) where a dB removes
   the most predicted error per byte it adds, until the predicted error meets the target;
   above it, models are lowered where a dB saves the most bytes per error it adds, while
   the prediction stays within the target. A model's error is predicted to fall by its
   slope × the offset change in dB: 1 dB of PSNR per dB of offset (the budgets' scaling was
   calibrated so on the benchmark) until two of its own measurements give one. A model is
   saturated (never raised again) when a raise changed none of its settings (uv at 2 samples
   a pixel, st at st_max) or two raises in a row bought less than `SATURATED_DB` each. A
   raise that made a model worse marks a cliff (st 1×1, which the renderer depth-corrects, to
   st 2×2, which it blends plainly): its slope is taken as 1 again and its next raise may go
   twice as far. A raise is at most `REFINE_MAX_RAISE_DB` a round. Only the models whose settings change are re-baked; at
   most `loop_rounds` re-bakes; no round goes over the cap.

The plan returned is the measured step closest to the target (the cheapest of those within
the tolerance), with every step recorded in `plan["steps"]` (formats/plan.md). If no step
comes within the tolerance below the target and the cap is what stopped the raises, that is
a `BudgetError` naming the models that needed the most and what they got at the cap.

Compute only: no file I/O (meshes are given).
"""
from __future__ import annotations

import time

import numpy as np

from lftools.plan.measure import Measurer, bake_models, psnr_from
from lftools.plan.planner import (BudgetError, PlanOptions, budget_message, mesh_shape, offset_at_cap, plan_model,
                                  plan_scene, survey)
from lftools.scene.model import Scene

REFINE_STEP_DB = 1.0
"""Offset step of the allocation, dB."""
REFINE_MAX_RAISE_DB = 4.0
"""Largest raise of a model's offset in one round, dB: bytes grow about 10^(4 Δ / 14) (uv² × st²),
so 4 dB is at most about 14× a model's bytes in a round, and a first guess far off cannot run away."""
SATURATED_DB = 0.1
"""A raise that bought less than this PSNR marks the model saturated."""
SLOPE_RANGE = (0.1, 2.0)
"""Measured dB of PSNR per dB of offset is clipped to this range."""
OFFSET_RANGE = (-30.0, 20.0)
"""Offsets stay within this range, dB (at -30 every budget is at its floor)."""


def sample_frames(seen: dict, n_frames: int, k: int) -> list[int]:
    """About `k` frame indices (sorted): `k` spread evenly over the animation (the mean over
    them stands for the mean over all), plus, for a model that none of those shows at half
    its best or more (camera rays crossing its boxes), the frame that shows it best.
    seen: a `survey` (its cams' per_frame counts)."""
    k = max(1, min(int(k), n_frames))
    chosen = sorted({int(round(x)) for x in np.linspace(0, n_frames - 1, k)})
    for m, rec in seen["cams"].items():
        per = rec["per_frame"]
        if not per:
            continue
        best = max(per.values())
        if max(per.get(f, 0) for f in chosen) < 0.5 * best:
            chosen.append(max(per, key=lambda f: (per[f], -f)))
    return sorted(set(chosen))


def _slope(hist: list) -> float:
    """dB of PSNR per dB of offset from a model's last two measurements with different offsets.
    A raise that made the model worse is a cliff between two kinds of settings (st 1×1, which
    the renderer depth-corrects, to st 2×2, which it blends plainly): the slope is then
    unknown, 1."""
    pts = [(o, p) for o, p, _ in hist]
    for i in range(len(pts) - 1, 0, -1):
        (o1, p1), (o2, p2) = pts[i - 1], pts[i]
        if abs(o2 - o1) > 1e-6:
            k = (p2 - p1) / (o2 - o1)
            return 1.0 if k < 0 else float(np.clip(k, *SLOPE_RANGE))
    return 1.0


def _fell(hist: list) -> bool:
    """The model's last raise made it worse (a cliff: the next raise may go twice as far)."""
    return len(hist) >= 2 and hist[-1][0] > hist[-2][0] and hist[-1][1] < hist[-2][1]


def _saturated(hist: list) -> bool:
    """Raising the offset changed no setting, or the last two raises bought almost nothing."""
    if len(hist) < 2:
        return False
    (o1, p1, b1), (o2, p2, b2) = hist[-2], hist[-1]
    if o2 > o1 and b1 == b2:
        return True
    if len(hist) < 3:
        return False
    o0, p0, _ = hist[-3]
    return o2 > o1 > o0 and 0 <= p2 - p1 < SATURATED_DB and 0 <= p1 - p0 < SATURATED_DB


def pooled_target(meas, target_db: float) -> float:
    """The error sum (8-bit sRGB, squared, over all channel samples of the measured frames)
    that gives a mean frame PSNR of `target_db`, the gap between the mean of the frames' PSNR
    and the pooled PSNR taken as measured (it is positive: Jensen)."""
    se_tot = sum(v["se"] for v in meas.models.values())
    gap = meas.mean_psnr_db - psnr_from(se_tot, meas.pixels)
    return meas.pixels * 255.0 ** 2 * 10 ** (-(target_db - gap) / 10)


def allocate(meas, offsets: dict, model_mb, slopes: dict, saturated: set, target_db: float, *, cap_mb=None,
             max_raise_db: float | dict = REFINE_MAX_RAISE_DB, step_db: float = REFINE_STEP_DB) -> tuple[dict, dict]:
    """New offsets from a measurement (module docstring, step 3). model_mb(name, offset) → the
    model's raw MB at that offset (by rule); slopes: name → dB of PSNR per dB of offset;
    max_raise_db: one for all or per model. Returns (offsets, notes): notes per changed model,
    'raised' or 'lowered' and why."""
    raise_cap = max_raise_db if isinstance(max_raise_db, dict) else {m: max_raise_db for m in offsets}
    allowed = pooled_target(meas, target_db)
    se = {m: v["se"] for m, v in meas.models.items() if m in offsets}
    pred = dict(se)
    new = dict(offsets)
    mb = {m: model_mb(m, offsets[m]) for m in offsets}
    total = sum(mb.values())
    notes = {}

    def after(m, d):
        return pred[m] * 10 ** (-slopes.get(m, 1.0) * d / 10)

    if sum(pred.values()) > allowed:  # miss: raise where a dB removes the most error per MB
        while sum(pred.values()) > allowed:
            best, best_eff, best_d = None, 0.0, 0.0
            for m in pred:
                if m in saturated:
                    continue
                top = min(OFFSET_RANGE[1], offsets[m] + raise_cap[m])
                d = step_db
                while new[m] + d <= top + 1e-9:  # the smallest raise that changes a setting (bytes)
                    add = model_mb(m, new[m] + d) - mb[m]
                    if add > 0:
                        if cap_mb is None or total + add <= cap_mb:
                            eff = (pred[m] - after(m, d)) / add
                            if eff > best_eff:
                                best, best_eff, best_d = m, eff, d
                        break
                    d += step_db
            if best is None:
                break
            add = model_mb(best, new[best] + best_d) - mb[best]
            pred[best] = after(best, best_d)
            new[best] += best_d
            mb[best] += add
            total += add
            notes[best] = "raised: misses the target"
    else:  # overshoot: lower where a dB saves the most MB per error it adds, staying within the target
        while True:
            best, best_eff, best_d = None, 0.0, 0.0
            for m in pred:
                for d in (step_db, 2 * step_db, 4 * step_db, 8 * step_db):  # a model at a cap saves only further down
                    if new[m] - d < OFFSET_RANGE[0]:
                        break
                    save = mb[m] - model_mb(m, new[m] - d)
                    if save <= 0:
                        continue
                    more = after(m, -d) - pred[m]
                    if sum(pred.values()) + more <= allowed and save / max(more, 1e-9) > best_eff:
                        best, best_eff, best_d = m, save / max(more, 1e-9), d
                    break
            if best is None:
                break
            save = mb[best] - model_mb(best, new[best] - best_d)
            pred[best] = after(best, -best_d)
            new[best] -= best_d
            mb[best] -= save
            total -= save
            notes[best] = "lowered: overshoots the target"
    return new, notes


def refine_plan(scene: Scene, meshes: dict, *, options: PlanOptions = PlanOptions(), log=None, measurer=None) -> dict:
    """Plan `scene` by rule, then measure and refine (module docstring). meshes: model name →
    MeshData. log(step dict) is called after each measured step. Returns the plan document
    (formats/plan.md) with 'steps' and 'loop'. Raises BudgetError (module docstring)."""
    from dataclasses import replace

    T, tol, cap = options.target_psnr_db, options.loop_tolerance_db, options.max_mb
    names = [n for n in scene.models if n in meshes]
    bounds = {n: meshes[n].bounds for n in names}
    shapes = {n: mesh_shape(meshes[n]) for n in names}
    sv = survey(scene, bounds, options, meshes)

    def plan_at(offsets):
        return plan_scene(scene, bounds, options=options, shapes=shapes, offsets=offsets, seen=sv)

    cache = {}

    def model_mb(n, off):
        key = (n, round(off, 4))
        if key not in cache:
            o = replace(options, target_psnr_db=T + off)
            cache[key] = plan_model(n, *bounds[n], sv["cams"][n], sv["lights"][n], o, shape=shapes[n])["estimate"]["raw_mb"]
        return cache[key]

    offsets = {n: 0.0 for n in names}
    rule = plan = plan_at(offsets)
    capped = False
    if cap is not None and plan["totals"]["raw_mb"] > cap:
        d = offset_at_cap(lambda x: plan_at({n: x for n in names}), cap)
        offsets = {n: d for n in names}
        plan = plan_at(offsets)
        capped = True
        if plan["totals"]["raw_mb"] > cap:
            raise BudgetError(budget_message(rule, None, cap))
    frames = sample_frames(sv, len(scene.frames), options.loop_frames)
    if options.loop_rounds < 0:
        plan["steps"] = []
        return plan
    measurer = measurer or Measurer(scene, meshes)
    fields, baked = {}, {}
    hist = {n: [] for n in names}
    steps, plans, saturated = [], [], set()
    for r in range(options.loop_rounds + 1):
        todo = {n: plan["models"][n]["bake"] for n in names if baked.get(n) != plan["models"][n]["bake"]}
        t0 = time.perf_counter()
        bake_models(scene, meshes, todo, fields=fields)
        bake_s = time.perf_counter() - t0
        baked.update(todo)
        meas = measurer.measure({n: fields[n] for n in names}, frames)
        for n in names:
            if n in meas.models:
                hist[n].append((offsets[n], meas.models[n]["psnr_db"], plan["models"][n]["bake"]))
                if _saturated(hist[n]):
                    saturated.add(n)
        step = {"round": r, "rebaked": sorted(todo), "bake_s": round(bake_s, 2), "raw_mb": round(plan["totals"]["raw_mb"], 3),
                "capped": capped, "offsets_db": {n: round(offsets[n], 3) for n in names},
                "settings": {n: _brief(plan["models"][n]["bake"]) for n in names},
                "measured": meas.as_dict(), "saturated": sorted(saturated)}
        steps.append(step)
        plans.append(plan)
        if log is not None:
            log(step)
        if abs(meas.mean_psnr_db - T) <= tol or r == options.loop_rounds:
            break
        slopes = {n: _slope(hist[n]) for n in names}
        lo = [i for i, st in enumerate(steps) if st["measured"]["mean_psnr_db"] < T]
        hi = [i for i, st in enumerate(steps) if st["measured"]["mean_psnr_db"] > T]
        if lo and hi:
            # bracketed: interpolate the offsets between the nearest steps below and above
            i = max(lo, key=lambda j: steps[j]["measured"]["mean_psnr_db"])
            j = min(hi, key=lambda j: steps[j]["measured"]["mean_psnr_db"])
            pi, pj = steps[i]["measured"]["mean_psnr_db"], steps[j]["measured"]["mean_psnr_db"]
            a = (T - pi) / (pj - pi)
            oi, oj = steps[i]["offsets_db"], steps[j]["offsets_db"]
            new = {n: oi[n] + a * (oj[n] - oi[n]) for n in names}
            notes = {n: f"between rounds {i} and {j} ({a:.2f} of the way)" for n in names if abs(new[n] - offsets[n]) > 1e-6}
        else:
            reach = {n: REFINE_MAX_RAISE_DB * (2 if _fell(hist[n]) else 1) for n in names}
            new, notes = allocate(meas, offsets, model_mb, slopes, saturated, T, cap_mb=cap, max_raise_db=reach)
        nxt = plan_at(new)
        if any(all(nxt["models"][n]["bake"] == q["models"][n]["bake"] for n in names) for q in plans[:-1]):
            step["next"] = {n: notes[n] for n in notes}
            step["stopped"] = "the next settings were measured already"
            break
        capped = cap is not None and meas.mean_psnr_db < T and any(
            n not in saturated and new[n] < offsets[n] + REFINE_MAX_RAISE_DB and
            nxt["totals"]["raw_mb"] + model_mb(n, new[n] + REFINE_STEP_DB) - model_mb(n, new[n]) > cap for n in names)
        step["next"] = {n: f"{notes[n]} ({offsets[n]:+.1f} -> {new[n]:+.1f} dB, slope {slopes[n]:.2f})" for n in notes}
        if all(nxt["models"][n]["bake"] == plan["models"][n]["bake"] for n in names):
            step["stopped"] = "no setting changes (saturated, at the floor or at the cap)"
            break
        offsets, plan = new, nxt
    # the measured step to keep: the cheapest within the tolerance, else the closest
    errs = [abs(s["measured"]["mean_psnr_db"] - T) for s in steps]
    within = [i for i, e in enumerate(errs) if e <= tol]
    k = min(within, key=lambda i: steps[i]["raw_mb"]) if within else int(np.argmin(errs))
    out = plans[k]
    out["steps"] = steps
    out["loop"] = {"frames": frames, "chosen_round": k, "converged": bool(within), "rounds": len(steps) - 1,
                   "rule_totals": rule["totals"], "tolerance_db": tol}
    short = T - steps[k]["measured"]["mean_psnr_db"]
    if not within and short > tol and cap is not None and (capped or steps[k]["capped"]):
        want = {n: offsets[n] + REFINE_MAX_RAISE_DB for n in names if n not in saturated}
        raise BudgetError(budget_message(plan_at({**offsets, **want}), out, cap, measured_db=steps[k]["measured"]["mean_psnr_db"]))
    return out


def _brief(bake: dict) -> str:
    return (f"{','.join(bake['slabs'])} uv {bake['uv'][0]}x{bake['uv'][1]} st {bake['st'][0]}x{bake['st'][1]} "
            f"{bake['diffuse']}")


def fmt_step(step: dict) -> str:
    """One line for a step (the stages print these)."""
    m = step["measured"]
    return (f"round {step['round']}: {step['raw_mb']:.1f} MB raw, re-baked {', '.join(step['rebaked']) or 'nothing'} "
            f"({step['bake_s']:.1f} s); frames {m['frames']}: mean {m['mean_psnr_db']:.2f} dB (min {m['min_psnr_db']:.2f}); "
            + ", ".join(f"{n} {v['psnr_db']:.1f}" for n, v in m["models"].items()))

