"""Per-model sub-light-fields in memory, and the fields container (formats/fields.md).

Per slab, over the grid (Ns, Nt, Nu, Nv) (st index first: ``ambient[s, t]`` is the image
of the uv plane seen from st sample (s, t)):

- ``ambient``: (Ns, Nt, Nu, Nv, 3) uint8, albedo at the first hit × 255 (linear);
- ``diffuse``: (Ns, Nt, Nu, Nv) uint8 ratio cos θ × 255 (kind 'ratio'), or
  (Ns, Nt, Nu, Nv, 2) uint8 octahedral normal, model frame, ``(o + 1) / 2 × 255`` ('normal');
- ``depth``: (Ns, Nt, Nu, Nv) uint8 (uint16 above 8 bits): code q in [0, miss) stands for
  ``offset + scale × q`` metres; q == miss = 2**bits - 1 is MISS (the ray hits nothing).

The container is read through lftools.containers (the checks and messages it shares with the
compressed container) and written sealed with its whole-file checksum.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from lftools import __version__
from lftools.containers import open_container, read_container, writing  # noqa: F401 - open_container: public name
from lftools.errors import ContainerError  # noqa: F401 - public name of this module
from lftools.fields.slabs import SLAB_AXES, Slab

FIELDS_FORMAT = "lftools-fields"
FIELDS_VERSION = 2
"""The newest version written (2: the whole-file checksum header); read_fields reads every
version from 1 to it."""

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
    def bytes_per_ray(self) -> int:
        """Stored bytes per ray: R, G, B, diffuse (1 or 2), depth (1 or 2)."""
        sf = next(iter(self.slabs.values()))
        return 3 + (1 if self.diffuse_kind == "ratio" else 2) + sf.depth.dtype.itemsize

    @property
    def raw_bytes(self) -> int:
        return self.rays * self.bytes_per_ray


@dataclass
class Fields:
    """All models' fields plus the scene-level facts the renderer needs."""

    models: dict  # name -> ModelFields
    scene_name: str = ""
    attrs: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------
# HDF5 container


def write_fields(path, fields: Fields, *, extra_attrs: dict | None = None) -> None:
    """Write the fields container atomically, sealed with its checksum (formats/fields.md)."""
    with writing(path) as f:
        f.attrs["format"] = FIELDS_FORMAT
        f.attrs["version"] = FIELDS_VERSION
        f.attrs["tool"] = f"lftools {__version__}"
        f.attrs["scene"] = fields.scene_name
        for k, v in {**fields.attrs, **(extra_attrs or {})}.items():
            if k not in ("format", "version", "tool", "scene"):  # this writer's own (a read file carries them)
                f.attrs[k] = v
        models = f.create_group("models")
        for name, mf in fields.models.items():
            g = models.create_group(name)
            write_model_meta(g, mf)
            sg = g.create_group("slabs")
            for sname, sf in mf.slabs.items():
                h = sg.create_group(sname)
                write_slab_meta(h, sf)
                for key, units in (("ambient", "albedo x 255, linear RGB"),
                                   ("diffuse", "cos(theta) x 255" if mf.diffuse_kind == "ratio" else "octahedral normal, (o+1)/2 x 255, model frame"),
                                   ("depth", "code q: offset + scale*q metres along the unit ray from its uv crossing; q == miss: no hit")):
                    arr = getattr(sf, key)
                    # track_times=False: no creation time in the file, so that the same bake
                    # gives the same bytes (h5py's default today; explicit so it stays so)
                    ds = h.create_dataset(key, data=arr, chunks=_chunks(arr.shape), compression=None, track_times=False)
                    ds.attrs["axes"] = "s,t,u,v" + (",c" if arr.ndim == 5 else "")
                    ds.attrs["units"] = units


def _chunks(shape):
    # One st view per chunk: the renderer and the image-codec baseline read views.
    return (1, 1) + tuple(shape[2:])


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


def read_fields(path) -> Fields:
    """Read a fields container (versions 1 … FIELDS_VERSION); raises ContainerError with a
    one-line message ``FILE: WHERE: WHAT`` (lftools.containers)."""
    with read_container(path, FIELDS_FORMAT, FIELDS_VERSION, sealed_since=SEALED_SINCE) as r:
        models = {}
        for mname, g in r.groups(r.f, "models"):
            mf = read_model_meta(r, g, mname)
            for sname, h in r.groups(g, "slabs"):
                slab, depth = read_slab_meta(r, h, sname, mf)
                arrs = read_slab_arrays(r, h, slab, mf.diffuse_kind, depth["depth_bits"])
                mf.slabs[sname] = SlabFields(slab, arrs["ambient"], arrs["diffuse"], arrs["depth"], **depth)
            models[mname] = mf
        scene = r.attr(r.f, "scene", str, optional=True, default="")
        attrs = r.plain_attrs(r.f, skip=("scene",))
        return Fields(models=models, scene_name=scene, attrs=attrs)
