"""The bake's per-ray work in numba: ray generation and hit shading, straight into the
uint8 fields. Same results as the numpy path in `lftools.fields.bake` (tested code for code, ±1 at
rounding ties), which stays the reference; `lftools.scene.meshes.surface_at` stays the one
definition of normals and albedo that the ground truth uses.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

numba.config.THREADING_LAYER = "workqueue"

TEX_KIND = {None: 0, "checker": 1, "stripes": 2}


def supported(mesh) -> bool:
    """Texture images go through the numpy path; vertex colours and solid textures here."""
    return mesh.texture is None or mesh.colors is not None


@njit(parallel=True, cache=True)
def gen_rays(center, axis, sign, dist, ss, ts, us, vs, rays, length):
    """rays (n, 6) float32 for st rows ss × ts × us × vs (plane coordinates), as Slab.grid_rays."""
    b0 = 1 if axis == 0 else 0
    b1 = 2 if axis != 2 else 1
    nt, nu, nv = len(ts), len(us), len(vs)
    per_s = nt * nu * nv
    for k in prange(len(ss) * nt):
        i, j = k // nt, k % nt
        st = np.empty(3)
        st[axis] = center[axis] + sign * dist
        st[b0] = center[b0] + ss[i]
        st[b1] = center[b1] + ts[j]
        base = i * per_s + j * nu * nv
        for a in range(nu):
            for b in range(nv):
                dx = np.empty(3)
                dx[axis] = center[axis] - st[axis]
                dx[b0] = center[b0] + us[a] - st[b0]
                dx[b1] = center[b1] + vs[b] - st[b1]
                L = math.sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2])
                r = base + a * nv + b
                for c in range(3):
                    rays[r, c] = st[c]
                    rays[r, 3 + c] = dx[c] / L
                length[r] = L


@njit(parallel=True, cache=True)
def shade_hits(rays, length, t_hit, prim, bary, verts, tris, normals, has_normals, colors, has_colors, base_color,
               tex_kind, tex_scale, tex_axis, tex_c0, tex_c1, diffuse_normal, amb_out, dif_out, depth_out):
    """Per ray: albedo × 255, ratio × 255 or octahedral normal, depth (NaN at MISS)."""
    for r in prange(len(t_hit)):
        t = t_hit[r]
        if not np.isfinite(t):
            depth_out[r] = np.nan
            continue
        f = prim[r]
        w1, w2 = np.float64(bary[r, 0]), np.float64(bary[r, 1])
        w0 = 1.0 - w1 - w2
        i0, i1, i2 = tris[f, 0], tris[f, 1], tris[f, 2]
        p = np.empty(3)
        for c in range(3):
            p[c] = np.float64(rays[r, c]) + np.float64(t) * np.float64(rays[r, 3 + c])
        n = np.empty(3)
        ln = 0.0
        if has_normals:
            for c in range(3):
                n[c] = w0 * normals[i0, c] + w1 * normals[i1, c] + w2 * normals[i2, c]
            ln = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        if ln < 1e-9:
            e1 = verts[i1] - verts[i0]
            e2 = verts[i2] - verts[i0]
            n[0] = e1[1] * e2[2] - e1[2] * e2[1]
            n[1] = e1[2] * e2[0] - e1[0] * e2[2]
            n[2] = e1[0] * e2[1] - e1[1] * e2[0]
            ln = max(math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1e-300)
        for c in range(3):
            n[c] /= ln
        # albedo: vertex colours or the model colour, times the solid texture
        if tex_kind == 1:
            s = 0
            for c in range(3):
                s += int(math.floor(p[c] / tex_scale + 1e-4))
            w = float(s & 1)
        elif tex_kind == 2:
            w = 0.5 + 0.5 * math.sin(2 * math.pi * p[tex_axis] / tex_scale)
        for c in range(3):
            a = (w0 * colors[i0, c] + w1 * colors[i1, c] + w2 * colors[i2, c]) if has_colors else base_color[c]
            if tex_kind != 0:
                a *= tex_c0[c] * (1 - w) + tex_c1[c] * w
            amb_out[r, c] = np.uint8(np.rint(min(max(a, 0.0), 1.0) * 255))
        if diffuse_normal:
            s1 = abs(n[0]) + abs(n[1]) + abs(n[2])
            x, y, z = n[0] / s1, n[1] / s1, n[2] / s1
            ox = x if z >= 0 else (1 - abs(y)) * (1.0 if x >= 0 else -1.0)
            oy = y if z >= 0 else (1 - abs(x)) * (1.0 if y >= 0 else -1.0)
            dif_out[r, 0] = np.uint8(np.rint((ox + 1) * 127.5))
            dif_out[r, 1] = np.uint8(np.rint((oy + 1) * 127.5))
        else:
            cos = -(n[0] * rays[r, 3] + n[1] * rays[r, 4] + n[2] * rays[r, 5])
            dif_out[r, 0] = np.uint8(np.rint(min(max(cos, 0.0), 1.0) * 255))
        depth_out[r] = t - length[r]
