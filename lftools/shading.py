"""The shading math, written once (docs/design.md §4).

    I(P) = a ⊙ A(P) + Σ_l c_l ⊙ A(P) · max(0, n·ω_l) · V(P, l) · S_l(P) · F_l(P)

Every factor of that model that is a formula lives here, as a numba ``@njit`` scalar function:

- ``spot_factor`` (S: the cone's smoothstep), ``falloff`` (F) and ``light_factor`` (S·F at a
  point), with ``cone_cosines`` to turn a light's cone angles into their cosines;
- ``lambert``: max(0, n·ω); the bake's ratio channel is the same cosine for a light on the ray;
- ``texture_weight`` and ``texture_blend``: the procedural solid texture (checker, stripes);
- ``barycentric``, ``face_normal`` and ``shading_normal``: attributes and the shading normal
  at a ray's hit on a triangle;
- ``oct_encode`` and ``oct_decode``: the octahedral normal code of 'normal' models.

The numba kernels (`lftools.render.numba_engine`, `lftools.fields.bake_kernels`) call these
per pixel or per ray. The numpy code (the reference renderer, the numpy bake, the ground
truth, `lftools.scene.meshes.surface_at`, `lftools.fields.slabs.oct_encode`) calls the
``*_array`` functions below, which are compiled loops over the very same scalar functions:
there is no second copy of a formula for the engines to drift apart on (pbrt-v4's
``SpotLight::Falloff``, marked ``PBRT_CPU_GPU`` and shared by its CPU and GPU integrators, is
the model). Arithmetic is written in one fixed order and without fastmath, so that a result
does not depend on which caller computed it (numpy's own reductions and BLAS products would
order or fuse it differently).

This module imports nothing from lftools, so scene/, fields/ and render/ may all use it.
It takes plain numbers and arrays; `lftools.render.shading` unpacks a scene's `Light` for it.

Numba's cache does not notice edits to functions defined in another file: after changing
this file, delete the kernels' caches (``lftools/**/__pycache__/*.nbi`` and ``*.nbc``) or
the kernels keep the old code.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

TEXTURE_KINDS = {None: 0, "checker": 1, "stripes": 2}
"""Procedural solid texture kind (formats/scene.md) → the code `texture_weight` takes."""
CHECKER_OFFSET = 1e-4
"""Checker cells are floor(p / scale + this): keeps planes through the origin (z = 0) off a
cell boundary, where float noise in the hit point would flip the colour pixel by pixel."""


# ---------------------------------------------------------------------------------------
# Lights: S and F


@njit(cache=True)
def smoothstep(e0, e1, x):
    """Hermite step: 0 at x <= e0, 1 at x >= e1, 3t² - 2t³ between (t = (x - e0)/(e1 - e0))."""
    t = min(max((x - e0) / max(e1 - e0, 1e-12), 0.0), 1.0)
    return t * t * (3 - 2 * t)


@njit(cache=True)
def cone_cosines(inner_deg, outer_deg):
    """(cos inner, cos outer) of a spot light's cone half-angles in degrees."""
    return math.cos(math.radians(inner_deg)), math.cos(math.radians(outer_deg))


@njit(cache=True)
def spot_factor(cos_angle, cos_inner, cos_outer):
    """S of a spot light at a point whose direction from the light makes cos_angle with the
    spot's axis: 1 inside the inner cone, a smoothstep in cos(angle) down to 0 at the outer
    cone; a hard cone (1 inside, 0 outside) when inner == outer."""
    if cos_inner <= cos_outer:
        return 1.0 if cos_angle >= cos_outer else 0.0
    return smoothstep(cos_outer, cos_inner, cos_angle)


@njit(cache=True)
def falloff(dist_sq, inverse_square):
    """F at squared distance dist_sq (m²) from the light: 1 ('none', as in the paper) or
    1/|L - P|² ('inverse-square')."""
    if not inverse_square:
        return 1.0
    return 1.0 / max(dist_sq, 1e-12)  # a light on the surface: bright, not infinite


@njit(cache=True)
def light_factor(wx, wy, wz, dx, dy, dz, spot, cos_inner, cos_outer, inverse_square):
    """S · F of one light at a point P, with (wx, wy, wz) = P - L (world, metres) and
    (dx, dy, dz) the spot's unit axis; spot and inverse_square are the light's flags,
    cos_inner and cos_outer from `cone_cosines`. Whether the light is on is the caller's."""
    d2 = wx * wx + wy * wy + wz * wz
    s = 1.0
    if spot:
        s = spot_factor((wx * dx + wy * dy + wz * dz) / max(math.sqrt(d2), 1e-12), cos_inner, cos_outer)
    return s * falloff(d2, inverse_square)


@njit(cache=True)
def lambert(nx, ny, nz, wx, wy, wz):
    """max(0, n·ω) for the unit normal n and the unit direction w = -ω from the light towards
    the point (the direction a ray from the light travels): the cosine of incidence."""
    return max(-(nx * wx + ny * wy + nz * wz), 0.0)


# ---------------------------------------------------------------------------------------
# Surfaces: texture, normals


@njit(cache=True)
def texture_weight(kind, scale, axis, x, y, z):
    """Weight in [0, 1] of the texture's second colour at model point (x, y, z), metres.

    kind (`TEXTURE_KINDS`): 1 checker, cells of `scale` metres, alternating 0 and 1; 2 stripes,
    smooth bands 0.5 + 0.5 sin(2π p_axis / scale), so that their spectrum is band-limited;
    0 no texture (weight 0: the first colour, which is then white)."""
    if kind == 1:
        s = int(math.floor(x / scale + CHECKER_OFFSET))
        s += int(math.floor(y / scale + CHECKER_OFFSET))
        s += int(math.floor(z / scale + CHECKER_OFFSET))
        return float(s & 1)
    if kind == 2:
        p = x if axis == 0 else (y if axis == 1 else z)
        return 0.5 + 0.5 * math.sin(2 * math.pi * p / scale)
    return 0.0


@njit(cache=True)
def texture_blend(w, c0, c1):
    """One channel of the texture's multiplicative albedo: c0 (1 - w) + c1 w."""
    return c0 * (1 - w) + c1 * w


@njit(cache=True)
def barycentric(w1, w2, a0, a1, a2):
    """The value at the point (1 - w1 - w2) v0 + w1 v1 + w2 v2 of a triangle whose corners
    carry a0, a1, a2 (w1, w2: open3d's primitive_uvs)."""
    return (1.0 - w1 - w2) * a0 + w1 * a1 + w2 * a2


@njit(cache=True)
def face_normal(verts, tris, f):
    """Unit normal (x, y, z) of triangle f, (v1 - v0) × (v2 - v0) normalised.

    verts: (V, 3) float64; tris: (F, 3) int vertex indices."""
    i0, i1, i2 = tris[f, 0], tris[f, 1], tris[f, 2]
    e1x, e1y, e1z = verts[i1, 0] - verts[i0, 0], verts[i1, 1] - verts[i0, 1], verts[i1, 2] - verts[i0, 2]
    e2x, e2y, e2z = verts[i2, 0] - verts[i0, 0], verts[i2, 1] - verts[i0, 1], verts[i2, 2] - verts[i0, 2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    ln = max(math.sqrt(nx * nx + ny * ny + nz * nz), 1e-300)
    return nx / ln, ny / ln, nz / ln


@njit(cache=True)
def shading_normal(verts, tris, normals, has_normals, f, w1, w2):
    """Unit shading normal (x, y, z) at barycentrics (w1, w2) of triangle f: the interpolated
    vertex normals when the mesh has them (has_normals; normals (V, 3) unit), else, or where
    they cancel out, the face normal."""
    if has_normals:
        i0, i1, i2 = tris[f, 0], tris[f, 1], tris[f, 2]
        nx = barycentric(w1, w2, normals[i0, 0], normals[i1, 0], normals[i2, 0])
        ny = barycentric(w1, w2, normals[i0, 1], normals[i1, 1], normals[i2, 1])
        nz = barycentric(w1, w2, normals[i0, 2], normals[i1, 2], normals[i2, 2])
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not ln < 1e-9:
            return nx / ln, ny / ln, nz / ln
    return face_normal(verts, tris, f)


@njit(cache=True)
def oct_encode(x, y, z):
    """Unit normal → octahedral coordinates (ox, oy) in [-1, 1]²: project onto the octahedron
    |x| + |y| + |z| = 1, fold the lower half (z < 0) over the upper one."""
    s = max(abs(x) + abs(y) + abs(z), 1e-300)
    x, y, z = x / s, y / s, z / s
    if z >= 0:
        return x, y
    return (1 - abs(y)) * (1.0 if x >= 0 else -1.0), (1 - abs(x)) * (1.0 if y >= 0 else -1.0)


@njit(cache=True)
def oct_decode(ox, oy):
    """Octahedral coordinates in [-1, 1]² → unit normal (x, y, z); inverse of `oct_encode`."""
    z = 1 - abs(ox) - abs(oy)
    t = max(-z, 0.0)
    x = ox - (t if ox >= 0 else -t)
    y = oy - (t if oy >= 0 else -t)
    n = math.sqrt(x * x + y * y + z * z)
    return x / n, y / n, z / n


# ---------------------------------------------------------------------------------------
# The same functions over arrays, for the numpy code


@njit(cache=True)
def light_factor_array(points, position, direction, spot, cos_inner, cos_outer, inverse_square):
    """(N,) `light_factor` at world points (N, 3) of a light at position (3,) with axis
    direction (3,)."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = light_factor(points[i, 0] - position[0], points[i, 1] - position[1], points[i, 2] - position[2],
                              direction[0], direction[1], direction[2], spot, cos_inner, cos_outer, inverse_square)
    return out


@njit(cache=True)
def lambert_array(normals, dirs):
    """(N,) `lambert` of unit normals (N, 3) lit along unit directions dirs (N, 3)."""
    out = np.empty(normals.shape[0])
    for i in range(normals.shape[0]):
        out[i] = lambert(normals[i, 0], normals[i, 1], normals[i, 2], dirs[i, 0], dirs[i, 1], dirs[i, 2])
    return out


@njit(cache=True)
def texture_factor_array(kind, scale, axis, c0, c1, points):
    """(N, 3) multiplicative albedo of a solid texture (colours c0, c1: (3,)) at model points
    (N, 3); see `texture_weight`."""
    out = np.empty((points.shape[0], 3))
    for i in range(points.shape[0]):
        w = texture_weight(kind, scale, axis, points[i, 0], points[i, 1], points[i, 2])
        for c in range(3):
            out[i, c] = texture_blend(w, c0[c], c1[c])
    return out


@njit(cache=True)
def barycentric_array(a0, a1, a2, bary):
    """(N, C) `barycentric` of corner values a0, a1, a2 (N, C) at bary (N, 2) float64."""
    out = np.empty(a0.shape)
    for i in range(a0.shape[0]):
        for c in range(a0.shape[1]):
            out[i, c] = barycentric(bary[i, 0], bary[i, 1], a0[i, c], a1[i, c], a2[i, c])
    return out


@njit(cache=True)
def face_normal_array(verts, tris):
    """(F, 3) `face_normal` of every triangle."""
    out = np.empty((tris.shape[0], 3))
    for f in range(tris.shape[0]):
        out[f, 0], out[f, 1], out[f, 2] = face_normal(verts, tris, f)
    return out


@njit(cache=True)
def shading_normal_array(verts, tris, normals, has_normals, prim, bary):
    """(N, 3) `shading_normal` at hits on triangles prim (N,) with barycentrics bary (N, 2)
    float64; normals (V, 3), ignored unless has_normals."""
    out = np.empty((prim.shape[0], 3))
    for i in range(prim.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = shading_normal(verts, tris, normals, has_normals, prim[i], bary[i, 0], bary[i, 1])
    return out


@njit(cache=True)
def oct_encode_array(normals):
    """(N, 2) `oct_encode` of unit normals (N, 3)."""
    out = np.empty((normals.shape[0], 2))
    for i in range(normals.shape[0]):
        out[i, 0], out[i, 1] = oct_encode(normals[i, 0], normals[i, 1], normals[i, 2])
    return out


@njit(cache=True)
def oct_decode_array(codes):
    """(N, 3) `oct_decode` of octahedral coordinates (N, 2)."""
    out = np.empty((codes.shape[0], 3))
    for i in range(codes.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = oct_decode(codes[i, 0], codes[i, 1])
    return out
