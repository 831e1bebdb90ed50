"""Block vectors: the 8-bit rays of a slab grouped into vectors for VQ (docs/design.md §6).

A *ray* of a slab has C channels, in this order: R, G, B (ambient), the diffuse channel(s)
(1 for kind 'ratio', 2 for 'normal': o_u, o_v), and the depth (in *vector space*, below).
A *block* is (bu, bv, bs, bt) neighbouring samples of the (Ns, Nt, Nu, Nv) grid; its vector
has ``bs·bt·bu·bv·C`` uint8 components in C order over (i_s, i_t, i_u, i_v, c): the channel
varies fastest. Blocks are numbered in C order over the block grid
(Ns/bs, Nt/bt, Nu/bu, Nv/bv) (st first, as the fields). A grid dimension that the block does
not divide is padded by repeating the last sample (``np.pad(mode='edge')``: it adds no
artificial silhouette) and cropped on decode.

Depth in vector space (the coverage gap). The depth code q of a hit, in [0, miss), is mapped
to ``round(q · depth_top / (miss − 1))`` in [0, depth_top]; MISS is mapped to 255. On decode a
component ``>= miss_threshold`` is MISS, anything below is a hit. The gap between depth_top
and 255 makes a codeword that turns a hit into a MISS (or back) cost at least
``(255 − miss_threshold)² × depth weight`` per sample, so that VQ keeps silhouettes;
`lftools.codec.container` then *guarantees* coverage by re-choosing, for the few vectors whose
decoded coverage still differs, among the codewords with exactly their coverage
(renderer interpolation treats MISS explicitly: a hit decoded as MISS punches a hole,
a MISS decoded as a hit grows a halo). The mapping also serves depth_bits > 8 (uint16
codes): the vector keeps depth_top + 1 levels whatever the bits, and the decoder maps back.

"Don't care" samples: the colour and diffuse channels of a MISS sample carry nothing (the
renderer never reads them). Before quantisation they are filled with the mean of the hit
samples of the same block (`fill_miss`), so that VQ spends no codewords on the jump from a
colour to the bake's zero; the decoder writes zeros there again, as the bake does.

All-MISS blocks (the background around an object) are flagged in `Blocks.empty` and are not
quantised: the container stores a skip map and codes only the other blocks.

Presets (the paper's §4 shapes; `BLOCK_PRESETS`):

- "80": (2, 2, 2, 2), depth in the vector: 16 rays × 5 channels, the paper's large parts.
- "20": (2, 2, 1, 1), depth in the vector: 4 rays × 5 channels, the paper's small parts.
- "16": (2, 2, 1, 1) with depth *beside* the vector (``depth='side'``): 4 rays × 4 channels
  (R, G, B, ratio), the paper's flat parts (walls, floor: st 1×1), where the depth carries
  nothing but the coverage and a constant. The depth codes are then stored losslessly in a
  side stream (zstd), so coverage is exact; this is cheap only where the depth codes are
  (nearly) constant over the hits, which is what the paper's 16 assumes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MISS_CODE = 255
"""Vector-space value of a MISS depth sample."""
DEPTH_TOP = 191
"""Vector-space value of the largest valid depth code (the suggestion of the design; see
formats/compressed.md for the measurement that kept it)."""
MISS_THRESHOLD = 223
"""Decoded depth components >= this are MISS (midway between DEPTH_TOP and MISS_CODE)."""

CHANNEL_WEIGHTS = {"rgb": 1.0, "diffuse": 1.0, "depth": 4.0}
"""Default distortion weight per channel group: squared error of a depth component (in
vector-space units) counts 4× an RGB or diffuse one. An error in depth moves a shadow edge
(the shadow test compares depths with a bias of a few codes) or a silhouette, an error in
colour only tints a pixel; measured in formats/compressed.md ("Channel weights")."""


DEPTHS = ("vector", "side", "near")
"""Where a block's depth goes (BlockSpec.depth)."""
MAX_DELTA = 64
"""Largest delta of depth 'near' (a step of 2·64 + 1 = 129 codes: half the 8-bit codes)."""


@dataclass(frozen=True)
class BlockSpec:
    """How a slab's rays are grouped into vectors."""

    shape: tuple = (2, 2, 2, 2)
    """(bu, bv, bs, bt) samples per block along u, v, s, t."""
    depth: str = "vector"
    """'vector': depth is a component of the vector; 'side': stored losslessly beside it
    (zstd); 'near': beside it in the near-lossless stream of lftools.codec.depthcode, every
    decoded code within `delta` of the baked one (with the coverage in its stream)."""
    delta: int = 0
    """The bound on a decoded depth code's error with depth 'near' (0: lossless); 0 otherwise."""

    def __post_init__(self):
        shp = tuple(int(x) for x in self.shape)
        if len(shp) != 4 or min(shp) < 1:
            raise ValueError(f"block shape must be 4 positive integers (bu, bv, bs, bt), got {self.shape!r}")
        if self.depth not in DEPTHS:
            raise ValueError(f"block depth must be one of {DEPTHS}, got {self.depth!r}")
        if not (0 <= int(self.delta) <= MAX_DELTA) or (self.depth != "near" and int(self.delta)):
            raise ValueError(f"block delta must be 0 … {MAX_DELTA} with depth 'near' and 0 otherwise, got {self.delta!r}")
        object.__setattr__(self, "shape", shp)
        object.__setattr__(self, "delta", int(self.delta))

    @property
    def samples(self) -> int:
        return int(np.prod(self.shape))

    def channels(self, diffuse_kind: str) -> int:
        """Channels per ray in the vector: 3 + (1 ratio | 2 normal) + (1 if depth in vector)."""
        return 3 + (1 if diffuse_kind == "ratio" else 2) + (1 if self.depth == "vector" else 0)

    def dim(self, diffuse_kind: str = "ratio") -> int:
        return self.samples * self.channels(diffuse_kind)

    def to_dict(self) -> dict:
        """{shape, depth} (and `delta` with depth 'near': older codecs keep their bytes)."""
        return {"shape": list(self.shape), "depth": self.depth, **({"delta": self.delta} if self.depth == "near" else {})}

    def label(self) -> str:
        """A short name: 'bu,bv,bs,bt:depth' ('…:near2' with delta 2), as the --block option writes it."""
        return ",".join(map(str, self.shape)) + ":" + self.depth + (str(self.delta) if self.depth == "near" else "")


BLOCK_PRESETS = {
    "80": BlockSpec((2, 2, 2, 2)),
    "20": BlockSpec((2, 2, 1, 1)),
    "16": BlockSpec((2, 2, 1, 1), depth="side"),
}
"""The paper's vector dimensions (with a ratio diffuse channel) as named block shapes."""


def block_spec(x) -> BlockSpec:
    """A BlockSpec from a preset name ("80", "20", "16"), a (bu, bv, bs, bt) tuple or a BlockSpec."""
    if isinstance(x, BlockSpec):
        return x
    if isinstance(x, (str, int)) and str(x) in BLOCK_PRESETS:
        return BLOCK_PRESETS[str(x)]
    if isinstance(x, dict):
        return BlockSpec(tuple(x["shape"]), x.get("depth", "vector"), x.get("delta", 0))
    if isinstance(x, str):
        raise ValueError(f"unknown block preset {x!r} (known: {', '.join(BLOCK_PRESETS)})")
    return BlockSpec(tuple(x))


def channel_weights(spec: BlockSpec, diffuse_kind: str, weights: dict | None = None) -> np.ndarray:
    """(dim,) float64 distortion weights of the vector components, from per-group weights
    {'rgb', 'diffuse', 'depth'} (missing keys take CHANNEL_WEIGHTS)."""
    w = {**CHANNEL_WEIGHTS, **(weights or {})}
    per_ray = [w["rgb"]] * 3 + [w["diffuse"]] * (1 if diffuse_kind == "ratio" else 2)
    if spec.depth == "vector":
        per_ray.append(w["depth"])
    return np.tile(np.asarray(per_ray, np.float64), spec.samples)


# ---------------------------------------------------------------------------------------
# Depth codes <-> vector space


def depth_to_vector(depth: np.ndarray, miss: int, *, depth_top: int = DEPTH_TOP) -> np.ndarray:
    """Depth codes (uint8/uint16, miss = MISS) → uint8 vector-space values (MISS → MISS_CODE)."""
    d = depth.astype(np.int64)
    out = np.rint(d * (depth_top / (miss - 1))).astype(np.uint8) if miss > 1 else np.zeros(d.shape, np.uint8)
    out[d == miss] = MISS_CODE
    return out


def depth_from_vector(x: np.ndarray, miss: int, *, depth_top: int = DEPTH_TOP,
                      miss_threshold: int = MISS_THRESHOLD) -> np.ndarray:
    """Vector-space uint8 values → depth codes (uint8 for miss <= 255, else uint16)."""
    dtype = np.uint8 if miss <= 255 else np.uint16
    x = np.asarray(x)
    q = np.clip(np.rint(x.astype(np.float64) * ((miss - 1) / depth_top)), 0, miss - 1).astype(dtype)
    q[x >= miss_threshold] = miss
    return q


def is_miss(x: np.ndarray, *, miss_threshold: int = MISS_THRESHOLD) -> np.ndarray:
    """Vector-space depth values → bool MISS."""
    return np.asarray(x) >= miss_threshold


# ---------------------------------------------------------------------------------------
# Slab <-> blocks


@dataclass
class Blocks:
    """The block vectors of one slab.

    vectors: (N, dim) uint8, N = prod(grid), C order over the block grid;
    empty: (N,) bool, the block is all MISS (it is not quantised);
    grid: (nbs, nbt, nbu, nbv) blocks along s, t, u, v;
    shape: (Ns, Nt, Nu, Nv) of the slab (before padding);
    side_depth: (Ns, Nt, Nu, Nv) depth codes when spec.depth == 'side', else None.
    """

    vectors: np.ndarray
    empty: np.ndarray
    grid: tuple
    shape: tuple
    spec: BlockSpec
    diffuse_kind: str
    depth_miss: int
    side_depth: np.ndarray | None = None

    @property
    def channels(self) -> int:
        return self.spec.channels(self.diffuse_kind)

    def coverage(self, vectors: np.ndarray | None = None) -> np.ndarray:
        """(N, samples) bool hit mask of `vectors` (default: self.vectors), from vector-space depth."""
        v = self.vectors if vectors is None else vectors
        if self.spec.depth == "side":
            raise ValueError("coverage is not in the vector when depth is stored beside it")
        return ~is_miss(v.reshape(len(v), self.spec.samples, self.channels)[:, :, -1])


def _pad_to(a: np.ndarray, mult: tuple) -> np.ndarray:
    pad = [(0, (-n) % m) for n, m in zip(a.shape[:4], mult)] + [(0, 0)] * (a.ndim - 4)
    return np.pad(a, pad, mode="edge") if any(p[1] for p in pad) else a


def block_axes(shape: tuple) -> tuple:
    """(bu, bv, bs, bt) → (bs, bt, bu, bv), the array axis order."""
    bu, bv, bs, bt = shape
    return (bs, bt, bu, bv)


def slab_rays(ambient: np.ndarray, diffuse: np.ndarray, depth: np.ndarray, depth_miss: int, *,
              depth_in_vector: bool = True, depth_top: int = DEPTH_TOP) -> np.ndarray:
    """(Ns, Nt, Nu, Nv, C) uint8 rays: R, G, B, diffuse (1|2), [vector-space depth]."""
    parts = [ambient, diffuse[..., None] if diffuse.ndim == 4 else diffuse]
    if depth_in_vector:
        parts.append(depth_to_vector(depth, depth_miss, depth_top=depth_top)[..., None])
    return np.concatenate(parts, axis=-1)


def fill_miss(vectors: np.ndarray, samples: int, channels: int, *, miss_threshold: int = MISS_THRESHOLD,
              depth: bool = False) -> np.ndarray:
    """Copy of (N, dim) vectors whose MISS samples' non-depth channels (and with `depth` the
    depth too) hold the mean of the block's hit samples (rounded); blocks without hits are
    left unchanged."""
    v = vectors.reshape(len(vectors), samples, channels).copy()
    hit = v[:, :, -1] < miss_threshold
    nhit = hit.sum(axis=1)
    part = (nhit > 0) & (nhit < samples)
    if part.any():
        vp, hp = v[part], hit[part]
        c = channels if depth else channels - 1
        col = vp[:, :, :c].astype(np.float64)
        mean = (col * hp[:, :, None]).sum(axis=1) / hp.sum(axis=1)[:, None]
        fill = np.rint(mean).astype(np.uint8)
        vp[:, :, :c] = np.where(hp[:, :, None], vp[:, :, :c], fill[:, None, :])
        v[part] = vp
    return v.reshape(vectors.shape)


def empty_blocks(depth: np.ndarray, depth_miss: int, spec) -> np.ndarray:
    """(blocks,) bool, in block order: the all-MISS blocks of a slab's (Ns, Nt, Nu, Nv) depth
    codes under block `spec` (padded as `to_blocks` pads), without building the vectors."""
    b = block_axes(block_spec(spec).shape)
    dpad = _pad_to(depth, b)
    g = tuple(n // m for n, m in zip(dpad.shape, b))
    return (dpad.reshape(g[0], b[0], g[1], b[1], g[2], b[2], g[3], b[3]) == depth_miss).all(axis=(1, 3, 5, 7)).reshape(-1)


def to_blocks(ambient: np.ndarray, diffuse: np.ndarray, depth: np.ndarray, depth_miss: int, spec=BLOCK_PRESETS["80"], *,
              depth_top: int = DEPTH_TOP, fill: bool = True, fill_depth: bool = False) -> Blocks:
    """Group a slab's fields into block vectors.

    ambient (Ns, Nt, Nu, Nv, 3) uint8, diffuse (Ns, Nt, Nu, Nv[, 2]) uint8, depth
    (Ns, Nt, Nu, Nv) uint8|uint16 with code depth_miss = MISS. `fill` replaces the colour of
    MISS samples by the block's mean hit colour (see module docstring); `fill_depth` their
    depth too, by the mean hit depth (when the coverage is coded apart from the vectors, a
    MISS sample is don't-care in every channel). `empty` is the baked coverage either way.
    """
    spec = block_spec(spec)
    kind = "ratio" if diffuse.ndim == 4 else "normal"
    in_vec = spec.depth == "vector"
    rays = slab_rays(ambient, diffuse, depth, depth_miss, depth_in_vector=in_vec, depth_top=depth_top)
    shape = tuple(depth.shape)
    b = block_axes(spec.shape)
    padded = _pad_to(rays, b)
    c = padded.shape[-1]
    grid = tuple(n // m for n, m in zip(padded.shape[:4], b))
    # (gs, bs, gt, bt, gu, bu, gv, bv, c) → (gs, gt, gu, gv, bs, bt, bu, bv, c)
    v = padded.reshape(grid[0], b[0], grid[1], b[1], grid[2], b[2], grid[3], b[3], c)
    v = v.transpose(0, 2, 4, 6, 1, 3, 5, 7, 8).reshape(int(np.prod(grid)), spec.samples * c)
    v = np.ascontiguousarray(v)
    if in_vec:
        empty = (v.reshape(len(v), spec.samples, c)[:, :, -1] == MISS_CODE).all(axis=1)
        if fill:
            v = fill_miss(v, spec.samples, c, depth=fill_depth)
        side = None
    else:
        empty = empty_blocks(depth, depth_miss, spec)
        side = np.ascontiguousarray(depth)
    return Blocks(v, empty, grid, shape, spec, kind, int(depth_miss), side)


def from_blocks(vectors: np.ndarray, grid: tuple, shape: tuple, spec, diffuse_kind: str, depth_miss: int, *,
                side_depth: np.ndarray | None = None, depth_top: int = DEPTH_TOP,
                miss_threshold: int = MISS_THRESHOLD, hit: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of `to_blocks`: (N, dim) uint8 vectors → (ambient, diffuse, depth) arrays of `shape`.

    Colour and diffuse channels of MISS samples are set to 0 (the bake's convention).
    With spec.depth 'side' or 'near' the depth is `side_depth` (required), and its MISS zeroes
    the colour the same way. `hit` (shape, bool): the coverage decoded apart from the
    vectors; a hit then takes its depth from its component whatever its value (never MISS),
    and every other ray is MISS.
    """
    spec = block_spec(spec)
    b = block_axes(spec.shape)
    c = spec.channels(diffuse_kind)
    g = tuple(int(x) for x in grid)
    a = np.asarray(vectors, np.uint8).reshape(g[0], g[1], g[2], g[3], b[0], b[1], b[2], b[3], c)
    a = a.transpose(0, 4, 1, 5, 2, 6, 3, 7, 8).reshape(g[0] * b[0], g[1] * b[1], g[2] * b[2], g[3] * b[3], c)
    a = a[: shape[0], : shape[1], : shape[2], : shape[3]]
    nd = 1 if diffuse_kind == "ratio" else 2
    if spec.depth == "vector" and hit is not None:
        depth = depth_from_vector(a[..., -1], depth_miss, depth_top=depth_top, miss_threshold=MISS_CODE + 1)
        depth[~hit] = depth_miss
    elif spec.depth == "vector":
        depth = depth_from_vector(a[..., -1], depth_miss, depth_top=depth_top, miss_threshold=miss_threshold)
    else:
        if side_depth is None:
            raise ValueError(f"block depth is {spec.depth!r}: side_depth is required")
        depth = np.asarray(side_depth)
    miss = depth == depth_miss
    ambient = np.ascontiguousarray(a[..., :3])
    diffuse = np.ascontiguousarray(a[..., 3] if nd == 1 else a[..., 3:5])
    ambient[miss] = 0
    diffuse[miss] = 0
    return ambient, diffuse, np.ascontiguousarray(depth)


def coverage_of(vectors: np.ndarray, samples: int, channels: int, *, miss_threshold: int = MISS_THRESHOLD) -> np.ndarray:
    """(N, samples) bool hit mask of (N, dim) vectors whose last channel is vector-space depth."""
    v = np.asarray(vectors)
    return v.reshape(len(v), samples, channels)[:, :, -1] < miss_threshold


@dataclass
class CoverageRepair:
    """What `enforce_coverage` changed: vectors re-chosen, codewords replaced or appended."""

    rechosen: int = 0
    patterns_added: int = 0
    replaced: int = 0
    appended: int = 0

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def enforce_coverage(vectors: np.ndarray, idx: np.ndarray, codebook: np.ndarray, samples: int, channels: int,
                     weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, CoverageRepair]:
    """Make every decoded vector keep its coverage exactly (hit stays hit, MISS stays MISS).

    vectors (N, dim) uint8 and their indices idx (N,) into codebook (K, dim) uint8.
    1. A coverage pattern of the data that no codeword has gets a new codeword: the rounded
       mean of the vectors with that pattern (a mean of hits is a hit and of MISS a MISS, so
       it has the pattern). It replaces the least-used *spare* codeword (one whose pattern
       the data lacks or other codewords also have), or is appended when none is left;
       K grows only when the data has more coverage patterns than K codewords can hold.
    2. Every vector whose codeword now has the wrong pattern is re-chosen by exhaustive
       weighted search among the codewords with its own pattern.
    Returns (codebook, idx, CoverageRepair). The same in pieces, for vectors that come in
    chunks: `CoverageStats` (step 1, fed chunk by chunk) and `rechoose` (step 2, per chunk).
    """
    stats = CoverageStats(codebook, samples, channels)
    stats.add(vectors, idx)
    cb, rep = stats.repaired()
    idx, rep.rechosen = rechoose(vectors, idx, cb, samples, channels, weights)
    return cb, idx, rep


def _patterns(vectors: np.ndarray, samples: int, channels: int) -> np.ndarray:
    """(N, ceil(samples / 8)) uint8: each vector's coverage pattern, packed."""
    return np.packbits(coverage_of(vectors, samples, channels), axis=1)


class CoverageStats:
    """Step 1 of `enforce_coverage` over vectors given chunk by chunk (`add`): the data's
    coverage patterns, the vectors' sums for those no codeword has, the codewords' usage."""

    def __init__(self, codebook: np.ndarray, samples: int, channels: int):
        self.cb = np.asarray(codebook, np.uint8).copy()
        self.samples, self.channels = samples, channels
        self.cb_keys = [k.tobytes() for k in _patterns(self.cb, samples, channels)]
        self.have = set(self.cb_keys)
        self.count: dict = {}  # pattern (bytes) → vectors with it
        self.sums: dict = {}  # pattern no codeword has → (dim,) float64 sum of its vectors (exact: integers)
        self.usage = np.zeros(len(self.cb), np.int64)

    def add(self, vectors: np.ndarray, idx: np.ndarray) -> None:
        """Count a chunk: vectors (n, dim) uint8 and their indices (n,) into the codebook."""
        self.usage += np.bincount(np.asarray(idx, np.int64), minlength=len(self.cb))
        if not len(vectors):
            return
        keys, inv, n = np.unique(_patterns(vectors, self.samples, self.channels), axis=0, return_inverse=True,
                                 return_counts=True)
        inv = inv.reshape(-1)
        for i, k in enumerate(keys):
            kb = k.tobytes()
            self.count[kb] = self.count.get(kb, 0) + int(n[i])
            if kb not in self.have:
                self.sums[kb] = self.sums.get(kb, 0.0) + vectors[inv == i].astype(np.float64).sum(axis=0)

    def repaired(self) -> tuple[np.ndarray, CoverageRepair]:
        """(the codebook with a codeword for every pattern of the data, CoverageRepair with
        everything but `rechosen`)."""
        rep = CoverageRepair()
        cb = self.cb.copy()
        keys = sorted(self.count)  # np.unique's order (bytes compare as the packed rows)
        missing = [k for k in keys if k not in self.have]
        if not missing:
            return cb, rep
        rep.patterns_added = len(missing)
        left = {k: 0 for k in keys}
        for k in self.cb_keys:
            if k in left:
                left[k] += 1
        # A codeword may go if the data lacks its pattern or another codeword keeps that
        # pattern; take them least-used first.
        slots = []
        for j in np.lexsort((np.arange(len(cb)), self.usage)):
            if len(slots) == len(missing):
                break
            k = self.cb_keys[j]
            if k in left:
                if left[k] <= 1:
                    continue
                left[k] -= 1
            slots.append(int(j))
        new = np.array([np.clip(np.rint(self.sums[k] / self.count[k]), 0, 255).astype(np.uint8) for k in missing], np.uint8)
        rep.replaced = len(slots)
        cb[slots] = new[: len(slots)]
        if len(new) > len(slots):
            rep.appended = len(new) - len(slots)
            cb = np.concatenate([cb, new[len(slots):]])
        return cb, rep


def rechoose(vectors: np.ndarray, idx: np.ndarray, codebook: np.ndarray, samples: int, channels: int,
             weights: np.ndarray) -> tuple[np.ndarray, int]:
    """Step 2 of `enforce_coverage`: (idx (N,) int64 with every vector whose codeword has
    another coverage pattern re-chosen by exhaustive weighted search among the codewords of
    its own pattern, how many were). Each vector on its own: chunks give the whole's answer."""
    idx = np.asarray(idx, np.int64).copy()
    if not len(vectors):
        return idx, 0
    pv, pc = _patterns(vectors, samples, channels), _patterns(codebook, samples, channels)
    wrong = np.flatnonzero((pc[idx] != pv).any(axis=1))
    if len(wrong):
        w = np.asarray(weights, np.float64)
        c_all = codebook.astype(np.float64)
        keys, inv = np.unique(pv[wrong], axis=0, return_inverse=True)
        for i, k in enumerate(keys):
            rows = wrong[inv.reshape(-1) == i]
            cand = np.flatnonzero((pc == k).all(axis=1))
            x = vectors[rows].astype(np.float64)
            c = c_all[cand]
            d = (c * c * w).sum(axis=1)[None, :] - 2 * (x * w) @ c.T
            idx[rows] = cand[np.argmin(d, axis=1)]
    return idx, int(len(wrong))


def slab_to_blocks(sf, spec=BLOCK_PRESETS["80"], **kw) -> Blocks:
    """`to_blocks` of a lftools.fields.container.SlabFields."""
    return to_blocks(sf.ambient, sf.diffuse, sf.depth, sf.depth_miss, spec, **kw)


def empty_vector(spec, diffuse_kind: str) -> np.ndarray:
    """(dim,) uint8: the vector of an all-MISS block (colour 0, depth MISS_CODE)."""
    spec = block_spec(spec)
    c = spec.channels(diffuse_kind)
    v = np.zeros((spec.samples, c), np.uint8)
    if spec.depth == "vector":
        v[:, -1] = MISS_CODE
    return v.reshape(-1)
