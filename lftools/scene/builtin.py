"""The benchmark scene: the analogue of the paper's room with a girl (its Figure 7, Table 1).

`build_benchmark()` returns the scene document (formats/scene.md) and the meshes, all in
memory; the `scene` stage (pipelines/scene.py) writes them as ``meshes/*.ply`` and
``scene.toml``. Everything is procedural and deterministic (no random numbers).

The figure
    Thirteen rigid objects of eight models, the paper's parts: head, upper_body, lower_body,
    upper_arm_{l,r}, forearm_{l,r} (forearm with hand), thigh_{l,r}, crus_{l,r},
    foot_{l,r}. ``_l`` is the girl's left, on world +x at rest (she faces +z at rest).
    Each model's mesh sits in its own model frame with its proximal joint at the origin,
    so that a pose rotation turns the part about its joint. Limbs are modelled along model
    +x (joint at x = 0, the distal end at +x): with the slab conventions of lftools/fields/slabs.py
    the in-plane u axis of the four side slabs (±y, ±z) is then x, so the paper's 64×32 uv
    has its 64 samples along the limb. The slab at the joint end (-x) is omitted (hidden by
    the parent part). Trunk and head are modelled y up.
    The animation is a walk: per frame, joint angles (hips, knees, ankles, shoulders, elbows,
    waist, neck) drive forward kinematics over `SKELETON`; the root (lower_body) follows a
    straight path across the room, and its height is set so that the lower foot touches
    the floor.

The room (6 m × 6 m × 3 m, floor at y = 0, centred on x = z = 0)
    Four walls (one model ``wall``, 6 × 3 m, 2:1 like its 1024×512 uv), floor and ceiling
    (one model ``ceiling_floor``, 6 × 6 m), two columns, each a lower column (shaft,
    ``lower_column``) and an upper column (capital, ``upper_column``).
    Flat models are one slab facing into the room with st 1×1 and ``diffuse = "normal"``
    (docs/design.md §3: a 1×1 st grid records the ratio for one light direction only).

Stored normals for the limbs
    Upper arm, forearm, thigh, crus and foot store the shading normal instead of the ratio
    (``diffuse = "normal"``, 6 B per ray): at the paper's st their ratio read along a light
    ray errs by 0.28–0.91 in cos θ, above `lftools.plan.planner.GIVEN_RATIO_COS_ERROR`
    (`given_diffuse`, the rule these settings follow); head, bodies and upper column keep
    the paper's ratio (0.09–0.15). Measured on this scene (docs/edges-study.md §7): the spot's
    shadow IoU 0.869 → 0.939 and the limbs +1.2 to +4.2 dB for +13.5 MB raw.

Foot and forearm (issue [edges]: every model ≥ 25 dB within +25% raw over Table 1)
    The foot at the paper's uv 16² rendered 23.7 dB (24 frames, from the fields); at uv 32²
    28.2 dB for +8.3 MB stored. The forearm's st 32×16 (the paper's) is more than the scene
    needs: at st 24×12 it renders 33.3 dB (33.1 at 32×16) and saves 16.1 MB, which pays for
    the foot. Stored, 458.8 MB against 466.6 MB before (+22.0% over the paper's 376.2 MB raw;
    README "Foot and forearm" has the table, the command and the variants tried).

Mapping to the paper's Table 1 rows (bake settings default to the table)
    Head, Upper body, Lower body, Upper arm, Forearm & hand, Thigh, Crus, Foot: one model
    each, shared by left and right instances, as the paper's 17.98 MB total implies.
    Head 5 slabs (no -y: the neck), upper body 5 (no -y), lower body 4 (-x, +y, ±z), limbs
    5 (no +x: the distal end, which hangs down), foot 6. The omitted sides are the ones that
    neither the camera nor a light ever uses (measured with `lftools.plan.planner.slab_usage`): the
    overhead lights read shadows from the sides that face up — the lower body's +y and the
    limbs' joint end -x — although the camera never sees them. Wall: the paper's 4 plane pairs are its 4 walls; here one model with
    one slab, instanced 4 times. Ceiling & floor: the paper's 2 plane pairs; here one model
    with one slab, instanced twice (so the ceiling carries the floor's tiles). Lower column:
    4 slabs (±y, ±z: the sides of the shaft, along model x), st 1×1, stored raw
    (codewords 0, the paper's compression rate 1). Upper column: 32×32 / 16×16; the table
    says 4 plane pairs but its raw size (6.55 MB = 5 × 32² × 16² × 5 B) is 5 slabs: the
    capital's 4 sides and its underside, which the camera below sees; its top touches the
    ceiling. Codecs: vector dimension 80 → block (2,2,2,2), 20 → (2,2,1,1); the paper's 16
    for flat models (4 samples of 4 bytes, no depth) has no 5-channel block, (2,2,1,1) is
    the nearest.

Raw size, 5 B per ray, MB = 1e6 B (`lftools info`), against Table 1's "Raw Data"
    Equal: upper body 104.86, lower body 83.89, upper column 6.55. Head 104.86
    against 125.83: the table's raw is 6 slabs although it lists 5 plane pairs; 5 here (no
    neck side). Limbs 6.55 / 26.21 against 5.57 / 21.10 (upper arm and crus / thigh): the
    paper's are about 4.25 slabs, i.e. its end slab was coarser than 64×32; one uv
    resolution per model here. Foot 7.86 against 1.97 (uv 32², 4× the paper's rays) and
    forearm 14.75 against 21.10 (st 24×12): see "Foot and forearm" above. Flat rows: the
    paper's wall 2.10, lower column 0.13 and ceiling & floor 2.10 are exactly plane pairs ×
    Nu × Nv × 1 byte (4 × 1024 × 512, 4 × 512 × 64, 2 × 1024 × 1024); here 5 B per ray and
    one instanced slab give wall 2.62, ceiling_floor 5.24, lower column (4 slabs) 0.66.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lftools.scene.meshes import MeshData

ROOM_WIDTH = 6.0
"""Room extent along x and z, metres (the walls are at ±ROOM_WIDTH / 2)."""
ROOM_HEIGHT = 3.0
"""Floor at y = 0, ceiling at y = ROOM_HEIGHT, metres."""
FRAMES = 24
"""Animation length: two gait cycles."""
GAIT_CYCLES = 2.0
"""Full walk cycles (two steps each) over the animation."""
PATH_START = (-1.3, -1.1)
"""(x, z) of the figure's root at frame 0, metres."""
PATH_END = (1.0, 0.1)
"""(x, z) of the figure's root at the last frame (a step is about 0.6 m)."""
RESOLUTION = (320, 240)
"""Camera (width, height) in pixels, as in the paper."""

SKIN = (0.86, 0.64, 0.52)
HAIR = (0.28, 0.15, 0.07)
SHIRT = ((0.80, 0.14, 0.16), (0.93, 0.89, 0.78))
SHORTS = (0.18, 0.28, 0.55)
STOCKING = ((0.95, 0.95, 0.92), (0.12, 0.14, 0.32))
SHOE = (0.70, 0.10, 0.12)

# Bake and codec settings from the paper's Table 1 (see the module docstring), except the
# foot's uv (32² for 16²) and the forearm's st (24×12 for 32×16): "Foot and forearm".
_ALL = ["+x", "-x", "+y", "-y", "+z", "-z"]
_LIMB = ["-x", "+y", "-y", "+z", "-z"]
BAKE = {
    "head": {"slabs": ["+x", "-x", "+y", "+z", "-z"], "uv": [64, 64], "st": [32, 32]},
    "upper_body": {"slabs": ["+x", "-x", "+y", "+z", "-z"], "uv": [64, 64], "st": [32, 32]},
    "lower_body": {"slabs": ["-x", "+y", "+z", "-z"], "uv": [64, 64], "st": [32, 32]},
    "upper_arm": {"slabs": _LIMB, "uv": [64, 32], "st": [16, 8], "diffuse": "normal"},
    "forearm": {"slabs": _LIMB, "uv": [64, 32], "st": [24, 12], "diffuse": "normal"},
    "thigh": {"slabs": _LIMB, "uv": [64, 32], "st": [32, 16], "diffuse": "normal"},
    "crus": {"slabs": _LIMB, "uv": [64, 32], "st": [16, 8], "diffuse": "normal"},
    "foot": {"slabs": _ALL, "uv": [32, 32], "st": [16, 16], "diffuse": "normal"},
    "wall": {"slabs": ["+z"], "uv": [1024, 512], "st": [1, 1], "diffuse": "normal"},
    "lower_column": {"slabs": ["+y", "-y", "+z", "-z"], "uv": [512, 64], "st": [1, 1], "diffuse": "normal"},
    "upper_column": {"slabs": ["+x", "-x", "-y", "+z", "-z"], "uv": [32, 32], "st": [16, 16]},
    "ceiling_floor": {"slabs": ["+z"], "uv": [1024, 1024], "st": [1, 1], "diffuse": "normal"},
}
CODEC = {
    "head": ([2, 2, 2, 2], 16384), "upper_body": ([2, 2, 2, 2], 16384), "lower_body": ([2, 2, 2, 2], 16384),
    "upper_arm": ([2, 2, 1, 1], 8192), "forearm": ([2, 2, 1, 1], 16384), "thigh": ([2, 2, 1, 1], 16384),
    "crus": ([2, 2, 1, 1], 8192), "foot": ([2, 2, 1, 1], 4096), "wall": ([2, 2, 1, 1], 16384),
    "lower_column": ([2, 2, 1, 1], 0), "upper_column": ([2, 2, 1, 1], 8192), "ceiling_floor": ([2, 2, 1, 1], 16384),
}
TEXTURE = {
    # solid textures (lftools/scene/meshes.py), evaluated in model coordinates
    "wall": {"kind": "stripes", "scale": 0.25, "axis": 0, "colors": [[1.0, 1.0, 1.0], [0.78, 0.82, 0.92]]},
    "ceiling_floor": {"kind": "checker", "scale": 0.5, "colors": [[1.0, 1.0, 1.0], [0.32, 0.28, 0.26]]},
    "upper_column": {"kind": "checker", "scale": 0.1, "colors": [[1.0, 1.0, 1.0], [0.55, 0.5, 0.45]]},
}


# ---------------------------------------------------------------------------------------
# Rotations


def rot(axis: str, deg: float) -> np.ndarray:
    """(3,3) right-handed rotation by `deg` degrees about 'x', 'y' or 'z'."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def quaternion(r: np.ndarray) -> list[float]:
    """Unit quaternion [w, x, y, z] of a (3,3) rotation (Shepperd's method), w >= 0."""
    m = np.asarray(r, np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = 2 * math.sqrt(1 + tr)
        q = [s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * math.sqrt(1 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = s / 4
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q) / np.linalg.norm(q)
    return [float(x) for x in (q if q[0] >= 0 else -q)]


# ---------------------------------------------------------------------------------------
# Mesh builders (numpy only)


def vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(V,3) unit vertex normals: area-weighted mean of the adjacent face normals."""
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def revolve(pos, ra, rb, n_around: int, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed surface around a coordinate axis with elliptical cross-sections.

    pos: (m,) positions along `axis` (non-decreasing); ra, rb: (m,) semi-axes along the
    two other axes in increasing order (x → (y, z), y → (x, z), z → (x, y));
    the first and last radius must be 0 (the poles). Returns vertices (V,3), outward
    triangles (F,3).
    """
    pos, ra, rb = (np.asarray(a, np.float64) for a in (pos, ra, rb))
    a0, a1 = {0: (1, 2), 1: (0, 2), 2: (0, 1)}[axis]
    phi = np.arange(n_around) * (2 * np.pi / n_around)
    rings = np.zeros((len(pos) - 2, n_around, 3))
    rings[..., axis] = pos[1:-1, None]
    rings[..., a0] = ra[1:-1, None] * np.cos(phi)
    rings[..., a1] = rb[1:-1, None] * np.sin(phi)
    poles = np.zeros((2, 3))
    poles[:, axis] = pos[[0, -1]]
    v = np.concatenate([poles[:1], rings.reshape(-1, 3), poles[1:]])
    m, n = len(pos) - 2, n_around
    idx = 1 + np.arange(m * n).reshape(m, n)
    nxt = np.roll(idx, -1, axis=1)
    last = len(v) - 1
    tris = [np.stack([np.zeros(n, int), nxt[0], idx[0]], 1)]
    tris += [np.stack([idx[:-1], nxt[:-1], nxt[1:]], -1).reshape(-1, 3), np.stack([idx[:-1], nxt[1:], idx[1:]], -1).reshape(-1, 3)]
    tris += [np.stack([np.full(n, last), idx[-1], nxt[-1]], 1)]
    f = np.concatenate(tris).astype(np.int64)
    # orient outward: the signed volume of a closed outward surface is positive
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum()
    if vol < 0:
        f = f[:, ::-1].copy()
    return v, f


def grid_plane(sx: float, sy: float, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """A plane in z = 0 facing +z, centred at the origin, nx × ny quads."""
    xs, ys = np.linspace(-sx / 2, sx / 2, nx + 1), np.linspace(-sy / 2, sy / 2, ny + 1)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    v = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1)
    idx = np.arange(v.shape[0]).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int64)


def frustum(bottom: float, top: float, height: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A square frustum, y from 0 to `height`, side `bottom` at y = 0 and `top` at the top.

    Each face has its own n × n grid of vertices, so that vertex normals are face normals.
    Returns vertices, triangles, normals.
    """
    hb, ht = bottom / 2, top / 2
    c = lambda x, y, z: np.array([x, y, z], np.float64)
    faces = [  # corners p00, p10, p11, p01 counter-clockwise seen from outside
        (c(-hb, 0, hb), c(hb, 0, hb), c(ht, height, ht), c(-ht, height, ht)),  # +z
        (c(hb, 0, -hb), c(-hb, 0, -hb), c(-ht, height, -ht), c(ht, height, -ht)),  # -z
        (c(hb, 0, hb), c(hb, 0, -hb), c(ht, height, -ht), c(ht, height, ht)),  # +x
        (c(-hb, 0, -hb), c(-hb, 0, hb), c(-ht, height, ht), c(-ht, height, -ht)),  # -x
        (c(-hb, 0, -hb), c(hb, 0, -hb), c(hb, 0, hb), c(-hb, 0, hb)),  # -y (underside)
        (c(-ht, height, ht), c(ht, height, ht), c(ht, height, -ht), c(-ht, height, -ht)),  # +y
    ]
    vs, fs, ns = [], [], []
    t = np.linspace(0, 1, n + 1)
    a, b = np.meshgrid(t, t, indexing="ij")
    a, b = a.ravel()[:, None], b.ravel()[:, None]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    q0, q1, q2, q3 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    for p00, p10, p11, p01 in faces:
        v = (1 - a) * (1 - b) * p00 + a * (1 - b) * p10 + a * b * p11 + (1 - a) * b * p01
        nrm = np.cross(p10 - p00, p01 - p00)
        nrm /= np.linalg.norm(nrm)
        off = sum(len(x) for x in vs)
        vs.append(v)
        fs.append(off + np.concatenate([np.stack([q0, q1, q2], 1), np.stack([q0, q2, q3], 1)]))
        ns.append(np.tile(nrm, (len(v), 1)))
    return np.concatenate(vs), np.concatenate(fs).astype(np.int64), np.concatenate(ns)


def _smooth_band(x, period, sharpness=3.0):
    """Soft square wave in [0, 1] of period `period` (1 on the first half period)."""
    return 0.5 + 0.5 * np.tanh(sharpness * np.sin(2 * np.pi * np.asarray(x) / period))


def _mix(c0, c1, w):
    w = np.asarray(w, np.float64)[..., None]
    return np.asarray(c0) * (1 - w) + np.asarray(c1) * w


def _capped(knots, ra_knots, rb_knots, n, over0, over1):
    """A body along an axis from knots[0] to knots[-1] with semi-axes interpolated between
    knots, closed by quarter-ellipse caps that reach `over0` before and `over1` beyond it.
    Returns pos, ra, rb (first and last radius 0: the poles)."""
    shaft = np.linspace(knots[0], knots[-1], n)
    ra_s, rb_s = np.interp(shaft, knots, ra_knots), np.interp(shaft, knots, rb_knots)
    c0, c1 = np.linspace(-np.pi / 2, 0, 7)[:-1], np.linspace(0, np.pi / 2, 7)[1:]
    pos = np.concatenate([knots[0] + over0 * np.sin(c0), shaft, knots[-1] + over1 * np.sin(c1)])
    ra = np.concatenate([ra_s[0] * np.cos(c0), ra_s, ra_s[-1] * np.cos(c1)])
    rb = np.concatenate([rb_s[0] * np.cos(c0), rb_s, rb_s[-1] * np.cos(c1)])
    ra[0] = rb[0] = ra[-1] = rb[-1] = 0.0
    return pos, ra, rb


def _mesh(v, f, colors, normals=None) -> MeshData:
    colors = np.clip(np.asarray(colors, np.float64), 0, 1)
    return MeshData(vertices=v, triangles=f, normals=vertex_normals(v, f) if normals is None else normals, colors=colors)


def make_head() -> MeshData:
    """Neck from y = 0 (the joint) and an ellipsoid head; hair, eyes and mouth in vertex colours."""
    yc, ax, ay, az = 0.165, 0.082, 0.112, 0.096
    neck_r, neck_top = 0.046, 0.10
    th = np.linspace(0.0, np.pi, 56)  # polar angle from the bottom of the ellipsoid
    y_head = yc - ay * np.cos(th)
    ys = np.concatenate([[0.0, 0.0], np.linspace(0.012, yc - ay, 4, endpoint=False), y_head[y_head >= yc - ay][1:]])
    e = np.sqrt(np.clip(1 - ((ys - yc) / ay) ** 2, 0, None))
    e[ys < yc - ay] = 0
    neck = np.where((ys <= neck_top) & (np.arange(len(ys)) > 0), neck_r, 0.0)
    ra, rb = np.maximum(neck, ax * e), np.maximum(neck, az * e)
    ra[-1] = rb[-1] = 0.0
    v, f = revolve(ys, ra, rb, 64, axis=1)
    ex, ey, ez = v[:, 0] / ax, (v[:, 1] - yc) / ay, v[:, 2] / az
    col = np.tile(SKIN, (len(v), 1))
    hair = (ey > 0.42 - 0.1 * np.clip(ez, 0, 1) ** 4) | ((ez < 0.05) & (ey > -0.45)) | ((np.abs(ex) > 0.9) & (ey > -0.1))
    col[hair] = HAIR
    for sx in (-1, 1):
        d = np.sqrt((ex - sx * 0.36) ** 2 + ((ey - 0.08) * 1.3) ** 2)
        front = ez > 0.7
        col[front & (d < 0.19)] = (0.95, 0.95, 0.95)
        col[front & (d < 0.12)] = (0.10, 0.20, 0.35)
    mouth = (ez > 0.7) & (np.abs(ex) < 0.26) & (ey > -0.55) & (ey < -0.44)
    col[mouth] = (0.72, 0.18, 0.20)
    return _mesh(v, f, col)


def make_upper_body() -> MeshData:
    """Torso from the waist joint (y = 0) to the shoulders; horizontal shirt stripes."""
    y = np.concatenate([[-0.03, -0.03], np.linspace(-0.025, 0.37, 62)])
    half_w = np.interp(y, [-0.03, 0.0, 0.12, 0.26, 0.37], [0.125, 0.125, 0.135, 0.158, 0.165])
    top = np.linspace(0, np.pi / 2, 9)[1:]
    y = np.concatenate([y, 0.37 + 0.085 * np.sin(top)])
    half_w = np.concatenate([half_w, 0.165 * np.cos(top)])
    half_w[0] = 0.0
    half_w[-1] = 0.0
    v, f = revolve(y, half_w, 0.62 * half_w, 48, axis=1)
    w = _smooth_band(v[:, 1] + 0.01, 0.06)
    col = _mix(SHIRT[0], SHIRT[1], w)
    collar = v[:, 1] > 0.425
    col[collar] = SHIRT[1]
    return _mesh(v, f, col)


def make_lower_body() -> MeshData:
    """Pelvis and shorts from y = +0.03 down to -0.24; a tartan in vertex colours, a belt."""
    y = np.concatenate([[0.03], np.linspace(0.03, -0.20, 36)])
    half_w = np.interp(-y, [-0.03, 0.0, 0.10, 0.20], [0.13, 0.135, 0.172, 0.168])
    bot = np.linspace(0, np.pi / 2, 8)[1:]
    y = np.concatenate([y, -0.20 - 0.045 * np.sin(bot)])
    half_w = np.concatenate([half_w, 0.168 * np.cos(bot)])
    half_w[0] = half_w[-1] = 0.0
    y = y[::-1]  # increasing axis positions
    half_w = half_w[::-1]
    v, f = revolve(y, half_w, 0.66 * half_w, 48, axis=1)
    phi = np.arctan2(v[:, 0] / 0.66, v[:, 2])
    w1 = _smooth_band(v[:, 1], 0.07, 2.0)
    w2 = _smooth_band(phi, 2 * np.pi / 12, 2.0)
    col = np.asarray(SHORTS) * (0.7 + 0.3 * w1)[:, None] * (0.75 + 0.25 * w2)[:, None]
    col[v[:, 1] > 0.0] = (0.35, 0.20, 0.10)  # belt
    return _mesh(v, f, col)


def make_limb(length, r0, r1, over0, over1, n_len, n_around, color_fn, bulge=0.0) -> MeshData:
    """A round limb along model +x, joint at x = 0, next joint at x = `length`."""
    knots = np.linspace(0, length, 9)
    r = r0 + (r1 - r0) * knots / length + bulge * np.sin(np.pi * knots / length) ** 2
    pos, ra, rb = _capped(knots, r, r, n_len, over0, over1)
    v, f = revolve(pos, ra, rb, n_around, axis=0)
    return _mesh(v, f, color_fn(v))


def make_upper_arm() -> MeshData:
    """Shoulder (x = 0) to elbow (x = UPPER_ARM); a striped sleeve, then skin."""
    def color(v):
        sleeve = _mix(SHIRT[0], SHIRT[1], _smooth_band(v[:, 0] + 0.01, 0.06))
        return np.where((v[:, 0] < 0.13)[:, None], sleeve, SKIN)
    return make_limb(UPPER_ARM, 0.048, 0.036, 0.048, 0.036, 34, 32, color)


def make_forearm() -> MeshData:
    """Elbow (x = 0) to wrist (x = FOREARM) and a flat hand beyond; a wristband.

    The hand is thin along model y, which the rest pose maps to the figure's lateral axis."""
    w = FOREARM
    knots = [0.0, w, w + 0.04, w + 0.10, w + 0.13]
    thick = [0.036, 0.026, 0.019, 0.017, 0.015]  # along y
    wide = [0.036, 0.030, 0.044, 0.042, 0.034]  # along z
    pos, ra, rb = _capped(knots, thick, wide, 40, 0.036, 0.035)
    v, f = revolve(pos, ra, rb, 32, axis=0)
    col = np.tile(SKIN, (len(v), 1))
    phi = np.arctan2(v[:, 2], v[:, 1])
    band = (v[:, 0] > w - 0.05) & (v[:, 0] < w - 0.015)
    col[band] = _mix((0.15, 0.35, 0.75), (0.95, 0.95, 0.92), _smooth_band(phi, 2 * np.pi / 8))[band]
    return _mesh(v, f, col)


def _stocking(v):
    return _mix(STOCKING[0], STOCKING[1], _smooth_band(v[:, 0], 0.06))


def make_thigh() -> MeshData:
    """Hip (x = 0) to knee (x = THIGH); shorts over the top, striped stockings below."""
    def color(v):
        shorts = np.asarray(SHORTS) * 0.85
        return np.where((v[:, 0] < 0.11)[:, None], shorts, _stocking(v))
    return make_limb(THIGH, 0.078, 0.052, 0.06, 0.052, 44, 32, color)


def make_crus() -> MeshData:
    """Knee (x = 0) to ankle (x = CRUS); striped stockings, a calf bulge."""
    return make_limb(CRUS, 0.050, 0.034, 0.045, 0.034, 40, 32, _stocking, bulge=0.008)


def make_foot() -> MeshData:
    """Ankle at the origin, y up, toes towards +z, flat sole at y = -ANKLE_HEIGHT; a shoe."""
    pos, ra, rb = _capped([-0.03, 0.04, 0.14], [0.040, 0.045, 0.042], [0.052, 0.047, 0.032], 22, 0.025, 0.035)
    v, f = revolve(pos, ra, rb, 32, axis=2)
    v[:, 1] -= 0.03
    v[:, 1] = np.maximum(v[:, 1], -ANKLE_HEIGHT)
    col = np.tile(SHOE, (len(v), 1))
    col[v[:, 1] < -ANKLE_HEIGHT + 0.012] = (0.95, 0.95, 0.92)  # sole
    strap = (np.abs(v[:, 2] - 0.06) < 0.015) & (v[:, 1] > -0.03)
    col[strap] = (0.95, 0.95, 0.92)
    return _mesh(v, f, col)


def make_wall() -> MeshData:
    """6 × 3 m in z = 0 facing +z, centred; wallpaper above a wooden dado, a rail between."""
    v, f = grid_plane(ROOM_WIDTH, ROOM_HEIGHT, 96, 48)
    h = v[:, 1] + ROOM_HEIGHT / 2  # height above the floor
    col = np.tile((0.80, 0.74, 0.60), (len(v), 1))
    col[h < 0.95] = (0.50, 0.34, 0.22)
    col[(h >= 0.95) & (h < 1.05)] = (0.30, 0.18, 0.10)
    col[h < 0.09] = (0.22, 0.14, 0.08)  # skirting board
    return _mesh(v, f, col, normals=np.tile([0.0, 0.0, 1.0], (len(v), 1)))


def make_ceiling_floor() -> MeshData:
    """6 × 6 m in z = 0 facing +z, centred; tiles come from the model's checker texture."""
    v, f = grid_plane(ROOM_WIDTH, ROOM_WIDTH, 48, 48)
    r = np.linalg.norm(v[:, :2], axis=1) / (ROOM_WIDTH / 2)
    col = _mix((0.86, 0.80, 0.70), (0.70, 0.62, 0.52), np.clip(r, 0, 1) ** 2)
    return _mesh(v, f, col, normals=np.tile([0.0, 0.0, 1.0], (len(v), 1)))


COLUMN_RADIUS = 0.13
SHAFT = 2.4
"""Height of the lower column (shaft); the upper column (capital) fills up to the ceiling."""


def make_lower_column() -> MeshData:
    """A fluted shaft along model +x from x = 0 (its base) to SHAFT; base ring darker."""
    x = np.concatenate([[0.0], np.linspace(0.0, SHAFT, 41), [SHAFT]])
    r = np.full(len(x), COLUMN_RADIUS)
    r[0] = r[-1] = 0.0
    r[(x < 0.16) & (r > 0)] = COLUMN_RADIUS + 0.02
    v, f = revolve(x, r, r, 64, axis=0)
    phi = np.arctan2(v[:, 2], v[:, 1])
    col = _mix((0.88, 0.86, 0.82), (0.62, 0.60, 0.57), _smooth_band(phi, 2 * np.pi / 16, 1.5))
    col[v[:, 0] < 0.16] = (0.45, 0.42, 0.40)
    return _mesh(v, f, col)


def make_upper_column() -> MeshData:
    """The capital: a flared square block, y from 0 to ROOM_HEIGHT - SHAFT - 0.005."""
    v, f, n = frustum(0.32, 0.52, ROOM_HEIGHT - SHAFT - 0.005, 8)
    col = np.tile((0.85, 0.82, 0.76), (len(v), 1))
    return _mesh(v, f, col, normals=n)


UPPER_ARM, FOREARM, THIGH, CRUS = 0.28, 0.245, 0.41, 0.37
"""Joint-to-joint lengths in metres (shoulder–elbow, elbow–wrist, hip–knee, knee–ankle)."""
ANKLE_HEIGHT = 0.08
"""Ankle joint above the sole, metres."""

MODEL_BUILDERS = {
    "head": make_head, "upper_body": make_upper_body, "lower_body": make_lower_body,
    "upper_arm": make_upper_arm, "forearm": make_forearm, "thigh": make_thigh, "crus": make_crus,
    "foot": make_foot, "wall": make_wall, "lower_column": make_lower_column,
    "upper_column": make_upper_column, "ceiling_floor": make_ceiling_floor,
}


# ---------------------------------------------------------------------------------------
# The skeleton and the walk


@dataclass(frozen=True)
class Part:
    """One rigid part of the figure.

    joint: its joint's position in the rest pose (world, figure at the origin facing +z);
    rest: (3,3) rotation model → world in the rest pose; parent: None for the root.
    """

    name: str
    model: str
    parent: str | None
    joint: tuple
    rest: np.ndarray

    def joint_in(self, parent: "Part") -> np.ndarray:
        """This part's joint in its parent's model frame (constant: the parts are rigid)."""
        return parent.rest.T @ (np.asarray(self.joint) - np.asarray(parent.joint))


WAIST_Y = 0.98
ARM_ABDUCTION = 6.0
"""Degrees the arms hang away from the body (the hands clear the hips)."""


def _skeleton() -> dict[str, Part]:
    down = rot("z", -90.0)  # model +x (along the limb) → world -y
    parts = [Part("lower_body", "lower_body", None, (0.0, WAIST_Y, 0.0), np.eye(3)),
             Part("upper_body", "upper_body", "lower_body", (0.0, WAIST_Y, 0.0), np.eye(3)),
             Part("head", "head", "upper_body", (0.0, WAIST_Y + 0.42, 0.0), np.eye(3))]
    for side, sx in (("l", 1.0), ("r", -1.0)):
        arm = rot("z", -90.0 + sx * ARM_ABDUCTION)
        shoulder = np.array([sx * 0.19, WAIST_Y + 0.37, 0.0])
        elbow = shoulder + arm @ [UPPER_ARM, 0, 0]
        hip = np.array([sx * 0.09, WAIST_Y - 0.12, 0.0])
        knee, ankle = hip - [0, THIGH, 0], hip - [0, THIGH + CRUS, 0]
        parts += [Part(f"upper_arm_{side}", "upper_arm", "upper_body", tuple(shoulder), arm),
                  Part(f"forearm_{side}", "forearm", f"upper_arm_{side}", tuple(elbow), arm),
                  Part(f"thigh_{side}", "thigh", "lower_body", tuple(hip), down),
                  Part(f"crus_{side}", "crus", f"thigh_{side}", tuple(knee), down),
                  Part(f"foot_{side}", "foot", f"crus_{side}", tuple(ankle), np.eye(3))]
    return {p.name: p for p in parts}


SKELETON = _skeleton()
"""The figure's parts in parent-before-child order."""


def joint_angles(phase: float) -> dict[str, np.ndarray]:
    """Per part, its joint rotation (3,3) at gait `phase` (radians), relative to the parent,
    about rest-pose world axes: x is the figure's lateral axis (a negative angle about x
    swings a hanging limb forward, towards +z)."""
    q = {}
    for side, ph in (("l", phase), ("r", phase + math.pi)):
        hip = -22.0 * math.sin(ph)
        knee = 5.0 + 45.0 * max(0.0, math.cos(ph)) ** 1.5
        ankle = -0.8 * (hip + knee) + 6.0 * math.sin(ph)
        shoulder = 18.0 * math.sin(ph)
        elbow = -(14.0 + 12.0 * max(0.0, -math.sin(ph)))
        q[f"thigh_{side}"] = rot("x", hip)
        q[f"crus_{side}"] = rot("x", knee)
        q[f"foot_{side}"] = rot("x", ankle)
        q[f"upper_arm_{side}"] = rot("x", shoulder)
        q[f"forearm_{side}"] = rot("x", elbow)
    q["upper_body"] = rot("y", 6.0 * math.sin(phase)) @ rot("x", -3.0)
    q["head"] = rot("y", -5.0 * math.sin(phase)) @ rot("x", 4.0)
    q["lower_body"] = rot("y", -4.0 * math.sin(phase))
    return q


def forward_kinematics(root_translation, root_rotation, angles: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World pose (R, t) of every part: R maps the part's model frame to world, t = its joint.

    With D_p = D_parent · Q_p (Q_p = angles[p], rest-world axes):
    R_p = D_p · rest_p, t_p = t_parent + D_parent · (joint_p − joint_parent).
    """
    delta, out = {}, {}
    for p in SKELETON.values():
        q = angles.get(p.name, np.eye(3))
        if p.parent is None:
            delta[p.name] = root_rotation @ q
            t = np.asarray(root_translation, np.float64)
        else:
            par = SKELETON[p.parent]
            delta[p.name] = delta[p.parent] @ q
            t = out[p.parent][1] + delta[p.parent] @ (np.asarray(p.joint) - np.asarray(par.joint))
        out[p.name] = (delta[p.name] @ p.rest, t)
    return out


def walk(frame: int, frames: int, meshes: dict[str, MeshData]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The figure's poses at `frame`: along the path, facing its direction, feet on the floor."""
    a = frame / max(frames - 1, 1)
    (x0, z0), (x1, z1) = PATH_START, PATH_END
    x, z = x0 + a * (x1 - x0), z0 + a * (z1 - z0)
    yaw = math.degrees(math.atan2(x1 - x0, z1 - z0))  # rest faces +z
    phase = 2 * math.pi * GAIT_CYCLES * frame / frames
    poses = forward_kinematics((x, WAIST_Y, z), rot("y", yaw), joint_angles(phase))
    lowest = min(float((meshes["foot"].vertices @ poses[f][0].T + poses[f][1])[:, 1].min()) for f in ("foot_l", "foot_r"))
    lift = np.array([0.0, 0.001 - lowest, 0.0])  # the lower sole 1 mm above the floor
    return {k: (r, t + lift) for k, (r, t) in poses.items()}


# ---------------------------------------------------------------------------------------
# The room, lights, camera, and the document


def room_objects() -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
    """Static objects: name → (model, R, t)."""
    w, h = ROOM_WIDTH / 2, ROOM_HEIGHT
    objs = {
        "wall_back": ("wall", np.eye(3), (0.0, h / 2, -w)),
        "wall_front": ("wall", rot("y", 180.0), (0.0, h / 2, w)),
        "wall_left": ("wall", rot("y", 90.0), (-w, h / 2, 0.0)),
        "wall_right": ("wall", rot("y", -90.0), (w, h / 2, 0.0)),
        "floor": ("ceiling_floor", rot("x", -90.0), (0.0, 0.0, 0.0)),
        "ceiling": ("ceiling_floor", rot("x", 90.0), (0.0, h, 0.0)),
    }
    for i, (cx, cz) in enumerate(((-2.1, -2.3), (2.1, -2.3)), start=1):
        objs[f"column{i}_lower"] = ("lower_column", rot("z", 90.0), (cx, 0.0, cz))
        objs[f"column{i}_upper"] = ("upper_column", np.eye(3), (cx, SHAFT, cz))
    return {k: (m, r, np.asarray(t, np.float64)) for k, (m, r, t) in objs.items()}


SPOT_WHITE = (1.2, 1.2, 1.2)
SPOT_BLUE = (0.05, 0.15, 1.5)
"""Spot colour at the start and at the end of the animation (the paper's Figure 7b)."""


def spot_color(frame: int, frames: int) -> list[float]:
    """White for the first quarter, blue for the last quarter, linear in between."""
    a = min(1.0, max(0.0, (frame / max(frames - 1, 1) - 0.25) / 0.5))
    return [float(w + a * (b - w)) for w, b in zip(SPOT_WHITE, SPOT_BLUE)]


def _vec(x) -> list[float]:
    return [round(float(v), 9) for v in x]


def _pose_entry(r, t) -> dict:
    return {"rotation": quaternion(r), "translation": _vec(t)}


def build_benchmark(*, frames: int = FRAMES, resolution=RESOLUTION, mesh_dir: str = "meshes") -> tuple[dict, dict[str, MeshData]]:
    """The benchmark scene: (scene document, model name → mesh in model coordinates).

    The document names its meshes ``{mesh_dir}/{model}.ply``, relative to the scene file.
    frames: animation length (≥ 2); resolution: camera (width, height).
    """
    if frames < 2:
        raise ValueError(f"frames must be >= 2, got {frames}")
    meshes = {name: build() for name, build in MODEL_BUILDERS.items()}
    models = {}
    for name in MODEL_BUILDERS:
        m = {"mesh": f"{mesh_dir}/{name}.ply", "bake": dict(BAKE[name])}
        if name in TEXTURE:
            m["texture"] = TEXTURE[name]
        block, k = CODEC[name]
        m["codec"] = {"block": block, "codewords": k}
        models[name] = m

    poses = [walk(f, frames, meshes) for f in range(frames)]
    objects = {}
    for name, (model, r, t) in room_objects().items():
        objects[name] = {"model": model, **_pose_entry(r, t)}
    for name, p in SKELETON.items():
        objects[name] = {"model": p.model, **_pose_entry(*poses[0][name])}

    def fig_xz(f):
        return poses[f]["lower_body"][1][[0, 2]]

    def spot_at(f):
        a = f / (frames - 1)
        x, z = fig_xz(f)
        aim = np.array([x + 0.6, 0.0, z + 0.2])  # the floor just ahead of the figure
        pos = np.array([aim[0] - 0.4 * a, 2.85, aim[2] + 0.5])  # and it swings a little
        return pos, aim - pos

    def lamp_at(f):
        a = f / (frames - 1)
        return np.array([-2.0 + 4.0 * a, 2.5, 1.3 + 0.4 * math.sin(math.pi * a)])

    def camera_at(f):
        a = f / (frames - 1)
        x, z = fig_xz(f)
        return np.array([-0.35 + 0.7 * a, 1.35, 2.7]), np.array([0.8 * x, 0.82, 0.5 * z - 0.1])

    pos, d = spot_at(0)
    lights = {
        "lamp": {"type": "point", "position": _vec(lamp_at(0)), "color": [0.55, 0.52, 0.46], "falloff": "none"},
        "spot": {"type": "spot", "position": _vec(pos), "direction": _vec(d), "color": spot_color(0, frames),
                 "inner_deg": 12.0, "outer_deg": 20.0, "falloff": "none"},
    }
    cpos, ctarget = camera_at(0)
    camera = {"position": _vec(cpos), "target": _vec(ctarget), "up": [0.0, 1.0, 0.0], "fov_deg": 45.0,
              "resolution": [int(resolution[0]), int(resolution[1])]}
    frame_list = []
    for f in range(frames):
        if f == 0:
            frame_list.append({})  # frame 0 is the top-level state
            continue
        pos, d = spot_at(f)
        cpos, ctarget = camera_at(f)
        frame_list.append({
            "camera": {"position": _vec(cpos), "target": _vec(ctarget)},
            "objects": {name: _pose_entry(*poses[f][name]) for name in SKELETON},
            "lights": {"lamp": {"position": _vec(lamp_at(f))},
                       "spot": {"position": _vec(pos), "direction": _vec(d), "color": spot_color(f, frames)}},
        })
    doc = {"format": "lftools-scene", "version": 1, "name": "benchmark: room with a walking girl",
           "ambient": [0.2, 0.2, 0.2], "models": models, "objects": objects, "lights": lights,
           "camera": camera, "frames": frame_list}
    return doc, meshes
