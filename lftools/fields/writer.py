"""Writing the fields container piece by piece (formats/fields.md), so that a bake never
holds more than a chunk of st views in memory.

`FieldsWriter.open(path, scene_name, attrs)` opens the container through
`lftools.containers.writing` (atomic, sealed with its whole-file checksum after it is
closed); `model(mf)` writes a model's attributes; `slab(...)` creates a slab's three
chunked datasets (one st view per HDF5 chunk) up front and returns a `SlabWriter`, which
takes the bake's chunks as they come (`write`) and, once every view is written, quantises
the depth (its offset and scale need the whole slab's range) from a scratch file of the
float depths and writes the slab's attributes (`finish`). `write_fields` of an in-memory
`Fields` goes through the same writer, so both give the same arrays and metadata.
"""
from __future__ import annotations

import contextlib
import tempfile

import numpy as np

from lftools import __version__
from lftools.containers import writing
from lftools.fields.container import (FIELDS_FORMAT, FIELDS_VERSION, ModelFields, SlabFields, slab_arrays_spec,
                                      write_model_meta, write_slab_meta)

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

    def slab(self, slabs_group, name: str, slab, diffuse_kind: str, depth_bits: int, scratch_dir=None) -> "SlabWriter":
        """Create the slab's group and its datasets; `scratch_dir`: where the float depths wait
        for their quantisation (default: the system's temporary folder)."""
        return SlabWriter(slabs_group.create_group(name), slab, diffuse_kind, depth_bits, scratch_dir)


class SlabWriter:
    """One slab's datasets, filled chunk by chunk; see the module docstring."""

    def __init__(self, h, slab, diffuse_kind: str, depth_bits: int, scratch_dir=None):
        from lftools.fields.bake import DepthRange

        self.h, self.slab, self.depth_bits = h, slab, depth_bits
        self.ds = {}
        for key, (dtype, shape) in slab_arrays_spec(slab, diffuse_kind, depth_bits).items():
            # track_times=False: no creation time in the file, so that the same bake gives
            # the same bytes (h5py's default today; explicit so it stays so)
            ds = h.create_dataset(key, shape=shape, dtype=dtype, chunks=(1, 1) + tuple(shape[2:]), compression=None,
                                  track_times=False)
            ds.attrs["axes"] = "s,t,u,v" + (",c" if len(shape) == 5 else "")
            ds.attrs["units"] = UNITS[key][diffuse_kind] if key == "diffuse" else UNITS[key]
            self.ds[key] = ds
        self.range = DepthRange()
        self.pieces = []  # (s slice, t slice, shape) of each chunk in the scratch file, in order
        self.scratch_dir, self.scratch = scratch_dir, None

    def write(self, s_index: slice, t_index: slice, ambient: np.ndarray, diffuse: np.ndarray, depth_f: np.ndarray) -> None:
        """Store views s_index × t_index: ambient and diffuse as baked (uint8), depth_f (float32
        metres, NaN = MISS) in the scratch file until `finish`."""
        from lftools.fields.bake import depth_reach

        self.ds["ambient"][s_index, t_index] = ambient
        self.ds["diffuse"][s_index, t_index] = diffuse
        self.range.add(depth_f, depth_reach(self.slab, s_index, t_index))
        if self.scratch is None:
            self.scratch = tempfile.TemporaryFile(dir=self.scratch_dir, prefix=".lftools-depth.")
        np.ascontiguousarray(depth_f, np.float32).tofile(self.scratch)
        self.pieces.append((s_index, t_index, depth_f.shape))

    def write_codes(self, sf: SlabFields) -> SlabFields:
        """Store an in-memory slab whose depth is already quantised, and its attributes."""
        for key in ("ambient", "diffuse", "depth"):
            self.ds[key][...] = getattr(sf, key)
        write_slab_meta(self.h, sf)
        return sf

    def finish(self) -> SlabFields:
        """Quantise the depths written (`lftools.fields.bake.depth_codes`), store them and the
        slab's attributes; returns the slab's SlabFields without arrays."""
        from lftools.fields.bake import depth_codes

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


def write_fields(path, fields, *, extra_attrs: dict | None = None) -> None:
    """Write an in-memory `Fields` atomically, sealed with its checksum (formats/fields.md)."""
    with FieldsWriter.open(path, fields.scene_name, {**fields.attrs, **(extra_attrs or {})}) as w:
        for mf in fields.models.values():
            slabs = w.model(mf)
            for sname, sf in mf.slabs.items():
                w.slab(slabs, sname, sf.slab, mf.diffuse_kind, sf.depth_bits).write_codes(sf)
