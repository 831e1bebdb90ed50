"""Where the method fails: one parameter at a time walks a tiny scene into trouble.

Each sweep bakes small procedural scenes (`lftools.scene.tiny`) in memory, renders every point with
the ground truth (`lftools.render.truth`) and from light fields alone (`lftools.render.reference`, or the numba
engine), and measures what a user would see (`lftools.eval.compare.compare_frame`, which
defines each figure):

- ``psnr``: PSNR on 8-bit sRGB over the whole frame;
- ``psnr_object``: the same over the pixels where either renderer hits an object (the figure
  that does not improve just because more background is in view);
- ``coverage_error``: pixels whose object differs (hit/miss or which object), as a fraction
  of the pixels that either renderer hits;
- ``shadow_iou``: IoU of the two renderers' shadow masks of light 0 (`RenderResult.shadow`:
  unlit inside the light's cone) on the pixels where both hit the same object;
- ``acne``: fraction of the pixels that the truth lights (both renderers on the same object)
  which the light field puts in shadow; ``detached``: fraction of the truth's shadow pixels
  (same object) which the light field lights.

No point may give NaN, infinity or an exception: each point is measured inside its own
``try``; an exception is *recorded* in the point (``error``), never swallowed silently, and
``finite`` says whether the image and every figure are finite. `failures(sweep)` lists them;
the `stability` stage (pipelines/stability.py) exits non-zero when there is one.

A threshold is where the swept figure first falls below its limit, walking in the order of
the sweep (towards trouble), linearly interpolated between the two points around the
crossing (`first_crossing`). Everything here is deterministic (no random numbers); frames
are small (`RESOLUTION`) so that every sweep runs in seconds on two cores.

No function here reads or writes a file.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from lftools.scene import tiny

RESOLUTION = (64, 48)
"""(width, height) of every sweep frame, pixels."""
PSNR_LIMIT_DB = 27.0
"""The PSNR below which a frame counts as failed (docs/design.md §5 measures 27 dB for a whole
frame dragged down by staircase silhouettes: the level of a visibly wrong image)."""
IOU_LIMIT = 0.8
"""The shadow IoU below which a shadow counts as failed (a fifth of the shadow wrong)."""
COVERAGE_LIMIT = 0.05
"""Coverage error (fraction of the object's pixels) above which silhouettes count as failed."""
ACNE_LIMIT = 0.01
"""Acne (false shadow) above 1% of the truly lit pixels counts as failed."""
DETACHED_LIMIT = 0.05
"""Missing shadow above 5% of the true shadow counts as failed."""
MIN_SHADOW_PIXELS = 20
"""Shadow IoU and detached are reported (not None) only where the truth has at least this
many shadow pixels: the IoU of two masks of a handful of pixels says nothing."""

SWEEPS = ("closing_in", "slab_seam", "one_slab_oblique", "light_grazing", "light_near_surface", "light_inside_slab",
          "light_between", "depth_bits", "interpenetrating", "partly_outside", "silhouettes")
"""Every sweep, by name (the keys of `SWEEP_FUNCTIONS`)."""


@dataclass
class Sweep:
    """The result of one sweep: its points (plain dicts, JSON-ready) and measured threshold."""

    name: str
    title: str
    parameter: str
    """The swept parameter, as plotted on the x axis."""
    unit: str
    points: list = field(default_factory=list)
    """One dict per point: the parameter value(s), the figures (module docstring), finite, error."""
    threshold: dict = field(default_factory=dict)
    """Where the figure crosses its limit: value (None when it never does), metric, limit, summary."""
    notes: str = ""
    """What the scene is and what is being watched."""
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"name": self.name, "title": self.title, "parameter": self.parameter, "unit": self.unit,
                "threshold": self.threshold, "notes": self.notes, "seconds": round(self.seconds, 2),
                "points": self.points}


# ---------------------------------------------------------------------------------------
# Measuring one point


class Pair:
    """The ground truth and the light field renderer of one baked scene, built once."""

    def __init__(self, scene, fields, meshes, *, options=None, engine: str = "numpy"):
        from lftools.render.reference import RenderOptions, make_renderer
        from lftools.render.truth import TruthRenderer

        self.scene = scene
        self.fields = fields
        self.truth = TruthRenderer(scene, meshes, nthreads=1)
        self.lf = make_renderer(fields, scene.object_models, scene.ambient, options or RenderOptions(), engine=engine)


def compare(gt, lf, light: int = 0) -> dict:
    """The figures of the module docstring for one frame rendered both ways (ground truth
    `gt`, light field `lf`: RenderResults), measured by `lftools.eval.compare.compare_frame`;
    the shadow figures are those of light `light`."""
    from lftools.eval.compare import compare_frame

    c = compare_frame(gt, lf)
    out = {"psnr": c.psnr_db, "psnr_object": c.psnr_objects_db, "coverage_error": c.coverage_error,
           "object_pixels": c.truth_hit_px}
    if len(c.shadows) > light:
        s = c.shadows[light]
        enough = s.same_shadow_px >= MIN_SHADOW_PIXELS
        out.update(shadow_iou=s.iou_same_object if enough else None, shadow_pixels=s.same_shadow_px, acne=s.acne,
                   detached=s.detached if enough else None)
    return out


def measure(pair: Pair, frame: int = 0, **params) -> dict:
    """Render frame `frame` both ways; the point's figures plus `params`, finite and error."""
    point = {k: _plain(v) for k, v in params.items()}
    t0 = time.perf_counter()
    try:
        fr = pair.scene.frames[frame]
        gt = pair.truth.render(fr)
        lf = pair.lf.render(fr)
        point.update(compare(gt, lf))
        figures = [v for v in point.values() if isinstance(v, float)]
        point["finite"] = bool(np.isfinite(lf.rgb).all() and np.isfinite(figures).all())
        point["error"] = None
    except Exception as e:  # recorded in the point and reported by the stage; never hidden
        point.update(finite=False, error=f"{type(e).__name__}: {e}")
    point["seconds"] = round(time.perf_counter() - t0, 4)
    return point


def measure_failed(err: Exception, **params) -> dict:
    """A point whose scene could not even be baked: the error, recorded."""
    return {**{k: _plain(v) for k, v in params.items()}, "finite": False, "error": f"{type(err).__name__}: {err}"}


def _plain(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def failures(sweep: Sweep) -> list:
    """The points of a sweep that raised or gave a non-finite number: (index, point)."""
    return [(i, p) for i, p in enumerate(sweep.points) if p.get("error") or not p.get("finite", False)]


def first_crossing(xs, ys, limit: float, *, below: bool = True):
    """The x where ys first crosses `limit` (falls below it, or rises above it with
    below=False), walking in list order; linear interpolation between the two points around
    it. None when it never crosses; xs[0] when the first point is already across."""
    prev = None
    for x, y in zip(xs, ys):
        if y is None or not math.isfinite(y):
            prev = None
            continue
        bad = y < limit if below else y > limit
        if bad:
            if prev is None:
                return float(x)
            x0, y0 = prev
            return float(x0 + (limit - y0) * (x - x0) / (y - y0)) if y != y0 else float(x)
        prev = (x, y)
    return None


def onset(xs, ys, limit: float, *, below: bool = True):
    """The x from which on ys stays across `limit` up to the end of the sweep (the regime the
    sweep walks into), interpolated between the last good point and the next one. None when
    the last point is good; xs[0] when every point is across."""
    pts = [(x, y) for x, y in zip(xs, ys) if y is not None and math.isfinite(y)]
    bad = [(y < limit) if below else (y > limit) for _, y in pts]
    if not pts or not bad[-1]:
        return None
    k = len(pts) - 1
    while k > 0 and bad[k - 1]:
        k -= 1
    if k == 0:
        return float(pts[0][0])
    (x0, y0), (x1, y1) = pts[k - 1], pts[k]
    return float(x0 + (limit - y0) * (x1 - x0) / (y1 - y0)) if y1 != y0 else float(x1)


def _threshold(sweep: Sweep, x: str, metric: str, limit: float, *, below: bool = True, what: str = "", fmt="{:.3g}",
               points=None, unit=None, headline: str = "onset") -> dict:
    """Threshold record of `metric` against `limit` along parameter `x`: ``onset`` (from
    there to the end of the sweep the figure stays failed) and ``first`` (`first_crossing`);
    ``value`` is the one named by `headline`; ``summary`` says it in words."""
    pts = [p for p in (points if points is not None else sweep.points) if p.get("error") is None and p.get(metric) is not None]
    xs, ys = [p[x] for p in pts], [p[metric] for p in pts]
    value = onset(xs, ys, limit, below=below)
    first = first_crossing(xs, ys, limit, below=below)
    if headline == "first":
        rel = "below" if below else "above"
        u = f" {sweep.unit if unit is None else unit}".rstrip()
        worst = (min(ys) if below else max(ys)) if ys else None
        if first is None:
            summary = f"{metric} never goes {rel} {limit:g}"
        else:
            summary = f"{what or x} {fmt.format(first)}{u}: {metric} first falls {rel} {limit:g}"
            if value is None:
                summary += " (and comes back at the end of the sweep)"
        return {"value": first, "first": first, "onset": value, "parameter": x, "metric": metric, "limit": limit,
                "direction": rel, "worst": worst, "summary": summary}
    unit = sweep.unit if unit is None else unit
    u = f" {unit}" if unit else ""
    rel = "below" if below else "above"
    lo, hi = (fmt.format(xs[0]), fmt.format(xs[-1])) if xs else ("?", "?")
    if value is None:
        summary = f"{metric} is not {rel} {limit:g} at the end of the sweep ({x} {lo} → {hi}{u})"
        if first is not None:
            summary += f"; it is {rel} at some points on the way (first at {fmt.format(first)}{u})"
    elif xs and value == float(xs[0]):
        summary = f"{metric} is {rel} {limit:g} over the whole sweep ({x} {lo} → {hi}{u})"
    else:
        summary = f"{what or x} {fmt.format(value)}{u}: {metric} {rel} {limit:g} from there on"
        if first is not None and first != value:
            summary += f" (first dips {rel} at {fmt.format(first)}{u})"
    worst = (min(ys) if below else max(ys)) if ys else None
    return {"value": value, "first": first, "onset": value, "parameter": x, "metric": metric, "limit": limit,
            "direction": rel, "worst": worst, "summary": summary}


# ---------------------------------------------------------------------------------------
# Sweeps


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def sweep_closing_in(*, distances=None, uv: int = 32, st: int = 8, texture=tiny.STRIPES, interps=("quadrilinear", "depth-corrected"),
                     resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """The camera closes in on a striped ball (radius 0.5 m, uv 32², st 8²) along a fixed line.

    uv samples per pixel = (footprint of one pixel at the ball's centre distance) / (uv
    sample spacing): below 1 one uv sample covers more than a pixel (the field is magnified).
    """
    sw = Sweep("closing_in", "Camera closing in beyond the uv sampling density", "uv_samples_per_pixel", "uv samples/pixel",
               notes=f"striped ball r=0.5 m, uv {uv}², st {st}², all six slabs; camera from far to 0.25 m above the surface")
    t0 = time.perf_counter()
    distances = list(np.geomspace(12.0, 0.75, 14) if distances is None else distances)
    axis = _unit([0.0, 0.25, 1.0])
    frames = [{"camera": tiny.frame_camera(axis * d)} for d in distances]
    # A headlight far behind the camera on its line: every visible point is lit, no
    # terminator or shadow is in view, so the sweep sees sampling alone.
    doc = tiny.scene_doc({"ball": tiny.ball(uv=uv, st=st, texture=texture)}, {"ball": {"model": "ball"}},
                         {"key": tiny.point_light(axis * 30.0)}, tiny.camera(axis * distances[0], resolution=resolution), frames)
    scene, fields, meshes = tiny.bake_doc(doc)
    from lftools.render.reference import RenderOptions

    sf = fields.models["ball"].slabs["+z"]
    spacing = 2 * float(sf.slab.uv_half[0]) / sf.slab.uv_res[0]
    st_dist = float(sf.slab.distance)
    h = resolution[1]
    for interp in interps:
        pair = Pair(scene, fields, meshes, options=RenderOptions(interp=interp), engine=engine)
        for i, d in enumerate(distances):
            footprint = 2 * d * math.tan(math.radians(tiny.FOV_DEG) / 2) / h
            sw.points.append(measure(pair, i, interp=interp, distance_m=float(d), uv_samples_per_pixel=footprint / spacing,
                                     inside_slab_volume=bool(d < st_dist)))
    per = {}
    for interp in interps:
        pts = [p for p in sw.points if p.get("interp") == interp]
        per[interp] = _threshold(sw, "uv_samples_per_pixel", "psnr", PSNR_LIMIT_DB, what="below", fmt="{:.2f}", points=pts,
                                 headline="first")
        per[interp]["distance_m"] = _interp_at(pts, "uv_samples_per_pixel", "distance_m", per[interp]["value"])
    sw.threshold = {**per[interps[0]], "per_interp": per, "uv_spacing_m": spacing,
                    "summary": "; ".join(f"{m}: {t['summary']}" for m, t in per.items())}
    sw.seconds = time.perf_counter() - t0
    return sw


def _interp_at(points: list, x: str, y: str, value):
    if value is None:
        return None
    pts = sorted((p[x], p[y]) for p in points if x in p and y in p)
    xs, ys = zip(*pts)
    return float(np.interp(value, xs, ys))


def sweep_slab_seam(*, azimuths=None, resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """The camera orbits a striped ball and a checkered cube from azimuth 0° (head-on to the
    +z slab) to 90° (head-on to +x), crossing the 45° boundary where the renderer switches
    slab for rays on either side of it (a seam runs through the image there)."""
    sw = Sweep("slab_seam", "Viewing direction crossing the 45° slab boundary", "azimuth_deg", "°",
               notes="camera 3 m away, elevation 10°, azimuth 0..90°, light behind it; ball (uv 32², st 8²) and cube (uv 32², st 8²)")
    t0 = time.perf_counter()
    azimuths = list(np.r_[np.arange(0, 91, 7.5), [40, 43, 44, 45, 46, 47, 50]] if azimuths is None else azimuths)
    azimuths = sorted(set(float(a) for a in azimuths))
    el = math.radians(10)

    def cam_at(a):
        a = math.radians(a)
        return tiny.camera(3.0 * np.array([math.sin(a) * math.cos(el), math.sin(el), math.cos(a) * math.cos(el)]), resolution=resolution)

    # The light follows the camera (10× farther out on its line): no terminator in view.
    frames = [{"camera": tiny.frame_camera(cam_at(a)["position"]),
               "lights": {"key": {"position": [10 * x for x in cam_at(a)["position"]]}}} for a in azimuths]
    for obj, model in (("ball", tiny.ball(uv=32, st=8)),
                       ("cube", tiny.box((1.0, 1.0, 1.0), uv=32, st=8, color=(1, 1, 1), texture=tiny.CUBE_STRIPES))):
        doc = tiny.scene_doc({obj: model}, {obj: {"model": obj}}, {"key": tiny.point_light([0, 0, 30.0])}, cam_at(azimuths[0]), frames)
        try:
            pair = Pair(*tiny.bake_doc(doc), engine=engine)
        except Exception as e:
            sw.points += [measure_failed(e, object=obj, azimuth_deg=a) for a in azimuths]
            continue
        for i, a in enumerate(azimuths):
            sw.points.append(measure(pair, i, object=obj, azimuth_deg=a, off_boundary_deg=abs(a - 45.0)))
    # The seam's cost: the PSNR at the boundary against the better head-on (0° or 90°) view.
    thr = {}
    for obj in ("ball", "cube"):
        pts = [p for p in sw.points if p.get("object") == obj and p.get("error") is None]
        if not pts:
            continue
        at = min(pts, key=lambda p: p["off_boundary_deg"])
        ends = [p["psnr"] for p in pts if p["azimuth_deg"] in (azimuths[0], azimuths[-1])]
        worst = min(pts, key=lambda p: p["psnr"])
        thr[obj] = {"psnr_at_45": at["psnr"], "psnr_head_on": max(ends) if ends else None,
                    "drop_at_45_db": (max(ends) - at["psnr"]) if ends else None,
                    "worst_psnr": worst["psnr"], "worst_azimuth_deg": worst["azimuth_deg"]}
    parts = [f"{o}: {t['psnr_at_45']:.1f} dB at 45° vs {t['psnr_head_on']:.1f} dB head-on "
             f"(worst {t['worst_psnr']:.1f} dB at {t['worst_azimuth_deg']:g}°)" for o, t in thr.items()]
    below = [p for p in sw.points if p.get("error") is None and p["psnr"] < PSNR_LIMIT_DB]
    sw.threshold = {"value": None, "parameter": "azimuth_deg", "metric": "psnr", "limit": PSNR_LIMIT_DB,
                    "per_object": thr, "points_below_limit": len(below),
                    "summary": "; ".join(parts) + f"; {len(below)} of {len(sw.points)} points below {PSNR_LIMIT_DB:g} dB"}
    sw.seconds = time.perf_counter() - t0
    return sw


def sweep_one_slab_oblique(*, angles=None, resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """A one-slab model (a floor: +z only, st 1×1, as the benchmark's walls) seen ever more
    obliquely: past 45° off its axis the slab's coverage guarantee (|d_b/d_a| <= 1) ends."""
    sw = Sweep("one_slab_oblique", "One-slab model (wall/floor) viewed past 45° off its axis", "off_axis_deg", "°",
               notes="floor 3×3 m, slab +z only, uv 64², st 1×1, normal channel; camera 3 m from its centre, "
                     "angle from the floor's normal 0..85°")
    t0 = time.perf_counter()
    angles = [float(a) for a in (np.r_[0, 15, 30, 40, 45, 50, 55, 60, 65, 70, 75, 80, 85] if angles is None else angles)]

    def cam_at(a):
        a = math.radians(a)
        return tiny.camera([0.0, 3.0 * math.cos(a), 3.0 * math.sin(a) + 1e-3], target=(0.0, 0.0, 0.0), resolution=resolution)

    # The camera's up is +y: keep it off the straight-down view by a millimetre in z.
    frames = [{"camera": tiny.frame_camera(cam_at(a)["position"])} for a in angles]
    doc = tiny.scene_doc({"floor": tiny.floor()}, {"floor": {"model": "floor", **tiny.FLOOR_POSE}},
                         {"key": tiny.point_light([0.8, 2.5, 0.6])}, cam_at(angles[0]), frames)
    pair = Pair(*tiny.bake_doc(doc), engine=engine)
    for i, a in enumerate(angles):
        sw.points.append(measure(pair, i, off_axis_deg=a))
    sw.threshold = _threshold(sw, "off_axis_deg", "psnr", PSNR_LIMIT_DB, what="past", fmt="{:.0f}")
    sw.threshold["coverage"] = _threshold(sw, "off_axis_deg", "coverage_error", COVERAGE_LIMIT, below=False, what="past",
                                          fmt="{:.0f}")
    sw.seconds = time.perf_counter() - t0
    return sw


def _floor_and_block(block_at=(0.0, 0.2, 0.0), *, depth_bits=8, ball_at=None) -> tuple[dict, dict]:
    models = {"floor": tiny.floor(depth_bits=depth_bits), "block": tiny.box(depth_bits=depth_bits)}
    objects = {"floor": {"model": "floor", **tiny.FLOOR_POSE}, "block": {"model": "block", "translation": list(block_at)}}
    if ball_at is not None:
        models["ball"] = tiny.ball(0.3, uv=24, st=8, depth_bits=depth_bits)
        objects["ball"] = {"model": "ball", "translation": list(ball_at)}
    return models, objects


FLOOR_VIEW = ([0.0, 2.6, 2.6], (0.0, 0.0, 0.0))
"""Camera position and target of the floor scenes."""


def _light_sweep(sw: Sweep, models, objects, positions, params: list[dict], resolution, engine: str) -> Pair:
    frames = [{"lights": {"key": {"position": [float(x) for x in p]}}} for p in positions]
    doc = tiny.scene_doc(models, objects, {"key": tiny.point_light(positions[0])}, tiny.camera(*FLOOR_VIEW, resolution=resolution), frames)
    pair = Pair(*tiny.bake_doc(doc), engine=engine)
    for i, prm in enumerate(params):
        sw.points.append(measure(pair, i, **prm))
    return pair


def sweep_light_grazing(*, elevations=None, resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """A point light 3 m from a floor with a block on it sinks from 60° to 1° above the horizon."""
    sw = Sweep("light_grazing", "Light at grazing incidence", "elevation_deg", "°",
               notes="floor 3×3 m (uv 64², st 1×1, normal) + block 0.4 m (uv 16², st 4²); light 3 m from the centre")
    t0 = time.perf_counter()
    elevations = [float(e) for e in (np.r_[60, 45, 30, 20, 15, 10, 7, 5, 3, 2, 1] if elevations is None else elevations)]
    az = _unit([1.0, 0.0, 0.6])
    pos = [3.0 * (math.cos(math.radians(e)) * az + math.sin(math.radians(e)) * np.array([0, 1.0, 0])) for e in elevations]
    models, objects = _floor_and_block()
    _light_sweep(sw, models, objects, pos, [{"elevation_deg": e} for e in elevations], resolution, engine)
    sw.threshold = _threshold(sw, "elevation_deg", "shadow_iou", IOU_LIMIT, what="below", fmt="{:.1f}")
    sw.threshold["psnr"] = _threshold(sw, "elevation_deg", "psnr", PSNR_LIMIT_DB, what="below", fmt="{:.1f}")
    sw.seconds = time.perf_counter() - t0
    return sw


def sweep_light_near_surface(*, heights=None, resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """A point light comes down onto the floor beside a block: height 2 m → 5 mm."""
    sw = Sweep("light_near_surface", "Light very close to a surface", "height_m", "m",
               notes="floor (uv 64²: 4.8 cm cells) + block 0.4 m; light above floor point (0.7, 0.5), height 2 m → 5 mm")
    t0 = time.perf_counter()
    heights = [float(h) for h in (np.geomspace(2.0, 0.005, 12) if heights is None else heights)]
    models, objects = _floor_and_block()
    pair = _light_sweep(sw, models, objects, [[0.7, h, 0.5] for h in heights], [{"height_m": h} for h in heights],
                        resolution, engine)
    fl = pair.fields.models["floor"].slabs["+z"]
    cell = 2 * float(fl.slab.uv_half[0]) / fl.slab.uv_res[0]  # the floor's uv sample spacing, m
    for p in sw.points:
        p["height_uv_cells"] = p["height_m"] / cell
    sw.threshold = _threshold(sw, "height_m", "shadow_iou", IOU_LIMIT, what="below", fmt="{:.3f}")
    sw.threshold["psnr"] = _threshold(sw, "height_m", "psnr", PSNR_LIMIT_DB, what="below", fmt="{:.3f}")
    sw.seconds = time.perf_counter() - t0
    return sw


def sweep_light_inside_slab(*, distances=None, resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """A point light approaches a ball on the floor from outside its slab volume (beyond its
    st planes, 2 × the half extent from the centre) to 5% above its surface."""
    sw = Sweep("light_inside_slab", "Light inside an object's slab volume", "distance_over_D", "× D",
               notes="ball r=0.3 m (uv 24², st 8², D = 0.61 m) on the floor; light along (1, 1.2, 0.8) from the ball centre")
    t0 = time.perf_counter()
    centre = np.array([0.0, 0.3, 0.0])
    dists = [float(x) for x in (np.r_[4.0, 3.0, 2.0, 1.5, 1.2, 1.0, 0.8, 0.65, 0.5, 0.4, 0.35, 0.32] if distances is None
                                else distances)]
    models, objects = _floor_and_block(block_at=(-0.9, 0.2, -0.6), ball_at=centre)
    dirn = _unit([1.0, 1.2, 0.8])
    _light_sweep(sw, models, objects, [centre + dirn * d for d in dists], [{"distance_m": d} for d in dists], resolution, engine)
    half = 0.3 * 1.01
    big_d = 2.0 * half  # st_distance 2 × the largest half extent
    for p in sw.points:
        lp = dirn * p["distance_m"]
        p["distance_over_D"] = p["distance_m"] / big_d
        p["inside_slab_volume"] = bool(np.abs(lp).max() < big_d)
        p["inside_box"] = bool(np.abs(lp).max() < half)
    sw.threshold = _threshold(sw, "distance_over_D", "shadow_iou", IOU_LIMIT, what="closer than", fmt="{:.2f}")
    sw.threshold["psnr"] = _threshold(sw, "distance_over_D", "psnr", PSNR_LIMIT_DB, what="closer than", fmt="{:.2f}")
    sw.seconds = time.perf_counter() - t0
    return sw


def sweep_light_between(*, gaps=None, resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """A point light midway between two balls on the floor while the gap closes (2 m → 2 cm)."""
    sw = Sweep("light_between", "Light between two objects", "gap_m", "m",
               notes="two balls r=0.3 m (uv 24², st 8²) on the floor, light at their mid-height in the middle of the gap")
    t0 = time.perf_counter()
    gaps = [float(g) for g in (np.geomspace(2.0, 0.02, 10) if gaps is None else gaps)]
    models = {"floor": tiny.floor(), "ball": tiny.ball(0.3, uv=24, st=8)}
    doc_objects = {"floor": {"model": "floor", **tiny.FLOOR_POSE}}
    for g in gaps:
        x = 0.3 + g / 2
        objects = {**doc_objects, "left": {"model": "ball", "translation": [-x, 0.3, 0.0]},
                   "right": {"model": "ball", "translation": [x, 0.3, 0.0]}}
        doc = tiny.scene_doc(models, objects, {"key": tiny.point_light([0.0, 0.3, 0.0])}, tiny.camera(*FLOOR_VIEW, resolution=resolution))
        if g == gaps[0]:
            scene, fields, meshes = tiny.bake_doc(doc)  # the same models for every gap: bake once
        from lftools.scene.model import scene_from_dict

        pair = Pair(scene_from_dict(doc), fields, meshes, engine=engine)
        sw.points.append(measure(pair, 0, gap_m=g))
    sw.threshold = _threshold(sw, "gap_m", "shadow_iou", IOU_LIMIT, what="below", fmt="{:.3f}")
    sw.threshold["psnr"] = _threshold(sw, "gap_m", "psnr", PSNR_LIMIT_DB, what="below", fmt="{:.3f}")
    sw.seconds = time.perf_counter() - t0
    return sw


def sweep_depth_bits(*, bits=range(4, 13), biases=(0.0, 0.5, 1.0, 2.0, 4.0, 8.0), cells=(1.0, 0.0),
                     resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """Depth quantisation from 4 to 12 bits against acne and detached shadows, for several
    self-shadow biases: RenderOptions.shadow_bias_steps (in depth steps of the light's slab;
    default 2) with the slope-scaled term RenderOptions.shadow_bias_cells at its default (1 uv
    cell × tan θ) and switched off (0), which shows what the step term alone does.
    Scene: floor, block and ball; light 3 m away, 35° above the horizon."""
    from lftools.render.reference import RenderOptions

    sw = Sweep("depth_bits", "Depth quantisation against shadow errors", "depth_bits", "bits",
               notes="floor + block 0.4 m + ball r=0.3 m; light 3 m away at 35°; every model baked at each depth_bits; "
                     "bias = shadow_bias_steps × depth step + shadow_bias_cells × uv cell × tan θ")
    t0 = time.perf_counter()
    e = math.radians(35)
    lpos = 3.0 * (math.cos(e) * _unit([1.0, 0.0, 0.6]) + math.sin(e) * np.array([0, 1.0, 0]))
    dflt_opts = RenderOptions()
    d_steps, d_cells = dflt_opts.shadow_bias_steps, dflt_opts.shadow_bias_cells
    for b in bits:
        models, objects = _floor_and_block(block_at=(-0.5, 0.2, -0.2), depth_bits=int(b), ball_at=(0.5, 0.3, 0.3))
        doc = tiny.scene_doc(models, objects, {"key": tiny.point_light(lpos)}, tiny.camera(*FLOOR_VIEW, resolution=resolution))
        try:
            scene, fields, meshes = tiny.bake_doc(doc)
        except Exception as err:
            sw.points += [measure_failed(err, depth_bits=int(b), bias_steps=float(s), bias_cells=float(c))
                          for c in cells for s in biases]
            continue
        for c in cells:
            for s in biases:
                opts = RenderOptions(shadow_bias_steps=float(s), shadow_bias_cells=float(c))
                pair = Pair(scene, fields, meshes, options=opts, engine=engine)
                sw.points.append(measure(pair, 0, depth_bits=int(b), bias_steps=float(s), bias_cells=float(c),
                                         default_bias=bool(s == d_steps and c == d_cells)))

    def good(p):
        return p.get("error") is None and p["acne"] <= ACNE_LIMIT and (p["detached"] or 0.0) <= DETACHED_LIMIT

    dflt = [p for p in sw.points if p.get("default_bias")]
    ok = [p["depth_bits"] for p in dflt if good(p)]
    bad = [p["depth_bits"] for p in dflt if p.get("error") is None and not good(p)]
    per_bias = {}
    for c in cells:
        for s in biases:
            pts = [p for p in sw.points if p.get("bias_steps") == float(s) and p.get("bias_cells") == float(c)
                   and p.get("error") is None]
            per_bias[f"steps={s:g},cells={c:g}"] = {
                "bits_ok": [p["depth_bits"] for p in pts if good(p)],
                "acne_by_bits": {str(p["depth_bits"]): p["acne"] for p in pts},
                "detached_by_bits": {str(p["depth_bits"]): p["detached"] for p in pts}}
    steps_only = {k: v["bits_ok"] for k, v in per_bias.items() if k.endswith("cells=0")}
    summary = (f"default bias ({d_steps:g} steps + {d_cells:g} cell × tan θ): acne <= {ACNE_LIMIT:.0%} and detached <= "
               f"{DETACHED_LIMIT:.0%} at {', '.join(map(str, ok)) or 'no'} bits"
               + (f", fails at {', '.join(map(str, bad))} bits" if bad else "")
               + "; step term alone (cells 0): " + "; ".join(f"{k.split(',')[0]} ok at {v or 'no'} bits" for k, v in steps_only.items()))
    sw.threshold = {"value": min(ok) if ok else None, "parameter": "depth_bits", "metric": "acne, detached",
                    "limit": {"acne": ACNE_LIMIT, "detached": DETACHED_LIMIT},
                    "default_bias": {"steps": d_steps, "cells": d_cells},
                    "bits_ok_at_default_bias": ok, "bits_failing_at_default_bias": bad, "per_bias": per_bias,
                    "summary": summary}
    sw.seconds = time.perf_counter() - t0
    return sw


def sweep_interpenetrating(*, overlaps=None, resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """Two differently coloured balls (r = 0.4 m) move into each other: centre distance from
    1.2 × their diameter to 0 (coincident)."""
    sw = Sweep("interpenetrating", "Two objects interpenetrating", "overlap", "× diameter",
               notes="balls r=0.4 m, uv 24², st 8², plain colours (orange, blue); overlap = 1 − centre distance / diameter")
    t0 = time.perf_counter()
    overlaps = [float(o) for o in (np.r_[-0.2, 0.0, 0.1, 0.25, 0.4, 0.55, 0.7, 0.85, 1.0] if overlaps is None else overlaps)]
    r = 0.4
    models = {"a": tiny.ball(r, uv=24, st=8, texture=None, color=(0.9, 0.5, 0.2)),
              "b": tiny.ball(r, uv=24, st=8, texture=None, color=(0.2, 0.45, 0.9))}

    def objs(o):
        x = (1.0 - o) * 2 * r / 2
        return {"a": {"translation": [-x, 0.0, 0.0]}, "b": {"translation": [x, 0.0, 0.1 * (1 - o)]}}

    frames = [{"objects": objs(o)} for o in overlaps]
    doc = tiny.scene_doc(models, {"a": {"model": "a"}, "b": {"model": "b"}}, {"key": tiny.point_light([1.2, 2.5, 2.0])},
                         tiny.camera([0.3, 0.9, 2.8], resolution=resolution), frames)
    pair = Pair(*tiny.bake_doc(doc), engine=engine)
    for i, o in enumerate(overlaps):
        sw.points.append(measure(pair, i, overlap=o))
    sw.threshold = _threshold(sw, "overlap", "psnr", PSNR_LIMIT_DB, what="past", fmt="{:.2f}")
    sw.threshold["shadow"] = _threshold(sw, "overlap", "shadow_iou", IOU_LIMIT, what="past", fmt="{:.2f}")
    sw.seconds = time.perf_counter() - t0
    return sw


def sweep_partly_outside(*, offsets=None, resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """A ball slides sideways out of the frame: visible fraction from 1 to about 0.1."""
    sw = Sweep("partly_outside", "An object partly outside the view", "visible_fraction", "",
               notes="striped ball r=0.5 m (uv 32², st 8²) 3 m from the camera, moved along x past the frame's edge")
    t0 = time.perf_counter()
    half_w = 3.0 * math.tan(math.radians(tiny.FOV_DEG) / 2) * resolution[0] / resolution[1]
    offsets = [float(x) for x in (np.linspace(0.0, half_w + 0.4, 10) if offsets is None else offsets)]
    frames = [{"objects": {"ball": {"translation": [x, 0.0, 0.0]}}} for x in offsets]
    doc = tiny.scene_doc({"ball": tiny.ball()}, {"ball": {"model": "ball"}}, {"key": tiny.point_light([2.0, 3.0, 2.5])},
                         tiny.camera([0.0, 0.0, 3.0], resolution=resolution), frames)
    pair = Pair(*tiny.bake_doc(doc), engine=engine)
    full = None
    for i, x in enumerate(offsets):
        p = measure(pair, i, offset_m=x)
        if full is None and p.get("object_pixels"):
            full = p["object_pixels"]
        p["visible_fraction"] = p.get("object_pixels", 0) / max(1, full or 1)
        sw.points.append(p)
    sw.threshold = _threshold(sw, "visible_fraction", "psnr", PSNR_LIMIT_DB, what="below", fmt="{:.2f}", unit="")
    sw.seconds = time.perf_counter() - t0
    return sw


SILHOUETTE_MODES = ("nearest", "bilinear-uv", "quadrilinear", "depth-corrected", "sdf")
"""The modes of `sweep_silhouettes` (a point's "interp"): the interpolations with the paper's
coverage, and 'sdf': quadrilinear with baked boundary codes (8 bits, R 2), coverage 'auto'."""


def sweep_silhouettes(*, st_list=(2, 4, 8, 16), resolution=RESOLUTION, engine: str = "numpy") -> Sweep:
    """Silhouettes of a ball and a cube at every mode (SILHOUETTE_MODES) as the st grid coarsens."""
    from lftools.experiments.edges import with_baked_boundary
    from lftools.render.reference import RenderOptions

    modes = SILHOUETTE_MODES
    sw = Sweep("silhouettes", "Silhouettes at every mode", "st", "st samples per axis",
               notes="striped ball r=0.5 m and checkered cube 1 m, uv 32², camera 3 m away at 30° azimuth, light behind it; "
                     "mode 'sdf': quadrilinear with the baked signed distance to the silhouette (8 bits, clamp 2 cells)")
    t0 = time.perf_counter()
    cam = tiny.camera(3.0 * _unit([math.sin(math.radians(30)), 0.35, math.cos(math.radians(30))]), resolution=resolution)
    for st in st_list:
        for obj, model in (("ball", tiny.ball(uv=32, st=int(st))),
                           ("cube", tiny.box((1.0, 1.0, 1.0), uv=32, st=int(st), color=(1, 1, 1), texture=tiny.CUBE_STRIPES))):
            doc = tiny.scene_doc({obj: model}, {obj: {"model": obj}}, {"key": tiny.point_light(10 * np.asarray(cam["position"]))}, cam)
            try:
                baked = tiny.bake_doc(doc)
            except Exception as e:
                sw.points += [measure_failed(e, st=int(st), object=obj, interp=m) for m in modes]
                continue
            for m in modes:
                scene, fields, meshes = baked
                if m == "sdf":
                    pair = Pair(scene, with_baked_boundary(scene, fields, meshes), meshes, options=RenderOptions(), engine=engine)
                else:
                    pair = Pair(*baked, options=RenderOptions(interp=m, coverage="classic"), engine=engine)
                sw.points.append(measure(pair, 0, st=int(st), object=obj, interp=m))
    per = {}
    for m in modes:
        for obj in ("ball", "cube"):
            pts = [p for p in sw.points if p.get("interp") == m and p.get("object") == obj]
            # walk from fine st to coarse: where does the coverage error pass its limit?
            pts = sorted(pts, key=lambda p: -p["st"])
            per[f"{obj}/{m}"] = _threshold(sw, "st", "coverage_error", COVERAGE_LIMIT, below=False, what="at st",
                                           fmt="{:.1f}", points=pts)
            per[f"{obj}/{m}"]["coverage_error_by_st"] = {str(p["st"]): p.get("coverage_error") for p in pts}
    worst = max((p for p in sw.points if p.get("error") is None), key=lambda p: p["coverage_error"], default=None)
    best8 = {m: max((p["coverage_error"] for p in sw.points if p.get("st") == 8 and p.get("interp") == m
                     and p.get("error") is None), default=None) for m in modes}
    sw.threshold = {"value": None, "parameter": "st", "metric": "coverage_error", "limit": COVERAGE_LIMIT, "per_mode": per,
                    "coverage_error_at_st8": best8,
                    "summary": "coverage error at st 8: " + ", ".join(f"{m} {v:.1%}" for m, v in best8.items() if v is not None)
                               + (f"; worst {worst['coverage_error']:.1%} ({worst['object']}, {worst['interp']}, st {worst['st']})"
                                  if worst else "")}
    sw.seconds = time.perf_counter() - t0
    return sw


SWEEP_FUNCTIONS = {
    "closing_in": sweep_closing_in, "slab_seam": sweep_slab_seam, "one_slab_oblique": sweep_one_slab_oblique,
    "light_grazing": sweep_light_grazing, "light_near_surface": sweep_light_near_surface,
    "light_inside_slab": sweep_light_inside_slab, "light_between": sweep_light_between, "depth_bits": sweep_depth_bits,
    "interpenetrating": sweep_interpenetrating, "partly_outside": sweep_partly_outside, "silhouettes": sweep_silhouettes,
}


def run_sweep(name: str, *, engine: str = "numpy", resolution=RESOLUTION, **kw) -> Sweep:
    """Run one sweep by name. A sweep whose set-up raises comes back as one failed point."""
    try:
        fn = SWEEP_FUNCTIONS[name]
    except KeyError:
        raise ValueError(f"unknown sweep {name!r} (known: {', '.join(SWEEP_FUNCTIONS)})") from None
    t0 = time.perf_counter()
    try:
        return fn(engine=engine, resolution=tuple(resolution), **kw)
    except Exception as e:  # the set-up itself failed: report it as the sweep's only point
        sw = Sweep(name, name, "", "", points=[measure_failed(e)],
                   threshold={"value": None, "summary": f"the sweep failed: {type(e).__name__}: {e}"})
        sw.seconds = time.perf_counter() - t0
        return sw
