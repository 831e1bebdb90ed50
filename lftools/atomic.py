"""Atomic writes: a temporary file in the target's folder, fsync, then rename.

A killed writer leaves either the previous file or none, never a truncated one; the
temporary name starts with '.' and ends with '.tmp' so that it is easy to clean up.

Temporary files are named ``.<name>.<pid>.<random>.tmp``. A writer killed with SIGKILL (or a
power cut) cannot remove its own; the next write of the same target removes those whose
process is gone (`remove_stale`), so they never pile up (tests/test_determinism.py kills
bake and compress at random moments). A temporary file of a live process is never touched.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path next to `path`; on success rename it over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a finished file gets the usual mode
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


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


def check_output_path(path, *, need_bytes: int | None = None) -> None:
    """Refuse, before any work, an output that cannot be written: `path` a folder, its
    nearest existing folder not writable, or (need_bytes given) fewer free bytes there than
    the output needs. Raises ValueError ``NAME: output: WHAT`` (this module is a leaf: the
    stage raises the message as its own one-line error); creates nothing."""
    import shutil

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path.name}: output: {path} is a folder")
    base = path.absolute().parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        raise ValueError(f"{path.name}: output: cannot write in {base}")
    if need_bytes is not None:
        free = shutil.disk_usage(base).free
        if need_bytes > free:
            raise ValueError(f"{path.name}: output: needs {bytes_words(need_bytes)}, only {bytes_words(free)} free in {base}")


def bytes_words(n: int) -> str:
    """A byte count for a message: '8.4 PB', '77.0 GB', '512 B'."""
    for unit, k in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= k:
            return f"{n / k:.1f} {unit}"
    return f"{n} B"
