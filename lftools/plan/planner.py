"""Planning: per-model bake and codec settings measured from the scene ("model no more than
a scene needs", issue 7 [adaptive]; the plan file is specified in formats/plan.md).

`plan_scene(scene, bounds, options=...)` looks at the animation (every frame's camera,
lights and poses) and chooses, for every model, with the reason for each choice:

- **slabs**: the sides from which a camera ray or a light ray ever reaches the model. Camera
  rays are the pixel rays of a grid every `ray_step_px` pixels (plus the rays to the box
  corners and centre, so that a model a few pixels across is not missed) that cross the
  model's box; light rays go from each light that is on to a 5×5×5 grid of the box (spots:
  only inside the outer cone, plus `spot_margin_deg`). A ray counts for the slab of its
  dominant axis (the renderer's choice, lftools.fields.slabs.choose_slab) and, by the margin rule,
  for every slab whose axis is within a factor 1 + `slab_margin` of the dominant one: a ray
  that sits on the 45° edge between two slabs keeps both, so that rays between the sampled
  ones and the surface points between the box samples stay covered. Shadows count as much as
  the view: an overhead light reads the slab that faces up (docs/design.md §2). A plane-like model
  (`shape_of`: its thickness along its thinnest principal axis at most `thin_fraction` of its
  extent, whatever the axis: a plane, a 4 × 0.05 × 4 m box floor, a tilted board) keeps one
  slab per side of its plane that a camera or light is ever on, on the model axis nearest its
  normal, with st 1×1: the renderer's depth-corrected pinhole reprojects a plane exactly, and
  draws its grazing rays from that slab.
- **uv**: samples along each uv axis = `uv_samples_per_pixel` × the axis's length in
  metres × the model's largest scale on screen (pixels per metre, f / z at the nearest point
  of its box that a camera ray crosses, over all frames), rounded up to `uv_multiple`.
- **st**: from parallax. Along a view ray, the nearest st sample's ray through the same uv
  point sees a surface point displaced by z × tan(angle between the two rays), z the model's
  depth extent about its uv plane (its half extent along the slab axis). With one st sample
  (1×1, the renderer's depth-corrected pinhole) the angle is the one between each camera ray
  and the pinhole's ray to the same point; with N samples it is half an st cell,
  st_half / (N D). N is the smallest even count that keeps the displacement within
  `st_parallax_px` pixels on screen; a flat model (z = 0) gets 1×1. Only the slabs that are
  the dominant choice of at least `resolution_share` of the camera rays set uv and st (one
  resolution per model); the st plane goes to `st_distance` × the largest half extent
  (a uv point uses the st samples within D of it: D / (uv_half + D) of the plane).
- **diffuse**: 'normal' (2 bytes) where st is 1×1 and a light reaches the model (one st
  sample records the ratio for one light direction only, docs/design.md §3), and where cos θ read
  along a light ray in the light's slab errs by more than `ratio_cos_error`: w² / 8 for the
  direction step of a cell w wide in tan, plus the parallax z × w / 2 over the model's
  smallest radius (the normal turns by that much); 'ratio' (1 byte) otherwise.
- **depth**: always kept (8 bits): the renderer composes objects and tests every shadow by
  depth, and the fields format has no depth-less slab.
- **codec**: block (2, 2, bs, bt) with bs = 2 only where the st axis has at least
  `block_st_min` samples (the paper's 80-dimensional vectors at st 32, 20-dimensional ones
  at st 16×8 and below); codewords K = the largest power of two with at least
  `vectors_per_codeword` training vectors each, at most `max_codewords`; raw storage
  (codewords 0) where VQ does not pay: K below `min_codewords` or a codebook of at least
  `raw_codebook_fraction` of the raw bytes.

The two resolution budgets were calibrated on the benchmark scene, where they give a mean
rendered PSNR of `reference_psnr_db`; another target scales them (uv density up, parallax
budget down) by 10^((target − reference) / `psnr_db_per_decade`), a slope measured on the
benchmark between targets 30 and 33.9 dB (README "Planning"); it is a fit to one scene.

Every plan carries its cost: raw and stored MB, bake seconds and the peak memory of `lftools
bake` (`estimate_cost`, `bake_peak_mb`, constants fitted to measured bakes). `max_mb` caps
it: `check_budget` (rule only) and the closed loop (lftools/plan/loop.py: propose by rule,
measure, refine) raise `BudgetError`, one line naming the models that need the most and what
they would get at the cap, instead of a plan that would not fit.

Compute only: no file I/O. The stage (pipelines/plan.py) loads the scene and the meshes,
and writes the plan and the derived scene file (`planned_document`).
"""
from __future__ import annotations

import copy
import math
import os
from dataclasses import asdict, dataclass, replace

import numpy as np

from lftools.errors import ConfigError
from lftools.scene.model import Scene
from lftools.fields.slabs import MIN_HALF_FRACTION, SLAB_AXES, make_slabs, model_box
from lftools.codec.table import index_bits

PLAN_FORMAT = "lftools-plan"
PLAN_VERSION = 2
READABLE_VERSIONS = (1, 2)
"""Plan versions this lftools reads (formats/plan.md: version 2 added steps, budget, shapes)."""
SAMPLES_PER_BOX = 125
"""Points per model box (5×5×5 grid) whose rays are counted."""


def _slab_names(dirs: np.ndarray) -> np.ndarray:
    """Dominant-axis slab name of each direction (travelling direction of the ray)."""
    a = np.argmax(np.abs(dirs), axis=1)
    sgn = np.sign(dirs[np.arange(len(dirs)), a])
    names = np.array(["+x", "+y", "+z", "-x", "-y", "-z"])
    # a ray travelling towards -x is seen from +x: slab '+x'
    return names[np.where(sgn < 0, a, a + 3)]


def box_points(bmin, bmax, n: int = 5) -> np.ndarray:
    g = [np.linspace(bmin[i], bmax[i], n) for i in range(3)]
    return np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3)


def slab_usage(scene: Scene, bounds: dict) -> dict:
    """Per model: {'camera': {slab: count}, 'lights': {slab: count}} over all frames.

    bounds: model name → (bmin, bmax) in the model frame. Rays go from the camera and from
    every light that is on to a 5×5×5 grid of each instance's box, in view or not.
    """
    out = {m: {"camera": {s: 0 for s in SLAB_AXES}, "lights": {s: 0 for s in SLAB_AXES}} for m in bounds}
    for fr in scene.frames:
        for ob in fr.objects:
            if ob.model not in bounds:
                continue
            pts = box_points(*bounds[ob.model])
            sources = [("camera", fr.camera.position)] + [("lights", l.position) for l in fr.lights if l.on]
            for who, pos in sources:
                src = ob.pose.inverse_apply(np.asarray(pos, float)[None])[0]
                d = pts - src
                names, counts = np.unique(_slab_names(d), return_counts=True)
                for n, c in zip(names, counts):
                    out[ob.model][who][str(n)] += int(c)
    return out


# ---------------------------------------------------------------------------------------
# Options


@dataclass(frozen=True)
class PlanOptions:
    """The planner's budgets and rules; every default is measured or sourced (README "Planning")."""

    target_psnr_db: float = 33.9
    """Rendered PSNR the plan aims at (8-bit sRGB against the ground truth, lftools verify)."""
    reference_psnr_db: float = 33.9
    """Mean rendered PSNR that the two budgets below gave on the benchmark scene (README "Planning")."""
    psnr_db_per_decade: float = 14.0
    """dB of rendered PSNR per tenfold change of both budgets (benchmark: targets 30 and 32 gave 29.8 and 31.1 dB)."""
    uv_samples_per_pixel: float = 1.25
    """uv samples per screen pixel at the model's largest scale (at the reference target; benchmark:
    1.1 instead costs the floor and walls 1.5 to 3 dB)."""
    st_parallax_px: float = 1.5
    """Largest parallax displacement on screen, pixels, that the st grid may leave (at the reference;
    benchmark, 5 frames, st distance 8: 2 → 1.5 → 1 px gave 32.6 → 33.8 → 34.7 dB for 87 → 139 → 302 MB raw)."""
    slab_margin: float = 0.05
    """A ray also counts for a slab whose axis component is within 1 + this of the dominant one."""
    resolution_share: float = 0.05
    """Slabs that are the dominant choice of at least this share of the camera rays set uv and st;
    the others are kept for coverage and take what those need (their pixels are few)."""
    ray_step_px: int = 4
    """Spacing of the camera rays traced to find what the camera sees, pixels."""
    light_grid: int = 5
    """Light rays go to a light_grid³ grid of each box."""
    spot_margin_deg: float = 5.0
    """A spot light reaches a box point within its outer cone plus this, degrees."""
    near_m: float = 0.05
    """Nearest camera depth counted for the scale on screen, metres (a camera inside a box)."""
    uv_multiple: int = 8
    """uv resolutions are rounded up to a multiple of this (blocks of 2 divide it)."""
    uv_min: int = 8
    """Smallest uv resolution per axis."""
    uv_max: int = 2048
    """Largest uv resolution per axis."""
    st_max: int = 32
    """Largest st resolution per axis (the paper's largest)."""
    ratio_cos_error: float = 0.05
    """Largest error of cos θ read along a light ray that 'ratio' may have (else stored normals)."""
    st_distance: float = 16.0
    """st plane distance, × the largest half extent: a uv point uses the st samples within D of
    it, D / (uv_half + D) of the plane (50% at the scene default 2, about 89% at 16). Benchmark
    head: st 12 at D 8 gave 26.5 dB, st 24 at D 2 25.8 dB (4x the rays)."""
    block_st_min: int = 16
    """An st axis with at least this many samples is blocked by 2 (the paper: 80-dim at st 32, 20 at 16×8)."""
    vectors_per_codeword: int = 40
    """Training vectors per codeword (the paper's Table 1: 24 to 80, median about 40)."""
    max_codewords: int = 16384
    """Largest codebook (the paper's largest)."""
    min_codewords: int = 256
    """Below this codebook size VQ does not pay: store raw."""
    raw_codebook_fraction: float = 0.25
    """Store raw where the codebook alone would take this fraction of the raw bytes."""
    thin_fraction: float = 0.05
    """A model is plane-like when its thickness (extent along its thinnest principal axis) is at
    most this × its largest extent, whatever the axis and its orientation in the model frame:
    one slab per side of the plane that is seen, st 1×1 (the depth-corrected pinhole reprojects a
    plane exactly), stored normals. The issue's 4 × 0.05 × 4 m box floor is 0.0125; its side
    faces, 5 cm, are not recorded (README "Scene corpus": room)."""
    max_mb: float | None = 2000.0
    """Largest plan, raw MB (5 B a ray): a plan that needs more to hold the target is an error
    (`BudgetError`) naming the models that need the most and what they would get at the cap.
    2 GB raw is about 2.4 GB stored, which `lftools bake` holds in memory until it writes, and
    1.9 GB more in the numba renderer's arrays. None: no cap."""
    bake_mrays_per_s: float = 6.9
    """Bake rate, M rays a second, for the bake-time estimate (README "How it works": the
    benchmark's 75.2 M rays in 10.9 s on this 2-core machine)."""
    bake_mrays_per_s_textured: float = 4.1
    """Bake rate of meshes with texture images, which take the numpy path (README Benchmarks:
    numpy bake 4.1 M rays/s)."""
    bake_base_mb: float = 370.0
    """Resident memory of `lftools bake` before its first ray (Python, numpy, open3d, numba, h5py,
    the meshes), MB: a bake of 25 k rays peaked at 371.5 MB here (README "Scene corpus")."""
    bake_quantize_bytes_per_ray: float = 23.0
    """Bytes a ray of the largest slab takes beyond its stored fields while it is quantised
    (float32 depths, masks, temporaries; lftools.fields.depth.quantize_depth). Fitted with the two
    below to the peak memory of 17 `lftools bake` runs, 25 k to 75 M rays (README "Scene corpus")."""
    bake_batch_bytes_per_ray: float = 47.0
    """Bytes a ray of one bake batch (up to 2M rays) takes: float32 rays, float64 lengths, open3d's
    hit arrays (the numba path)."""
    bake_batch_bytes_per_ray_textured: float = 160.0
    """The same for meshes with texture images, whose hits are shaded by the numpy path."""
    loop_rounds: int = 4
    """Closed loop: re-bakes after the first bake (each re-bakes only the models whose settings
    change); 0 plans by rule only."""
    loop_frames: int = 4
    """Closed loop: frames measured, spread over the animation, plus a frame for each model that
    they do not show near its largest (lftools.plan.loop.sample_frames)."""
    loop_tolerance_db: float = 0.5
    """Closed loop: stop when the measured mean PSNR is within this of the target."""

    @property
    def budget_scale(self) -> float:
        """Factor > 1 for a target above the reference: uv density × it, parallax budget / it."""
        return 10.0 ** ((self.target_psnr_db - self.reference_psnr_db) / self.psnr_db_per_decade)

    @property
    def samples_per_pixel(self) -> float:
        # Beyond 2 samples a pixel the image, not the uv grid, limits. Below 0.5 detail aliases,
        # but a plan that overshoots its target may go there (README "Scene corpus": the
        # closeup's relief still renders 31.7 dB at 0.5): the floor is 0.25.
        return float(np.clip(self.uv_samples_per_pixel * self.budget_scale, 0.25, 2.0))

    @property
    def parallax_px(self) -> float:
        return self.st_parallax_px / self.budget_scale


# ---------------------------------------------------------------------------------------
# What the camera and the lights see


def _camera_frame(cam):
    fwd = cam.target - cam.position
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, cam.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    w, h = cam.resolution
    f_px = (h / 2) / math.tan(math.radians(cam.fov_deg) / 2)
    return fwd, right, up, f_px, w, h


def _project(cam, pts):
    """Pixel coordinates (N, 2) and camera depth (N,) of world points."""
    fwd, right, up, f, w, h = _camera_frame(cam)
    d = pts - cam.position
    z = d @ fwd
    zs = np.where(z > 1e-9, z, 1e-9)
    return np.stack([w / 2 + f * (d @ right) / zs, h / 2 - f * (d @ up) / zs], axis=1), z


def _ray_box(o, d, lo, hi):
    """Entry and exit ray parameters of lines o + t d (d (N, 3)) through the box [lo, hi]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        dd = np.where(np.abs(d) < 1e-12, 1e-12, d)
        t1, t2 = (lo - o) / dd, (hi - o) / dd
    return np.minimum(t1, t2).max(axis=1), np.maximum(t1, t2).min(axis=1)


def camera_samples(scene: Scene, bounds: dict, *, step_px: int = 4, near_m: float = 0.05, meshes: dict | None = None) -> dict:
    """What the camera sees of each model over the animation.

    Per model: 'dirs' (N, 3) unit directions of the camera rays that cross an instance's box,
    model frame; 'points' (N, 3) where they enter it (model frame); 'px_per_m' (N,) the
    screen scale there (f / z, pixels per metre); 'on_surface' (N,) bool: the ray hits the
    mesh (when `meshes` are given: model name → MeshData), and then 'px_per_m' is the scale at
    the hit, not at the box entry (a camera inside a ring's box sees the ring metres away, not
    at `near_m`); 'frames' the frame indices in which it is seen; 'per_frame' frame index →
    camera rays that cross its boxes there; 'px_per_m_unseen' the largest f / distance to
    the box centre over all frames (the scale it would have in view, for models only the
    lights see); 'positions' (M, 3) the camera in the model frame, one per instance and frame
    in which it is seen.
    """
    out = {m: {"dirs": [], "points": [], "px_per_m": [], "on_surface": [], "positions": [], "frames": set(),
               "px_per_m_unseen": 0.0, "per_frame": {}} for m in bounds}
    boxes = {m: model_box(*b) for m, b in bounds.items()}
    casters = {}
    if meshes:
        from lftools.fields.bake import cast, raycasting_scene

        casters = {m: raycasting_scene(meshes[m]) for m in bounds if m in meshes}
    for fr in scene.frames:
        cam = fr.camera
        _, dirs = cam.rays()
        s = max(1, int(step_px))
        dirs = dirs[s // 2::s, s // 2::s].reshape(-1, 3)
        fwd, _, _, f_px, w, h = _camera_frame(cam)
        for ob in fr.objects:
            if ob.model not in bounds:
                continue
            c, hh = boxes[ob.model]
            lo, hi = c - hh, c + hh
            corners = np.array([[lo[0] if i & 1 else hi[0], lo[1] if i & 2 else hi[1], lo[2] if i & 4 else hi[2]]
                                for i in range(8)] + [c])
            wc = ob.pose.apply(corners)
            px, z = _project(cam, wc)
            inside = (z > near_m) & (px[:, 0] >= 0) & (px[:, 0] <= w) & (px[:, 1] >= 0) & (px[:, 1] <= h)
            extra = wc[inside] - cam.position
            extra = extra / np.linalg.norm(extra, axis=1, keepdims=True)
            dw = np.concatenate([dirs, extra])  # small models a ray grid could miss
            o = ob.pose.inverse_apply(cam.position[None])[0]
            dm = ob.pose.inverse_apply_dir(dw)
            t0, t1 = _ray_box(o, dm, lo - 1e-9, hi + 1e-9)
            hit = t1 >= np.maximum(t0, 0.0)
            dist = np.linalg.norm(ob.pose.apply(c[None])[0] - cam.position)
            rec = out[ob.model]
            rec["px_per_m_unseen"] = max(rec["px_per_m_unseen"], f_px / max(dist, near_m))
            if not hit.any():
                continue
            te = np.maximum(t0[hit], 0.0)
            on = np.zeros(int(hit.sum()), bool)
            if ob.model in casters:
                th = cast(casters[ob.model], np.broadcast_to(o, (len(te), 3)), dm[hit])["t_hit"].astype(np.float64)
                on = np.isfinite(th)
                te = np.where(on, th, te)
            rec["dirs"].append(dm[hit])
            rec["points"].append(o + np.maximum(t0[hit], 0.0)[:, None] * dm[hit])
            rec["px_per_m"].append(f_px / np.maximum(te * (dw[hit] @ fwd), near_m))
            rec["on_surface"].append(on)
            rec["positions"].append(o)
            rec["frames"].add(fr.index)
            rec["per_frame"][fr.index] = rec["per_frame"].get(fr.index, 0) + int(hit.sum())
    for rec in out.values():
        for k in ("dirs", "points"):
            rec[k] = np.concatenate(rec[k]) if rec[k] else np.zeros((0, 3))
        rec["px_per_m"] = np.concatenate(rec["px_per_m"]) if rec["px_per_m"] else np.zeros(0)
        rec["on_surface"] = np.concatenate(rec["on_surface"]) if rec["on_surface"] else np.zeros(0, bool)
        rec["positions"] = np.array(rec["positions"]).reshape(-1, 3)
        rec["frames"] = sorted(rec["frames"])
    return out


def light_samples(scene: Scene, bounds: dict, *, grid: int = 5, spot_margin_deg: float = 5.0) -> dict:
    """Light rays to each model: per model 'dirs' (N, 3) unit travelling directions in the
    model frame; 'positions' {(object, light): (M, 3)} the light's positions in the model
    frame over the frames in which it reaches that instance; 'lights' the names of the
    lights that reach the model."""
    out = {m: {"dirs": [], "positions": {}, "lights": set()} for m in bounds}
    for fr in scene.frames:
        for ob in fr.objects:
            if ob.model not in bounds:
                continue
            pts = ob.pose.apply(box_points(*bounds[ob.model], n=grid))
            for light in fr.lights:
                if not light.on:
                    continue
                d = pts - light.position
                d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
                if light.kind == "spot":
                    cos = d @ (light.direction / np.linalg.norm(light.direction))
                    d = d[cos >= math.cos(math.radians(min(180.0, light.outer_deg + spot_margin_deg)))]
                if len(d) == 0:
                    continue
                rec = out[ob.model]
                rec["dirs"].append(ob.pose.inverse_apply_dir(d))
                rec["positions"].setdefault((ob.name, light.name), []).append(ob.pose.inverse_apply(light.position[None])[0])
                rec["lights"].add(light.name)
    for rec in out.values():
        rec["dirs"] = np.concatenate(rec["dirs"]) if rec["dirs"] else np.zeros((0, 3))
        rec["positions"] = {k: np.array(v) for k, v in rec["positions"].items()}
        rec["lights"] = sorted(rec["lights"])
    return out


def slab_counts(dirs: np.ndarray, *, margin: float = 0.0) -> dict:
    """Rays (travelling directions (N, 3)) per slab: a ray counts for every slab that faces it
    whose axis component is within 1 + margin of its largest (margin 0: the dominant slab)."""
    a = np.abs(dirs)
    top = a.max(axis=1) if len(dirs) else np.zeros(0)
    out = {}
    for name, (axis, sign) in SLAB_AXES.items():
        ok = (-sign * dirs[:, axis] > 0) & (a[:, axis] * (1 + margin) >= top)
        out[name] = int(ok.sum())
    return out


# ---------------------------------------------------------------------------------------
# Per-model choices


def _round_up(x: float, m: int) -> int:
    return int(m * math.ceil(max(x, 1e-9) / m))


def _fmt_counts(c: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in c.items() if v) or "none"


def shape_of(vertices, triangles=None) -> dict:
    """How plane-like a mesh is, whatever its orientation in the model frame.

    The principal axes of its surface (area-weighted second moments of its triangles; of the
    vertices when no triangles are given): `normal` (3,) the unit axis of least spread,
    `center` a point of the mid-plane, `thickness_m` the extent of the vertices along the
    normal, `extent_m` their largest extent along the other two axes, `ratio` = thickness /
    extent (0 for a plane; 0.0125 for a 4 × 0.05 × 4 m box, turned any way).
    """
    v = np.asarray(vertices, np.float64)
    if triangles is not None and len(triangles):
        tri = v[np.asarray(triangles)]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        g = tri.mean(axis=1)
        w = area / max(float(area.sum()), 1e-300)
        mu = w @ g
        dg = g - mu
        # a uniform triangle's own second moment about its centroid is Σ_k (v_k − g)(v_k − g)ᵀ / 12
        dv = tri - g[:, None, :]
        cov = np.einsum("f,fi,fj->ij", w, dg, dg) + np.einsum("f,fki,fkj->ij", w, dv, dv) / 12.0
    else:
        mu = v.mean(axis=0)
        dv = v - mu
        cov = dv.T @ dv / max(len(v), 1)
    vals, vecs = np.linalg.eigh(cov)  # ascending
    n = vecs[:, 0]
    a = int(np.argmax(np.abs(n)))
    n = n if n[a] >= 0 else -n
    thick = float(np.ptp(v @ n))
    extent = _in_plane_extent(v @ vecs[:, 1:])
    mid = float((v @ n).max() + (v @ n).min()) / 2
    center = mu + (mid - float(mu @ n)) * n  # on the mid-plane of the vertices along n
    return {"normal": [float(x) for x in n], "center": [float(x) for x in center], "thickness_m": thick,
            "extent_m": extent, "ratio": thick / extent if extent > 0 else 1.0}


def _in_plane_extent(p: np.ndarray) -> float:
    """The longer side of the smallest bounding rectangle (by its longer side) of points (N, 2),
    over the directions of their convex hull's edges: 4 for a 4 × 4 m square (not its 5.7 m
    diagonal), whatever way the principal axes of a square happened to fall."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = p[ConvexHull(p).vertices]
    except (QhullError, ValueError):  # collinear or too few points
        return float(np.ptp(p, axis=0).max())
    e = np.roll(hull, -1, axis=0) - hull
    e = e[np.linalg.norm(e, axis=1) > 0]
    u = e / np.linalg.norm(e, axis=1, keepdims=True)
    w = np.stack([-u[:, 1], u[:, 0]], axis=1)
    a, b = hull @ u.T, hull @ w.T  # (H, edges)
    return float(np.maximum(np.ptp(a, axis=0), np.ptp(b, axis=0)).min())


def shape_from_bounds(bmin, bmax) -> dict:
    """`shape_of` from a bounding box alone: its thinnest axis is the candidate normal."""
    ext = np.asarray(bmax, np.float64) - np.asarray(bmin, np.float64)
    a = int(np.argmin(ext))
    n = np.zeros(3)
    n[a] = 1.0
    center = (np.asarray(bmin, np.float64) + np.asarray(bmax, np.float64)) / 2
    return {"normal": [float(x) for x in n], "center": [float(x) for x in center], "thickness_m": float(ext[a]),
            "extent_m": float(ext.max()), "ratio": float(ext[a] / ext.max()) if ext.max() > 0 else 1.0}


def plan_model(name: str, bmin, bmax, cam: dict, lights: dict, options: PlanOptions, *, instances=(),
               shape: dict | None = None) -> dict:
    """The plan entry of one model (formats/plan.md, models.NAME) from its camera and light
    samples; shape: `shape_of` its mesh (default: `shape_from_bounds`)."""
    o = options
    bmin, bmax = np.asarray(bmin, float), np.asarray(bmax, float)
    raw_half = (bmax - bmin) / 2
    center, half = model_box(bmin, bmax)
    shape = shape or shape_from_bounds(bmin, bmax)
    plane = shape["ratio"] <= o.thin_fraction
    normal = np.asarray(shape["normal"], float)
    seen = len(cam["dirs"]) > 0
    lit = len(lights["dirs"]) > 0
    reasons, measures = {}, {}

    # -- slabs --------------------------------------------------------------------------
    cam_dom = slab_counts(cam["dirs"])
    cam_margin = slab_counts(cam["dirs"], margin=o.slab_margin)
    light_dom = slab_counts(lights["dirs"])
    light_margin = slab_counts(lights["dirs"], margin=o.slab_margin)
    a = int(np.argmax(np.abs(normal)))
    measures.update(camera_rays=cam_dom, light_rays=light_dom, frames_seen=len(cam["frames"]),
                    lights=lights["lights"], flat_axis="xyz"[a] if plane else None,
                    thickness_ratio=shape["ratio"], plane_normal=normal if plane else None)
    if plane:
        # One slab per side of the plane that a camera or light is on, on the model axis nearest
        # its normal: every ray that reaches that side is drawn from it, grazing ones included
        # (the renderer takes the most head-on baked slab, and a pinhole lookup whose own uv
        # crossing misses starts where the ray enters the box).
        # A camera or light on the + side of the plane (beyond half its thickness) sees that side
        # only; slab '+a' records the rays travelling towards -a, which reach the + side.
        c0 = np.asarray(shape.get("center", center), float)
        h_t = shape["thickness_m"] / 2
        cam_s = (np.asarray(cam.get("positions", np.zeros((0, 3)))).reshape(-1, 3) - c0) @ normal
        lpos = [np.asarray(p).reshape(-1, 3) for p in lights["positions"].values()]
        light_s = (np.concatenate(lpos) - c0) @ normal if lpos else np.zeros(0)
        sides, cam_sides = [], []
        for sign in (1, -1):
            name_s = ("+" if sign > 0 else "-") + "xyz"[a]
            on_cam = bool((sign * cam_s > -h_t).any())
            if on_cam or bool((sign * light_s > -h_t).any()):
                sides.append(name_s)
            if on_cam:
                cam_sides.append(name_s)
        slabs = sides or ["+" + "xyz"[a]]
        tilt = math.degrees(math.acos(min(1.0, abs(float(normal[a])))))
        reasons["slabs"] = (f"plane-like: {shape['thickness_m']:.3g} m thick, {shape['ratio']:.4f} of its "
                            f"{shape['extent_m']:.3g} m (<= {o.thin_fraction:g}), normal {tilt:.0f}° from model "
                            f"{'xyz'[a]}: one slab per side of the plane that a camera or light is on "
                            f"({', '.join(slabs)}); its side faces are not recorded")
        cam_slabs = [s for s in slabs if s in cam_sides] or slabs
        res_slabs = cam_slabs
    else:
        slabs = [s for s in SLAB_AXES if cam_margin[s] or light_margin[s]]
        if not slabs:
            slabs = list(SLAB_AXES)
            reasons["slabs"] = "neither the camera nor a light ever reaches the model: all six kept (nothing to measure)"
        else:
            dropped = [s for s in SLAB_AXES if s not in slabs]
            only_l = [s for s in slabs if not cam_margin[s]]
            reasons["slabs"] = (f"rays per slab (dominant axis), camera: {_fmt_counts(cam_dom)}; lights: {_fmt_counts(light_dom)}; "
                                f"kept every slab a ray uses within the {o.slab_margin:g} margin"
                                + (f"; {', '.join(only_l)} only for lights (shadows, shading)" if only_l else "")
                                + (f"; dropped {', '.join(dropped)}: never reached" if dropped else ""))
        cam_slabs = [s for s in slabs if cam_margin[s]] or slabs
        n_cam = sum(cam_dom.values())
        res_slabs = [s for s in cam_slabs if n_cam and cam_dom[s] >= o.resolution_share * n_cam] or cam_slabs
    slab_geo = make_slabs(center, half, slabs, (1, 1), (1, 1), o.st_distance)
    D = next(iter(slab_geo.values())).distance

    # -- screen scale and uv -------------------------------------------------------------
    on = cam.get("on_surface")
    if seen and on is not None and on.any():
        px_per_m = float(cam["px_per_m"][on].max())
        scale_why = f"largest scale on screen {px_per_m:.0f} px/m (nearest surface point a camera ray hits, over {len(cam['frames'])} frames)"
    elif seen:
        px_per_m = float(cam["px_per_m"].max())
        scale_why = f"largest scale on screen {px_per_m:.0f} px/m (nearest point of the box a camera ray crosses, over {len(cam['frames'])} frames)"
    else:
        px_per_m = float(cam.get("px_per_m_unseen", 0.0)) or 1.0
        scale_why = f"never in view: scale it would have, {px_per_m:.0f} px/m (f / distance to the box centre)"
    measures["px_per_m"] = px_per_m
    spp = o.samples_per_pixel
    uv = [o.uv_min, o.uv_min]
    for s in res_slabs:
        uh = slab_geo[s].uv_half
        for j in range(2):
            n = _round_up(spp * 2 * uh[j] * px_per_m, o.uv_multiple)
            uv[j] = max(uv[j], min(o.uv_max, n))
    uv = [max(o.uv_min, x) for x in uv]
    reasons["uv"] = (f"{scale_why}; {spp:g} samples per pixel over the uv planes of {', '.join(res_slabs)} "
                     f"(up to {2 * max(slab_geo[s].uv_half.max() for s in res_slabs):.2f} m), rounded up to {o.uv_multiple}"
                     + (f"; {', '.join(x for x in cam_slabs if x not in res_slabs)} seen by under {o.resolution_share:.0%} "
                        "of the camera rays: not counted" if len(res_slabs) < len(cam_slabs) else ""))

    # -- st from parallax ------------------------------------------------------------------
    P = o.parallax_px
    st = [1, 1]
    pinhole_px, par = {}, {}
    for s in res_slabs:
        axis, sign = SLAB_AXES[s]
        z = float(raw_half[axis])
        g = slab_geo[s]
        sel = _slab_names(cam["dirs"]) == s if seen else np.zeros(0, bool)
        if plane:
            pinhole_px[s] = 0.0  # the pinhole's depth correction reprojects a plane exactly
        elif z * px_per_m <= 1e-9:
            pinhole_px[s] = 0.0
        else:
            if sel.any():
                pin = np.asarray(center, float).copy()
                pin[axis] += sign * D
                v = cam["points"][sel] - pin
                d = cam["dirs"][sel]
                cr = np.linalg.norm(np.cross(d, v), axis=1)
                dt = np.maximum((d * v).sum(axis=1), 1e-12)
                spread = float((cr / dt).max())
            else:
                spread = float(g.st_half.max() / D)  # unseen: any direction the slab covers
            pinhole_px[s] = z * spread * px_per_m
        if pinhole_px[s] <= P:
            continue
        for j in range(2):
            n = z * g.st_half[j] / D * px_per_m / P  # half a cell of tan width 2 st_half / (N D)
            st[j] = max(st[j], min(o.st_max, max(2, 2 * math.ceil(n / 2))))
    if st != [1, 1]:
        st = [max(2, x) for x in st]
    for s in res_slabs:
        par[s] = slab_parallax_px(raw_half, slab_geo[s], st, px_per_m) if st != [1, 1] else [round(pinhole_px[s], 3)] * 2
    measures.update(depth_extent_m={s: float(raw_half[SLAB_AXES[s][0]]) for s in res_slabs}, resolution_slabs=res_slabs,
                    pinhole_parallax_px={s: round(v, 3) for s, v in pinhole_px.items()}, parallax_px=par)
    if st == [1, 1]:
        why = ("plane-like (flat or thin): a single pinhole reprojects a plane exactly through its depth" if plane else
               "flat (depth extent 0)" if all(v == 0 for v in pinhole_px.values()) else
               f"a single pinhole's parallax is at most {max(pinhole_px.values()):.2f} px")
        reasons["st"] = (f"{why}: st 1x1 (depth-corrected pinhole)" if plane else
                         f"{why} <= {P:g} px: st 1x1 (depth-corrected pinhole)")
    else:
        worst = max(pinhole_px, key=pinhole_px.get)
        reasons["st"] = (f"a single pinhole would leave {pinhole_px[worst]:.1f} px of parallax ({worst}, depth extent "
                         f"{raw_half[SLAB_AXES[worst][0]]:.3f} m); {st[0]}x{st[1]} keeps half an st cell's parallax "
                         f"within {P:g} px on the slabs that set the resolution ({', '.join(res_slabs)})")

    # -- diffuse channel (`ratio_cos_errors`) ----------------------------------------------
    moving = any(len(p) > 1 and np.ptp(p, axis=0).max() > 1e-6 * max(1.0, float(half.max())) for p in lights["positions"].values())
    radius = model_radius(raw_half)
    light_slabs = [s for s in slabs if light_margin[s]] or slabs
    ratio_err = ratio_cos_errors(raw_half, {s: slab_geo[s] for s in light_slabs}, st) if st != [1, 1] else {}
    measures.update(lights_move=moving, ratio_cos_error=ratio_err or None, radius_m=radius)
    if not lit:
        diffuse = "ratio"
        reasons["diffuse"] = "no light ever reaches the model: the 1-byte ratio (never read)"
    elif st == [1, 1]:
        diffuse = "normal"
        reasons["diffuse"] = ("st 1x1 records the ratio for one light direction only (docs/design.md §3) and lights "
                              f"{'move relative to the model' if moving else 'reach it from elsewhere than the pinhole'}: "
                              "stored normals (2 bytes)")
    else:
        worst = max(ratio_err, key=ratio_err.get)
        if ratio_err[worst] > o.ratio_cos_error:
            diffuse = "normal"
            reasons["diffuse"] = (f"cos θ read along the light rays errs up to {ratio_err[worst]:.2f} ({worst}: st cell "
                                  f"direction and parallax over radius {radius:.3f} m) > {o.ratio_cos_error:g}: stored normals (2 bytes)")
        else:
            diffuse = "ratio"
            reasons["diffuse"] = (f"cos θ read along the light rays errs at most {ratio_err[worst]:.3f} "
                                  f"<= {o.ratio_cos_error:g}: the paper's ratio (1 byte)")
    reasons["depth"] = ("kept, 8 bits: the renderer orders objects and tests self and cast shadows by depth; "
                        "the fields format has no depth-less slab")

    bake = {"slabs": slabs, "uv": [int(x) for x in uv], "st": [int(x) for x in st], "diffuse": diffuse,
            "depth_bits": 8, "st_distance": float(o.st_distance)}
    codec, codec_reasons, est = choose_codec(bmin, bmax, bake, o)
    est.update(estimate_cost(bmin, bmax, bake, o, textured=bool(shape.get("textured", False))))
    reasons.update(codec_reasons)
    return {"instances": list(instances), "bake": bake, "codec": codec, "reasons": reasons,
            "measures": _jsonable(measures), "estimate": est}


def model_radius(raw_half) -> float:
    """A model's smallest radius, metres: its smallest half extent (3,) that is not flat (1 for
    an empty box)."""
    raw_half = np.asarray(raw_half, float)
    return float(min(x for x in raw_half if x > MIN_HALF_FRACTION * raw_half.max())) if raw_half.max() > 0 else 1.0


def ratio_cos_errors(raw_half, slabs: dict, st) -> dict:
    """Per slab (name → Slab; only its st plane's geometry counts), the error of cos θ that
    the 'ratio' channel read along a light ray may have with st (Ns, Nt) samples: between st
    samples it is the ratio of a neighbouring direction, w² / 8 for st cells w wide in tan (w =
    2 st_half / (min(st) D)), at a surface point displaced by the parallax z × w / 2 (z the
    model's half extent along the slab axis), whose normal differs by that over the model's
    smallest radius (`model_radius`). raw_half (3,): the mesh's half extents, metres. Stored
    normals come with the view lookup instead (docs/design.md §3.3)."""
    raw_half = np.asarray(raw_half, float)
    radius = model_radius(raw_half)
    out = {}
    for name, g in slabs.items():
        w = 2 * float(g.st_half.max()) / (min(st) * g.distance)
        out[name] = round(w * w / 8 + float(raw_half[SLAB_AXES[name][0]]) * w / 2 / radius, 4)
    return out


GIVEN_RATIO_COS_ERROR = 0.2
"""`given_diffuse`: the largest `ratio_cos_errors` at which a scene's own resolutions keep the
paper's ratio. Not `PlanOptions.ratio_cos_error` (0.05): that one bounds the planner's own
plans, whose st plane lies at 16 × the half extent (narrower st cells); at a scene's own st
plane (2 ×, the paper's) every curved model of the benchmark is above 0.05. Measured there
(docs/edges-study.md §7, 24 frames, numpy reference): the limbs (0.28–0.91) gain 1.2–4.2 dB
each with stored normals and the spot's shadow IoU 0.869 → 0.939, for +13.5 MB raw; head and
bodies (0.09–0.14) 0.0–0.3 dB for +58.7 MB, the upper column (0.15) −0.1 dB. Fitted to that
scene: on the corpus (README) the models it keeps on the ratio lose with normals, but of those
it gives normals only light_between's pillar gains (+6.0 dB); room's torus and tilted's three
lose 0.2–0.6 dB."""


def given_diffuse(bmin, bmax, bake: dict) -> tuple[str, str]:
    """The diffuse channel that a model's own bake settings call for ("model no more than a
    scene needs"), and why: bake (slabs, st, st_distance: a scene file's, as `_given` reads
    them), bmin, bmax (3,) the mesh's bounds, model frame, metres. 'normal' with st 1×1 (one st
    sample records the ratio for one light direction) or where the largest `ratio_cos_errors`
    over its slabs exceeds GIVEN_RATIO_COS_ERROR; 'ratio' (the paper's, 1 byte less) otherwise.
    Every slab counts (no survey: any may be read along a light ray)."""
    bmin, bmax = np.asarray(bmin, float), np.asarray(bmax, float)
    st = [int(x) for x in bake["st"]]
    if st == [1, 1]:
        return "normal", "st 1x1 records the ratio for one light direction only (docs/design.md §3.3): stored normals"
    center, half = model_box(bmin, bmax)
    err = ratio_cos_errors((bmax - bmin) / 2, make_slabs(center, half, bake["slabs"], (1, 1), st, bake.get("st_distance", 2.0)), st)
    worst = max(err, key=err.get)
    if err[worst] > GIVEN_RATIO_COS_ERROR:
        return "normal", (f"cos θ read along the light rays errs up to {err[worst]:.2f} ({worst}) > {GIVEN_RATIO_COS_ERROR:g} "
                          "at these st: stored normals (2 bytes)")
    return "ratio", f"cos θ read along the light rays errs at most {err[worst]:.2f} <= {GIVEN_RATIO_COS_ERROR:g}: the ratio (1 byte)"


def estimate_cost(bmin, bmax, bake: dict, options: PlanOptions, *, textured: bool = False) -> dict:
    """Bake seconds (rays / the bake rate) and the bake's memory for one model: 'kept_mb' its
    stored fields (held until the container is written), 'transient_mb' what its largest slab
    takes beyond them while it is baked: its quantisation arrays and one ray batch."""
    from lftools.fields.bake import BATCH_RAYS

    center, half = model_box(bmin, bmax)
    slabs = make_slabs(center, half, bake["slabs"], bake["uv"], bake["st"], bake.get("st_distance", 2.0))
    rays = sum(s.rays for s in slabs.values())
    bpr = 3 + (1 if bake.get("diffuse", "ratio") == "ratio" else 2) + (1 if bake.get("depth_bits", 8) <= 8 else 2)
    rate = options.bake_mrays_per_s_textured if textured else options.bake_mrays_per_s
    biggest = max(s.rays for s in slabs.values())
    batch = options.bake_batch_bytes_per_ray_textured if textured else options.bake_batch_bytes_per_ray
    return {"bake_s": rays / (rate * 1e6), "kept_mb": rays * bpr / 1e6,
            "transient_mb": (biggest * options.bake_quantize_bytes_per_ray + min(biggest, BATCH_RAYS) * batch) / 1e6}


def bake_peak_mb(models: dict, options: PlanOptions, key: str = "estimate") -> float:
    """Peak resident memory of `lftools bake`, MB: the process before its first ray, every
    model's stored fields (the stage writes the container at the end) and the largest
    transient of one model's slab."""
    ests = [m[key] for m in models.values()]
    if not ests:
        return options.bake_base_mb
    return options.bake_base_mb + sum(e["kept_mb"] for e in ests) + max(e["transient_mb"] for e in ests)


def slab_parallax_px(raw_half, slab, st, px_per_m: float) -> list:
    """Half an st cell's parallax on screen, pixels, per st axis: z × st_half / (N D) × px/m,
    z the model's half extent along the slab axis (st 1×1: the pinhole case, not this)."""
    z = float(np.asarray(raw_half)[slab.axis])
    return [round(z * float(slab.st_half[j]) / (st[j] * slab.distance) * px_per_m, 3) for j in range(2)]


def given_measures(bmin, bmax, bake: dict, measures: dict) -> dict:
    """uv samples per pixel and st parallax (pixels) of given bake settings, at the model's
    measured scale on screen: the plan's two budgets, evaluated for the settings it replaces."""
    bmin, bmax = np.asarray(bmin, float), np.asarray(bmax, float)
    center, half = model_box(bmin, bmax)
    ppm = measures["px_per_m"]
    slabs = make_slabs(center, half, bake["slabs"], bake["uv"], bake["st"], bake.get("st_distance", 2.0))
    out = {"samples_per_pixel": {}, "parallax_px": {}}
    for s in measures.get("resolution_slabs", []):
        if s not in slabs:
            continue
        g = slabs[s]
        out["samples_per_pixel"][s] = [round(g.uv_res[j] / (2 * g.uv_half[j] * ppm), 3) for j in range(2)]
        out["parallax_px"][s] = slab_parallax_px((bmax - bmin) / 2, g, list(bake["st"]), ppm) if tuple(bake["st"]) != (1, 1) else None
    return out


def estimate_bytes(bmin, bmax, bake: dict, codec: dict | None = None) -> dict:
    """Rays, raw bytes (the paper's 5 B a ray, and as stored) and, for a codec, the
    fixed-length VQ bytes (codebook K × dim + index N_vectors × ceil(log2 K) bit)."""
    center, half = model_box(bmin, bmax)
    slabs = make_slabs(center, half, bake["slabs"], bake["uv"], bake["st"], bake.get("st_distance", 2.0))
    rays = sum(s.rays for s in slabs.values())
    bpr = 3 + (1 if bake.get("diffuse", "ratio") == "ratio" else 2) + (1 if bake.get("depth_bits", 8) <= 8 else 2)
    out = {"rays": int(rays), "bytes_per_ray": bpr, "raw_mb": rays * 5 / 1e6, "stored_mb": rays * bpr / 1e6}
    if codec is not None:
        bu, bv, bs, bt = codec["block"]
        vectors = sum(math.ceil(s.st_res[0] / bs) * math.ceil(s.st_res[1] / bt) * math.ceil(s.uv_res[0] / bu)
                      * math.ceil(s.uv_res[1] / bv) for s in slabs.values())
        k = int(codec["codewords"])
        dim = bu * bv * bs * bt * bpr
        vq = rays * bpr if k == 0 else k * dim + vectors * index_bits(k) / 8
        out.update(vectors=int(vectors), dim=int(dim), vq_total_mb=vq / 1e6)
    return out


def choose_codec(bmin, bmax, bake: dict, options: PlanOptions) -> tuple[dict, dict, dict]:
    """Block shape and codebook size (0 = raw) for a model's bake settings; with reasons and the estimate."""
    o = options
    ns, nt = bake["st"]
    block = [2, 2, 2 if ns >= o.block_st_min else 1, 2 if nt >= o.block_st_min else 1]
    reasons = {"block": (f"(2, 2) uv samples; st axes with at least {o.block_st_min} samples blocked by 2 "
                         f"(the paper's 80-dim vectors at st 32, 20-dim at 16x8): st {ns}x{nt} → {tuple(block)}")}
    est = estimate_bytes(bmin, bmax, bake, {"block": block, "codewords": 0})
    raw = est["rays"] * est["bytes_per_ray"]
    k = 1 << int(math.floor(math.log2(max(est["vectors"] / o.vectors_per_codeword, 1))))
    k = min(k, o.max_codewords)
    dim = est["dim"]
    if k < o.min_codewords:
        reasons["codewords"] = (f"{est['vectors']} vectors give a codebook of {k} (< {o.min_codewords}) at "
                                f"{o.vectors_per_codeword} vectors a codeword: VQ does not pay, stored raw")
        k = 0
    elif k * dim >= o.raw_codebook_fraction * raw:
        reasons["codewords"] = (f"codebook {k} × {dim} B would be {k * dim / raw:.0%} of the raw {raw / 1e6:.2f} MB "
                                f"(>= {o.raw_codebook_fraction:.0%}): stored raw")
        k = 0
    else:
        reasons["codewords"] = (f"{est['vectors']} vectors of {dim} B: {k} codewords ({est['vectors'] / k:.0f} vectors each, "
                                f"at least {o.vectors_per_codeword}; at most {o.max_codewords}); codebook {k * dim / raw:.1%} of raw")
    codec = {"block": block, "codewords": int(k)}
    return codec, reasons, estimate_bytes(bmin, bmax, bake, codec)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return round(float(x), 6)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


TOTAL_KEYS = ("rays", "raw_mb", "stored_mb", "vq_total_mb", "bake_s")


def _totals(models: dict, options: PlanOptions, key: str = "estimate") -> dict:
    out = {k: (int if k == "rays" else float)(sum(m[key].get(k, 0) for m in models.values())) for k in TOTAL_KEYS}
    out["bake_peak_mb"] = bake_peak_mb(models, options, key)
    return out


def mesh_shape(mesh) -> dict:
    """`shape_of` a MeshData, plus 'textured' (a texture image: the bake takes the numpy path)."""
    out = shape_of(mesh.vertices, mesh.triangles)
    out["textured"] = bool(mesh.texture is not None and mesh.colors is None)
    return out


def survey(scene: Scene, bounds: dict, options: PlanOptions = PlanOptions(), meshes: dict | None = None) -> dict:
    """What the camera and the lights see of every model over the animation (the expensive
    part of a plan, kept apart so that the closed loop re-plans without repeating it);
    meshes (model name → MeshData): the screen scale is taken where camera rays hit them."""
    instances = {}
    for ob in scene.frames[0].objects:
        instances.setdefault(ob.model, []).append(ob.name)
    return {"cams": camera_samples(scene, bounds, step_px=options.ray_step_px, near_m=options.near_m, meshes=meshes),
            "lights": light_samples(scene, bounds, grid=options.light_grid, spot_margin_deg=options.spot_margin_deg),
            "instances": instances}


def _given(model) -> dict:
    b = model.bake
    return {"slabs": list(b.slabs), "uv": list(b.uv), "st": list(b.st), "diffuse": b.diffuse, "depth_bits": b.depth_bits,
            "st_distance": b.st_distance}


def plan_scene(scene: Scene, bounds: dict, *, options: PlanOptions = PlanOptions(), shapes: dict | None = None,
               offsets: dict | None = None, seen: dict | None = None) -> dict:
    """The plan document (formats/plan.md) of a scene: per model its settings, reasons,
    measures and size estimate, the same estimate for the scene's own settings, and totals.

    bounds: model name → (bmin, bmax), model frame, metres (the meshes' bounds); shapes:
    model name → `mesh_shape` of its mesh (default: judged from the bounds); offsets: model
    name → dB added to the target for that model's budgets (the closed loop's refinements,
    lftools/plan/loop.py); seen: a `survey` of this scene (computed when not given).
    Rule only: nothing is baked or rendered here.
    """
    sv = seen or survey(scene, bounds, options)
    shapes, offsets = shapes or {}, offsets or {}
    models = {}
    for name in scene.models:
        if name not in bounds:
            continue
        opt = options if not offsets.get(name) else replace(options, target_psnr_db=options.target_psnr_db + offsets[name])
        m = plan_model(name, *bounds[name], sv["cams"][name], sv["lights"][name], opt, instances=sv["instances"].get(name, ()),
                       shape=shapes.get(name))
        m["offset_db"] = round(float(offsets.get(name, 0.0)), 3)
        given = scene.models[name]
        gb = _given(given)
        m["given"] = {"bake": gb, "codec": {"block": list(given.codec.block), "codewords": int(given.codec.codewords)}}
        m["given"]["estimate"] = estimate_bytes(*bounds[name], gb, m["given"]["codec"])
        m["given"]["estimate"].update(estimate_cost(*bounds[name], gb, options, textured=bool((shapes.get(name) or {}).get("textured"))))
        m["given"]["measures"] = given_measures(*bounds[name], gb, m["measures"])
        models[name] = m
    return {"format": PLAN_FORMAT, "version": PLAN_VERSION, "scene_name": scene.name,
            "target_psnr_db": options.target_psnr_db, "options": asdict(options),
            "models": models, "totals": _totals(models, options),
            "given_totals": _totals({k: m["given"] for k, m in models.items()}, options)}


# ---------------------------------------------------------------------------------------
# Budgets


class BudgetError(ConfigError):
    """A plan needs more than the budget (--max-mb): one line naming the models that need the
    most and what they would get at the cap."""


def offset_at_cap(plan_at, cap_mb: float, *, lo: float = -40.0, hi: float = 0.0, iters: int = 24) -> float:
    """The largest common dB offset (≤ hi) whose plan fits `cap_mb` raw MB: bisection on
    plan_at(offset) → plan, whose raw MB grows with the offset. lo if even that does not fit."""
    if plan_at(hi)["totals"]["raw_mb"] <= cap_mb:
        return hi
    if plan_at(lo)["totals"]["raw_mb"] > cap_mb:
        return lo
    for _ in range(iters):
        mid = (lo + hi) / 2
        if plan_at(mid)["totals"]["raw_mb"] <= cap_mb:
            lo = mid
        else:
            hi = mid
    return lo


def budget_message(plan: dict, capped: dict | None, cap_mb: float, *, measured_db: float | None = None, top: int = 3) -> str:
    """One line: the plan's raw MB against the cap, the `top` models needing the most (their
    uv, st and MB) and what they would get at the cap (the plan `capped`, or nothing fits)."""
    t = plan["totals"]["raw_mb"]
    need = sorted(plan["models"].items(), key=lambda kv: -kv[1]["estimate"]["raw_mb"])[:top]

    def fmt(b, mb):
        return f"uv {b['uv'][0]}x{b['uv'][1]} st {b['st'][0]}x{b['st'][1]} {len(b['slabs'])} slab(s) {mb:.0f} MB"

    parts = []
    for name, m in need:
        s = f"{name} {fmt(m['bake'], m['estimate']['raw_mb'])}"
        if capped is not None:
            c = capped["models"][name]
            s += f" -> {fmt(c['bake'], c['estimate']['raw_mb'])}"
        parts.append(s)
    at_cap = ("nothing fits the cap" if capped is None else
              f"at the cap: {capped['totals']['raw_mb']:.0f} MB"
              + (f", measured {measured_db:.1f} dB" if measured_db is not None else
                 f", budgets {_common_offset(capped):+.1f} dB"))
    return (f"plan for {plan['target_psnr_db']:g} dB needs {t:.0f} MB raw > --max-mb {cap_mb:g}; most: "
            + "; ".join(parts) + f"; {at_cap} (raise --max-mb or lower --target-psnr)")


def check_budget(plan: dict, plan_at, cap_mb: float | None) -> None:
    """Raise BudgetError when `plan` (by rule, unmeasured) is over `cap_mb` raw MB; the message
    names what the biggest models would get at the cap: plan_at(offset) → the plan with that
    common dB offset on every model (`offset_at_cap` finds the one that fits)."""
    if cap_mb is None or plan["totals"]["raw_mb"] <= cap_mb:
        return
    d = offset_at_cap(plan_at, cap_mb)
    capped = plan_at(d)
    raise BudgetError(budget_message(plan, capped if capped["totals"]["raw_mb"] <= cap_mb else None, cap_mb))


def _common_offset(plan: dict) -> float:
    offs = [m.get("offset_db", 0.0) for m in plan["models"].values()]
    return float(min(offs)) if offs else 0.0


# ---------------------------------------------------------------------------------------
# The derived scene document


def planned_document(doc: dict, plan: dict, *, scene_dir, out_dir) -> dict:
    """A copy of the scene document `doc` (read from `scene_dir`) with every planned model's
    bake and codec settings replaced by the plan's, and mesh paths rewritten relative to
    `out_dir`, where the derived scene file will be written (paths are relative to the scene
    file, formats/scene.md). Pure: only path strings are computed."""
    new = copy.deepcopy(doc)
    src, dst = os.path.abspath(str(scene_dir)), os.path.abspath(str(out_dir))
    for name, m in new["models"].items():
        if "mesh" in m:
            mesh = m["mesh"]
            full = mesh if os.path.isabs(mesh) else os.path.normpath(os.path.join(src, mesh))
            m["mesh"] = os.path.relpath(full, dst).replace(os.sep, "/")
        p = plan["models"].get(name)
        if p is not None:
            m["bake"] = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in p["bake"].items()}
            m["codec"] = {"block": list(p["codec"]["block"]), "codewords": int(p["codec"]["codewords"])}
    new["name"] = f"{doc.get('name', 'scene')} (planned for {plan['target_psnr_db']:g} dB)"
    return new


# ---------------------------------------------------------------------------------------
# A second scene of another kind


def static_far_variant(doc: dict, *, resolution_scale: float = 0.5) -> dict:
    """The benchmark document changed in kind (the [adaptive] issue's second scene): the
    camera stays where it is in frame 0 and renders at `resolution_scale` × the resolution
    (every object smaller on screen), and the lights stay as in frame 0 (they never move or
    change). The figure still walks. A planner should answer with lower uv and st, and with
    no slab that only the moving lights or camera used to need."""
    new = copy.deepcopy(doc)
    w, h = new["camera"].get("resolution", [320, 240])
    new["camera"]["resolution"] = [max(1, int(round(w * resolution_scale))), max(1, int(round(h * resolution_scale)))]
    for fr in new.get("frames", []):
        fr.pop("camera", None)
        fr.pop("lights", None)
    new["name"] = f"{doc.get('name', 'scene')}, static camera at {resolution_scale:g}x resolution, static lights"
    return new


# ---------------------------------------------------------------------------------------
# The plan file (formats/plan.md)


class PlanError(ValueError):
    """A plan file cannot be read; the message names the file and what is wrong."""


def write_plan(path, plan: dict) -> None:
    """Write a plan document as JSON, atomically."""
    import json

    from lftools.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(plan, indent=1, ensure_ascii=False) + "\n")


def read_plan(path) -> dict:
    """Read a plan file and check its format name, version and per-model fields."""
    import json
    from pathlib import Path

    name = Path(path).name
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as e:
        raise PlanError(f"{name}: cannot read: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise PlanError(f"{name}: not a JSON file: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != PLAN_FORMAT:
        raise PlanError(f"{name}: not an {PLAN_FORMAT} file (format is {doc.get('format') if isinstance(doc, dict) else None!r})")
    if doc.get("version") not in READABLE_VERSIONS:
        raise PlanError(f"{name}: {PLAN_FORMAT} version {doc.get('version')} is not supported "
                        f"(this lftools reads {', '.join(map(str, READABLE_VERSIONS))})")
    for m, entry in doc.get("models", {}).items():
        for key in ("bake", "codec", "reasons", "estimate"):
            if key not in entry:
                raise PlanError(f"{name}: models.{m}.{key}: missing required field")
    return doc
