"""Two-plane light slabs around a model (docs/design.md §2).

Conventions (also in formats/fields.md):

- A model's slabs live in its model frame, around the centre ``c`` of its bounding box,
  with half extents ``h`` (a flat model gets a tiny non-zero thickness; every extent is
  padded by 1% of the largest, `BOX_PAD_FRACTION`).
- Slab ``'+x'`` records the rays seen from the +x side: rays travelling towards -x.
  Its *uv plane* is ``x = c_x`` (through the centre), its *st plane* is
  ``x = c_x + D`` on the viewer's side. In general slab (axis a, sign σ) has its st plane
  at ``c_a + σ D`` and records rays with ``σ d_a < 0``.
- The in-plane axes (b0, b1) are the other two axes in increasing order:
  x → (y, z), y → (x, z), z → (x, y). u and s run along b0, v and t along b1, all
  measured from the centre, in metres.
- Coverage: choosing the slab by the dominant axis of the direction bounds
  ``|d_b / d_a| <= 1``, so the uv plane needs half extents ``h_b + h_a`` and the st plane
  ``h_b + h_a + D``.
- Grids: Nu×Nv on uv, Ns×Nt on st, samples at cell centres. The continuous *grid
  coordinate* of sample i is i: ``gu = (u + U) / (2U) * Nu - 0.5``.
- Depth: signed distance along the unit ray direction from the ray's uv-plane crossing to
  its first hit (negative in front of the uv plane, i.e. on the st side).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lftools import shading
from lftools.scene.model import SLAB_NAMES

SLAB_AXES = {name: ("xyz".index(name[1]), 1 if name[0] == "+" else -1) for name in SLAB_NAMES}
"""Slab name → (axis a, sign σ), read off the name (`SLAB_NAMES`, their one definition)."""
IN_PLANE = {0: (1, 2), 1: (0, 2), 2: (0, 1)}
MIN_HALF_FRACTION = 1e-3
"""Flat models get half extent MIN_HALF_FRACTION × their largest one on the flat axis."""
BOX_PAD_FRACTION = 0.01
"""Every half extent grows by this × the largest: the grids then reach a little past the
geometry, so that a ray grazing a model's edge (a wall meeting the floor) still finds
samples on both sides instead of falling off the grid and showing the background."""


def model_box(bmin, bmax) -> tuple[np.ndarray, np.ndarray]:
    """Centre and (strictly positive) half extents of a bounding box."""
    bmin, bmax = np.asarray(bmin, np.float64), np.asarray(bmax, np.float64)
    c = (bmin + bmax) / 2
    h = (bmax - bmin) / 2
    big = max(float(h.max()), 1e-9)
    h = np.maximum(h, MIN_HALF_FRACTION * big) + BOX_PAD_FRACTION * big
    return c, h


@dataclass(frozen=True)
class Slab:
    """Geometry of one slab of one model; see the module docstring for conventions."""

    name: str
    center: tuple  # (3,) model frame
    half: tuple  # (3,) half extents of the model box
    distance: float  # D, metres from uv plane to st plane
    uv_res: tuple  # (Nu, Nv)
    st_res: tuple  # (Ns, Nt)

    @property
    def axis(self) -> int:
        return SLAB_AXES[self.name][0]

    @property
    def sign(self) -> int:
        return SLAB_AXES[self.name][1]

    @property
    def in_plane(self) -> tuple[int, int]:
        return IN_PLANE[self.axis]

    @property
    def uv_half(self) -> np.ndarray:
        h = np.asarray(self.half)
        b0, b1 = self.in_plane
        return np.array([h[b0] + h[self.axis], h[b1] + h[self.axis]])

    @property
    def st_half(self) -> np.ndarray:
        return self.uv_half + self.distance

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """Array shape of a field over this slab: (Ns, Nt, Nu, Nv)."""
        return (self.st_res[0], self.st_res[1], self.uv_res[0], self.uv_res[1])

    @property
    def rays(self) -> int:
        return int(np.prod(self.shape))

    # -- grid <-> plane coordinates ------------------------------------------------------

    def sample_coords(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """Plane coordinates (metres from the centre) of the samples of 'uv' or 'st'."""
        half = self.uv_half if which == "uv" else self.st_half
        n0, n1 = self.uv_res if which == "uv" else self.st_res
        a = -half[0] + (np.arange(n0) + 0.5) * (2 * half[0] / n0)
        b = -half[1] + (np.arange(n1) + 0.5) * (2 * half[1] / n1)
        return a, b

    def plane_point(self, which: str, a, b) -> np.ndarray:
        """(..., 3) model-frame points of plane coordinates (a, b) on 'uv' or 'st'."""
        a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
        p = np.empty(a.shape + (3,))
        b0, b1 = self.in_plane
        c = np.asarray(self.center)
        p[..., self.axis] = c[self.axis] + (self.sign * self.distance if which == "st" else 0.0)
        p[..., b0] = c[b0] + a
        p[..., b1] = c[b1] + b
        return p

    def to_grid(self, u, v, s, t):
        """Continuous grid coordinates (gu, gv, gs, gt) of plane coordinates; sample i sits at i."""
        uh, sh = self.uv_half, self.st_half
        gu = (u + uh[0]) / (2 * uh[0]) * self.uv_res[0] - 0.5
        gv = (v + uh[1]) / (2 * uh[1]) * self.uv_res[1] - 0.5
        gs = (s + sh[0]) / (2 * sh[0]) * self.st_res[0] - 0.5
        gt = (t + sh[1]) / (2 * sh[1]) * self.st_res[1] - 0.5
        return gu, gv, gs, gt

    def intersect(self, origins: np.ndarray, dirs: np.ndarray):
        """Plane coordinates of lines (model frame): u, v, s, t and the ray parameters.

        origins, dirs: (N, 3); dirs need not be unit but must have ``sign * d_a < 0``.
        Returns u, v, s, t (N,) in metres and lam_uv (N,), the ray parameter of the uv crossing.
        """
        a = self.axis
        b0, b1 = self.in_plane
        c = np.asarray(self.center)
        da = dirs[:, a]
        lam_uv = (c[a] - origins[:, a]) / da
        lam_st = (c[a] + self.sign * self.distance - origins[:, a]) / da
        u = origins[:, b0] + lam_uv * dirs[:, b0] - c[b0]
        v = origins[:, b1] + lam_uv * dirs[:, b1] - c[b1]
        s = origins[:, b0] + lam_st * dirs[:, b0] - c[b0]
        t = origins[:, b1] + lam_st * dirs[:, b1] - c[b1]
        return u, v, s, t, lam_uv

    def grid_rays(self, s_index: slice = slice(None)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The baked rays of st rows `s_index`: origins on st, unit directions, and the
        distance from origin to the uv crossing; arrays shaped (ns, Nt, Nu, Nv, 3) / (...)."""
        us, vs = self.sample_coords("uv")
        ss, ts = self.sample_coords("st")
        ss = ss[s_index]
        st = self.plane_point("st", ss[:, None], ts[None, :])  # (ns, Nt, 3)
        uv = self.plane_point("uv", us[:, None], vs[None, :])  # (Nu, Nv, 3)
        d = uv[None, None] - st[:, :, None, None]
        length = np.linalg.norm(d, axis=-1)
        d /= length[..., None]
        o = np.broadcast_to(st[:, :, None, None], d.shape)
        return o, d, length


def make_slabs(center, half, names, uv_res, st_res, st_distance: float) -> dict[str, Slab]:
    """The slabs of one model; D = st_distance × the largest half extent."""
    center = tuple(float(x) for x in center)
    half = tuple(float(x) for x in half)
    dist = float(st_distance) * max(half)
    return {n: Slab(n, center, half, dist, tuple(int(x) for x in uv_res), tuple(int(x) for x in st_res)) for n in names}


def choose_slab(dirs: np.ndarray, slabs: dict[str, Slab]) -> tuple[np.ndarray, list[str]]:
    """For each direction (N, 3), the index into `names` of the most head-on baked slab.

    The chosen slab maximises ``-sign * d_a / |d|``; with all six slabs this is the dominant
    axis. Returns (index (N,) int, names); index is -1 where no slab faces the ray.
    """
    names = list(slabs)
    dn = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    scores = np.stack([-slabs[n].sign * dn[:, slabs[n].axis] for n in names], axis=1)
    idx = np.argmax(scores, axis=1)
    best = scores[np.arange(len(dirs)), idx]
    idx[best <= 1e-9] = -1
    return idx, names


def oct_encode(n: np.ndarray) -> np.ndarray:
    """Unit normals (N, 3) → octahedral coordinates in [-1, 1]^2 (N, 2) float64
    (`lftools.shading.oct_encode` per row, the function the numba bake calls)."""
    return shading.oct_encode_array(np.asarray(n, np.float64))


def oct_decode(o: np.ndarray) -> np.ndarray:
    """Octahedral coordinates (N, 2) in [-1, 1]^2 → unit normals (N, 3) float64
    (`lftools.shading.oct_decode` per row, the function the numba renderer calls)."""
    return shading.oct_decode_array(np.asarray(o, np.float64))
