"""The bake's per-ray work in numba: ray generation and hit shading, straight into the
uint8 fields. The numpy path in `lftools.fields.bake` stays the reference it is tested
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
