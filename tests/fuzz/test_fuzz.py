"""The structural fuzzer (tests/fuzz/strategies.py): valid scene documents, fields and
compressed containers, mutated, given to every reader.

Contract (tests/stages/test_bad_input.py's): every reader — read_scene / scene_from_dict,
read_fields, read_compressed / decode_compressed, load_light_fields — returns a valid
object or raises only lftools.errors.USER_ERRORS, with a one-line message naming the file;
never another exception, never a crash, never an output file.

Each container example's readers run in a reader process (`ReaderProcess`: one forked
child that reads one example at a time, on request, and sends back one outcome line), so
that a crash (a segfault in the HDF5 library, say) fails that example, with its input,
instead of killing the run; the next example gets a new reader process. A child forked per
example (before) cost more than the readers: on the same 80 container examples, paired, 179
ms against 24 ms through the reader process (medians, load 19-25); whole runs of 110 cases
went from 1.7-2.1 to 3.1 cases/s (ABBA, load 16-22; tests/fuzz/conftest.py prints cases/s).
Examples whose bytes fail the whole-file checksum (the "checksum" outcome) reach no HDF5
code; they take the reader process too, which costs them as little as reading in process.
The readers are warmed up in the parent first (imports, the scene schema) and the reader
process is forked from it. Scene
documents are read in process: their readers are Python (tomllib, json, jsonschema, numpy)
and raise rather than crash; a crash there still fails the run. Example files live in
/dev/shm where there is one (a tmpfs: the writers' fsync costs nothing there).

Examples: LFTOOLS_FUZZ_EXAMPLES in all (default 300, what `make test` runs; `make fuzz`
sets 20,000), shared out by SHARE; seeded by hypothesis' derandomisation, so a run is the
same every time. The counts by input kind and mutation are printed at the end of the run
and, with LFTOOLS_FUZZ_RESULTS set, written there as JSON (tests/fuzz/conftest.py).
"""
from __future__ import annotations

import atexit
import contextlib
import json
import math
import os
import shutil
import tempfile
import traceback
from collections import Counter
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

import strategies as S  # tests/fuzz/strategies.py (this folder is on sys.path: pytest inserts it)

TOTAL = int(os.environ.get("LFTOOLS_FUZZ_EXAMPLES", "300"))
SHARE = {"scene_valid": 0.03, "scene": 0.45, "fields_valid": 0.02, "fields": 0.22, "compressed": 0.28}
COUNTS: Counter = Counter()
"""(input kind, mutation, outcome) → examples run; read by tests/fuzz/conftest.py."""


def fuzz(share: str):
    return settings(max_examples=max(5, round(TOTAL * SHARE[share])), deadline=None, derandomize=True,
                    database=None, suppress_health_check=list(HealthCheck))


# ---------------------------------------------------------------------------------------
# One example: the readers in a forked child


class ReaderProcess:
    """A forked child that runs container readers on request, one example at a time.

    `run(reader, path)` sends one request line (a name in READERS and a file) and returns
    the child's outcome, {"ok": summary} | {"user": message, "type": ...} | {"error":
    traceback}, or {"signal": n} when the child died of signal n while reading that file
    (then the next request forks a new child)."""

    def __init__(self):
        self.pid = None

    def _start(self) -> None:
        req_r, req_w = os.pipe()
        rep_r, rep_w = os.pipe()
        pid = os.fork()
        if pid == 0:  # child
            try:
                os.close(req_w)
                os.close(rep_r)
                with os.fdopen(req_r, "rb") as requests, os.fdopen(rep_w, "wb") as replies:
                    for line in requests:
                        reader, path = json.loads(line)
                        replies.write(json.dumps(in_process(lambda: READERS[reader](Path(path))), default=str).encode() + b"\n")
                        replies.flush()
            finally:
                os._exit(0)
        os.close(req_r)
        os.close(rep_w)
        self.pid, self.requests, self.replies = pid, os.fdopen(req_w, "wb"), os.fdopen(rep_r, "rb")

    def run(self, reader: str, path: Path) -> dict:
        if self.pid is None:
            self._start()
        try:
            self.requests.write(json.dumps([reader, str(path)]).encode() + b"\n")
            self.requests.flush()
            line = self.replies.readline()
        except BrokenPipeError:
            line = b""
        if line:
            return json.loads(line)
        self.close()
        status = self.status
        if os.WIFSIGNALED(status):
            return {"signal": os.WTERMSIG(status)}
        return {"error": f"the reader process ended with status {status} and no outcome"}

    def close(self) -> None:
        """End the child (it exits at the end of its requests) and reap it."""
        if self.pid is None:
            return
        for f in (self.requests, self.replies):
            with contextlib.suppress(OSError):
                f.close()
        _, self.status = os.waitpid(self.pid, 0)
        self.pid = None


def in_process(fn) -> dict:
    from lftools.errors import USER_ERRORS

    try:
        return {"ok": fn()}
    except USER_ERRORS as e:
        return {"user": str(e), "type": type(e).__name__}
    except BaseException:
        return {"error": traceback.format_exc()}


def warm_up():
    """Import and run every reader once on a valid file, in the parent."""
    from lftools.codec.container import decode_compressed
    from lftools.fields.load import load_light_fields
    from lftools.scene.model import read_scene

    read_scene(S.BAD / "ok_scene.toml")
    load_light_fields(S.BAD / "ok_fields.h5")
    decode_compressed(S.BAD / "ok_compressed.h5")


warm_up()
READER = ReaderProcess()
atexit.register(READER.close)
SHM = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
"""Where example files are written (None: the system's temporary folder)."""


def check(kind: str, mutation: str, outcome, name: str, folder: Path) -> dict:
    """The contract for one example, whose readers `outcome()` runs; counts it."""
    before = sorted(p.name for p in folder.iterdir())
    out = outcome()
    outcome = next(iter(out))
    if outcome == "user" and "checksum" in out["user"]:
        outcome = "checksum"  # refused by the whole-file checksum: HDF5 parsed nothing
    COUNTS[(kind, mutation, outcome)] += 1
    assert "signal" not in out, f"{kind}/{mutation}: the reader crashed (signal {out.get('signal')}) on {name}"
    assert "error" not in out, f"{kind}/{mutation}: not a user error:\n{out.get('error')}"
    if "user" in out:
        msg = out["user"]
        assert "\n" not in msg and msg.strip(), repr(msg)
        assert name in msg, f"the message does not name {name}: {msg}"
    assert sorted(p.name for p in folder.iterdir()) == before, "a reader wrote a file"
    return out


# ---------------------------------------------------------------------------------------
# What a valid object is (checked in the child)


def finite(*xs) -> bool:
    return all(np.isfinite(np.asarray(x, np.float64)).all() for x in xs)


def valid_scene(scene) -> str:
    from lftools.scene.model import Scene

    assert isinstance(scene, Scene)
    assert scene.frames and scene.models and finite(scene.ambient)
    for fr in scene.frames:
        assert fr.objects
        for o in fr.objects:
            assert o.model in scene.models and finite(o.pose.rotation, o.pose.translation)
        for light in fr.lights:
            assert finite(light.position, light.color, light.direction)
        assert finite(fr.camera.position, fr.camera.target)
    return f"{len(scene.models)} models, {len(scene.frames)} frames"


def valid_fields(fields) -> str:
    from lftools.fields.container import DIFFUSE_KINDS, Fields, slab_arrays_spec

    assert isinstance(fields, Fields) and fields.models
    for mf in fields.models.values():
        assert mf.diffuse_kind in DIFFUSE_KINDS and mf.slabs
        assert finite(mf.bounds_min, mf.bounds_max, mf.center, mf.half)
        for sf in mf.slabs.values():
            assert finite(sf.depth_offset, sf.depth_scale) and 1 <= sf.depth_bits <= 16
            for k, (dtype, shape) in slab_arrays_spec(sf.slab, mf.diffuse_kind, sf.depth_bits).items():
                a = getattr(sf, k)
                assert a.dtype == dtype and a.shape == shape, (k, a.dtype, a.shape, shape)
            assert int(sf.depth.max(initial=0)) <= sf.depth_miss, "a depth code beyond the miss code"
    return f"{len(fields.models)} models"


# ---------------------------------------------------------------------------------------
# Scene documents


@fuzz("scene_valid")
@given(doc=S.scene_docs())
def test_valid_scene_documents_read(doc):
    from lftools.scene.model import scene_from_dict

    with tempfile.TemporaryDirectory(dir=SHM) as d:
        out = check("scene", "none", lambda: in_process(lambda: valid_scene(scene_from_dict(doc, name="fuzz.toml"))),
                    "fuzz.toml", Path(d))
    assert "ok" in out, out


@fuzz("scene")
@given(mdoc=S.mutated_scene_docs(), via=st.sampled_from(["dict", "json", "toml"]))
def test_mutated_scene_documents(mdoc, via):
    from lftools.scene.model import read_scene, scene_from_dict

    mutation, doc = mdoc
    with tempfile.TemporaryDirectory(dir=SHM) as d:
        folder = Path(d)
        if via == "dict":
            fn, name = (lambda: valid_scene(scene_from_dict(doc, name="fuzz.toml", base=folder))), "fuzz.toml"
        else:
            p = folder / f"fuzz.{via}"
            try:
                p.write_text(json.dumps(doc) if via == "json" else toml_dumps(doc))
            except (TypeError, ValueError):  # not representable in that syntax
                return
            fn, name = (lambda: valid_scene(read_scene(p))), p.name
        check("scene", mutation, lambda: in_process(fn), name, folder)


def toml_dumps(doc) -> str:
    """A TOML text of a document (tomllib reads, it does not write); nested tables inline."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            if isinstance(v, float) and not math.isfinite(v):
                return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + "}"
        raise TypeError(type(v))  # None has no TOML form

    if not isinstance(doc, dict):
        raise TypeError(type(doc))
    return "".join(f"{json.dumps(k)} = {value(v)}\n" for k, v in doc.items())


# ---------------------------------------------------------------------------------------
# Containers


def read_fields_twice(p: Path) -> str:
    from lftools.fields.container import read_fields
    from lftools.fields.load import load_light_fields

    s = valid_fields(read_fields(p))
    valid_fields(load_light_fields(p))
    return s


def read_compressed_all(p: Path) -> str:
    from lftools.codec.container import decode_compressed, read_compressed
    from lftools.fields.load import load_light_fields

    read_compressed(p)
    s = valid_fields(decode_compressed(p))
    valid_fields(load_light_fields(p))
    return s


READERS = {"fields": read_fields_twice, "compressed": read_compressed_all}
"""What the reader process runs on an example of each kind."""


@fuzz("fields_valid")
@given(fields=S.synthetic_fields())
def test_valid_fields_containers_read_back(fields):
    with tempfile.TemporaryDirectory(dir=SHM) as d:
        p = S.fields_file(fields, Path(d) / "fuzz.h5")
        out = check("fields", "none", lambda: READER.run("fields", p), p.name, Path(d))
    assert "ok" in out, out


@fuzz("fields")
@given(fields=S.synthetic_fields(), data=st.data())
def test_mutated_fields_containers(fields, data):
    with tempfile.TemporaryDirectory(dir=SHM) as d:
        p = S.fields_file(fields, Path(d) / "fuzz.h5")
        mutation = data.draw(S.container_mutation(p))
        check("fields", mutation, lambda: READER.run("fields", p), p.name, Path(d))


_BASES = tempfile.mkdtemp(prefix="lftools-fuzz-", dir=SHM)
atexit.register(shutil.rmtree, _BASES, ignore_errors=True)


@fuzz("compressed")
@given(which=st.integers(0, 100), data=st.data())
def test_mutated_compressed_containers(which, data):
    bases = S.compressed_bases(_BASES)
    with tempfile.TemporaryDirectory(dir=SHM) as d:
        p = Path(d) / "fuzz.h5"
        base = bases[which % len(bases)]
        shutil.copyfile(base, p)
        mutation = data.draw(S.container_mutation(p))
        check("compressed", mutation, lambda: READER.run("compressed", p), p.name, Path(d))


def test_the_compressed_bases_are_valid():
    for base in S.compressed_bases(_BASES):
        with tempfile.TemporaryDirectory(dir=SHM) as d:
            p = Path(d) / "fuzz.h5"
            shutil.copyfile(base, p)
            out = check("compressed", "none", lambda: READER.run("compressed", p), p.name, Path(d))
            assert "ok" in out, (base.name, out)


def test_the_reader_process_reports_a_crash_and_goes_on(monkeypatch, tmp_path):
    """A reader that dies of a signal fails its own example, as {"signal": n}; the next
    request gets a new reader process."""
    import signal

    monkeypatch.setitem(READERS, "crash", lambda p: os.kill(os.getpid(), signal.SIGKILL))
    monkeypatch.setitem(READERS, "name", lambda p: p.name)
    reader = ReaderProcess()  # forked after the patch: it has both
    try:
        first = reader.run("name", tmp_path / "a.h5")
        pid = reader.pid
        assert first == {"ok": "a.h5"} and reader.run("name", tmp_path / "b.h5") == {"ok": "b.h5"} and reader.pid == pid
        assert reader.run("crash", tmp_path / "c.h5") == {"signal": signal.SIGKILL} and reader.pid is None
        assert reader.run("name", tmp_path / "d.h5") == {"ok": "d.h5"} and reader.pid not in (None, pid)
    finally:
        reader.close()
