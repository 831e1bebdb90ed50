"""Light fields from either container: a fields container (formats/fields.md) as stored, or
a compressed container (formats/compressed.md) decoded at load, or (``chunked=True``, version
4) opened for random access: its chunks are decoded when a renderer reads them
(lftools.codec.access, lftools.render.access).

The codec is imported only when the file is not a fields container, so loading a fields
container does not pay for it.
"""
from __future__ import annotations

from pathlib import Path

from lftools.errors import ContainerError
from lftools.fields.container import FIELDS_FORMAT, Fields, read_fields


def load_light_fields(path, *, chunked: bool = False, cache_mb: float | None = None, packed: bool = False) -> Fields:
    """`Fields` from a fields container, or decoded from a compressed container (the same
    models, slabs, shapes and dtypes; quantised values); a ContainerError with a one-line
    message for anything else. chunked: a compressed container of version 4 comes back as
    lftools.codec.access.ChunkedFields (no arrays; the numba engine decodes what each frame
    reads, keeping at most `cache_mb` MB decoded, default access.CACHE_MB); an older one
    is decoded whole. packed: a fields container is read in the numba renderer's layout
    (read_fields(packed=True): the renderer then copies nothing).

    A fields container's checksum is verified once: the file opened to read its format is
    the one read_fields reads."""
    from lftools.containers import container_format

    path = Path(path)
    try:
        # not h5py.File: a container's checksum must be verified before HDF5 parses it
        fmt, _, opened = container_format(path, keep_open=True)
    except ContainerError:  # missing, not HDF5, truncated, no format: the fields reader says which
        return read_fields(path)
    if fmt == FIELDS_FORMAT:
        return read_fields(path, packed=packed, opened=opened)
    opened[0].close()
    from lftools.codec.container import COMPRESSED_FORMAT, decode_compressed

    if fmt != COMPRESSED_FORMAT:
        raise ContainerError(f"{path.name}: neither a fields nor a compressed container (format {fmt!r})")
    if chunked:
        from lftools.codec.access import CACHE_MB, open_chunked

        lazy = open_chunked(path, cache_mb=CACHE_MB if cache_mb is None else cache_mb)
        if lazy is not None:
            return lazy
    return decode_compressed(path)


def describe_fields(fields: Fields) -> dict:
    """What `fields` holds, in the paper's accounting: per model its slabs, uv and st
    resolution (of its first slab), rays, bytes per ray as stored, raw MB at 5 B/ray
    (MB = 1e6 B), boundary MB (boundary_bits / 8 B per ray of the slabs that have boundary
    data), stored MB (all of it), diffuse kind and half extents (metres); and the total raw
    and boundary MB."""
    models = []
    for name, mf in fields.models.items():
        first = next(iter(mf.slabs.values())).slab
        models.append({"name": name, "slabs": len(mf.slabs), "slab_names": list(mf.slabs),
                       "uv": list(first.uv_res), "st": list(first.st_res), "rays": mf.rays,
                       "bytes_per_ray": mf.bytes_per_ray, "raw_mb": mf.rays * 5 / 1e6,
                       "boundary_mb": mf.boundary_bytes / 1e6, "stored_mb": mf.raw_bytes / 1e6, "diffuse": mf.diffuse_kind,
                       "half_extents_m": [round(float(x), 4) for x in mf.half]})
    return {"scene": fields.scene_name, "format": fields.attrs.get("format"), "version": int(fields.attrs.get("version", 0)),
            "models": models, "total_raw_mb": sum(m["raw_mb"] for m in models),
            "total_boundary_mb": sum(m["boundary_mb"] for m in models)}
