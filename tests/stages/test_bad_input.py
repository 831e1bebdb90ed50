"""Bad input never costs data and never crashes: the corpus in tests/data/bad (generated once
by tests/data/bad/make_corpus.py; MANIFEST.json lists every case, its reader and what the
error must say) and hypothesis-driven random bytes and mutations of valid files.

Contract checked here, for every reader (read_scene, load_mesh through a scene, read_fields,
read_compressed / decode_compressed):

- a malformed input raises the documented error type only (SceneError, MeshError,
  ContainerError; all in lftools.errors.USER_ERRORS), with a one-line message that names the
  file and what is wrong;
- through the command line (`lftools bake BAD.toml -o X`, `lftools info BAD.h5`,
  `lftools render BAD.h5 SCENE -o DIR`): exit status 2, exactly one line on stderr, nothing
  on stdout, no output file (and no temporary file) left behind;
- no reader unpickles or evaluates what it reads: object-dtype HDF5 datasets are refused,
  and no module of lftools/ or pipelines/ calls pickle, eval, exec or the like.

Decisions recorded by the `ok_*` cases: a non-manifold mesh is accepted (ray casting needs
no manifold; bake and ground truth see the same triangles), and zero-area faces among good
ones are dropped (lftools.scene.meshes); only a mesh with no usable triangle is refused.

Hypothesis examples are seeded by hypothesis' own database-free derandomisation
(``derandomize=True``), so the run is the same every time.
"""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from lftools.codec.container import decode_compressed, read_compressed
from lftools.containers import seal
from lftools.errors import USER_ERRORS
from lftools.fields.container import ContainerError, read_fields
from lftools.scene.meshes import MeshError, load_mesh
from lftools.scene.model import SceneError, read_scene

ROOT = Path(__file__).resolve().parents[2]
BAD = Path(__file__).resolve().parents[1] / "data" / "bad"
MANIFEST = json.loads((BAD / "MANIFEST.json").read_text())
ERRORS = {"scene": SceneError, "mesh": MeshError, "fields": ContainerError, "compressed": ContainerError}

RENDERABLE = {"fields_is_compressed.h5", "compressed_is_fields.h5"}
"""Valid containers of the other kind: wrong for that one reader, but `lftools render` and
`lftools info` read both."""


def cases(reader=None):
    out = []
    for c in MANIFEST["bad"]:
        if reader is not None and c["reader"] not in reader:
            continue
        out.append(pytest.param(c, id=c["file"]))
    return out


def read(reader: str, path: Path):
    """Run the reader a case is for, as the stages do."""
    if reader == "scene":
        return read_scene(path)
    if reader == "mesh":
        scene = read_scene(path)
        return [load_mesh(m) for m in scene.models.values()]
    if reader == "fields":
        return read_fields(path)
    read_compressed(path)
    return decode_compressed(path)


def named(c) -> str:
    return c.get("mesh", c["file"])


def test_the_corpus_is_big_and_covers_every_reader():
    bad = MANIFEST["bad"]
    assert len(bad) >= 30
    kinds = {r: sum(c["reader"] == r for c in bad) for r in ERRORS}
    assert kinds["scene"] >= 10 and kinds["mesh"] >= 8 and kinds["fields"] >= 8 and kinds["compressed"] >= 6, kinds
    for c in bad + MANIFEST["ok"]:
        assert (BAD / c["file"]).is_file(), c
        assert (BAD / c["file"]).stat().st_size < 64 * 1024  # tiny
    whats = " ".join(c["what"] for c in bad)
    for word in ("missing", "string for a number", "negative", "NaN", "zero-area", "no vertices", "cut",
                 "newer version", "another kind", "wrong shape", "object"):
        assert word in whats, word


@pytest.mark.parametrize("case", cases())
def test_each_bad_input_fails_with_one_line_naming_the_file(case):
    with pytest.raises(ERRORS[case["reader"]]) as e:
        read(case["reader"], BAD / case["file"])
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{named(case)}:"), msg
    assert case["expect"] in msg, (msg, case["expect"])


@pytest.mark.parametrize("case", MANIFEST["ok"], ids=lambda c: c["file"])
def test_the_valid_files_read_cleanly(case):
    out = read(case["reader"], BAD / case["file"])
    if case["reader"] == "mesh":
        assert all(len(m.triangles) >= 1 and np.isfinite(m.vertices).all() for m in out)


def test_some_zero_area_faces_are_dropped_and_a_nonmanifold_mesh_bakes():
    from lftools.fields.bake import bake_model

    scene = read_scene(BAD / "ok_some_zero_area_obj.toml")
    mesh = load_mesh(scene.models["part"])
    assert len(mesh.triangles) == 1
    scene = read_scene(BAD / "ok_nonmanifold_obj.toml")
    mf = bake_model(scene.models["part"], load_mesh(scene.models["part"]))
    assert all(sf.hit.any() for sf in mf.slabs.values())


# ---------------------------------------------------------------------------------------
# Through the command line (in process: the same code path as the console script; a few
# cases below also run as real processes)


def cli(argv, capfd):
    from lftools.cli import main

    rc = main([str(a) for a in argv])
    out, err = capfd.readouterr()
    return rc, out, err


def assert_one_line(rc, out, err, name):
    assert rc == 2, (rc, err)
    lines = err.splitlines()
    assert len(lines) == 1 and name in lines[0], err
    assert out == "", out


def no_files(folder: Path) -> list:
    return sorted(p.name for p in folder.rglob("*")) if folder.exists() else []


@pytest.mark.parametrize("case", cases(("scene", "mesh")))
def test_bake_cli_one_line_and_no_output(case, tmp_path, capfd):
    out = tmp_path / "out" / "fields.h5"
    rc, so, se = cli(["bake", BAD / case["file"], "-o", out], capfd)
    assert_one_line(rc, so, se, named(case))
    assert se.startswith("lftools bake: error: ")
    assert no_files(tmp_path / "out") == []


@pytest.mark.parametrize("case", cases(("fields", "compressed")))
def test_info_and_render_cli_one_line_and_no_output(case, tmp_path, capfd):
    bad = BAD / case["file"]
    if case["file"] in RENDERABLE:
        return
    if case["reader"] == "fields":
        assert_one_line(*cli(["info", bad], capfd), case["file"])
    frames = tmp_path / "frames"
    rc, so, se = cli(["render", bad, BAD / "ok_scene.toml", "-o", frames, "--engine", "numpy"], capfd)
    assert_one_line(rc, so, se, case["file"])
    assert no_files(frames) == []


def test_the_valid_container_renders_through_the_cli(tmp_path, capfd):
    rc, so, se = cli(["render", BAD / "ok_compressed.h5", BAD / "ok_scene.toml", "-o", tmp_path / "f", "--engine", "numpy"],
                     capfd)
    assert rc == 0, se
    assert (tmp_path / "f" / "frame_0000.png").exists()


@pytest.mark.parametrize("argv,name", [
    (["bake", BAD / "mesh_truncated_ply.toml", "-o", "OUT/fields.h5"], "mesh_truncated.ply"),
    (["bake", BAD / "scene_nan.toml", "-o", "OUT/fields.h5"], "scene_nan.toml"),
    (["info", BAD / "fields_truncated.h5"], "fields_truncated.h5"),
    (["render", BAD / "compressed_checksum.h5", BAD / "ok_scene.toml", "-o", "OUT/frames"], "compressed_checksum.h5"),
    *[(["render", BAD / c["file"], BAD / "ok_scene.toml", "-o", "OUT/frames"], c["file"]) for c in MANIFEST["crash"]],
])
def test_real_process_exit_2_and_one_stderr_line(argv, name, tmp_path):
    """As a user runs it: the console script, progress bars on (LFTOOLS_QUIET unset)."""
    env = {k: v for k, v in os.environ.items() if k != "LFTOOLS_QUIET"}
    argv = [str(a).replace("OUT", str(tmp_path / "out")) for a in argv]
    p = subprocess.run([str(ROOT / ".venv" / "bin" / "lftools"), *argv], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=120)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.splitlines()) == 1 and name in p.stderr, p.stderr
    assert p.stdout == ""
    assert no_files(tmp_path / "out") == []


# ---------------------------------------------------------------------------------------
# Hypothesis: random bytes and random mutations of valid files, for every reader

FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def mutate(data: bytes, ops) -> bytes:
    """Apply (kind, position, byte) edits: flip, insert, delete, truncate."""
    b = bytearray(data)
    for kind, pos, val in ops:
        if not b:
            break
        i = pos % len(b)
        if kind == "flip":
            b[i] ^= val or 1
        elif kind == "set":
            b[i] = val
        elif kind == "insert":
            b.insert(i, val)
        elif kind == "delete":
            del b[i]
        else:
            del b[i:]
    return bytes(b)


EDITS = st.lists(st.tuples(st.sampled_from(["flip", "set", "insert", "delete", "truncate"]), st.integers(0, 1 << 30),
                           st.integers(0, 255)), min_size=1, max_size=4)


def only_documented(fn, *args):
    """Call a reader; a documented user error is fine, anything else fails the test."""
    try:
        fn(*args)
    except USER_ERRORS as e:
        assert "\n" not in str(e), str(e)
        return e
    return None


def _scene_then_meshes(path):
    scene = read_scene(path)
    for m in scene.models.values():
        if m.mesh is not None:  # procedural shapes of a mutated file may ask for millions of triangles: skip
            load_mesh(m)


@FUZZ
@given(data=st.binary(max_size=600), suffix=st.sampled_from([".toml", ".json"]))
def test_read_scene_random_bytes(tmp_path, data, suffix):
    p = tmp_path / f"random{suffix}"
    p.write_bytes(data)
    only_documented(read_scene, p)


@FUZZ
@given(edits=EDITS, which=st.sampled_from(["ok_scene.toml", "scene_spot_inner_gt_outer.toml", "ok_tetra_ply.toml"]))
def test_read_scene_mutations(tmp_path, edits, which):
    p = tmp_path / which
    p.write_bytes(mutate((BAD / which).read_bytes(), edits))
    for m in ("ok_tetra.ply",):
        (tmp_path / m).write_bytes((BAD / m).read_bytes())
    only_documented(_scene_then_meshes, p)


@FUZZ
@given(data=st.binary(max_size=400), suffix=st.sampled_from([".ply", ".obj", ".off", ".stl"]))
def test_load_mesh_random_bytes_via_a_scene(tmp_path, data, suffix):
    (tmp_path / f"part{suffix}").write_bytes(data)
    (tmp_path / "s.toml").write_text((BAD / "ok_tetra_ply.toml").read_text().replace("ok_tetra.ply", f"part{suffix}"))
    only_documented(_scene_then_meshes, tmp_path / "s.toml")


@FUZZ
@given(edits=EDITS, which=st.sampled_from(["ok_tetra.ply", "ok_nonmanifold.obj", "ok_some_zero_area.obj"]))
def test_load_mesh_mutations_via_a_scene(tmp_path, edits, which):
    (tmp_path / which).write_bytes(mutate((BAD / which).read_bytes(), edits))
    (tmp_path / "s.toml").write_text((BAD / "ok_tetra_ply.toml").read_text().replace("ok_tetra.ply", which))
    only_documented(_scene_then_meshes, tmp_path / "s.toml")


@FUZZ
@given(data=st.binary(max_size=3000))
def test_container_readers_random_bytes(tmp_path, data):
    p = tmp_path / "random.h5"
    p.write_bytes(data)
    only_documented(read_fields, p)
    only_documented(decode_compressed, p)


def _h5_edits():
    # Edits anywhere in the file; HDF5 files are mostly metadata at these sizes.
    return st.lists(st.tuples(st.sampled_from(["flip", "set", "truncate"]), st.integers(0, 1 << 30),
                              st.integers(0, 255)), min_size=1, max_size=6)


# Mutations of a sealed file stop at its checksum; those of the frozen version-1 files (no
# checksum) reach the readers' checks behind it.


@FUZZ
@given(edits=_h5_edits(), which=st.sampled_from(["ok_fields.h5", "ok_fields_v1.h5"]))
def test_read_fields_mutations(tmp_path, edits, which):
    p = tmp_path / "f.h5"
    p.write_bytes(mutate((BAD / which).read_bytes(), edits))
    only_documented(read_fields, p)


@FUZZ
@given(edits=_h5_edits(), which=st.sampled_from(["ok_compressed.h5", "ok_compressed_raw.h5", "ok_compressed_v1.h5",
                                                "ok_compressed_near.h5"]))
def test_read_compressed_mutations(tmp_path, edits, which):
    p = tmp_path / "c.h5"
    p.write_bytes(mutate((BAD / which).read_bytes(), edits))
    only_documented(decode_compressed, p)


def test_the_crash_corpus_really_crashes_the_hdf5_library():
    """The crash_* files are single-byte corruptions on which h5py itself (h5py 3.16, HDF5
    2.0.0) segfaults when it walks the file, so the test below tests the checksum, not luck.
    (A future HDF5 that no longer crashes on them would fail this: regenerate the corpus.)"""
    assert len(MANIFEST["crash"]) >= 2
    for case in MANIFEST["crash"]:
        status = _in_child(_walk_with_h5py, BAD / case["file"])
        assert os.WIFSIGNALED(status), f"{case['file']}: h5py no longer crashes on it"


def _walk_with_h5py(path):
    import h5py

    def visit(name, obj):  # as make_corpus.probe does; returns None, or visititems would stop
        dict(obj.attrs)
        if isinstance(obj, h5py.Dataset):
            obj[()]

    with h5py.File(path, "r") as f:
        dict(f.attrs)
        f.visititems(visit)


def _in_child(fn, *args) -> int:
    """Run fn(*args) in a forked child; its wait status (an exception is a normal end)."""
    pid = os.fork()
    if pid == 0:  # child
        import faulthandler

        faulthandler.disable()  # a crash may be expected: no traceback dump into the test output
        try:
            fn(*args)
        except BaseException:
            pass
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    return status


@pytest.mark.parametrize("case", [pytest.param(c, id=c["file"]) for c in MANIFEST["crash"]])
def test_a_corrupt_container_never_kills_the_process(case):
    """Read in a forked child: the child must end normally, and the reader refuses the file
    by its whole-file checksum before h5py parses it (lftools.containers)."""
    from lftools.containers import container_format

    for fn in (lambda p: read(case["reader"], p), container_format):
        status = _in_child(fn, BAD / case["file"])
        assert not os.WIFSIGNALED(status), f"{case['file']}: killed by signal {os.WTERMSIG(status)}"
    with pytest.raises(ContainerError, match=rf"^{case['file']}: checksum mismatch: the file is damaged"):
        read(case["reader"], BAD / case["file"])


# ---------------------------------------------------------------------------------------
# Nothing read is ever unpickled or evaluated

FORBIDDEN = re.compile(r"\b(pickle|cPickle|dill|shelve|marshal|jsonpickle|joblib\.load|torch\.load)\b|\b(eval|exec)\s*\("
                       r"|allow_pickle\s*=\s*True|yaml\.load\s*\(|yaml\.unsafe_load|literal_eval|__reduce__")


def test_no_reader_unpickles_or_evaluates_anything():
    hits = []
    for folder in ("lftools", "pipelines"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for i, line in enumerate(path.read_text().splitlines(), 1):
                code = line.split("#", 1)[0]
                if FORBIDDEN.search(code):
                    hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert hits == [], hits


def test_object_dtype_datasets_are_refused_before_they_are_read(tmp_path):
    """h5py would hand back an object array for a vlen dataset; the fields reader must refuse
    it from its dtype alone (no element is ever decoded)."""
    import h5py

    p = tmp_path / "f.h5"
    p.write_bytes((BAD / "ok_fields.h5").read_bytes())
    with h5py.File(p, "r+") as f:
        ds = "models/ball/slabs/+z/ambient"
        shape = f[ds].shape
        del f[ds]
        f.create_dataset(ds, shape=shape, dtype=h5py.vlen_dtype(np.uint8))
    seal(p)  # a well-formed file with this dataset, not a damaged one
    with pytest.raises(ContainerError, match=r"ambient: dtype object, expected uint8"):
        read_fields(p)
