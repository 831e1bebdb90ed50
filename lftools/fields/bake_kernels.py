"""The bake's per-ray work in numba: ray generation and hit shading, straight into the
uint8 fields, and the boundary bake's bisection rays and its band-local distance to the
boundary polyline (lftools.fields.boundary). The numpy path in `lftools.fields.bake` stays the reference it is tested
against (code for code, ±1 at rounding ties: the numpy path casts float64 rays, open3d the
float32 rays made here). The shading itself is not re-derived here: `shade_hits` calls the
scalar functions of `lftools.shading` (shading normal, barycentric colour, solid texture,
octahedral code, cosine) that `lftools.scene.meshes.surface_at`, the numpy bake and the
ground truth run over their arrays.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from lftools.shading import barycentric, lambert, oct_encode, shading_normal, texture_blend, texture_weight

numba.config.THREADING_LAYER = "workqueue"


def supported(mesh) -> bool:
    """Texture images go through the numpy path; vertex colours and solid textures here."""
    return mesh.texture is None or mesh.colors is not None


@njit(cache=True, inline="always")
def plane_ray(center, axis, sign, dist, s, t, u, v, rays, r):
    """Write into rays[r] (float32 origin, unit direction) the ray from st plane point (s, t)
    to uv plane point (u, v) (plane coordinates, metres from the centre) of the slab (center,
    axis, sign, dist), as Slab.plane_point; returns its length from origin to the uv crossing."""
    b0 = 1 if axis == 0 else 0
    b1 = 2 if axis != 2 else 1
    o_a, o_0, o_1 = center[axis] + sign * dist, center[b0] + s, center[b1] + t
    d_a, d_0, d_1 = center[axis] - o_a, center[b0] + u - o_0, center[b1] + v - o_1
    L = math.sqrt(d_a * d_a + d_0 * d_0 + d_1 * d_1)
    rays[r, axis], rays[r, b0], rays[r, b1] = o_a, o_0, o_1
    rays[r, 3 + axis], rays[r, 3 + b0], rays[r, 3 + b1] = d_a / L, d_0 / L, d_1 / L
    return L


@njit(parallel=True, cache=True)
def gen_rays(center, axis, sign, dist, ss, ts, us, vs, rays, length):
    """rays (n, 6) float32 for st rows ss × ts × us × vs (plane coordinates), as Slab.grid_rays."""
    nt, nu, nv = len(ts), len(us), len(vs)
    per_s = nt * nu * nv
    for k in prange(len(ss) * nt):
        i, j = k // nt, k % nt
        base = i * per_s + j * nu * nv
        for a in range(nu):
            for b in range(nv):
                r = base + a * nv + b
                length[r] = plane_ray(center, axis, sign, dist, ss[i], ts[j], us[a], vs[b], rays, r)


@njit(parallel=True, cache=True)
def gen_probe_rays(center, axis, sign, dist, ss, ts, us, vs, rows, off, lam, rays):
    """rays (n, 6) float32 from st sample (s, t) of each row (n, 4) int [s, t, u, v] to the
    uv point of sample (u, v) moved by lam[k] × off[k] (off (n, 2), metres along u, v)."""
    for k in prange(len(rows)):
        plane_ray(center, axis, sign, dist, ss[rows[k, 0]], ts[rows[k, 1]], us[rows[k, 2]] + lam[k] * off[k, 0],
                  vs[rows[k, 3]] + lam[k] * off[k, 1], rays, k)


@njit(cache=True, inline="always")
def _segment_d2(px, py, ax, ay, bx, by):
    """Squared distance from point p to segment a–b (2-D)."""
    ex, ey = bx - ax, by - ay
    e2 = ex * ex + ey * ey
    w = 0.0 if e2 == 0.0 else min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / e2))
    dx, dy = ax + w * ex - px, ay + w * ey - py
    return dx * dx + dy * dy


@njit(cache=True, inline="always")
def _splat(best, ax, ay, bx, by, su, sv, limit):
    """best[i, j] = min(best[i, j], squared distance from sample centre (i su, j sv) to the
    segment a–b) for every sample within `limit` of the segment's bounding box (cells)."""
    nu, nv = best.shape
    i0, i1 = max(0, int(math.floor((min(ax, bx) - limit) / su))), min(nu - 1, int(math.ceil((max(ax, bx) + limit) / su)))
    j0, j1 = max(0, int(math.floor((min(ay, by) - limit) / sv))), min(nv - 1, int(math.ceil((max(ay, by) + limit) / sv)))
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            best[i, j] = min(best[i, j], _segment_d2(i * su, j * sv, ax, ay, bx, by))


@njit(parallel=True, cache=True)
def edge_distance(hit, lam_u, lam_v, su, sv, limit, out):
    """Signed distance (cells) from each sample centre to the boundary polyline of its view,
    clamped to ±limit, > 0 exactly where `hit` (at least 1e-3 in magnitude).

    hit (Ns, Nt, Nu, Nv) bool; lam_u (Ns, Nt, Nu - 1, Nv), lam_v (Ns, Nt, Nu, Nv - 1) float32:
    the fraction along each edge between neighbouring samples where the hit flag changes
    (NaN: no change); su, sv: a sample step along u, v in cells (cell_u / cell, cell_v / cell).
    The polyline joins the crossings square by square of four sample centres (marching
    squares); a saddle (four crossings) is resolved with its centre taken as a hit: its
    segments cut off the two miss corners. A view one sample wide has no squares: its
    crossings are points. Each segment updates the samples within `limit` of it; the
    others stay ±limit. Writes out (Ns, Nt, Nu, Nv) float32."""
    ns, nt, nu, nv = hit.shape
    for k in prange(ns * nt):
        s, t = k // nt, k % nt
        h, o, lu, lv = hit[s, t], out[s, t], lam_u[s, t], lam_v[s, t]
        best = np.full((nu, nv), limit * limit)
        if nu == 1 or nv == 1:
            for a in range(nu):
                for b in range(nv):
                    if a + 1 < nu and lu[a, b] == lu[a, b]:
                        x = (a + lu[a, b]) * su
                        _splat(best, x, b * sv, x, b * sv, su, sv, limit)
                    if b + 1 < nv and lv[a, b] == lv[a, b]:
                        y = (b + lv[a, b]) * sv
                        _splat(best, a * su, y, a * su, y, su, sv, limit)
        for a in range(nu - 1):
            for b in range(nv - 1):
                lb, lt, ll, lr = lu[a, b], lu[a, b + 1], lv[a, b], lv[a + 1, b]
                fb, ft, fl, fr = lb == lb, lt == lt, ll == ll, lr == lr  # finite (not NaN)
                n = fb + ft + fl + fr
                if n < 2:
                    continue
                bx, by = (a + lb) * su, b * sv
                tx, ty = (a + lt) * su, (b + 1) * sv
                lx, ly = a * su, (b + ll) * sv
                rx, ry = (a + 1) * su, (b + lr) * sv
                if n == 4:
                    if h[a, b]:  # misses at (a + 1, b) and (a, b + 1)
                        _splat(best, bx, by, rx, ry, su, sv, limit)
                        _splat(best, tx, ty, lx, ly, su, sv, limit)
                    else:  # misses at (a, b) and (a + 1, b + 1)
                        _splat(best, bx, by, lx, ly, su, sv, limit)
                        _splat(best, tx, ty, rx, ry, su, sv, limit)
                else:  # two crossings: the segment between them
                    x0, y0 = (bx, by) if fb else ((tx, ty) if ft else (lx, ly))
                    x1, y1 = (rx, ry) if fr else ((lx, ly) if fl else (tx, ty))
                    _splat(best, x0, y0, x1, y1, su, sv, limit)
        for i in range(nu):
            for j in range(nv):
                d = min(max(math.sqrt(best[i, j]), 1e-3), limit)
                o[i, j] = d if h[i, j] else -d


@njit(parallel=True, cache=True)
def shade_hits(rays, length, t_hit, prim, bary, verts, tris, normals, has_normals, colors, has_colors, base_color,
               tex_kind, tex_scale, tex_axis, tex_c0, tex_c1, diffuse_normal, amb_out, dif_out, depth_out):
    """Per ray: albedo × 255, ratio × 255 or octahedral normal, depth (NaN at MISS).

    rays (n, 6) float32 origin and unit direction; length (n,) origin to uv crossing; t_hit,
    prim, bary: open3d's cast_rays; mesh arrays as MeshData (normals, colors ignored unless
    has_*); tex_kind: lftools.shading.TEXTURE_KINDS. Writes amb_out (n, 3), dif_out (n, 1 or 2)
    uint8 and depth_out (n,) metres from the uv crossing."""
    for r in prange(len(t_hit)):
        t = t_hit[r]
        if not np.isfinite(t):
            depth_out[r] = np.nan
            continue
        f = prim[r]
        w1, w2 = np.float64(bary[r, 0]), np.float64(bary[r, 1])
        i0, i1, i2 = tris[f, 0], tris[f, 1], tris[f, 2]
        p = np.empty(3)
        for c in range(3):
            p[c] = np.float64(rays[r, c]) + np.float64(t) * np.float64(rays[r, 3 + c])
        nx, ny, nz = shading_normal(verts, tris, normals, has_normals, f, w1, w2)
        # albedo: vertex colours or the model colour, times the solid texture
        w = texture_weight(tex_kind, tex_scale, tex_axis, p[0], p[1], p[2])
        for c in range(3):
            a = barycentric(w1, w2, colors[i0, c], colors[i1, c], colors[i2, c]) if has_colors else base_color[c]
            if tex_kind != 0:
                a *= texture_blend(w, tex_c0[c], tex_c1[c])
            amb_out[r, c] = np.uint8(np.rint(min(max(a, 0.0), 1.0) * 255))
        if diffuse_normal:
            ox, oy = oct_encode(nx, ny, nz)
            dif_out[r, 0] = np.uint8(np.rint((ox + 1) * 127.5))
            dif_out[r, 1] = np.uint8(np.rint((oy + 1) * 127.5))
        else:
            # the ratio: cos θ for a unit white light on the ray itself
            cos = lambert(nx, ny, nz, np.float64(rays[r, 3]), np.float64(rays[r, 4]), np.float64(rays[r, 5]))
            dif_out[r, 0] = np.uint8(np.rint(min(cos, 1.0) * 255))
        depth_out[r] = t - length[r]
