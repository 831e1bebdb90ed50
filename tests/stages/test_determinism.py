"""Determinism and safety of outputs.

- The same inputs and seed give byte-identical containers: the fields container (bake), and
  the compressed container (compress; its timings go to compressed.config.json).
  HDF5 stores no timestamps in them (h5py's default ``track_times=False``; checked by writing
  twice more than a second apart).
- A bake or compress killed with SIGKILL at a random moment (seeded; half of the kills at a
  uniformly random time over a whole run, half inside the write itself) leaves the previous
  output byte-identical or the complete new one, never a partial file; the only leftovers
  are ``.<name>.<pid>.*.tmp`` temporary files, which the next run of the same stage removes
  (lftools.atomic.remove_stale).

Scenes are tiny (one procedural ball; bake ~0.3 s, compress of 16 codewords ~1 s); the kill
test runs 22 processes. Randomness: numpy generator seeded with KILL_SEED.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PY = str(ROOT / ".venv" / "bin" / "python")
KILL_SEED = 20250611
TABLE = "tables/t1"
"""Where compress writes its Table 1 (``--table ''`` means none)."""
BAKE_KILLS = 12
COMPRESS_KILLS = 10

SCENE = """\
format = "lftools-scene"
version = 1
name = "kill"
[models.ball]
procedural = {{ kind = "sphere", radius = 0.5, resolution = 24 }}
color = [{color}]
bake = {{ uv = [24, 24], st = [6, 6] }}
codec = {{ block = [2, 2, 2, 2], codewords = 16 }}
[objects.ball]
model = "ball"
[lights.lamp]
type = "point"
position = [1.5, 2.5, 1.0]
color = [1.0, 1.0, 1.0]
[camera]
position = [0.0, 0.5, 3.0]
target = [0.0, 0.0, 0.0]
resolution = [16, 12]
"""

# Runs the console script's main() with the container writers announcing the start of the
# write on stdout, so that the test can kill inside the write itself.
DRIVER = """\
import sys
import lftools.codec.container as C
import lftools.fields.container as W

def announce(mod, name):
    real = getattr(mod, name)
    def wrapped(*a, **k):
        print("WRITING", flush=True)
        return real(*a, **k)
    setattr(mod, name, wrapped)

announce(W.FieldsWriter, "open")  # the bake streams into the container from its start
announce(C, "write_compressed")
from lftools.cli import main
sys.exit(main(sys.argv[1:]))
"""


def lftools(*argv, cwd):
    env = {**os.environ, "LFTOOLS_QUIET": "1"}
    return subprocess.run([PY, "-c", DRIVER, *map(str, argv)], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """Scenes A and B (they differ in colour), their fields and compressed references."""
    d = tmp_path_factory.mktemp("kill")
    (d / "a.toml").write_text(SCENE.format(color="0.9, 0.6, 0.3"))
    (d / "b.toml").write_text(SCENE.format(color="0.2, 0.5, 0.9"))
    for s in ("a", "b"):
        t0 = time.perf_counter()
        p = lftools("bake", f"{s}.toml", "-o", f"ref/{s}.h5", cwd=d)
        (d / f"t_bake_{s}").write_text(str(time.perf_counter() - t0))
        assert p.returncode == 0, p.stderr
        t0 = time.perf_counter()
        p = lftools("compress", f"ref/{s}.h5", "-o", f"ref/{s}_c.h5", "--table", TABLE, cwd=d)
        (d / f"t_comp_{s}").write_text(str(time.perf_counter() - t0))
        assert p.returncode == 0, p.stderr
    return d


@pytest.fixture(scope="module")
def compressed_twice(work):
    """Fields A compressed a second time, beside the reference: (first, second)."""
    p = lftools("compress", work / "ref" / "a.h5", "-o", work / "ref" / "a_c2.h5", "--table", TABLE, cwd=work)
    assert p.returncode == 0, p.stderr
    return work / "ref" / "a_c.h5", work / "ref" / "a_c2.h5"


def test_bake_twice_gives_byte_identical_fields(work, tmp_path):
    """Two bakes of one scene (more than a second apart: HDF5 timestamps have 1 s steps)."""
    p = lftools("bake", work / "a.toml", "-o", tmp_path / "x.h5", cwd=work)
    assert p.returncode == 0, p.stderr
    time.sleep(1.1)
    p = lftools("bake", work / "a.toml", "-o", tmp_path / "y.h5", cwd=work)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "x.h5").read_bytes() == (tmp_path / "y.h5").read_bytes()


def _contents(path) -> dict:
    """Every attribute and dataset of an HDF5 file, as comparable values; stats parsed."""
    out = {}
    with h5py.File(path, "r") as f:
        def take(name, obj):
            for k, v in obj.attrs.items():
                out[f"{name}@{k}"] = json.loads(v) if k == "stats" else (v.tolist() if hasattr(v, "tolist") else v)
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()].tobytes()
        take("/", f)
        f.visititems(take)
    return out


TIMING_KEYS = ("train_s", "encode_s", "decode_s")


def test_compress_twice_gives_the_same_container_up_to_its_timings(compressed_twice):
    """Same fields and seed: every dataset and attribute equal, except the wall-clock
    seconds in each model's `stats` attribute."""
    a, b = (_contents(p) for p in compressed_twice)
    assert a.keys() == b.keys()
    for k in a:
        if k.endswith("@stats"):
            for t in TIMING_KEYS:
                a[k].pop(t, None), b[k].pop(t, None)
        assert a[k] == b[k], k


def test_compress_twice_gives_byte_identical_containers(compressed_twice):
    """The wall-clock seconds live in the stage's config sidecar, not in the container
    (formats/compressed.md, version 2)."""
    first, second = compressed_twice
    assert first.read_bytes() == second.read_bytes()
    for p in compressed_twice:
        side = json.loads(p.with_suffix(".config.json").read_text())
        assert set(side["stats"]["models"]["ball"]) == set(TIMING_KEYS)


def _decoded(path):
    from lftools.codec.container import decode_compressed

    f = decode_compressed(path)
    return {(m, s, k): getattr(sf, k).tobytes() for m, mf in f.models.items() for s, sf in mf.slabs.items()
            for k in ("ambient", "diffuse", "depth")}


def _kill_run(argv, cwd, delay, during_write, write_window):
    env = {**os.environ, "LFTOOLS_QUIET": "1"}
    p = subprocess.Popen([PY, "-c", DRIVER, *map(str, argv)], cwd=cwd, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True)
    try:
        if during_write:
            for line in p.stdout:
                if line.startswith("WRITING"):
                    break
            time.sleep(delay * write_window)
        else:
            time.sleep(delay)
        p.send_signal(signal.SIGKILL)
    finally:
        p.wait(timeout=120)
        p.stdout.close()
    return p.returncode


def _check_folder(folder: Path, target: str, allowed: set):
    """Only complete files and this run's stale temporaries; returns the temporaries."""
    stale = []
    for q in folder.iterdir():
        if q.name in allowed:
            continue
        assert q.name.startswith(".") and q.name.endswith(".tmp"), q.name
        stale.append(q)
    cfg = folder / (Path(target).stem + ".config.json")
    if cfg.exists():
        json.loads(cfg.read_text())  # complete JSON or absent
    return stale


def test_killed_bake_and_compress_never_leave_a_partial_file(work):
    rng = np.random.default_rng(KILL_SEED)
    out = work / "out"
    out.mkdir()
    old_f, new_f = (work / "ref" / "a.h5").read_bytes(), (work / "ref" / "b.h5").read_bytes()
    old_c = (work / "ref" / "a_c.h5").read_bytes()
    new_c = _decoded(work / "ref" / "b_c.h5")
    # A full run's duration (the reference runs), to draw uniform kill times over it.
    t_bake, t_comp = float((work / "t_bake_b").read_text()), float((work / "t_comp_b").read_text())
    t_start = time.perf_counter()
    outcomes = {"old": 0, "new": 0, "stale_tmp": 0, "killed": 0}

    for i in range(BAKE_KILLS):
        (out / "fields.h5").write_bytes(old_f)
        during = i % 2 == 1
        rc = _kill_run(["bake", "b.toml", "-o", "out/fields.h5"], work, rng.uniform(0, 1.1 * t_bake) if not during
                       else rng.uniform(0, 1), during, 0.05)
        outcomes["killed"] += rc == -signal.SIGKILL
        got = (out / "fields.h5").read_bytes()
        assert got in (old_f, new_f), f"kill {i}: fields.h5 is neither the previous nor the new container"
        outcomes["old" if got == old_f else "new"] += 1
        outcomes["stale_tmp"] += len(_check_folder(out, "fields.h5", {"fields.h5", "fields.config.json"}))

    for i in range(COMPRESS_KILLS):
        (out / "c.h5").write_bytes(old_c)
        during = i % 2 == 1
        rc = _kill_run(["compress", "ref/b.h5", "-o", "out/c.h5", "--table", TABLE], work,
                       rng.uniform(0, 1.1 * t_comp) if not during else rng.uniform(0, 1), during, 0.05)
        outcomes["killed"] += rc == -signal.SIGKILL
        got = (out / "c.h5").read_bytes()
        if got == old_c:
            outcomes["old"] += 1
        else:
            assert _decoded(out / "c.h5") == new_c, f"kill {i}: c.h5 is neither the previous nor a complete new container"
            outcomes["new"] += 1
        outcomes["stale_tmp"] += len(_check_folder(out, "c.h5", {"fields.h5", "fields.config.json", "c.h5", "c.config.json"}))

    assert outcomes["old"] + outcomes["new"] == BAKE_KILLS + COMPRESS_KILLS >= 20
    assert outcomes["killed"] >= 15, outcomes  # most runs really were killed, not finished first
    assert outcomes["old"] >= 5, outcomes  # and many of them before the rename
    print("kill outcomes:", outcomes, f"{time.perf_counter() - t_start:.0f} s")
    # The next clean run of each stage removes the stale temporaries of the killed ones.
    assert lftools("bake", "b.toml", "-o", "out/fields.h5", cwd=work).returncode == 0
    assert lftools("compress", "ref/b.h5", "-o", "out/c.h5", "--table", TABLE, cwd=work).returncode == 0
    left = sorted(q.name for q in out.iterdir() if q.name.endswith(".tmp"))
    assert left == [], left
    assert (out / "fields.h5").read_bytes() == new_f


def test_compress_with_no_table(work, tmp_path):
    p = lftools("compress", work / "ref" / "a.h5", "-o", tmp_path / "c.h5", "--table", "", cwd=work)
    assert p.returncode == 0, p.stderr


def test_remove_stale_keeps_live_writers_files(tmp_path):
    from lftools.atomic import atomic_write_bytes, remove_stale

    target = tmp_path / "x.h5"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".x.h5.{dead_pid}.abc123.tmp"
    live = tmp_path / f".x.h5.{os.getpid()}.def456.tmp"
    other = tmp_path / ".y.h5.1.zzz.tmp"
    legacy = tmp_path / ".x.h5.nopid.tmp"
    for q in (stale, live, other, legacy):
        q.write_bytes(b"partial")
    assert remove_stale(target) == [stale]
    atomic_write_bytes(target, b"complete")
    assert target.read_bytes() == b"complete"
    assert sorted(q.name for q in tmp_path.iterdir()) == sorted([live.name, other.name, legacy.name, "x.h5"])
