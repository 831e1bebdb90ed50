"""The numba renderer's arrays filled from a chunked compressed container on demand
(docs/design.md §6.7; lftools.codec.access).

The renderer's per-ray arrays (`FastRenderer.chan`, `.depth`: 7 bytes a ray, and `.bnd`, one
byte a ray of the slabs whose boundary codes it uses) are anonymous memory maps: a page is resident only once a chunk is written into it. Before each frame,
`ChunkCache.prepare` finds every st sample the frame's lookups can read (`_footprint`, from
the camera, the lights and the objects' poses), decodes the chunks holding them that are not
resident, and drops the least recently used chunks beyond the cache bound (their pages
given back with madvise(MADV_DONTNEED)). The kernel and its lookups are unchanged: they read
the same arrays at the same offsets, and never an st sample outside the footprint, which
tests/render/test_access.py checks by filling the arrays outside the decoded chunks with
poison (a render then equals the one from the fully decoded fields pixel for pixel).

The footprint is conservative, per object, source (the camera, each light that is on) and
slab of the object's model:

- the slab can be chosen for a ray from the source into the object's box (grown by
  `FOOTPRINT_PAD`) only if, over the cone of directions towards the box's corners, its
  score can reach every other slab's and exceed 0 (the scores are linear in the direction,
  so the cone's corners decide); a pinhole slab (st 1 × 1) is always taken, since pinhole
  'march' looks a line that misses in the chosen slab up in the model's other pinhole slabs
  (`numba_engine._fallback`);
- the st crossings of those rays are the central projection of the box from the source onto
  the st plane: between the corners' crossings when the whole box lies on one side of the
  plane through the source parallel to the st plane, else anywhere;
- the st samples read lie between floor(g) and floor(g) + 1 of those crossings along s and
  along t, with one sample more on each side.

Self-shadow lookups go from a light towards P on the object: P lies on the object's surface
as its depth field puts it, inside the grown box; occluder lookups go from the light through
the occluder's box, which the per-pixel test has checked.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import math
import mmap

import numpy as np
from numba import njit

from lftools.codec.blocks import MISS_THRESHOLD
from lftools.codec.container import agree_with_depth
from lftools.render.numba_engine import (P_AXIS, P_CELL, P_CX, P_DIST, P_NS, P_PIN, P_SH0, P_SIGN, _pack, _to_model)

FOOTPRINT_PAD = (0.1, 4.0)
"""The object's box is grown by this fraction of its largest half extent plus this many of
its largest uv cell before it is projected: room for a surface point P that the depth
interpolation or the depth correction puts outside the box."""

POISON = (255, 0, 255)
"""What `ChunkCache(poison=True)` writes outside the decoded chunks: channel bytes 255,
depth code 0 (a hit) and boundary code 255 (deep inside), so that a lookup reading there
changes the pixel."""


class ChunkCache:
    """The decoded chunks of a `ChunkedFields` in a `FastRenderer`'s arrays, bounded by
    `fields.cache_bytes` (7 bytes a ray, 8 with boundary codes), least recently used dropped first.

    Built by the renderer, which registers each slab (`add_slab`) and then calls `finish`;
    `chan`, `depth` are the arrays it renders from; `prepare(renderer, frame)` makes them
    hold what the frame reads. ``stats`` counts frames, chunks decoded and dropped, and the
    bytes resident."""

    def __init__(self, fields, total_rays: int, boundary_rays: int = 0, *, poison: bool = False):
        self.fields = fields
        self.budget = int(fields.cache_bytes)
        self.poison = poison
        self._maps = [mmap.mmap(-1, max(1, n * item)) for n, item in ((total_rays, 5), (total_rays, 2), (boundary_rays, 1))]
        self.chan = np.frombuffer(self._maps[0], np.uint8)[:total_rays * 5].reshape(total_rays, 5)
        self.depth = np.frombuffer(self._maps[1], np.uint16)[:total_rays]
        self.bnd = np.frombuffer(self._maps[2], np.uint8)[:boundary_rays]
        if poison:
            self.chan[:] = POISON[0]
            self.depth[:] = POISON[1]
            self.bnd[:] = POISON[2]
        self.chunks = []  # (model, slab, c, [(first ray, end ray) per s sample], bytes, geometry, boundary offset)
        self.st_first = []  # per slab row: its first entry in st_chunk
        self.st_chunk = []  # per slab row and st sample (s * Nt + t): the chunk holding it
        self.stats = {"frames": 0, "decoded": 0, "dropped": 0, "resident_bytes": 0}

    def add_slab(self, model: str, slab: str, row: int, off: int, shape: tuple, boff: int = -1) -> None:
        """Register slab `row` of the renderer's parameter table, whose rays start at `off`
        (its boundary codes at `boff` in `bnd`, −1: the renderer does not use them)."""
        assert row == len(self.st_first)
        ns, nt, nu, nv = (int(x) for x in shape)
        self.st_first.append(sum(x.size for x in self.st_chunk))
        ids = np.empty((ns, nt), np.int64)
        for c, (s0, s1, t0, t1) in enumerate(self.fields.spans(model, slab)):
            ids[s0:s1, t0:t1] = len(self.chunks)
            runs = [(off + (s * nt + t0) * nu * nv, off + (s * nt + t1) * nu * nv) for s in range(s0, s1)]
            rays = (s1 - s0) * (t1 - t0) * nu * nv
            self.chunks.append((model, slab, c, runs, rays * (7 + (boff >= 0)), (off, s0, s1, t0, t1, nt, nu, nv), boff))
        self.st_chunk.append(ids.reshape(-1))

    def finish(self) -> None:
        """After the last `add_slab`: the tables `prepare` uses."""
        self.st_first = np.asarray(self.st_first + [0], np.int64)
        self.st_chunk = np.concatenate(self.st_chunk) if self.st_chunk else np.zeros(0, np.int64)
        self.nbytes = np.array([c[4] for c in self.chunks], np.int64)
        self.filled = np.zeros(len(self.chunks), bool)
        self.used = np.zeros(len(self.chunks), np.int64)  # the frame counter when last needed

    def needed(self, renderer, frame) -> np.ndarray:
        """(chunks,) bool: the chunks the frame's lookups can read."""
        objs = frame.objects
        om = np.array([renderer.model_index[ob.model] for ob in objs], np.int64)
        rot = np.stack([ob.pose.rotation for ob in objs]).astype(np.float64)
        tra = np.stack([ob.pose.translation for ob in objs]).astype(np.float64)
        src = np.array([frame.camera.position] + [l.position for l in frame.lights if l.on], np.float64).reshape(-1, 3)
        need_st = np.zeros(len(self.st_chunk), np.bool_)
        _footprint(renderer.params, renderer.slab_of, renderer.boxes, om, rot, tra, src, FOOTPRINT_PAD[0],
                   FOOTPRINT_PAD[1], self.st_first, need_st)
        need = np.zeros(len(self.chunks), bool)
        need[self.st_chunk[need_st]] = True
        return need

    def prepare(self, renderer, frame) -> None:
        """Decode the chunks the frame reads that are not resident; then drop the least
        recently used ones beyond the bound (never one this frame reads)."""
        self.stats["frames"] += 1
        tick = self.stats["frames"]
        need = self.needed(renderer, frame)
        self.used[need] = tick
        boundaries = {}  # (model, slab) -> its stored boundary codes, decoded once this frame
        todo = np.flatnonzero(need & ~self.filled)
        for k in todo:
            self._fill(int(k), boundaries)
        if len(todo):
            del boundaries
            give_back_heap()
        over = int(self.nbytes[self.filled].sum()) - self.budget
        if over > 0:
            old = np.flatnonzero(self.filled & ~need)
            for k in old[np.argsort(self.used[old], kind="stable")]:
                if over <= 0:
                    break
                self._drop(int(k))
                over -= int(self.nbytes[k])
        self.stats["resident_bytes"] = int(self.nbytes[self.filled].sum())

    def _fill(self, k: int, boundaries: dict) -> None:
        model, slab, c, runs, _, (off, s0, s1, t0, t1, nt, nu, nv), boff = self.chunks[k]

        def stored():  # the slab's stored boundary codes, decoded once a frame
            if (model, slab) not in boundaries:
                boundaries[model, slab] = self.fields.boundary(model, slab)
            return boundaries[model, slab]
        codes = self.fields.codes(model, slab, c)
        if codes is not None:  # straight from the codebook into the arrays (`_unpack`)
            ch, codebook = codes
            bu, bv, bs, bt, nc, nd, miss, scale = self.fields.layout(model, slab)
            hit = np.zeros(0, np.uint8) if ch.hit is None else ch.hit.reshape(-1).view(np.uint8)
            lo, hi = _unpack(codebook, ch.idx, ch.empty, hit, -(-(s1 - s0) // bs), -(-(t1 - t0) // bt), -(-nu // bu),
                             -(-nv // bv), bs, bt, bu, bv, nc, nd, s0, t0, s1 - s0, t1 - t0, nt, nu, nv, off, miss, scale,
                             MISS_THRESHOLD, self.chan, self.depth)
            err = self.fields.hit_error(model, slab, c, (lo, hi) if lo <= hi else ())
            if err is not None:
                raise err
            if boff >= 0:
                bnd = stored()[s0:s1, t0:t1]
        else:
            a, d, z, bnd = self.fields.decode(model, slab, c, stored() if boff >= 0 else None)
            for i, (r0, r1) in enumerate(runs):  # one run of rays per s sample of the chunk
                n = r1 - r0
                _pack(np.ascontiguousarray(a[i]).reshape(n, 3), np.ascontiguousarray(d[i]).reshape(n, -1),
                      np.ascontiguousarray(z[i]).reshape(n), self.chan[r0:r1], self.depth[r0:r1])
        if boff >= 0:
            sf = self.fields.models[model].slabs[slab]
            for i, (r0, r1) in enumerate(runs):  # the codes as decode_compressed gives them
                hits = self.depth[r0:r1] != sf.depth_miss
                self.bnd[boff + r0 - off:boff + r1 - off] = agree_with_depth(bnd[i].reshape(-1), hits, sf.boundary_bits)
        self.filled[k] = True
        self.stats["decoded"] += 1

    def _drop(self, k: int) -> None:
        off, boff = self.chunks[k][5][0], self.chunks[k][6]
        for r0, r1 in self.chunks[k][3]:
            if self.poison:
                self.chan[r0:r1] = POISON[0]
                self.depth[r0:r1] = POISON[1]
                if boff >= 0:
                    self.bnd[boff + r0 - off:boff + r1 - off] = POISON[2]
                continue
            spans = [(self._maps[0], 5, r0, r1), (self._maps[1], 2, r0, r1)]
            if boff >= 0:
                spans.append((self._maps[2], 1, boff + r0 - off, boff + r1 - off))
            for mm, item, a, b in spans:
                lo = -(-a * item // mmap.PAGESIZE) * mmap.PAGESIZE
                hi = b * item // mmap.PAGESIZE * mmap.PAGESIZE
                if hi > lo:  # whole pages only: the pages at either end may hold a neighbour's rays
                    mm.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
        self.filled[k] = False
        self.stats["dropped"] += 1


def give_back_heap() -> None:
    """Return the C heap's free memory to the system (glibc's malloc_trim; nothing elsewhere):
    a chunk's decoding frees its temporaries (wavefront tables, a slab's boundary codes), which
    glibc otherwise keeps resident (the benchmark's 24 frames: 363 -> 304 MB growth)."""
    name = ctypes.util.find_library("c")
    trim = getattr(ctypes.CDLL(name), "malloc_trim", None) if name else None
    if trim is not None:
        trim(0)


@njit(cache=True)
def _unpack(codebook, idx, empty, hit, gs, gt, gu, gv, bs, bt, bu, bv, nc, nd, s0, t0, ns, nt_c, nt, nu, nv, off, miss, scale,
            threshold, chan, depth):
    """Write a chunk's rays into the renderer's arrays straight from its codewords: what
    lftools.codec.blocks.from_blocks and then `_pack` write, bit for bit (depth in the vector:
    a component >= threshold is MISS, else rint(x * scale) clipped to [0, miss − 1]; with a
    coverage stream, `hit` (the chunk's rays, C order; empty without) decides MISS instead of
    the threshold; colour and diffuse 0 at MISS; an empty block is all MISS). The chunk: blocks (gs, gt, gu, gv) of
    (bs, bt, bu, bv) samples with nc channels (nd diffuse), covering st samples s0 … s0 + ns,
    t0 … t0 + nt_c of a slab with nt t samples and nu × nv uv samples, whose rays start at
    `off`. Returns the lowest and highest hit depth code written (lo > hi when none)."""
    lo, hi = miss, -1
    j = 0
    for b in range(gs * gt * gu * gv):  # blocks in C order over (s, t, u, v)
        sb, tb, ub, vb = b // (gt * gu * gv), b // (gu * gv) % gt, b // gv % gu, b % gv
        e = empty[b]
        row = 0
        if not e:
            row = idx[j]
            j += 1
        for i_s in range(bs):
            s = sb * bs + i_s
            for i_t in range(bt):
                t = tb * bt + i_t
                for i_u in range(bu):
                    u = ub * bu + i_u
                    for i_v in range(bv):
                        v = vb * bv + i_v
                        if s >= ns or t >= nt_c or u >= nu or v >= nv:
                            continue  # padding past the slab's edge
                        r = off + (((s0 + s) * nt + t0 + t) * nu + u) * nv + v
                        comp = (((i_s * bt + i_t) * bu + i_u) * bv + i_v) * nc
                        q = miss
                        if not e:
                            x = codebook[row, comp + nc - 1]
                            covered = hit[((s * nt_c + t) * nu + u) * nv + v] != 0 if hit.shape[0] > 0 else x < threshold
                            if covered:
                                q = int(min(max(np.rint(x * scale), 0.0), miss - 1.0))
                        depth[r] = q
                        if q == miss:
                            for ch in range(5):
                                chan[r, ch] = 0
                            continue
                        lo, hi = min(lo, q), max(hi, q)
                        for ch in range(4):
                            chan[r, ch] = codebook[row, comp + ch]
                        chan[r, 4] = codebook[row, comp + 4] if nd == 2 else 0
    return lo, hi


@njit(cache=True)
def _footprint(params, slab_of, boxes, om, rot, tra, sources, pad_frac, pad_cells, st_first, need):
    """need[st_first[si] + s * Nt + t] = True for every st sample of slab si that a lookup along a line
    from one of `sources` (world points, (S, 3)) into an object's box can read (module doc).
    params, slab_of, boxes: the FastRenderer's tables; om, rot, tra: the frame's objects'
    model rows and poses (world = rot @ model + tra)."""
    corners = np.empty((8, 3))
    dirs = np.empty((8, 3))
    for i in range(om.shape[0]):
        m = om[i]
        cell = 0.0
        for k in range(6):
            if slab_of[m, k] >= 0:
                cell = max(cell, params[slab_of[m, k], P_CELL])
        half = 0.0
        for ax in range(3):
            half = max(half, (boxes[m, 3 + ax] - boxes[m, ax]) / 2)
        pad = pad_frac * half + pad_cells * cell
        for k in range(8):
            corners[k, 0] = boxes[m, 3] + pad if k & 1 else boxes[m, 0] - pad
            corners[k, 1] = boxes[m, 4] + pad if k & 2 else boxes[m, 1] - pad
            corners[k, 2] = boxes[m, 5] + pad if k & 4 else boxes[m, 2] - pad
        for q in range(sources.shape[0]):
            x = _to_model(rot, tra, i, sources[q, 0], sources[q, 1], sources[q, 2])
            inside = True
            for ax in range(3):
                if x[ax] < boxes[m, ax] - pad or x[ax] > boxes[m, 3 + ax] + pad:
                    inside = False
            for k in range(8):
                for ax in range(3):
                    dirs[k, ax] = corners[k, ax] - x[ax]
            for k6 in range(6):
                si = slab_of[m, k6]
                if si < 0:
                    continue
                # a pinhole slab is also read by pinhole 'march' for lines that miss in the
                # slab _choose picks (numba_engine._fallback): any line may read it
                if not inside and params[si, P_PIN] <= 0 and not _can_choose(params, slab_of[m], si, dirs):
                    continue
                _mark(params, si, x, dirs, inside, st_first, need)


@njit(cache=True)
def _score(params, si, d):
    a = int(params[si, P_AXIS])
    return -params[si, P_SIGN] * d[a]


@njit(cache=True)
def _can_choose(params, slabs_m, si, dirs):
    """Whether some direction in the cone of `dirs` (8, 3) gives slab si a positive score
    not below any other slab's (the renderer's `_choose` can pick it)."""
    best = -np.inf
    for k in range(8):
        best = max(best, _score(params, si, dirs[k]))
    if best <= 0:
        return False
    for k6 in range(6):
        sj = slabs_m[k6]
        if sj < 0 or sj == si:
            continue
        gap = -np.inf
        for k in range(8):
            gap = max(gap, _score(params, si, dirs[k]) - _score(params, sj, dirs[k]))
        if gap < 0:
            return False
    return True


@njit(cache=True)
def _mark(params, si, x, dirs, inside, st_first, need):
    """Mark the st samples of slab si that lines from x through the box (corner directions
    `dirs`) can read: around their st crossings, one sample more on each side."""
    a = int(params[si, P_AXIS])
    pos, neg = 0, 0
    for k in range(8):
        if dirs[k, a] > 0:
            pos += 1
        elif dirs[k, a] < 0:
            neg += 1
    bounded = not inside and (pos == 8 or neg == 8)
    s0, s1 = _range(params, si, x, dirs, bounded, 0)
    t0, t1 = _range(params, si, x, dirs, bounded, 1)
    nt = int(params[si, P_NS + 1])
    for s in range(s0, s1 + 1):
        for t in range(t0, t1 + 1):
            need[st_first[si] + s * nt + t] = True


@njit(cache=True)
def _range(params, si, x, dirs, bounded, j):
    """The samples (first, last) along st axis j (0: s, 1: t) of slab si around the crossings
    of the lines from x along `dirs`; every sample when not `bounded`."""
    n = int(params[si, P_NS + j])
    if not bounded:
        return 0, n - 1
    a = int(params[si, P_AXIS])
    b = (1 if a == 0 else 0) if j == 0 else (1 if a == 2 else 2)
    plane = params[si, P_CX + a] + params[si, P_SIGN] * params[si, P_DIST]
    half = params[si, P_SH0 + j]
    gmin, gmax = np.inf, -np.inf
    for k in range(8):
        lst = (plane - x[a]) / dirs[k, a]
        v = x[b] + lst * dirs[k, b] - params[si, P_CX + b]
        g = (v + half) / (2 * half) * n - 0.5
        gmin, gmax = min(gmin, g), max(gmax, g)
    return max(0, int(math.floor(max(gmin, -2.0))) - 1), min(n - 1, int(math.floor(min(gmax, n + 1.0))) + 2)
