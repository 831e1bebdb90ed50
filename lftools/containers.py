"""What the fields and the compressed container share on read (formats/fields.md,
formats/compressed.md): one checked way into an HDF5 container.

Both readers open their file with `read_container` and take every group, attribute and
dataset through the `ContainerReader` it yields, so that both make the same checks and say
the same thing. Every failure is one `ContainerError` line ``FILE: WHERE: WHAT``, WHERE the
HDF5 path of the group or dataset (absent for the file itself), whatever h5py, the HDF5
library, numpy or json raised underneath:

- the file: present, a regular readable file, HDF5 (empty, cut, text, random bytes: "not a
  readable HDF5 file (...)");
- root attributes ``format`` (which kind of container; another kind is refused) and
  ``version`` (every version from 1 to the newest this lftools writes is read; a newer one is
  refused);
- members: hard links inside the file only (a soft or external link could open another
  file), of the expected kind (group or dataset);
- attributes (`attr`, `json_attr`): type, shape, range or choices, checked before a value is
  used; an attribute's stored size is checked before it is read;
- datasets (`dataset`): dtype, shape, and the bytes the shape declares against the bytes
  the file stores for it (all of its chunks or its contiguous block; no HDF5 filters, no
  external or virtual storage), all before an array is allocated, so a damaged size cannot
  make the reader allocate what the file does not hold;
- coded streams (`blob`): 1-D uint8 datasets carrying the CRC-32 of their bytes;
- invariants between datasets (`flags_agree`): two per-sample flags that must be equal (a
  slab's boundary code sign and its depth MISS), the first disagreement named;
- a slab's boundary codes (`boundary_codes`), in either container: below 2^bits, and their
  sign the depth's hit flag where the codes are stored as they were baked (a fields slab,
  a raw model of a compressed container).

A size that only the file's numbers state (a coded stream's decoded length, a grid of
blocks) is bounded by `check_allocation` before anything is allocated for it.

The whole-file checksum. The HDF5 C library can crash (segfault) on a damaged file, which
no Python reader can catch, and a flipped byte of raw data is invisible to it. So every
container written since fields version 2 / compressed version 2 starts with a 512-byte HDF5
user block (which HDF5 sets aside for applications and never reads) holding one line,

    lftools-checksum crc32 1a2b3c4d size 123456

zero-padded: the zlib CRC-32 of every byte after the user block and the file's size.
`seal` writes it last, after h5py has closed the file and before the atomic rename;
`open_reader` verifies it before h5py sees a byte of the file. A file that starts with the
HDF5 signature has no header (version 1, written before it existed): it is read unverified,
so a damaged version-1 file can still crash the HDF5 library. The checksum detects damage,
not malice: a crafted file with a correct header is parsed like any other.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import zlib
from pathlib import Path

import numpy as np

from lftools.errors import ContainerError

try:  # ISA-L's CRC-32 (SIMD): zlib's value, bit for bit, several times faster
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is a dependency; zlib gives the same value
    crc32 = zlib.crc32

ARRAY_LIMIT_BYTES: int | None = None
"""The largest array a reader allocates from sizes that only the file's own numbers state
(decoded streams, block grids); None: the machine's physical memory. A damaged size is
usually astronomically large; a real one that exceeds physical memory could not be decoded
here anyway. The benchmark's largest decoded array is 21 MB (a head slab's 262,144 block
vectors of 80 bytes; its largest dataset, a head slab's ambient field, is 12.6 MB)."""

USERBLOCK = 512
"""Bytes of the HDF5 user block that carries the checksum header (HDF5's smallest)."""

CHECKSUM_MAGIC = b"lftools-checksum "
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_CHUNK = 1 << 24  # bytes read at a time while checksumming

READ_ERRORS = (OSError, KeyError, RuntimeError, ValueError, TypeError, IndexError, OverflowError, MemoryError)
"""What h5py, the HDF5 library, numpy, json and the stream decoders raise on a damaged file;
the readers turn each into a one-line ContainerError."""


def brief(e: BaseException) -> str:
    """``Type: first line of the message`` of an exception, for a one-line error."""
    msg = str(e).strip().splitlines()
    return f"{type(e).__name__}: {msg[0]}" if msg else type(e).__name__


def array_limit() -> int:
    """ARRAY_LIMIT_BYTES, or the machine's physical memory."""
    if ARRAY_LIMIT_BYTES is not None:
        return int(ARRAY_LIMIT_BYTES)
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # no sysconf: a generous fixed bound
        return 1 << 36


def check_allocation(nbytes: int, what: str) -> None:
    """Raise ValueError if an array of `nbytes` (a size read from a file) exceeds array_limit()."""
    if nbytes < 0 or nbytes > array_limit():
        raise ValueError(f"{what}: {nbytes} bytes, more than this machine can hold ({array_limit()} B)")


def _str(v) -> str:
    if isinstance(v, bytes):
        return v.decode("utf-8")
    if isinstance(v, np.ndarray) and v.shape == () and v.dtype.kind in "OSU":
        return _str(v[()])
    if isinstance(v, str):
        return v
    raise TypeError(f"expected a string, got {type(v).__name__}")


def _show(v) -> str:
    """A short description of a value of the wrong kind, for a message."""
    if isinstance(v, (str, bytes)):
        t = v.decode("utf-8", "replace") if isinstance(v, bytes) else v
        return repr(t if len(t) <= 40 else t[:40] + "...")
    return f"dtype {np.asarray(v).dtype}" if isinstance(v, (np.ndarray, np.generic)) else type(v).__name__


class ContainerReader:
    """An open container, read only through checks; see the module docstring.

    f: the h5py.File; name: the file's name (what every message starts with); kind: the
    container's kind in words ("fields container"); version: the file's format version;
    file_bytes: the file's size, the bound on anything stored in it."""

    def __init__(self, f, name: str, kind: str, version: int, file_bytes: int):
        self.f, self.name, self.kind, self.version, self.file_bytes = f, name, kind, version, file_bytes

    # -- messages ------------------------------------------------------------------------

    def error(self, where: str, what: str) -> ContainerError:
        """The one-line error ``FILE: WHERE: WHAT`` (WHERE left out when empty)."""
        return ContainerError(": ".join(p for p in (self.name, where, what) if p))

    @contextlib.contextmanager
    def at(self, where: str):
        """Errors raised inside become ``FILE: WHERE: damaged KIND (Type: message)``."""
        try:
            yield
        except ContainerError:
            raise
        except READ_ERRORS as e:
            raise self.error(where, f"damaged {self.kind} ({brief(e)})") from None

    @staticmethod
    def path(obj, key: str = "") -> str:
        """The HDF5 path of `obj` (and its member `key`) without the leading '/'."""
        base = obj.name.strip("/") if obj.name else ""
        return f"{base}/{key}" if base and key else (base or key)

    # -- structure -----------------------------------------------------------------------

    def has(self, parent, key: str) -> bool:
        with self.at(self.path(parent)):
            return parent.get(key, getlink=True) is not None

    def node(self, parent, key: str, kind: str = "group"):
        """The member `key` of `parent`: a hard link to a 'group' or a 'dataset'."""
        import h5py

        where = self.path(parent, key)
        with self.at(where):
            link = parent.get(key, getlink=True)
            if link is None:
                raise self.error(where, "missing")
            if not isinstance(link, h5py.HardLink):
                raise self.error(where, f"a {type(link).__name__} (only members stored in this file are read)")
            obj = parent[key]
            want = h5py.Group if kind == "group" else h5py.Dataset
            if not isinstance(obj, want):
                raise self.error(where, f"expected a {kind}, got a {type(obj).__name__.lower()}")
            return obj

    def groups(self, parent, key: str) -> list:
        """[(name, group)] of the members of the group `parent/key`, in stored (name) order;
        at least one (a container holds at least one model, a model at least one slab, as
        a scene file does)."""
        g = self.node(parent, key, "group")
        with self.at(self.path(g)):
            names = list(g.keys())
        if not names:
            raise self.error(self.path(g), "empty (at least one member expected)")
        for n in names:
            if not isinstance(n, str) or not n or "/" in n:
                raise self.error(self.path(g), f"member {n!r}: not a name")
        return [(n, self.node(g, n, "group")) for n in names]

    # -- attributes ----------------------------------------------------------------------

    def _raw_attr(self, obj, key: str, where: str, max_elements: int):
        import h5py

        if key not in obj.attrs:
            raise self.error(where, f"attribute {key}: missing")
        aid = h5py.h5a.open(obj.id, key.encode() if isinstance(key, str) else key)
        n = math.prod(aid.shape) if aid.shape is not None else 0
        if n > max_elements or aid.get_storage_size() > self.file_bytes:
            raise self.error(where, f"attribute {key}: {n} elements stored, at most {max_elements} expected")
        dt = aid.dtype
        if dt.kind in "iuf" and dt.subdtype is None and aid.shape is not None:
            # a plain number or array of numbers, read from the attribute already open as
            # h5py's attrs[key] would read it (same dtype, a scalar for shape ()); a third of
            # a reader's time went to opening each attribute a second time for attrs[key]
            a = np.empty(aid.shape, dt)
            aid.read(a)
            return a[()] if a.ndim == 0 else a
        return obj.attrs[key]

    def attr(self, obj, key: str, kind: type, *, shape: tuple = (), lo=None, hi=None, choices=None,
             default=None, optional: bool = False):
        """The attribute `key` of `obj` as a checked Python value.

        kind int, float, str or bool; shape () for a scalar (returns int / float / str) or
        (n,) for a vector (returns a tuple); lo / hi: inclusive bounds of every element;
        choices: the allowed values; floats must be finite. optional: a missing attribute
        gives `default`."""
        where = self.path(obj)
        with self.at(where):
            if optional and not key in obj.attrs:
                return default
            v = self._raw_attr(obj, key, where, max(1, math.prod(shape)))
            if kind is str:
                try:
                    out = _str(v)
                except (TypeError, UnicodeDecodeError) as e:
                    raise self.error(where, f"attribute {key}: {brief(e)}") from None
                vals = [out]
            else:
                a = np.asarray(v)
                if a.shape != tuple(shape):
                    raise self.error(where, f"attribute {key}: shape {a.shape}, expected {tuple(shape)}")
                ok = {int: "iu", float: "iuf", bool: "b"}[kind]
                if a.dtype.kind not in ok:
                    raise self.error(where, f"attribute {key}: expected {'an integer' if kind is int else 'a ' + kind.__name__}, got {_show(v)}")
                vals = [kind(x) for x in a.reshape(-1)]
                if kind is float and not all(math.isfinite(x) for x in vals):
                    raise self.error(where, f"attribute {key}: {vals} is not finite")
                out = vals[0] if shape == () else tuple(vals)
            for x in vals:
                if choices is not None and x not in choices:
                    raise self.error(where, f"attribute {key}: {x!r} is not one of {', '.join(map(repr, choices))}")
                if (lo is not None and x < lo) or (hi is not None and x > hi):
                    rng = (f"outside {lo}..{hi}" if lo is not None and hi is not None
                           else f"must be >= {lo}" if lo is not None else f"must be <= {hi}")
                    raise self.error(where, f"attribute {key}: {x} {rng}")
            return out

    def json_attr(self, obj, key: str, kind: type = dict):
        """A JSON string attribute, parsed, whose top level is a `kind`."""
        text = self.attr(obj, key, str)
        where = self.path(obj)
        try:
            v = json.loads(text)
        except ValueError as e:
            raise self.error(where, f"attribute {key}: not valid JSON ({brief(e)})") from None
        if not isinstance(v, kind):
            raise self.error(where, f"attribute {key}: expected a JSON {kind.__name__}, got {type(v).__name__}")
        return v

    def plain_attrs(self, obj, *, skip=()) -> dict:
        """Every attribute of `obj` not in `skip` as a plain value: strings, numbers and
        numeric arrays (what a container carries for provenance); other kinds are refused."""
        where = self.path(obj)
        out = {}
        with self.at(where):
            keys = list(obj.attrs.keys())
        for k in keys:
            if not isinstance(k, str):  # h5py gives a name that is not UTF-8 as bytes
                raise self.error(where, f"attribute {k!r}: a name that is not UTF-8 text")
            if k in skip:
                continue
            with self.at(where):
                v = self._raw_attr(obj, k, where, 1 << 16)
                if isinstance(v, (bytes, str)):
                    v = _str(v)
                elif isinstance(v, np.ndarray) and v.dtype.kind not in "biuf":
                    raise self.error(where, f"attribute {k}: dtype {v.dtype} (expected a string or numbers)")
                elif not isinstance(v, (np.ndarray, np.generic, int, float)):
                    raise self.error(where, f"attribute {k}: a {type(v).__name__} (expected a string or numbers)")
            out[k] = v
        return out

    # -- datasets ------------------------------------------------------------------------

    def _check_storage(self, ds, where: str) -> None:
        """The bytes the dataset's shape declares are all stored in this file, as written."""
        import h5py

        plist = ds.id.get_create_plist()
        layout = plist.get_layout()
        if layout == h5py.h5d.VIRTUAL:
            raise self.error(where, "a virtual dataset (data in other files)")
        if plist.get_external_count():
            raise self.error(where, "stored in external files")
        if plist.get_nfilters():
            raise self.error(where, "stored through HDF5 filters (lftools containers store datasets unfiltered)")
        item = ds.dtype.itemsize
        shape = tuple(int(n) for n in ds.shape)
        if layout == h5py.h5d.CHUNKED:
            chunk = tuple(int(c) for c in ds.chunks)
            need = math.prod(-(-n // c) for n, c in zip(shape, chunk)) * math.prod(chunk) * item
        else:
            need = math.prod(shape) * item
        got = int(ds.id.get_storage_size())
        if got != need or need > self.file_bytes:
            raise self.error(where, f"declares {need} bytes, the file stores {got} of them (damaged or cut)")

    def dataset(self, parent, key: str, dtype, shape: tuple, rows: slice | None = None, *,
                into: np.ndarray | None = None) -> np.ndarray:
        """The dataset `parent/key` as an array of `dtype` and `shape`, after checking both
        and its storage (either byte order is read; the array is native); rows: only that
        range of the first axis (a piece of a dataset too large to read whole); into: a
        C-contiguous array of that dtype and at least that many elements whose first ones
        receive it (a buffer reused from one dataset to the next: no fresh memory), returned
        as a view of that shape."""
        ds = self.node(parent, key, "dataset")
        where = self.path(parent, key)
        want = np.dtype(dtype)
        with self.at(where):
            got = ds.dtype
            if got.kind != want.kind or got.itemsize != want.itemsize or got.fields is not None or got.subdtype is not None:
                raise self.error(where, f"dtype {got}, expected {want}")
            if tuple(ds.shape) != tuple(shape):
                raise self.error(where, f"shape {tuple(ds.shape)}, expected {tuple(shape)}")
            self._check_storage(ds, where)
            out_shape = tuple(shape) if rows is None else (len(range(*rows.indices(shape[0]))),) + tuple(shape[1:])
            if into is None:
                out = np.empty(out_shape, want)
            else:
                n = math.prod(out_shape)
                if into.dtype != want or not into.flags.c_contiguous or into.size < n:
                    raise ValueError(f"a buffer of {into.size} {into.dtype} for {n} {want}")
                out = into.reshape(-1)[:n].reshape(out_shape)
            if out.size:
                ds.read_direct(out, source_sel=None if rows is None else np.s_[rows])
            return out

    def flags_agree(self, where: str, got: np.ndarray, want: np.ndarray, got_name: str, want_name: str,
                    words: tuple = ("MISS", "hit")) -> None:
        """Two per-sample bool arrays of one shape that must be equal (an invariant between
        two datasets), else the error ``N of M samples disagree, first at [i, j, ...]:
        GOT_NAME says W, WANT_NAME says W'`` (the first disagreement in C order; `words`
        name the values False and True)."""
        bad = got != want
        n = int(np.count_nonzero(bad))
        if n:
            first = np.unravel_index(int(np.argmax(bad)), bad.shape)
            raise self.error(where, f"{n} of {bad.size} samples disagree, first at [{', '.join(map(str, first))}]: "
                                    f"{got_name} says {words[bool(got[first])]}, {want_name} says {words[bool(want[first])]}")

    def boundary_codes(self, where: str, codes: np.ndarray, bits: int, hit: np.ndarray | None = None) -> np.ndarray:
        """A slab's boundary codes (uint8, the slab's shape, read from `where`) checked for both
        containers: every code below 2^bits and, given the slab's depth hit flags `hit`, a hit
        code (>= 2^(bits-1)) exactly where a ray hits (`flags_agree`); returns `codes`."""
        top = int(codes.max(initial=0))
        if top >= 1 << bits:
            raise self.error(where, f"boundary code {top} beyond the {(1 << bits) - 1} of {bits}-bit codes")
        if hit is not None:
            self.flags_agree(where, codes >= 1 << (bits - 1), hit, "the boundary code", "the depth")
        return codes

    def blob(self, parent, key: str) -> tuple[bytes, object]:
        """A coded stream: (its bytes, the dataset) after checking dtype uint8, 1-D, its
        storage and its ``crc32`` attribute."""
        ds = self.node(parent, key, "dataset")
        where = self.path(parent, key)
        with self.at(where):
            if ds.ndim != 1:
                raise self.error(where, f"shape {tuple(ds.shape)}, expected a 1-D stream of bytes")
        data = self.dataset(parent, key, np.uint8, tuple(ds.shape)).tobytes()
        crc = self.attr(ds, "crc32", int, lo=0, hi=0xFFFFFFFF)
        if zlib.crc32(data) != crc:
            raise self.error(where, "checksum mismatch (damaged file)")
        return data, ds


# ---------------------------------------------------------------------------------------
# Opening


def _kind_words(fmt: str) -> str:
    return f"{fmt.removeprefix('lftools-')} container"


def _crc_after_userblock(fh) -> int:
    """zlib CRC-32 of everything after the user block of the open binary file `fh` (read
    in pieces of at most _CHUNK bytes into one buffer no larger than the file; computed by
    `crc32`: ISA-L's where the isal package is installed, else zlib's, the same value)."""
    size = os.fstat(fh.fileno()).st_size
    fh.seek(USERBLOCK)
    crc, buf = 0, bytearray(max(1, min(_CHUNK, size - USERBLOCK)))
    view = memoryview(buf)
    while True:
        n = fh.readinto(buf)
        if not n:
            return crc
        crc = crc32(view[:n], crc)


def checksum_header(crc: int, size: int) -> bytes:
    """The user block: ``lftools-checksum crc32 XXXXXXXX size N`` and a newline, zero-padded."""
    line = CHECKSUM_MAGIC + f"crc32 {crc:08x} size {size}\n".encode("ascii")
    return line + bytes(USERBLOCK - len(line))


def seal(path) -> None:
    """Write the checksum header into the user block of a closed container that h5py wrote
    with ``userblock_size=USERBLOCK`` (the writers call it last; a test that edits a sealed
    file with h5py calls it again)."""
    with open(path, "r+b") as fh:
        fh.seek(USERBLOCK)
        if fh.read(len(HDF5_SIGNATURE)) != HDF5_SIGNATURE:
            raise ValueError(f"{Path(path).name}: no HDF5 superblock after a {USERBLOCK}-byte user block")
        size = fh.seek(0, os.SEEK_END)
        crc = _crc_after_userblock(fh)
        fh.seek(0)
        fh.write(checksum_header(crc, size))


def _parse_header(head: bytes) -> tuple[int, int] | None:
    """(crc, size) of a checksum header, None unless it is exactly one well-formed line
    followed by zeros."""
    line, nl, pad = head[:USERBLOCK].partition(b"\n")
    if not nl or any(pad) or not line.startswith(CHECKSUM_MAGIC):
        return None
    words = line[len(CHECKSUM_MAGIC):].split(b" ")
    if len(words) != 4 or words[0] != b"crc32" or words[2] != b"size" or len(words[1]) != 8 or not words[3].isdigit():
        return None
    try:
        return int(words[1], 16), int(words[3])
    except ValueError:
        return None


def _verify_seal(p: Path, head: bytes, size: int) -> None:
    """Check the checksum header of a file whose first bytes are `head` (raises)."""
    name = p.name
    parsed = _parse_header(head)
    if parsed is None:
        if head.startswith(CHECKSUM_MAGIC) and size < USERBLOCK:
            raise ContainerError(f"{name}: not a readable HDF5 file (truncated: {size} bytes, within its checksum header)")
        raise ContainerError(f"{name}: damaged checksum header (its first {USERBLOCK} bytes)")
    want_crc, want_size = parsed
    if size != want_size:
        raise ContainerError(f"{name}: not a readable HDF5 file (truncated: {size} of {want_size} bytes)" if size < want_size
                             else f"{name}: not a readable HDF5 file ({size - want_size} bytes after its end)")
    with open(p, "rb") as fh:
        got = _crc_after_userblock(fh)
    if got != want_crc:
        raise ContainerError(f"{name}: checksum mismatch: the file is damaged (crc32 {got:08x}, written {want_crc:08x})")


def _open_verified(path):
    """(h5py.File, name, size, sealed): the file opened read-only after its checksum header,
    if it has one, was verified; one-line ContainerError otherwise."""
    import h5py

    p = Path(path)
    name = p.name
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise ContainerError(f"{name}: no such file") from None
    except OSError as e:
        raise ContainerError(f"{name}: cannot read the file ({brief(e)})") from None
    if not p.is_file():
        raise ContainerError(f"{name}: not a regular file")
    if size == 0:
        raise ContainerError(f"{name}: not a readable HDF5 file (empty)")
    try:
        with open(p, "rb") as fh:
            head = fh.read(USERBLOCK + len(HDF5_SIGNATURE))
    except OSError as e:
        raise ContainerError(f"{name}: cannot read the file ({brief(e)})") from None
    sealed = not head.startswith(HDF5_SIGNATURE)
    if sealed:
        if not head.startswith(CHECKSUM_MAGIC) and head[USERBLOCK:] != HDF5_SIGNATURE:
            raise ContainerError(f"{name}: not a readable HDF5 file (neither an HDF5 signature nor an lftools "
                                 f"checksum header at its start)")
        try:
            _verify_seal(p, head, size)
        except OSError as e:
            raise ContainerError(f"{name}: cannot read the file ({brief(e)})") from None
    try:
        f = h5py.File(p, "r")
    except FileNotFoundError:
        raise ContainerError(f"{name}: no such file") from None
    except READ_ERRORS as e:
        raise ContainerError(f"{name}: not a readable HDF5 file (truncated or another kind: "
                             f"{str(e).split('(')[0].strip() or type(e).__name__})") from None
    return f, name, size, sealed


def open_reader(path, fmt: str, version: int, *, sealed_since: int | None = None, opened: tuple | None = None) -> ContainerReader:
    """Open `path` read-only as a container of format `fmt`, versions 1 … `version`,
    versions from `sealed_since` on with their checksum header (verified before h5py parses
    the file); raises a one-line ContainerError naming the file. opened: the file as
    `container_format(path, keep_open=True)` opened and verified it (then not verified
    again; this reader closes it)."""
    f, name, size, sealed = _open_verified(path) if opened is None else opened
    r = ContainerReader(f, name, _kind_words(fmt), 0, size)
    try:
        with r.at(""):
            has_format = "format" in f.attrs
        got = r.attr(f, "format", str) if has_format else None
        if got != fmt:
            raise r.error("", f"not an {fmt} container (format attribute is {got!r})")
        v = r.attr(f, "version", int)
        if v > version:
            raise r.error("", f"{fmt} version {v} is not supported (this lftools reads versions 1 to {version})")
        if v < 1:
            raise r.error("", f"{fmt} version {v} does not exist")
        if sealed_since is not None and v >= sealed_since and not sealed:
            raise r.error("", f"{fmt} version {v} without its checksum header (damaged)")
        r.version = v
    except BaseException:
        with contextlib.suppress(Exception):
            f.close()
        raise
    return r


def container_format(path, *, keep_open: bool = False) -> tuple:
    """(format, version) of an HDF5 file's root attributes, after its checksum header (if
    any) was verified; for a loader that reads either container (version None when absent:
    the reader of that format says so). One-line ContainerError when the file cannot be
    read or carries no format. keep_open: (format, version, opened), the file left open for
    `open_reader(..., opened=opened)` (read_container, read_fields), so that a loader
    verifies the checksum once; the caller closes ``opened[0]`` if it does not hand it on."""
    opened = _open_verified(path)
    f, name, size, _ = opened
    r = ContainerReader(f, name, "container", 0, size)
    ok = False
    try:
        with r.at(""):
            has_format = "format" in f.attrs
        if not has_format:
            raise r.error("", "not an lftools container (no format attribute)")
        with r.at(""):
            has_version = "version" in f.attrs
        out = r.attr(f, "format", str), (r.attr(f, "version", int) if has_version else None)
        ok = True
        return (*out, opened) if keep_open else out
    finally:
        if not (ok and keep_open):
            with contextlib.suppress(Exception):
                f.close()


@contextlib.contextmanager
def read_container(path, fmt: str, version: int, *, sealed_since: int | None = None, opened: tuple | None = None):
    """``with read_container(path, fmt, version) as r:`` a checked ContainerReader
    (`open_reader`, `opened` as there); any error inside the block leaves as one
    ContainerError line naming the file, and the file is closed."""
    r = open_reader(path, fmt, version, sealed_since=sealed_since, opened=opened)
    try:
        yield r
    except ContainerError as e:
        msg = str(e)
        raise ContainerError(msg if msg.startswith(f"{r.name}:") else f"{r.name}: {msg}") from None
    except READ_ERRORS as e:
        raise r.error("", f"damaged {r.kind} ({brief(e)})") from None
    finally:
        with contextlib.suppress(Exception):
            r.f.close()


def open_container(path, fmt: str, version: int, *, sealed_since: int | None = None):
    """The h5py.File of a container of format `fmt` (versions 1 … `version`), checked as
    `open_reader` does; the caller closes it."""
    return open_reader(path, fmt, version, sealed_since=sealed_since).f


@contextlib.contextmanager
def writing(path):
    """``with writing(path) as f:`` a new h5py.File with the checksum user block, written
    atomically (lftools.atomic) and sealed after it is closed, before the rename.

    HDF5 writes through a `_FailSafeFile`: a write that fails (no space left on the disk)
    ends in that OSError here, after HDF5 closed the file (whatever else it led to), and so
    in lftools.atomic's OutputError, the previous file kept."""
    import h5py

    from lftools.atomic import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "r+b", buffering=0) as raw:
            sink = _FailSafeFile(raw)
            try:
                with h5py.File(sink, "w", userblock_size=USERBLOCK) as f:
                    yield f
            except Exception:
                if sink.error is None:
                    raise
        if sink.error is not None:
            raise sink.error
        seal(tmp)


class _FailSafeFile:
    """A file as h5py's file-object driver writes it, whose writes never fail for HDF5.

    The HDF5 library crashes the process when one of its own writes fails (a segfault when
    the file is closed, on a full 256 KiB tmpfs). Here the first OSError of a write, flush or
    truncate is kept in `error` and that call, and every later write, is reported to HDF5 as
    done without touching the file, so that HDF5 finishes and closes cleanly; the caller then
    raises `error` and throws the file away."""

    def __init__(self, raw):
        self.raw, self.error = raw, None

    def _guard(self, op, *args, done=None):
        if self.error is None:
            try:
                return op(*args)
            except OSError as e:
                self.error = e
        return done

    def write(self, data) -> int:
        return self._guard(self.raw.write, data, done=memoryview(data).nbytes)

    def flush(self) -> None:
        self._guard(self.raw.flush)

    def truncate(self, size=None):
        return self._guard(self.raw.truncate, size, done=size)

    def readinto(self, buf):
        return self.raw.readinto(buf)

    def read(self, size=-1):
        return self.raw.read(size)

    def seek(self, offset, whence=os.SEEK_SET):
        return self.raw.seek(offset, whence)

    def tell(self) -> int:
        return self.raw.tell()
