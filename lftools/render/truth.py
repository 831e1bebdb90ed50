"""Geometric ground truth: render a frame straight from the posed meshes (docs/design.md §4).

Primary rays from the camera, first hit by open3d ray casting over every posed object at once,
then one shadow ray per light. Normals and albedo come from `meshes.surface_at` (the same
lookup the numpy bake uses, over the functions the numba bake calls), the hit point, the
cosine max(0, n·ω), the spot factor and the falloff from the compiled functions of
`lftools.shading` that both light field renderers call too, so the renderers differ only in
how they find P, n, A and V, which is what verification measures.

    I(P) = a ⊙ A(P) + Σ_l c_l ⊙ A(P) · max(0, n·ω_l) · V(P, l) · S_l(P) · F_l(P)

Conventions and choices (each one is what a test in tests/test_truth.py checks):

- The hit point P is the barycentric combination of the hit triangle's model-frame vertices
  (float64), then posed into world; the texture is evaluated at that model point.
- n is the shading normal of `surface_at` (interpolated vertex normals, else face normals),
  rotated into world. It is one-sided, as in the bake (r = max(0, n·-d)): nothing is flipped
  towards the viewer.
- The *geometric* normal g is the hit triangle's face normal, turned to the viewer's side
  (g·d < 0). A light on the far side of the triangle (g·ω ≤ 0) is not visible: V = 0. Where
  the shading normal still faces the light (n·ω > 0: the terminator band of a tessellated
  smooth surface, or the back of an open surface), the pixel is therefore dark. This is what
  a closed mesh does physically (the line from the light enters the mesh before it reaches
  P) and what the light field's self-shadow test sees; it never leaks light through a
  surface. There n·ω is small, so the radiance it removes is small too.
- `RenderResult.shadow` (lftools/render/result.py): inside the light's cone but unlit (facing away
  or occluded). ``extra["cast_shadow"]``: P would receive light l (on, inside the cone,
  n·ω > 0), is not hidden from it by its own object (neither the triangle test above nor a
  hit of its own object on the shadow ray), and another object blocks it. The
  self-shadowed set goes to ``extra["self_shadow"]``. All of them darken the pixel.
- Shadow rays start at P + ε g (ε = `shadow_epsilon` × the frame's world bounding-box
  diagonal) so that the surface does not shadow itself ("acne"); they run along the
  unnormalised L − P' with tfar = 1 − `SHADOW_TFAR_MARGIN`, so an occluder must lie strictly
  between P and the light. A blocked ray walks its hits in order to tell its own object
  from the others (an instance of the same model is another object).
- Background is black, object_id -1, depth inf.
"""
from __future__ import annotations

import time

import numpy as np

from lftools.scene.meshes import MeshData, surface_at
from lftools.render.result import RenderResult
from lftools.scene.model import Frame, Scene
from lftools.render.shading import light_scale
from lftools.shading import barycentric_array, lambert_array

SHADOW_EPSILON = 1e-5
"""Shadow-ray origin offset along the geometric normal, as a fraction of the frame's world
bounding-box diagonal. Float32 ray/triangle hits are good to about 1e-7 of the coordinates'
magnitude; 1e-5 keeps a wide margin (tests/test_truth.py: no acne on a grazing-lit plane)
while moving contact shadows by 1e-5 of the scene (0.1 mm in a 10 m room, far below a pixel)."""
SHADOW_TFAR_MARGIN = 1e-6
"""Shadow rays end at t = 1 - this along L - P': geometry within this fraction of the
distance from the light does not occlude (a light placed on a surface still shines)."""
SHADOW_MAX_HITS = 64
"""Most surfaces of its own object a shadow ray walks through while looking for another
occluder (a closed convex part needs 2); past it the ray counts as blocked by another."""


class TruthRenderer:
    """Ground-truth renderer for one scene; `render(frame)` per frame.

    meshes: model name → MeshData in model coordinates (load each model once, e.g. with
    `meshes.load_mesh`); every model used by a frame's objects must be present.
    shadow_epsilon: see `SHADOW_EPSILON`. nthreads: open3d threads (0 = all cores).

    `render` fills RenderResult (rgb, object_id, shadow, seconds) and extra:
    depth (H, W) float32 distance from the camera along the pixel ray, metres, inf on the
    background; normal (H, W, 3) float32 world shading normal (0 on the background);
    albedo (H, W, 3) float32 linear; self_shadow (L, H, W) bool (see the module docstring);
    timing: seconds per step (build, primary, surface, lights); triangles: int;
    shadow_epsilon_m: the origin offset used, metres.
    """

    def __init__(self, scene: Scene, meshes: dict, *, shadow_epsilon: float = SHADOW_EPSILON, nthreads: int = 0):
        self.scene = scene
        self.meshes = meshes
        self.shadow_epsilon = shadow_epsilon
        self.nthreads = nthreads
        self._face_normals = {}  # model name → (F, 3) unit face normals, model frame; filled on first use

    def _faces(self, name: str) -> np.ndarray:
        fn = self._face_normals.get(name)
        if fn is None:
            fn = self._face_normals[name] = self.meshes[name].face_normals()
        return fn

    def _shadow_rays(self, rscene, origins, light_pos, own, lut, eps):
        """Which of the segments origins → light_pos (N of them) are blocked, by own object, by another.

        own: (N,) object index of each origin's surface. Returns (by_self, by_other) bool (N,).
        An any-hit test sorts out the unblocked majority; the blocked ones walk their hits in
        order (first hit, restart just past it) until they meet another object or the light.
        """
        import open3d as o3d

        n = len(origins)
        by_self, by_other = np.zeros(n, bool), np.zeros(n, bool)
        tfar = 1.0 - SHADOW_TFAR_MARGIN
        rays = np.concatenate([origins, light_pos - origins], axis=1).astype(np.float32)
        occ = rscene.test_occlusions(o3d.core.Tensor(rays), tnear=0.0, tfar=tfar, nthreads=self.nthreads).numpy()
        todo = np.flatnonzero(occ)
        o = origins[todo]
        for _ in range(SHADOW_MAX_HITS):
            if len(todo) == 0:
                break
            seg = light_pos - o  # the ray parameter runs 0 → 1 from o to the light
            out = rscene.cast_rays(o3d.core.Tensor(np.concatenate([o, seg], axis=1).astype(np.float32)),
                                   nthreads=self.nthreads)
            t = out["t_hit"].numpy().astype(np.float64)
            gid = out["geometry_ids"].numpy()
            hit = t < tfar
            k = np.where(hit, lut[np.minimum(gid, len(lut) - 1)], -1)
            mine = hit & (k == own[todo])
            by_self[todo[mine]] = True
            other = hit & ~mine
            by_other[todo[other]] = True
            # Only rays whose nearest hit is their own object go on: restart eps past that hit.
            seg_len = np.linalg.norm(seg, axis=1)
            o = o[mine] + (t[mine] + eps / np.maximum(seg_len[mine], 1e-300))[:, None] * seg[mine]
            todo = todo[mine]
        else:
            by_other[todo] = True  # pathological: more own hits than SHADOW_MAX_HITS; call it blocked
        return by_self, by_other

    def render(self, frame: Frame) -> RenderResult:
        """Render `frame` at its camera's resolution. See the module docstring for the model."""
        import open3d as o3d

        t0 = time.perf_counter()
        timing = {}
        objects = frame.objects
        missing = sorted({o.model for o in objects} - set(self.meshes))
        if missing:
            raise ValueError(f"no mesh given for model {missing[0]!r} (frame {frame.index})")

        # One raycasting scene with every posed object: geometry id → object index.
        rscene = o3d.t.geometry.RaycastingScene(nthreads=self.nthreads)
        geom_to_obj = {}
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for k, obj in enumerate(objects):
            mesh: MeshData = self.meshes[obj.model]
            vw = obj.pose.apply(mesh.vertices)
            lo, hi = np.minimum(lo, vw.min(axis=0)), np.maximum(hi, vw.max(axis=0))
            gid = rscene.add_triangles(o3d.core.Tensor(vw.astype(np.float32)),
                                       o3d.core.Tensor(mesh.triangles.astype(np.uint32)))
            geom_to_obj[gid] = k
        timing["build"] = time.perf_counter() - t0

        cam = frame.camera
        w, h = cam.resolution
        origins, dirs = cam.rays()
        origins, dirs = origins.reshape(-1, 3), dirs.reshape(-1, 3)
        t1 = time.perf_counter()
        rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
        out = rscene.cast_rays(o3d.core.Tensor(rays), nthreads=self.nthreads)
        t_hit = out["t_hit"].numpy()
        gids = out["geometry_ids"].numpy()
        prims = out["primitive_ids"].numpy().astype(np.int64)
        bary = out["primitive_uvs"].numpy().astype(np.float64)
        timing["primary"] = time.perf_counter() - t1

        t2 = time.perf_counter()
        n_pix = w * h
        hit = np.isfinite(t_hit)
        obj_id = np.full(n_pix, -1, np.int16)
        lut = np.full(max(geom_to_obj, default=0) + 1, -1, np.int16)
        for gid, k in geom_to_obj.items():
            lut[gid] = k
        obj_id[hit] = lut[gids[hit]]

        idx = np.flatnonzero(hit)
        P = np.zeros((len(idx), 3))  # world hit points
        N = np.zeros((len(idx), 3))  # world shading normals
        G = np.zeros((len(idx), 3))  # world geometric normals (not yet viewer-facing)
        A = np.zeros((len(idx), 3))  # albedo
        oid = obj_id[idx]
        for k in np.unique(oid):
            sel = np.flatnonzero(oid == k)
            obj = objects[int(k)]
            mesh = self.meshes[obj.model]
            pr, b = prims[idx[sel]], bary[idx[sel]]
            tri = mesh.vertices[mesh.triangles[pr]]  # (n, 3 corners, 3)
            pm = barycentric_array(tri[:, 0], tri[:, 1], tri[:, 2], b)
            n_m, alb = surface_at(mesh, self.scene.models[obj.model], pr, b, pm)
            P[sel] = obj.pose.apply(pm)
            N[sel] = obj.pose.apply_dir(n_m)
            G[sel] = obj.pose.apply_dir(self._faces(obj.model)[pr])
            A[sel] = alb
        d = dirs[idx]
        G *= np.where((G * d).sum(axis=1) > 0, -1.0, 1.0)[:, None]  # face the viewer
        timing["surface"] = time.perf_counter() - t2

        t3 = time.perf_counter()
        ambient = np.asarray(self.scene.ambient, dtype=np.float64)
        rgb = np.zeros((n_pix, 3))
        rgb[idx] = ambient * A
        shadow = np.zeros((len(frame.lights), n_pix), bool)
        diag = float(np.linalg.norm(hi - lo)) if len(objects) else 1.0
        eps = self.shadow_epsilon * max(diag, 1e-12)
        P_off = P + eps * G
        self_shadow = np.zeros((len(frame.lights), n_pix), bool)
        cast = np.zeros((len(frame.lights), n_pix), bool)
        for li, light in enumerate(frame.lights):
            if not light.on or len(idx) == 0:
                continue
            to_l = light.position - P
            dist = np.linalg.norm(to_l, axis=1)
            omega = to_l / np.maximum(dist, 1e-300)[:, None]
            cos_n = lambert_array(N, -omega)  # max(0, n·ω): -ω runs from the light to P
            scale = light_scale(light, P)
            # Would receive light unless occluded: on, inside the cone, shading normal facing it.
            recv = (scale > 0) & (cos_n > 0)
            by_self = recv & ((G * omega).sum(axis=1) <= 0)  # light behind P's own triangle
            by_other = np.zeros(len(idx), bool)
            test = np.flatnonzero(recv & ~by_self)
            if len(test):
                s_self, s_other = self._shadow_rays(rscene, P_off[test], light.position, oid[test], lut, eps)
                by_self[test] |= s_self
                by_other[test] = s_other
            vis = recv & ~by_self & ~by_other
            shadow[li, idx] = (scale > 0) & ~vis
            cast[li, idx] = recv & ~by_self & by_other
            self_shadow[li, idx] = by_self
            term = np.where(vis, cos_n * scale, 0.0)
            rgb[idx] += np.asarray(light.color, dtype=np.float64) * A * term[:, None]
        timing["lights"] = time.perf_counter() - t3

        depth = np.full(n_pix, np.inf, np.float32)
        depth[idx] = np.linalg.norm(P - origins[idx], axis=1)
        normal = np.zeros((n_pix, 3), np.float32)
        normal[idx] = N
        albedo = np.zeros((n_pix, 3), np.float32)
        albedo[idx] = A
        seconds = time.perf_counter() - t0
        return RenderResult(
            rgb=rgb.reshape(h, w, 3).astype(np.float32), object_id=obj_id.reshape(h, w),
            shadow=shadow.reshape(len(frame.lights), h, w), seconds=seconds,
            extra={"depth": depth.reshape(h, w), "normal": normal.reshape(h, w, 3), "albedo": albedo.reshape(h, w, 3),
                   "self_shadow": self_shadow.reshape(len(frame.lights), h, w),
                   "cast_shadow": cast.reshape(len(frame.lights), h, w), "timing": timing, "triangles": int(sum(len(self.meshes[o.model].triangles) for o in objects)),
                   "shadow_epsilon_m": eps})


def render_truth(scene: Scene, frame: Frame, meshes: dict, **kwargs) -> RenderResult:
    """Render one frame of `scene` from its meshes (model name → MeshData); kwargs as TruthRenderer."""
    return TruthRenderer(scene, meshes, **kwargs).render(frame)
