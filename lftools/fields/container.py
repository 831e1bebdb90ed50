"""Per-model sub-light-fields in memory, and the fields container (formats/fields.md).

Per slab, over the grid (Ns, Nt, Nu, Nv) (st index first: ``ambient[s, t]`` is the image
of the uv plane seen from st sample (s, t)):

- ``ambient``: (Ns, Nt, Nu, Nv, 3) uint8, albedo at the first hit × 255 (linear);
- ``diffuse``: (Ns, Nt, Nu, Nv) uint8 ratio cos θ × 255 (kind 'ratio'), or
  (Ns, Nt, Nu, Nv, 2) uint8 octahedral normal, model frame, ``(o + 1) / 2 × 255`` ('normal');
- ``depth``: (Ns, Nt, Nu, Nv) uint8 (uint16 above 8 bits): code q in [0, miss) stands for
  ``offset + scale × q`` metres; q == miss = 2**bits - 1 is MISS (the ray hits nothing).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from lftools import __version__
from lftools.atomic import atomic_path
from lftools.fields.slabs import Slab
from lftools.errors import ContainerError

FIELDS_FORMAT = "lftools-fields"
FIELDS_VERSION = 1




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
    """Write the fields container atomically (formats/fields.md)."""
    import h5py

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FIELDS_FORMAT
            f.attrs["version"] = FIELDS_VERSION
            f.attrs["tool"] = f"lftools {__version__}"
            f.attrs["scene"] = fields.scene_name
            for k, v in {**fields.attrs, **(extra_attrs or {})}.items():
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


def open_container(path, fmt: str, version: int):
    """Open an HDF5 container read-only and check its format name and version."""
    import h5py

    from pathlib import Path

    name = Path(path).name
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise ContainerError(f"{name}: no such file") from None
    except OSError as e:
        raise ContainerError(f"{name}: not a readable HDF5 file (truncated or another kind): {str(e).split('(')[0].strip()}") from None
    try:
        got = f.attrs.get("format")
        if isinstance(got, bytes):
            got = got.decode()
        ver = f.attrs.get("version") if got == fmt else None
        ver_ok = ver is not None and int(ver) == version
    except Exception as e:  # a damaged attribute: h5py raises OSError, RuntimeError, TypeError, ...
        f.close()
        raise ContainerError(f"{name}: damaged HDF5 attributes: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from None
    if got != fmt:
        f.close()
        raise ContainerError(f"{name}: not an {fmt} container (format attribute is {got!r})")
    if not ver_ok:
        f.close()
        raise ContainerError(f"{name}: {fmt} version {ver} is not supported (this lftools reads version {version})")
    return f


def read_model_meta(g, name: str) -> ModelFields:
    return ModelFields(name=name, bounds_min=np.asarray(g.attrs["bounds_min"]), bounds_max=np.asarray(g.attrs["bounds_max"]),
                       center=np.asarray(g.attrs["center"]), half=np.asarray(g.attrs["half_extents"]),
                       diffuse_kind=str(g.attrs["diffuse_kind"]), bake=json.loads(g.attrs["bake"]))


def read_slab_meta(h, sname: str, mf: ModelFields) -> tuple[Slab, dict]:
    slab = Slab(sname, tuple(map(float, mf.center)), tuple(map(float, mf.half)), float(h.attrs["distance"]),
                tuple(int(x) for x in h.attrs["uv_res"]), tuple(int(x) for x in h.attrs["st_res"]))
    if slab.axis != int(h.attrs["axis"]) or slab.sign != int(h.attrs["sign"]):
        raise ContainerError(f"slab {sname}: axis/sign attributes disagree with its name")
    depth = dict(depth_offset=float(h.attrs["depth_offset"]), depth_scale=float(h.attrs["depth_scale"]),
                 depth_bits=int(h.attrs["depth_bits"]))
    return slab, depth


def read_fields(path) -> Fields:
    """Read a fields container; raises ContainerError with a one-line message."""
    from pathlib import Path

    name = Path(path).name
    f = open_container(path, FIELDS_FORMAT, FIELDS_VERSION)
    try:
        models = {}
        for mname, g in f["models"].items():
            mf = read_model_meta(g, mname)
            for sname, h in g["slabs"].items():
                slab, depth = read_slab_meta(h, sname, mf)
                # Check dtypes before reading: an object (vlen) dataset must never become an array.
                check_dtypes(h, depth["depth_bits"], f"{name}: models/{mname}/slabs/{sname}")
                arrs = {k: h[k][()] for k in ("ambient", "diffuse", "depth")}
                want = {"ambient": slab.shape + (3,), "depth": slab.shape,
                        "diffuse": slab.shape if mf.diffuse_kind == "ratio" else slab.shape + (2,)}
                for k, shp in want.items():
                    if arrs[k].shape != shp:
                        raise ContainerError(f"{name}: models/{mname}/slabs/{sname}/{k}: shape {arrs[k].shape}, expected {shp}")
                mf.slabs[sname] = SlabFields(slab, arrs["ambient"], arrs["diffuse"], arrs["depth"], **depth)
            models[mname] = mf
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        return Fields(models=models, scene_name=str(attrs.pop("scene", "")), attrs=attrs)
    except ContainerError as e:
        msg = str(e)
        raise ContainerError(msg if msg.startswith(f"{name}:") else f"{name}: {msg}") from None
    except Exception as e:  # whatever h5py or numpy raise on a damaged file, the reader says "damaged"
        raise ContainerError(f"{name}: damaged fields container: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from None
    finally:
        f.close()


def check_dtypes(h, depth_bits: int, where: str) -> None:
    """Refuse a slab group whose datasets are not the documented dtypes (formats/fields.md):
    ambient and diffuse uint8, depth uint8 (uint16 above 8 bits), depth_bits in 1..16."""
    if not 1 <= depth_bits <= 16:
        raise ContainerError(f"{where}: depth_bits {depth_bits} outside 1..16")
    want = {"ambient": np.uint8, "diffuse": np.uint8, "depth": np.uint8 if depth_bits <= 8 else np.uint16}
    for k, dt in want.items():
        got = h[k].dtype
        if got != np.dtype(dt):
            raise ContainerError(f"{where}/{k}: dtype {got}, expected {np.dtype(dt)}")
