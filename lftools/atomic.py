"""Atomic writes: a temporary file in the target's folder, fsync, then rename.

A killed writer leaves either the previous file or none, never a truncated one; the
temporary name starts with '.' and ends with '.tmp' so that it is easy to clean up.

Temporary files are named ``.<name>.<pid>.<random>.tmp``. A writer killed with SIGKILL (or a
power cut) cannot remove its own; the next write of the same target removes those whose
process is gone (`remove_stale`), so they never pile up (tests/test_determinism.py kills
bake and compress at random moments). A temporary file of a live process is never touched.

Before a stage starts its work, `check_output_path` refuses an output that could not be
written (a directory where a file goes, a path under a file, a folder that takes no new
file, a full disk); a write that fails all the same (the disk fills up meanwhile) removes
its temporary file, leaves the previous output as it was and raises an OutputError. Both
are one line naming the path (lftools.errors: exit 2).
"""
from __future__ import annotations

import contextlib
import os
import re
import tempfile
from pathlib import Path

from lftools.errors import OutputError


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path next to `path`; on success rename it over `path`.

    An OSError on the way (no space left, a folder that takes no file) removes the temporary
    file, leaves `path` as it was and becomes an OutputError naming `path`."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale(path)
        tmp = _temporary(path.parent, path.name)
    except OSError as e:
        raise OutputError(f"{path}: output: cannot be written: {_reason(e)}") from None
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a finished file gets the usual mode
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise OutputError(f"{path}: output: writing failed, the previous file is kept: {_reason(e)}") from None
        raise


def _temporary(folder: Path, name: str) -> Path:
    """A new empty file ``.<name>.<pid>.<random>.tmp`` in `folder` (the name remove_stale knows)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.{os.getpid()}.", suffix=".tmp", dir=folder)
    os.close(fd)
    return Path(tmp)


def _reason(e: OSError) -> str:
    """An OSError as a few words on one line, its own path left out (the message names the
    output); HDF5's write errors carry the errno only inside their text."""
    if e.strerror:
        return e.strerror
    text = str(e)
    code = re.search(r"errno = (\d+)", text)
    return os.strerror(int(code.group(1))) if code else " ".join(text.split())


def check_output_path(path, *, need_bytes: int | None = None, folder: bool = False) -> Path:
    """Refuse, before any work, an output that cannot be written; returns `path` as a Path.

    `path` is a file that will be written with `atomic_path`, or with ``folder=True`` a
    folder that files will be written into (made if missing). Raises OutputError
    (``PATH: output: WHAT``) when
    - `path` is a directory (a file output) or a file (a folder output);
    - a folder above it is a file (nothing can be made under it);
    - the nearest existing folder takes no new file: probed by making and removing a
      temporary file there, so that what really happens counts (root ignores permission
      bits but not a read-only mount, an immutable folder or /proc);
    - that folder's file system has fewer than `need_bytes` bytes free for unprivileged
      writers (statvfs f_bavail × f_frsize; default: one block, i.e. a full disk).
    Nothing is left behind and no folder is made."""
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise OutputError(f"{path}: output: is a file, not a folder to write into")
    if not folder and path.is_dir():
        raise OutputError(f"{path}: output: is a directory, not a file to write")
    here = path if folder else path.parent
    while not here.exists():
        if here.is_symlink():
            raise OutputError(f"{path}: output: {here} is a broken symbolic link")
        here = here.parent
    if not here.is_dir():
        raise OutputError(f"{path}: output: cannot be made under {here}: it is a file, not a folder")
    try:
        _temporary(here, path.name or "probe").unlink()
    except OSError as e:
        raise OutputError(f"{path}: output: {here} takes no new file: {_reason(e)}") from None
    st = os.statvfs(here)
    free, need = st.f_bavail * st.f_frsize, st.f_frsize if need_bytes is None else int(need_bytes)
    if free < need:
        raise OutputError(f"{path}: output: not enough free space: {here} has {free:,} bytes free, {need:,} needed")
    return path


def remove_stale(path) -> list:
    """Remove the temporary files of `path` left by writers that no longer run; returns them.

    Only names ``.<name>.<pid>.*.tmp`` whose pid is not a live process are removed (a pid
    reused since is mistaken for the writer, and its file is kept: harmless)."""
    path = Path(path)
    prefix = f".{path.name}."
    gone = []
    try:
        names = os.listdir(path.parent)  # plain names: cheap in a folder of thousands of files (an export)
    except OSError:
        return gone
    for n in names:
        if not (n.startswith(prefix) and n.endswith(".tmp")):
            continue
        p = path.parent / n
        pid = n[len(prefix):].split(".", 1)[0]
        if not pid.isdigit() or _alive(int(pid)):
            continue
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
            gone.append(p)
    return gone


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def bytes_words(n: int) -> str:
    """A byte count for a message: '8.4 PB', '77.0 GB', '512 B'."""
    for unit, k in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= k:
            return f"{n / k:.1f} {unit}"
    return f"{n} B"
