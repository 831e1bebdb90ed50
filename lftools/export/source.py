"""The light fields an export reads: a fields container, or a compressed one decoded."""
from __future__ import annotations

from pathlib import Path

from lftools.errors import ContainerError


def load_light_fields(path):
    """`Fields` of a fields container (read_fields) or of a compressed container
    (decode_compressed: the decoded fields, so an export shows what compression did).

    The one place that tells the two apart, so that a shared loader can replace it."""
    import h5py

    from lftools.fields.container import FIELDS_FORMAT, read_fields

    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format")
    except OSError:
        return read_fields(path)  # raises its one-line ContainerError (missing, truncated, not HDF5)
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    from lftools.codec.container import COMPRESSED_FORMAT, decode_compressed

    if fmt == COMPRESSED_FORMAT:
        return decode_compressed(path)
    if fmt != FIELDS_FORMAT:
        raise ContainerError(f"{path.name}: neither a fields nor a compressed container (format {fmt!r})")
    return read_fields(path)
