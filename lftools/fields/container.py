"""Per-model sub-light-fields in memory, and the fields container (formats/fields.md).

Per slab, over the grid (Ns, Nt, Nu, Nv) (st index first: ``ambient[s, t]`` is the image
of the uv plane seen from st sample (s, t)):

- ``ambient``: (Ns, Nt, Nu, Nv, 3) uint8, albedo at the first hit × 255 (linear);
- ``diffuse``: (Ns, Nt, Nu, Nv) uint8 ratio cos θ × 255 (kind 'ratio'), or
  (Ns, Nt, Nu, Nv, 2) uint8 octahedral normal, model frame, ``(o + 1) / 2 × 255`` ('normal');
- ``depth``: (Ns, Nt, Nu, Nv) uint8 (uint16 above 8 bits): code q in [0, miss) stands for
  ``offset + scale × q`` metres; q == miss = 2**bits - 1 is MISS (the ray hits nothing);
- ``boundary`` (optional, version 3): (Ns, Nt, Nu, Nv) uint8 code of the ray's signed distance
  to the silhouette in its own st view (lftools.fields.boundary.quantize_boundary); a code
  >= 2**(boundary_bits - 1) exactly where the ray hits (docs/design.md §10).

The container is read through lftools.containers (the checks and messages it shares with the
compressed container) and written sealed with its whole-file checksum, piece by piece:
`FieldsWriter.open(path, scene_name, attrs)` opens it through `lftools.containers.writing`
(atomic, sealed after it is closed); `model(mf)` writes a model's attributes; `slab(...)`
creates a slab's chunked datasets (one st view per HDF5 chunk) up front and returns a
`SlabWriter`, which takes the bake's chunks as they come (`write`) and, once every view is
written, quantises the depth (its offset and scale need the whole slab's range) from a
scratch file of the float depths and writes the slab's attributes (`finish`). `write_fields`
of an in-memory `Fields` goes through the same writer, so both give the same bytes, and a
bake never holds more than a chunk of st views in memory.

`read_fields(packed=True)` (what `lftools render` reads for the numba engine) reads the same
values with the same checks straight into the numba renderer's layout (`PackedRays`): every
slab's arrays are views of three shared arrays, which a renderer then uses without copying
them, so that the rays are written once in the process instead of twice (read, then packed)
and held once (7 bytes a ray, 8 with boundary codes, instead of 6-8 + 7-8).
"""
from __future__ import annotations

import contextlib
import json
import math
import tempfile
from dataclasses import dataclass, field

import numpy as np

from lftools import __version__
from lftools.containers import open_container, read_container, writing  # noqa: F401 - open_container: public name
from lftools.errors import ContainerError  # noqa: F401 - public name of this module
from lftools.fields.slabs import SLAB_AXES, Slab

FIELDS_FORMAT = "lftools-fields"
FIELDS_VERSION = 3
"""The newest version written (2: the whole-file checksum header; 3: the optional per-slab
boundary dataset); read_fields reads every version from 1 to it."""

BOUNDARY_SINCE = 3
"""The first version whose slabs may carry a `boundary` dataset."""

SEALED_SINCE = 2
"""The first version whose files carry the checksum header (lftools.containers); a file of
this version or later without one is refused."""

DIFFUSE_KINDS = ("ratio", "normal")


def hit_code_range(depth: np.ndarray, miss: int) -> tuple:
    """(lowest, highest) code of the hit rays of a depth code array, () when none hits."""
    hits = depth[depth != miss]
    return (int(hits.min()), int(hits.max())) if hits.size else ()


@dataclass
class SlabFields:
    slab: Slab
    ambient: np.ndarray
    diffuse: np.ndarray
    depth: np.ndarray
    depth_offset: float
    depth_scale: float
    depth_bits: int = 8
    boundary: np.ndarray | None = None
    """(Ns, Nt, Nu, Nv) uint8 codes of the signed distance to the silhouette
    (lftools.fields.boundary.quantize_boundary), None = no boundary data. Invariant:
    ``(boundary >= 2**(boundary_bits-1)) == hit``."""
    boundary_bits: int = 0
    """Bits of the boundary codes: 0 when `boundary` is None, else 1..8 (8 as baked)."""
    boundary_radius_cells: float = 2.0
    """Clamp R of the quantised distance, uv cells (the larger cell side)."""

    @property
    def depth_miss(self) -> int:
        return (1 << self.depth_bits) - 1

    @property
    def hit(self) -> np.ndarray:
        """(Ns, Nt, Nu, Nv) bool: the ray hits the model."""
        return self.depth != self.depth_miss

    def hit_codes(self) -> tuple:
        """(lowest, highest) depth code of the hit rays, () when none hits."""
        return hit_code_range(self.depth, self.depth_miss)

    def has_boundary(self) -> bool:
        """Whether the slab has boundary codes (a slab not decoded yet may have them without
        the array: lftools.codec.access)."""
        return self.boundary is not None

    def depth_m(self) -> np.ndarray:
        """Depth in metres, NaN at MISS."""
        d = self.depth_offset + self.depth_scale * self.depth.astype(np.float64)
        d[~self.hit] = np.nan
        return d


@dataclass
class ModelFields:
    name: str
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    center: np.ndarray
    half: np.ndarray
    diffuse_kind: str  # 'ratio' | 'normal'
    slabs: dict = field(default_factory=dict)  # name -> SlabFields
    bake: dict = field(default_factory=dict)  # resolved bake settings, for provenance

    @property
    def rays(self) -> int:
        return sum(sf.slab.rays for sf in self.slabs.values())

    @property
    def bytes_per_ray(self) -> float:
        """Raw bytes per ray, over all slabs: R, G, B, diffuse (1 or 2), depth (1 or 2), and
        boundary_bits / 8 where a slab has boundary data."""
        return self.raw_bytes / self.rays

    @property
    def raw_bytes(self) -> float:
        """Raw bytes of every slab's rays (`bytes_per_ray`); boundary codes count bits / 8."""
        return self.boundary_bytes + sum(sf.slab.rays * (3 + (1 if self.diffuse_kind == "ratio" else 2) + sf.depth.dtype.itemsize)
                                         for sf in self.slabs.values())

    @property
    def boundary_bytes(self) -> float:
        """Raw bytes of the boundary codes, boundary_bits / 8 per ray of each slab that has them."""
        return sum(sf.slab.rays * sf.boundary_bits / 8 for sf in self.slabs.values() if sf.boundary is not None)


@dataclass
class Fields:
    """All models' fields plus the scene-level facts the renderer needs."""

    models: dict  # name -> ModelFields
    scene_name: str = ""
    attrs: dict = field(default_factory=dict)
    packed: "PackedRays | None" = None
    """The arrays every slab's arrays are views of, in the numba renderer's layout
    (read_fields(packed=True)); None: each array is its own."""


@dataclass
class PackedRays:
    """Every slab's rays in the numba renderer's layout (lftools.render.numba_engine), read so
    by `read_fields(packed=True)`: the slabs' arrays are views of these, and a renderer built
    on the fields renders from them as they are (nothing is copied).

    chan: (R, 5) uint8, per ray R, G, B, then the diffuse codes (1 ratio code and a 0, or 2
    octahedral codes); depth: (R,) uint16 codes (an 8-bit slab's ``depth`` is the view of
    their low bytes, little-endian); bnd: (B,) uint8 boundary codes of the slabs that have
    them; offsets: (model, slab) -> (first ray in chan and depth, first code in bnd or -1)."""

    chan: np.ndarray
    depth: np.ndarray
    bnd: np.ndarray
    offsets: dict

    def holds(self, model: str, slab: str, sf: "SlabFields") -> bool:
        """Whether `sf`'s arrays are still the views of these arrays made for (model, slab)
        (none of them replaced since it was read)."""
        at = self.offsets.get((model, slab))
        if at is None or sf.ambient is None:
            return False
        off, boff = at
        rays = sf.slab.rays

        def ptr(a):
            return a.__array_interface__["data"][0]

        chan0, depth0 = ptr(self.chan) + 5 * off, ptr(self.depth) + 2 * off
        ok = (sf.ambient.shape == sf.slab.shape + (3,) and ptr(sf.ambient) == chan0 and sf.ambient.strides[-2:] == (5, 1)
              and sf.diffuse.size in (rays, 2 * rays) and ptr(sf.diffuse) == chan0 + 3 and sf.diffuse.strides[len(sf.slab.shape) - 1] == 5
              and sf.depth.size == rays and ptr(sf.depth) == depth0 and sf.depth.strides[-1] == 2)
        if sf.boundary is None:
            return ok and boff < 0
        return ok and boff >= 0 and sf.boundary.size == rays and ptr(sf.boundary) == ptr(self.bnd) + boff


# ---------------------------------------------------------------------------------------
# HDF5 container


def write_model_meta(g, mf: ModelFields) -> None:
    g.attrs["bounds_min"] = mf.bounds_min
    g.attrs["bounds_max"] = mf.bounds_max
    g.attrs["center"] = mf.center
    g.attrs["half_extents"] = mf.half
    g.attrs["diffuse_kind"] = mf.diffuse_kind
    g.attrs["bake"] = json.dumps(mf.bake)


def write_slab_meta(h, sf: SlabFields) -> None:
    s = sf.slab
    h.attrs["axis"] = s.axis
    h.attrs["sign"] = s.sign
    h.attrs["uv_res"] = np.asarray(s.uv_res, np.int64)
    h.attrs["st_res"] = np.asarray(s.st_res, np.int64)
    h.attrs["uv_half"] = s.uv_half
    h.attrs["st_half"] = s.st_half
    h.attrs["distance"] = s.distance
    h.attrs["depth_offset"] = sf.depth_offset
    h.attrs["depth_scale"] = sf.depth_scale
    h.attrs["depth_bits"] = sf.depth_bits
    h.attrs["depth_miss"] = sf.depth_miss


def view_chunks(shape: tuple) -> tuple:
    """HDF5 chunk shape of a slab dataset: one st view per chunk (the renderer, the streaming
    bake and the image-codec baseline read and write views)."""
    return (1, 1) + tuple(shape[2:])


def boundary_dataset(h, shape: tuple, bits: int, radius_cells: float):
    """Create the slab group `h`'s `boundary` dataset, (Ns, Nt, Nu, Nv) uint8 chunked one st
    view per chunk, unfilled, and write the four boundary attributes of the slab; returns
    the dataset (a streaming writer fills it view by view)."""
    from lftools.fields.boundary import BOUNDARY_FACTOR, BOUNDARY_REFINE_STEPS

    h.attrs["boundary_bits"] = bits
    h.attrs["boundary_radius_cells"] = radius_cells
    h.attrs["boundary_factor"] = BOUNDARY_FACTOR
    h.attrs["boundary_refine_steps"] = BOUNDARY_REFINE_STEPS
    ds = h.create_dataset("boundary", shape=shape, dtype=np.uint8, chunks=view_chunks(shape), compression=None, track_times=False)
    ds.attrs["axes"] = "s,t,u,v"
    ds.attrs["units"] = (f"code q: signed distance to the silhouette (q - {(1 << bits) - 1}/2) x 2R/{(1 << bits) - 1} "
                         f"uv cells, R = {radius_cells}; q >= {1 << (bits - 1)}: hit")
    return ds


def read_model_meta(r, g, name: str) -> ModelFields:
    """The model attributes of a container group (formats/fields.md, shared by the
    compressed container), checked; `r` is the lftools.containers.ContainerReader."""
    vec = {k: r.attr(g, k, float, shape=(3,)) for k in ("bounds_min", "bounds_max", "center", "half_extents")}
    if min(vec["half_extents"]) <= 0:
        raise r.error(r.path(g), f"attribute half_extents: {vec['half_extents']} must be positive")
    return ModelFields(name=name, bounds_min=np.array(vec["bounds_min"]), bounds_max=np.array(vec["bounds_max"]),
                       center=np.array(vec["center"]), half=np.array(vec["half_extents"]),
                       diffuse_kind=r.attr(g, "diffuse_kind", str, choices=DIFFUSE_KINDS), bake=r.json_attr(g, "bake", dict))


def read_slab_meta(r, h, sname: str, mf: ModelFields) -> tuple[Slab, dict]:
    """(Slab, depth attributes) of a slab group, checked against each other and the slab's
    name; shared by the compressed container."""
    where = r.path(h)
    if sname not in SLAB_AXES:
        raise r.error(where, f"slab name {sname!r} is not one of {' '.join(SLAB_AXES)}")
    slab = Slab(sname, tuple(map(float, mf.center)), tuple(map(float, mf.half)), r.attr(h, "distance", float),
                r.attr(h, "uv_res", int, shape=(2,), lo=1), r.attr(h, "st_res", int, shape=(2,), lo=1))
    if slab.distance <= 0:
        raise r.error(where, f"attribute distance: {slab.distance} must be positive")
    axis, sign = r.attr(h, "axis", int), r.attr(h, "sign", int)
    if (slab.axis, slab.sign) != (axis, sign):
        raise r.error(where, f"axis/sign attributes disagree with its name {sname} (axis {axis}, sign {sign})")
    depth = dict(depth_offset=r.attr(h, "depth_offset", float), depth_scale=r.attr(h, "depth_scale", float),
                 depth_bits=r.attr(h, "depth_bits", int, lo=1, hi=16))
    miss = r.attr(h, "depth_miss", int)
    if miss != (1 << depth["depth_bits"]) - 1:
        raise r.error(where, f"attribute depth_miss: {miss}, but depth_bits {depth['depth_bits']} make it {(1 << depth['depth_bits']) - 1}")
    return slab, depth


def slab_arrays_spec(slab: Slab, diffuse_kind: str, depth_bits: int) -> dict:
    """{name: (dtype, shape)} of a slab's ambient, diffuse and depth arrays (formats/fields.md)."""
    return {"ambient": (np.uint8, slab.shape + (3,)),
            "diffuse": (np.uint8, slab.shape if diffuse_kind == "ratio" else slab.shape + (2,)),
            "depth": (np.uint8 if depth_bits <= 8 else np.uint16, slab.shape)}


def read_slab_arrays(r, h, slab: Slab, diffuse_kind: str, depth_bits: int) -> dict:
    """The slab's ambient, diffuse and depth arrays, each checked for dtype, shape and stored
    size before it is read (an object dataset never becomes an array); shared by the raw
    models of the compressed container. A depth code beyond the miss code (2^depth_bits - 1;
    possible in 16-bit storage of fewer bits) is refused."""
    out = {k: r.dataset(h, k, dt, shp) for k, (dt, shp) in slab_arrays_spec(slab, diffuse_kind, depth_bits).items()}
    check_depth_codes(r, r.path(h, "depth"), out["depth"], depth_bits)
    return out


def check_depth_codes(r, where: str, depth: np.ndarray, depth_bits: int) -> None:
    """Every depth code at most the miss code (2^depth_bits - 1), or a ContainerError."""
    top = int(depth.max(initial=0))
    if top > (1 << depth_bits) - 1:
        raise r.error(where, f"depth code {top} beyond the miss code {(1 << depth_bits) - 1} of {depth_bits}-bit depth")


def read_slab_boundary(r, h, slab: Slab, hit: np.ndarray, *, into: np.ndarray | None = None) -> dict:
    """The slab's boundary data as SlabFields keywords ({} when the slab has none), its
    attributes and codes checked: dtype uint8, the slab's shape, codes below 2^bits, and the
    invariant that a code is a hit code (>= 2^(bits-1)) exactly where `hit` (depth != MISS).
    into: where the codes are read (ContainerReader.dataset)."""
    if not r.has(h, "boundary"):
        return {}
    where = r.path(h, "boundary")
    if r.version < BOUNDARY_SINCE:
        raise r.error(where, f"a boundary dataset in a version-{r.version} file (boundary data exists since version {BOUNDARY_SINCE})")
    bits = r.attr(h, "boundary_bits", int, lo=1, hi=8)
    radius = r.attr(h, "boundary_radius_cells", float)
    if radius <= 0:
        raise r.error(r.path(h), f"attribute boundary_radius_cells: {radius} must be positive")
    factor = r.attr(h, "boundary_factor", int, lo=1)
    if factor % 2 == 0:
        raise r.error(r.path(h), f"attribute boundary_factor: {factor} must be odd")
    r.attr(h, "boundary_refine_steps", int, lo=0)
    codes = r.boundary_codes(where, r.dataset(h, "boundary", np.uint8, slab.shape, into=into), bits, hit)
    return dict(boundary=codes, boundary_bits=bits, boundary_radius_cells=radius)


def read_fields(path, *, models=None, arrays: bool = True, packed: bool = False, opened: tuple | None = None) -> Fields:
    """Read a fields container (versions 1 … FIELDS_VERSION); raises ContainerError with a
    one-line message ``FILE: WHERE: WHAT`` (lftools.containers).

    models: only these model names (in the file's order; a name the file lacks is an
    error); arrays False: every slab's geometry and depth attributes, its arrays None (what
    the compress stage needs to plan; a cluster's tasks then read one model each).
    packed: the arrays read straight into the numba renderer's layout (`PackedRays`,
    `Fields.packed`): the same values, checked the same way, each slab's arrays views of
    the shared ones (ambient and diffuse strided, an 8-bit depth the low bytes of 16-bit
    codes), which a renderer then uses without copying them. opened: the file as
    lftools.containers.container_format(path, keep_open=True) left it (its checksum
    verified there, not again)."""
    with read_container(path, FIELDS_FORMAT, FIELDS_VERSION, sealed_since=SEALED_SINCE, opened=opened) as r:
        out = {}
        groups = r.groups(r.f, "models")
        missing = sorted(set(models or ()) - {n for n, _ in groups})
        if missing:
            raise r.error("models", f"no model named {missing[0]!r}")
        todo = []  # (ModelFields, [(slab name, group, Slab, depth attributes)])
        for mname, g in groups:
            if models is not None and mname not in models:
                continue
            mf = read_model_meta(r, g, mname)
            todo.append((mf, [(sname, h, *read_slab_meta(r, h, sname, mf)) for sname, h in r.groups(g, "slabs")]))
        pack = _Packer(r, todo) if arrays and packed else None
        if pack is not None and pack.rays is None:  # more rays than the file holds: the plain read says where
            pack = None
        for mf, slabs in todo:
            for sname, h, slab, depth in slabs:
                if pack is not None:
                    arrs = pack.slab(h, mf, sname, slab, depth["depth_bits"])
                elif arrays:
                    arrs = read_slab_arrays(r, h, slab, mf.diffuse_kind, depth["depth_bits"])
                    hit = arrs["depth"] != (1 << depth["depth_bits"]) - 1
                    arrs.update(read_slab_boundary(r, h, slab, hit))
                else:
                    arrs = dict.fromkeys(("ambient", "diffuse", "depth"))
                mf.slabs[sname] = SlabFields(slab, **arrs, **depth)
            out[mf.name] = mf
        scene = r.attr(r.f, "scene", str, optional=True, default="")
        attrs = r.plain_attrs(r.f, skip=("scene",))
        return Fields(models=out, scene_name=scene, attrs=attrs, packed=None if pack is None else pack.rays)


def _fresh(shape: tuple, dtype) -> np.ndarray:
    """An array for the packed read's shared arrays, its pages mapped up front
    (MAP_POPULATE, Linux; elsewhere np.empty): every byte of it is written next, and taking
    the pages in one call, as plain 4 KiB pages, costs a fraction of faulting them in one by
    one as numpy's allocation does, whose transparent huge pages the kernel may first have
    to compact (the slow tail of the benchmark's load: README, "Warm start")."""
    import mmap

    n = math.prod(shape)
    flags = getattr(mmap, "MAP_POPULATE", 0)
    if not flags or n == 0:
        return np.empty(shape, dtype)
    buf = mmap.mmap(-1, n * np.dtype(dtype).itemsize, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | flags)
    return np.frombuffer(buf, dtype, count=n).reshape(shape)


class _Packer:
    """read_fields(packed=True): each slab's datasets read (and checked as read_slab_arrays
    and read_slab_boundary check them) into scratch buffers reused from slab to slab, then
    written into the shared arrays (lftools.fields.packing.pack_rays, which the renderer
    packs with too); the boundary codes read
    straight into theirs. Only the shared arrays are fresh memory (7 bytes a ray, 8 with
    boundary codes), written once."""

    def __init__(self, r, todo):
        """The shared arrays for the slabs of `todo` (read_fields), or `rays` None when the
        slabs' attributes declare more rays than the file can store (nothing allocated)."""
        import sys

        from lftools.fields.packing import pack_rays

        if sys.byteorder != "little":  # pragma: no cover - an 8-bit depth is the low byte of its 16-bit code
            raise r.error("", "packed reading needs a little-endian machine")
        self.r, self._pack = r, pack_rays
        offsets, rays, brays, most = {}, 0, 0, 0
        for mf, slabs in todo:
            for sname, h, slab, _ in slabs:
                has_b = r.has(h, "boundary")
                offsets[mf.name, sname] = (rays, brays if has_b else -1)
                rays += slab.rays
                brays += slab.rays if has_b else 0
                most = max(most, slab.rays)
        self.rays = None
        if 5 * rays > r.file_bytes:  # every ray stores at least 5 bytes: a damaged grid allocates nothing
            return
        self.rays = PackedRays(_fresh((rays, 5), np.uint8), _fresh((rays,), np.uint16), _fresh((brays,), np.uint8), offsets)
        self.scratch = {"ambient": np.empty(3 * most, np.uint8), "diffuse": np.empty(2 * most, np.uint8),
                        "depth8": np.empty(most, np.uint8), "depth16": np.empty(most, np.uint16)}

    def slab(self, h, mf, sname: str, slab: Slab, depth_bits: int) -> dict:
        r, p = self.r, self.rays
        off, boff = p.offsets[mf.name, sname]
        n = slab.rays
        spec = slab_arrays_spec(slab, mf.diffuse_kind, depth_bits)
        src = {k: r.dataset(h, k, dt, shp, into=self.scratch[k if k != "depth" else f"depth{8 * np.dtype(dt).itemsize}"])
               for k, (dt, shp) in spec.items()}
        check_depth_codes(r, r.path(h, "depth"), src["depth"], depth_bits)
        chan, depth = p.chan[off:off + n], p.depth[off:off + n]
        self._pack(src["ambient"].reshape(n, 3), src["diffuse"].reshape(n, -1), src["depth"].reshape(n), chan, depth)
        k = 1 if mf.diffuse_kind == "ratio" else 2
        out = {"ambient": chan[:, :3].reshape(spec["ambient"][1]),
               "diffuse": chan[:, 3:3 + k].reshape(spec["diffuse"][1]),
               "depth": (depth if depth_bits > 8 else depth.view(np.uint8)[0::2]).reshape(slab.shape)}
        if boff >= 0:
            hit = src["depth"] != (1 << depth_bits) - 1
            out.update(read_slab_boundary(r, h, slab, hit, into=p.bnd[boff:boff + n]))
        return out

# Writing, piece by piece (the streaming bake) or whole (`write_fields`)

OWN_ATTRS = ("format", "version", "tool", "scene")
"""Root attributes this writer sets itself; a read file's copies of them are not written again."""

UNITS = {"ambient": "albedo x 255, linear RGB",
         "diffuse": {"ratio": "cos(theta) x 255", "normal": "octahedral normal, (o+1)/2 x 255, model frame"},
         "depth": "code q: offset + scale*q metres along the unit ray from its uv crossing; q == miss: no hit"}
"""The ``units`` attribute of each dataset (diffuse: by diffuse kind)."""


class FieldsWriter:
    """An open fields container being written (see the module docstring)."""

    def __init__(self, f):
        self.f = f
        self.models = f.create_group("models")

    @classmethod
    @contextlib.contextmanager
    def open(cls, path, scene_name: str, attrs: dict | None = None):
        """``with FieldsWriter.open(path, scene, attrs) as w:``; the file appears (atomically,
        sealed) only when the block ends without an error."""
        with writing(path) as f:
            f.attrs["format"] = FIELDS_FORMAT
            f.attrs["version"] = FIELDS_VERSION
            f.attrs["tool"] = f"lftools {__version__}"
            f.attrs["scene"] = scene_name
            for k, v in (attrs or {}).items():
                if k not in OWN_ATTRS:
                    f.attrs[k] = v
            yield cls(f)

    def model(self, mf: ModelFields):
        """Write the model's attributes; returns its ``slabs`` group."""
        g = self.models.create_group(mf.name)
        write_model_meta(g, mf)
        return g.create_group("slabs")

    def slab(self, slabs_group, name: str, slab, diffuse_kind: str, depth_bits: int, scratch_dir=None, *,
             boundary_bits: int = 0, boundary_radius_cells: float | None = None) -> "SlabWriter":
        """Create the slab's group and its datasets (with `boundary` when boundary_bits > 0);
        `scratch_dir`: where the float depths wait for their quantisation (default: the
        system's temporary folder)."""
        return SlabWriter(slabs_group.create_group(name), slab, diffuse_kind, depth_bits, scratch_dir, boundary_bits,
                          boundary_radius_cells)


class SlabWriter:
    """One slab's datasets, filled chunk by chunk; see the module docstring."""

    def __init__(self, h, slab, diffuse_kind: str, depth_bits: int, scratch_dir=None, boundary_bits: int = 0,
                 boundary_radius_cells: float | None = None):
        from lftools.fields.depth import DepthRange

        self.h, self.slab, self.depth_bits = h, slab, depth_bits
        self.ds = {}
        for key, (dtype, shape) in slab_arrays_spec(slab, diffuse_kind, depth_bits).items():
            # track_times=False: no creation time in the file, so that the same bake gives
            # the same bytes (h5py's default today; explicit so it stays so)
            ds = h.create_dataset(key, shape=shape, dtype=dtype, chunks=view_chunks(shape), compression=None,
                                  track_times=False)
            ds.attrs["axes"] = "s,t,u,v" + (",c" if len(shape) == 5 else "")
            ds.attrs["units"] = UNITS[key][diffuse_kind] if key == "diffuse" else UNITS[key]
            self.ds[key] = ds
        if boundary_bits:
            from lftools.fields.boundary import BOUNDARY_RADIUS_CELLS

            radius = BOUNDARY_RADIUS_CELLS if boundary_radius_cells is None else boundary_radius_cells
            self.ds["boundary"] = boundary_dataset(h, slab.shape, boundary_bits, radius)
        self.range = DepthRange()
        self.pieces = []  # (s slice, t slice, shape) of each chunk in the scratch file, in order
        self.scratch_dir, self.scratch = scratch_dir, None

    def write(self, s_index: slice, t_index: slice, ambient: np.ndarray, diffuse: np.ndarray, depth_f: np.ndarray,
              boundary: np.ndarray | None = None) -> None:
        """Store views s_index × t_index: ambient, diffuse and boundary codes as baked (uint8;
        boundary None when the slab has none), depth_f (float32 metres, NaN = MISS) in the
        scratch file until `finish`."""
        from lftools.fields.depth import depth_reach

        if (boundary is None) != ("boundary" not in self.ds):
            raise ValueError("boundary codes are given exactly when the slab was created with boundary_bits > 0")
        self.ds["ambient"][s_index, t_index] = ambient
        self.ds["diffuse"][s_index, t_index] = diffuse
        if boundary is not None:
            self.ds["boundary"][s_index, t_index] = boundary
        self.range.add(depth_f, depth_reach(self.slab, s_index, t_index))
        if self.scratch is None:
            self.scratch = tempfile.TemporaryFile(dir=self.scratch_dir, prefix=".lftools-depth.")
        np.ascontiguousarray(depth_f, np.float32).tofile(self.scratch)
        self.pieces.append((s_index, t_index, depth_f.shape))

    def write_codes(self, sf: SlabFields) -> SlabFields:
        """Store an in-memory slab whose depth is already quantised, and its attributes."""
        for key, ds in self.ds.items():
            ds[...] = getattr(sf, key)
        write_slab_meta(self.h, sf)
        return sf

    def finish(self) -> SlabFields:
        """Quantise the depths written (`lftools.fields.depth.depth_codes`), store them and the
        slab's attributes; returns the slab's SlabFields without arrays."""
        from lftools.fields.depth import depth_codes

        lo, scale = self.range.quantizer(self.slab, self.depth_bits)
        if self.scratch is not None:
            self.scratch.seek(0)
            for s_index, t_index, shape in self.pieces:
                d = np.fromfile(self.scratch, np.float32, count=int(np.prod(shape))).reshape(shape)
                self.ds["depth"][s_index, t_index] = depth_codes(d, lo, scale, self.depth_bits)
            self.scratch.close()
        sf = SlabFields(self.slab, None, None, None, lo, scale, self.depth_bits)
        write_slab_meta(self.h, sf)
        return sf


def write_fields(path, fields: Fields, *, extra_attrs: dict | None = None) -> None:
    """Write an in-memory `Fields` atomically, sealed with its checksum (formats/fields.md),
    through the streaming writer (`FieldsWriter`), so that both give the same bytes."""
    with FieldsWriter.open(path, fields.scene_name, {**fields.attrs, **(extra_attrs or {})}) as w:
        for mf in fields.models.values():
            slabs = w.model(mf)
            for sname, sf in mf.slabs.items():
                w.slab(slabs, sname, sf.slab, mf.diffuse_kind, sf.depth_bits, boundary_bits=sf.boundary_bits,
                       boundary_radius_cells=sf.boundary_radius_cells).write_codes(sf)
