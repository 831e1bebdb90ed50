"""Output paths are checked before a stage's work starts, and a write that fails all the
same keeps the previous output.

- `lftools.atomic.check_output_path` refuses a directory where a file goes (and a file where
  a folder goes), a path under a file, a folder that takes no new file (/proc; a folder made
  immutable with ``chattr +i``, which root cannot write either), a disk without the space
  asked for and a full disk (a 64 KiB tmpfs filled up), each with one line naming the path;
  it leaves nothing behind.
- Every stage that writes declares its outputs (`Config.OUTPUTS`); through the console
  script, a bad path for any of them exits 2 with that one line, writes nothing and never
  reaches the stage's `main` (the work).
- A bake onto a disk that fills up during the write exits 2 with one line, and the previous
  fields container is kept and still verifies (its whole-file checksum, lftools.containers).
  (A writer killed with SIGKILL mid-write: tests/stages/test_determinism.py.)

The tmpfs and ``chattr`` need root: without it those cases skip and say so.
"""
from __future__ import annotations

import contextlib
import dataclasses
import importlib
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from lftools.atomic import check_output_path
from lftools.cli import STAGES, main
from lftools.errors import OutputError

ROOT = Path(__file__).resolve().parents[2]

def scene_file(path: Path, uv: int, st: int) -> Path:
    """A one-ball scene (lftools/scene/tiny.py) whose bake is one +z slab of uv² × st² rays."""
    from lftools.scene import tiny
    from lftools.scene.model import write_scene

    write_scene(path, tiny.scene_doc({"ball": tiny.ball(uv=uv, st=st, slabs=["+z"], resolution=16)},
                                     {"ball": {"model": "ball"}}, {"lamp": tiny.point_light([1.5, 2.5, 1.0])},
                                     tiny.camera([0.0, 0.5, 3.0])))
    return path


def tree(folder: Path) -> list[str]:
    """Every path under `folder`, hidden ones included."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@contextlib.contextmanager
def tmpfs(where: Path, size: str):
    """A tmpfs of `size` mounted at `where` (skips when mounting is not permitted)."""
    where.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"a tmpfs cannot be mounted here (needs root): {p.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=True)


@contextlib.contextmanager
def immutable(folder: Path):
    """`folder` made immutable (chattr +i: no new entry, for root too); skips without chattr."""
    folder.mkdir()
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode:
        pytest.skip("chattr +i is not available here (needs root and a file system that has it)")
    try:
        yield folder
    finally:
        subprocess.run(["chattr", "-i", str(folder)], check=True)


def refused(path, match: str, **kw) -> str:
    with pytest.raises(OutputError, match=match) as e:
        check_output_path(path, **kw)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{path}: output: "), msg
    return msg


def test_check_output_path_refuses_what_cannot_be_written(tmp_path):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    before = tree(tmp_path)
    refused(tmp_path / "adir", "is a directory")
    refused(tmp_path / "afile", "is a file, not a folder", folder=True)
    refused(tmp_path / "afile" / "x.h5", r"cannot be made under .*afile: it is a file")
    refused(tmp_path / "afile" / "deeper" / "x.h5", r"cannot be made under .*afile: it is a file")
    refused(Path("/proc/lftools/x.h5"), "/proc takes no new file")
    refused(Path("/proc/lftools"), "/proc takes no new file", folder=True)
    free = shutil.disk_usage(tmp_path).free
    refused(tmp_path / "new" / "x.h5", "not enough free space", need_bytes=free + 2**40)
    # what can be written passes: a new file (folders to be made), an existing file, folders
    assert check_output_path(tmp_path / "new" / "deeper" / "x.h5", need_bytes=1024) == tmp_path / "new" / "deeper" / "x.h5"
    check_output_path(tmp_path / "afile")
    check_output_path(tmp_path / "adir", folder=True)
    check_output_path(tmp_path / "new" / "frames", folder=True)
    assert tree(tmp_path) == before  # no probe, no folder left behind


def test_an_immutable_folder_is_refused_for_root_too(tmp_path):
    with immutable(tmp_path / "locked") as d:
        msg = refused(d / "x.h5", "takes no new file: Operation not permitted")
        assert str(d) in msg
        refused(d / "frames", "takes no new file", folder=True)


def test_a_full_disk_is_refused(tmp_path):
    with tmpfs(tmp_path / "small", "64k") as d:
        check_output_path(d / "x.h5")
        with open(d / "fill", "wb") as f:
            with contextlib.suppress(OSError):  # ENOSPC: the disk is full
                f.write(b"\0" * (1 << 20))
        refused(d / "x.h5", r"not enough free space: .* has 0 bytes free")
        refused(d / "frames", "not enough free space", folder=True)


# ---------------------------------------------------------------------------------------
# Every stage, through the console script


def writing_stages() -> list[tuple[str, str, str]]:
    """(stage, field, kind) of every output every stage declares."""
    out = []
    for name in STAGES:
        cls = importlib.import_module(f"pipelines.{name}").Config
        out += [(name, f, k) for f, k in getattr(cls, "OUTPUTS", {}).items()]
    return out


def test_every_stage_with_an_output_declares_it():
    for name in STAGES:
        cls = importlib.import_module(f"pipelines.{name}").Config
        fields = {f.name for f in dataclasses.fields(cls)}
        declared = getattr(cls, "OUTPUTS", {})
        assert "output" not in fields or "output" in declared, name
    assert {s for s, _, _ in writing_stages()} == set(STAGES) - {"info", "table"}  # those two only print


def command_line(stage: str, field: str, path: Path) -> list[str]:
    """The stage's command line with its required inputs (absent files: never read) and
    `field` set to `path`."""
    cls = importlib.import_module(f"pipelines.{stage}").Config
    argv = [stage]
    for f in dataclasses.fields(cls):
        if f.name in getattr(cls, "POSITIONAL", ()) and f.default is dataclasses.MISSING:
            argv.append(f"absent_{f.name}.input")
    return argv + ["--" + field.replace("_", "-"), str(path)]


BAD = {  # (folder with afile, adir/ and stem.md/, the output's kind) -> a path that cannot be written
    "a directory": lambda d, kind: {"file": d / "adir", "folder": d / "afile", "stem": d / "stem"}[kind],
    "under a file": lambda d, kind: d / "afile" / "out",
    "in /proc": lambda d, kind: Path("/proc/lftools_out"),
}


@pytest.mark.parametrize("bad", list(BAD))
@pytest.mark.parametrize("stage,field,kind", writing_stages())
def test_every_stage_refuses_a_bad_output_before_its_work(stage, field, kind, bad, tmp_path, capsys, monkeypatch):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    (tmp_path / "stem.md").mkdir()
    before = tree(tmp_path)
    mod = importlib.import_module(f"pipelines.{stage}")
    monkeypatch.setattr(mod, "main", lambda cfg: pytest.fail(f"{stage} started its work"))
    path = BAD[bad](tmp_path, kind)
    assert main(command_line(stage, field, path)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"lftools {stage}: error: {path}"), err
    assert tree(tmp_path) == before


def test_a_bake_onto_a_disk_that_fills_up_keeps_the_previous_fields(tmp_path):
    from lftools.fields.container import read_fields

    small = scene_file(tmp_path / "small.toml", 8, 2)
    large = scene_file(tmp_path / "large.toml", 64, 4)  # 328 kB of rays for a disk of 256 kB
    env = {**os.environ, "LFTOOLS_QUIET": "1"}

    # The bake's preflight (lftools.fields.estimate) would refuse the large bake before it
    # starts; told that the output is tiny, as if the disk filled up after the check, the
    # write itself runs out of space.
    run = ("import sys, dataclasses, lftools.fields.estimate as e; from lftools.cli import main; f = e.bake_estimate; "
           "e.bake_estimate = lambda m: dataclasses.replace(f(m), output_bytes=1, scratch_bytes=0); "
           "sys.exit(main(sys.argv[1:]))")

    def bake(scene, out):
        return subprocess.run([str(ROOT / ".venv" / "bin" / "python"), "-c", run, "bake", str(scene), "-o", str(out)],
                              cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)

    with tmpfs(tmp_path / "disk", "256k") as d:
        p = bake(small, d / "fields.h5")
        assert p.returncode == 0, p.stderr
        old = (d / "fields.h5").read_bytes()
        p = bake(large, d / "fields.h5")
        assert p.returncode == 2, p.stderr
        estimate, error = p.stderr.splitlines()  # the preflight's estimate, then one error line
        assert estimate.startswith("lftools bake: ") and error.startswith(f"lftools bake: error: {d / 'fields.h5'}: output: "), p.stderr
        assert "No space left on device" in p.stderr and "previous file is kept" in p.stderr
        assert (d / "fields.h5").read_bytes() == old
        assert read_fields(d / "fields.h5").models["ball"].slabs["+z"].slab.shape == (2, 2, 8, 8)  # verifies
        assert sorted(os.listdir(d)) == ["fields.config.json", "fields.h5"]  # no temporary left
