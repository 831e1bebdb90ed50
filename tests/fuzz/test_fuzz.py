"""The structural fuzzer (tests/fuzz/strategies.py): valid scene documents, fields and
compressed containers, mutated, given to every reader.

Contract (tests/stages/test_bad_input.py's): every reader — read_scene / scene_from_dict,
read_fields, read_compressed / decode_compressed, load_light_fields — returns a valid
object or raises only lftools.errors.USER_ERRORS, with a one-line message naming the file;
never another exception, never a crash, never an output file.

Every example is read out of process, by a pool of READER_PROCESSES reader processes
(`ReaderPool`: forked children that each read one example at a time, on request, and send
back one outcome line), so that a crash (a segfault in the HDF5 library, say) fails that
example, with its input, instead of killing the run; a reader that died is replaced for
the next example. While the readers read, the parent builds the next examples (both cores
busy): an example is judged (`judge`) when its outcome comes back, and one that breaks the
contract is kept (its folder moved to a `lftools-fuzz-failed-*` folder in the system's
temporary folder) and fails its test once the test's last example was read
(`ReaderPool.drain`), with the kept input named. Examples whose bytes fail the whole-file
checksum (the "checksum" outcome) reach no HDF5 code; they take the readers too. The
readers are warmed up in the parent first (imports, the scene schema) and the reader
processes are forked from it. A scene document given to scene_from_dict travels to its
reader as a JSON file (`read_scene_dict`). Example files live in /dev/shm where there is
one (a tmpfs: the writers' fsync costs nothing there).

Examples: LFTOOLS_FUZZ_EXAMPLES in all (default 300, what `make test` runs; `make fuzz`
sets 20,500), shared out by SHARE; seeded by hypothesis' derandomisation, so a run is the
same every time. The counts by input kind and mutation are printed at the end of the run
and, with LFTOOLS_FUZZ_RESULTS set, written there as JSON (tests/fuzz/conftest.py).
"""
from __future__ import annotations

import atexit
import collections
import contextlib
import json
import math
import os
import select
import shutil
import tempfile
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

import strategies as S  # tests/fuzz/strategies.py (this folder is on sys.path: pytest inserts it)

TOTAL = int(os.environ.get("LFTOOLS_FUZZ_EXAMPLES", "300"))
SHARE = {"scene_valid": 0.03, "scene": 0.45, "fields_valid": 0.02, "fields": 0.22, "compressed": 0.28}
COUNTS: collections.Counter = collections.Counter()
"""(input kind, mutation, outcome) → examples run; read by tests/fuzz/conftest.py."""
READER_PROCESSES = 2
"""Reader processes (this machine's two cores: the parent builds while they read)."""


def fuzz(share: str):
    return settings(max_examples=max(5, round(TOTAL * SHARE[share])), deadline=None, derandomize=True,
                    database=None, suppress_health_check=list(HealthCheck))


# ---------------------------------------------------------------------------------------
# One example: the readers in a forked child


class ReaderProcess:
    """A forked child that runs readers on request, one example at a time.

    `send(reader, path)` sends one request line (a name in READERS and a file); the child
    answers the requests in order, and `receive()` returns the outcome of the oldest one not
    yet received, {"ok": summary} | {"user": message, "type": ...} | {"error": traceback},
    or {"signal": n} when the child died of signal n while reading that file (the requests
    sent after it are then lost, and the next request forks a new child); `run` does both."""

    PARENT_ENDS: set = set()
    """The parent's ends of every live child's pipes: a child closes those it inherits, so
    that another child sees the end of its requests when the parent closes them."""

    def __init__(self):
        self.pid = None

    def _start(self) -> None:
        req_r, req_w = os.pipe()
        rep_r, rep_w = os.pipe()
        pid = os.fork()
        if pid == 0:  # child
            try:
                for fd in ReaderProcess.PARENT_ENDS | {req_w, rep_r}:
                    os.close(fd)
                with os.fdopen(req_r, "rb") as requests, os.fdopen(rep_w, "wb") as replies:
                    for line in requests:
                        reader, path = json.loads(line)
                        replies.write(json.dumps(in_process(lambda: READERS[reader](Path(path))), default=str).encode() + b"\n")
                        replies.flush()
            finally:
                os._exit(0)
        os.close(req_r)
        os.close(rep_w)
        # replies unbuffered, lines split here: a buffered reader could hold a whole reply
        # that select() on the pipe would then never report
        self.pid, self.requests, self.replies = pid, os.fdopen(req_w, "wb"), os.fdopen(rep_r, "rb", buffering=0)
        self.pending = b""
        ReaderProcess.PARENT_ENDS |= {req_w, rep_r}

    def send(self, reader: str, path: Path) -> None:
        if self.pid is None:
            self._start()
        with contextlib.suppress(BrokenPipeError):  # a child that died: receive() says how
            self.requests.write(json.dumps([reader, str(path)]).encode() + b"\n")
            self.requests.flush()

    def has_reply(self) -> bool:
        """A whole reply already read from the pipe (receive() returns it without waiting)."""
        return self.pid is not None and b"\n" in self.pending

    def receive(self) -> dict:
        while b"\n" not in self.pending:
            chunk = self.replies.read(1 << 16)
            if not chunk:
                self.close()
                status = self.status
                if os.WIFSIGNALED(status):
                    return {"signal": os.WTERMSIG(status)}
                return {"error": f"the reader process ended with status {status} and no outcome"}
            self.pending += chunk
        line, self.pending = self.pending.split(b"\n", 1)
        return json.loads(line)

    def run(self, reader: str, path: Path) -> dict:
        self.send(reader, path)
        return self.receive()

    def close(self) -> None:
        """End the child (it exits at the end of its requests) and reap it."""
        if self.pid is None:
            return
        ReaderProcess.PARENT_ENDS -= {self.requests.fileno(), self.replies.fileno()}
        for f in (self.requests, self.replies):
            with contextlib.suppress(OSError):
                f.close()
        _, self.status = os.waitpid(self.pid, 0)
        self.pid = None


@dataclass
class Example:
    """One example in its own folder: `reader` (a name in READERS) reads `path`;
    `expect_ok`: a valid input, which must read as valid."""
    kind: str
    mutation: str
    reader: str
    path: Path
    expect_ok: bool = False
    name: str = ""
    """The name a one-line error must give (default: the file's)."""
    before: list = field(default_factory=list)
    """The folder's file names when the example was handed over (nothing may be added)."""


class ReaderPool:
    """Examples read by `n` ReaderProcess children while the parent goes on.

    `submit(example)` queues the example at the reader with the fewest (at most `depth`
    each, so that a reader never waits for the parent; first waiting for one to finish when
    every queue is full); each finished example is judged (`judge`): its folder is removed,
    or, when it breaks the contract, moved to `kept` and listed in `failures`. A reader that
    died gets the rest of its queue again (a new child). `drain()` waits for every example
    handed over and returns (and clears) the failures."""

    def __init__(self, n: int, depth: int = 4):
        self.readers = [ReaderProcess() for _ in range(n)]
        self.queues: list[collections.deque] = [collections.deque() for _ in range(n)]
        self.depth = depth
        self.failures: list[str] = []
        self.kept: Path | None = None

    def submit(self, ex: Example) -> None:
        ex.before = sorted(p.name for p in ex.path.parent.iterdir())
        while min(len(q) for q in self.queues) >= self.depth:
            self._finish_one()
        i = min(range(len(self.queues)), key=lambda i: len(self.queues[i]))
        self.readers[i].send(ex.reader, ex.path)
        self.queues[i].append(ex)

    def _finish_one(self) -> None:
        waiting = [i for i, q in enumerate(self.queues) if q]
        ready = [i for i in waiting if self.readers[i].has_reply()]
        if not ready:
            fds, _, _ = select.select([self.readers[i].replies for i in waiting], [], [])
            ready = [i for i in waiting if self.readers[i].replies in fds]
        i = ready[0]
        out, ex = self.readers[i].receive(), self.queues[i].popleft()
        if self.readers[i].pid is None:  # it died reading `ex`: the rest of its queue again
            for later in self.queues[i]:
                self.readers[i].send(later.reader, later.path)
        problem = judge(ex.kind, ex.mutation, out, ex.name or ex.path.name, ex.path.parent, ex.before)
        if problem is None and ex.expect_ok and "ok" not in out:
            problem = f"{ex.kind}/{ex.mutation}: a valid file did not read as valid: {out}"
        if problem is None:
            shutil.rmtree(ex.path.parent, ignore_errors=True)
            return
        if self.kept is None:
            self.kept = Path(tempfile.mkdtemp(prefix="lftools-fuzz-failed-"))
        kept = self.kept / f"{len(self.failures):04d}"
        shutil.move(str(ex.path.parent), kept)
        self.failures.append(f"{problem}\n  (the input is kept in {kept})")

    def drain(self) -> list[str]:
        while any(self.queues):
            self._finish_one()
        failures, self.failures = self.failures, []
        return failures

    def close(self) -> None:
        for r in self.readers:
            r.close()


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
POOL = ReaderPool(READER_PROCESSES)
atexit.register(POOL.close)
SHM = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
"""Where example files are written (None: the system's temporary folder)."""


def judge(kind: str, mutation: str, out: dict, name: str, folder: Path, before: list) -> str | None:
    """Count one example's outcome `out` (its readers' in_process result) and return the
    contract it breaks, in words (None when it held). `before`: the folder's file names
    before the readers ran."""
    outcome = next(iter(out))
    if outcome == "user" and "checksum" in out["user"]:
        outcome = "checksum"  # refused by the whole-file checksum: HDF5 parsed nothing
    COUNTS[(kind, mutation, outcome)] += 1
    if "signal" in out:
        return f"{kind}/{mutation}: the reader crashed (signal {out['signal']}) on {name}"
    if "error" in out:
        return f"{kind}/{mutation}: not a user error:\n{out['error']}"
    if "user" in out:
        msg = out["user"]
        if "\n" in msg or not msg.strip():
            return f"{kind}/{mutation}: not a one-line message: {msg!r}"
        if name not in msg:
            return f"{kind}/{mutation}: the message does not name {name}: {msg}"
    if sorted(p.name for p in folder.iterdir()) != before:
        return f"{kind}/{mutation}: a reader wrote a file"
    return None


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


def read_scene_file(p: Path) -> str:
    from lftools.scene.model import read_scene

    return valid_scene(read_scene(p))


def read_scene_dict(p: Path) -> str:
    """scene_from_dict on the document that `p` holds as JSON (exactly: Python's json writes
    and reads back NaN, ±inf, -0.0 and integers of any size), named fuzz.toml."""
    from lftools.scene.model import scene_from_dict

    return valid_scene(scene_from_dict(json.loads(p.read_text()), name="fuzz.toml", base=p.parent))


def scene_example(mutation: str, doc, via: str, expect_ok: bool = False) -> Example | None:
    """The example of a document read `via` scene_from_dict ('dict') or read_scene from a
    'json' or 'toml' file; None when the document has no form in that syntax."""
    p = example_folder() / ("fuzz.doc.json" if via == "dict" else f"fuzz.{via}")
    try:
        p.write_text(json.dumps(doc) if via in ("dict", "json") else toml_dumps(doc))
    except (TypeError, ValueError):  # not representable in that syntax
        shutil.rmtree(p.parent)
        return None
    if via == "dict":
        return Example("scene", mutation, "scene_dict", p, expect_ok, name="fuzz.toml")
    return Example("scene", mutation, "scene_file", p, expect_ok)


@fuzz("scene_valid")
@given(doc=S.scene_docs())
def build_valid_scenes(doc):
    POOL.submit(scene_example("none", doc, "dict", expect_ok=True))


def test_valid_scene_documents_read():
    read_all(build_valid_scenes)


@fuzz("scene")
@given(mdoc=S.mutated_scene_docs(), via=st.sampled_from(["dict", "json", "toml"]))
def build_mutated_scenes(mdoc, via):
    ex = scene_example(*mdoc, via)
    if ex is not None:
        POOL.submit(ex)


def test_mutated_scene_documents():
    read_all(build_mutated_scenes)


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


def read_compressed_twice(p: Path) -> str:
    """decode_compressed (whose first step is read_compressed, its errors unchanged) and
    load_light_fields."""
    from lftools.codec.container import decode_compressed
    from lftools.fields.load import load_light_fields

    s = valid_fields(decode_compressed(p))
    valid_fields(load_light_fields(p))
    return s


READERS = {"fields": read_fields_twice, "compressed": read_compressed_twice, "scene_file": read_scene_file,
           "scene_dict": read_scene_dict}
"""What a reader process runs on an example of each kind."""


def read_all(build) -> None:
    """Run the hypothesis test `build`, which hands its examples to POOL, then wait for the
    last of them; fails with every example that broke the contract."""
    try:
        build()
    finally:
        failures = POOL.drain()
    assert not failures, f"{len(failures)} examples broke the contract:\n" + "\n".join(failures)


def example_folder() -> Path:
    """A new folder for one example (POOL removes it once the example was read)."""
    return Path(tempfile.mkdtemp(prefix="ex-", dir=SHM))


@fuzz("fields_valid")
@given(fields=S.synthetic_fields())
def build_valid_fields(fields):
    p = S.fields_file(fields, example_folder() / "fuzz.h5")
    POOL.submit(Example("fields", "none", "fields", p, expect_ok=True))


def test_valid_fields_containers_read_back():
    read_all(build_valid_fields)


@fuzz("fields")
@given(fields=S.synthetic_fields(), seed=S.SEEDS)
def build_mutated_fields(fields, seed):
    p = S.fields_file(fields, example_folder() / "fuzz.h5")
    POOL.submit(Example("fields", S.mutate_container(p, seed), "fields", p))


def test_mutated_fields_containers():
    read_all(build_mutated_fields)


_BASES = tempfile.mkdtemp(prefix="lftools-fuzz-", dir=SHM)
atexit.register(shutil.rmtree, _BASES, ignore_errors=True)


@fuzz("compressed")
@given(which=st.integers(0, 100), seed=S.SEEDS)
def build_mutated_compressed(which, seed):
    bases = S.compressed_bases(_BASES)
    p = example_folder() / "fuzz.h5"
    shutil.copyfile(bases[which % len(bases)], p)
    POOL.submit(Example("compressed", S.mutate_container(p, seed), "compressed", p))


def test_mutated_compressed_containers():
    read_all(build_mutated_compressed)


def test_the_compressed_bases_are_valid():
    def build():
        for base in S.compressed_bases(_BASES):
            p = example_folder() / "fuzz.h5"
            shutil.copyfile(base, p)
            POOL.submit(Example("compressed", "none", "compressed", p, expect_ok=True))
    read_all(build)


def test_fields_file_writes_what_write_fields_writes(tmp_path):
    """The fuzzer's fast writer (a file of the same layout, its arrays overwritten) gives
    write_fields' bytes, for layouts seen before and new ones."""
    from lftools.fields.container import write_fields

    for seed in (1, 2, 3, 1, 2, 3, 4):
        fields = S.fields_from_seed(seed)
        write_fields(tmp_path / "a.h5", fields)
        S.fields_file(fields, tmp_path / "b.h5")
        assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes(), seed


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


def test_the_pool_counts_and_keeps_a_crash_and_goes_on(monkeypatch):
    """Through the pool: a crash is counted, its example fails with its input kept, and the
    examples handed over after it are read by a new reader process."""
    import signal

    monkeypatch.setitem(READERS, "crash", lambda p: os.kill(os.getpid(), signal.SIGKILL))
    monkeypatch.setitem(READERS, "name", lambda p: p.name)
    monkeypatch.setitem(globals(), "COUNTS", collections.Counter())
    pool = ReaderPool(2)  # forked after the patches
    try:
        for i, reader in enumerate(["name", "crash", "name", "name"]):
            p = example_folder() / f"e{i}.h5"
            p.write_bytes(b"input %d" % i)
            pool.submit(Example("test", reader, reader, p))
        failures = pool.drain()
        assert COUNTS == collections.Counter({("test", "name", "ok"): 3, ("test", "crash", "signal"): 1})
        assert len(failures) == 1 and f"the reader crashed (signal {int(signal.SIGKILL)}) on e1.h5" in failures[0]
        kept = Path(failures[0].split("kept in ")[1].rstrip(")"))
        assert (kept / "e1.h5").read_bytes() == b"input 1"
        shutil.rmtree(pool.kept)
    finally:
        pool.close()
