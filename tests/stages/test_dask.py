"""The Dask path (lftools.cluster) on a real cluster: a `dask scheduler` and two `dask worker`
processes on localhost. A tiny scene is baked and compressed through them, once with one
worker killed (SIGKILL to its whole process group, nanny included: a machine gone) while
it holds tasks, and every output is compared byte for byte with the in-process path."""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from lftools.scene import tiny  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DASK = str(Path(sys.executable).with_name("dask"))
START_TIMEOUT_S = 120
"""Seconds a loaded machine may take to start the scheduler and the workers."""


def _doc():
    models = {"ball": tiny.ball(uv=16, st=8), "box": tiny.box(uv=16, st=6)}
    for m in models.values():
        m["codec"] = {"block": [2, 2, 2, 2], "codewords": 16}
    return tiny.scene_doc(models, {"ball": {"model": "ball"}, "box": {"model": "box", "translation": [1, 0, 0]}},
                          {"lamp": tiny.point_light((1, 2, 1))}, tiny.camera((0, 0.5, 3)))


def _spawn(args, log):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "LFTOOLS_QUIET": "1"}
    return subprocess.Popen([DASK, *args], env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _kill(p):
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)


@pytest.fixture()
def cluster(tmp_path):
    """(client, {worker name: its `dask worker` process}, respawn(name)) of a scheduler and
    two single-threaded workers, w0 and w1."""
    from distributed import Client

    sf = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    procs = [_spawn(["scheduler", "--scheduler-file", str(sf), "--port", "0", "--no-dashboard"], log)]
    workers = {}

    def start(name):
        workers[name] = _spawn(["worker", "--scheduler-file", str(sf), "--nthreads", "1", "--name", name,
                                "--no-dashboard", "--death-timeout", "60"], log)
        procs.append(workers[name])

    def respawn(name):
        start(name)
        client.wait_for_workers(2, timeout=START_TIMEOUT_S)

    try:
        t0 = time.monotonic()
        while not sf.exists() and time.monotonic() - t0 < START_TIMEOUT_S:
            time.sleep(0.2)
        start("w0")
        client = Client(scheduler_file=str(sf), timeout=START_TIMEOUT_S)
        respawn("w1")
        yield client, workers, respawn
        client.close()
    finally:
        for p in reversed(procs):
            _kill(p)
        log.close()


def _address(client, name):
    return next(a for a, w in client.scheduler_info()["workers"].items() if w["name"] == name)


def _running_on(client, address, prefix: str) -> int:
    """Tasks whose key starts with `prefix` that the scheduler has given the worker at `address`."""
    return sum(str(k).startswith(prefix) for k in client.processing().get(address, ()))


def test_bake_and_compress_on_a_cluster_survive_a_killed_worker(cluster, tmp_path, monkeypatch):
    from lftools.cluster import DaskRunner, compress_on_cluster
    from lftools.codec.compress import compressed_fields, compress_models, largest_first, resolve_codecs
    from lftools.codec.container import write_compressed
    from lftools.fields import bake as B
    from lftools.fields.container import read_fields
    from lftools.fields.stream import SerialRunner, bake_to_file
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import scene_from_dict

    client, workers, respawn = cluster
    scene = scene_from_dict(_doc())
    models = list(scene.models.values())
    meshes = {m.name: load_mesh(m) for m in models}
    monkeypatch.setattr(B, "BATCH_RAYS", 2 * 16 * 16)  # two st views a chunk: 32 and 18 chunks a slab

    def bake(path, runner, progress=None):
        bake_to_file(path, scene.name, {"ambient": scene.ambient}, models, meshes, runner=runner, progress=progress)
        return Path(path).read_bytes()

    serial = bake(tmp_path / "serial.h5", SerialRunner())
    assert bake(tmp_path / "dask.h5", DaskRunner(client)) == serial

    # Kill w1 once the scheduler has given it chunks not yet written here: they must run
    # again on w0, and the container be the same.
    victim, held = _address(client, "w1"), []

    def progress(n):
        if not held and (k := _running_on(client, victim, "bake-")):
            held.append(k)
            _kill(workers["w1"])

    assert bake(tmp_path / "killed.h5", DaskRunner(client), progress) == serial
    assert held, "w1 was never given a chunk"

    # Compress: one task per model; a new w1 joins, and is killed while it compresses one.
    respawn("w1")
    fields = read_fields(tmp_path / "serial.h5")
    codecs = resolve_codecs(fields, {n: m.codec for n, m in scene.models.items()}, train_size=4096)
    write_compressed(tmp_path / "c_serial.h5", compress_models(fields, codecs, workers=2))
    victim, held = _address(client, "w1"), []

    def killer():
        t0 = time.monotonic()
        while time.monotonic() - t0 < START_TIMEOUT_S and not held:
            if _running_on(client, victim, "compress-"):
                held.append(1)
                _kill(workers["w1"])
            time.sleep(0.02)

    th = threading.Thread(target=killer)
    th.start()
    done = compress_on_cluster(client, tmp_path / "serial.h5", largest_first(fields), codecs)
    th.join()
    assert held, "w1 never compressed a model"
    write_compressed(tmp_path / "c_dask.h5", compressed_fields(fields, done))
    assert (tmp_path / "c_dask.h5").read_bytes() == (tmp_path / "c_serial.h5").read_bytes()


def _env(keys):
    return {k: os.environ.get(k) for k in keys}


def test_local_cluster_workers_start_without_the_malloc_trim_setting():
    """distributed sets MALLOC_TRIM_THRESHOLD_ in its workers' environment, which turns off
    glibc's dynamic mmap threshold (every large array page-faulted afresh: the bake's worker
    CPU +50%); the LocalCluster of `--workers N` starts its workers without it."""
    from lftools.cluster import WORKER_ENV_UNSET, dask_client

    assert all(os.environ.get(k) is None for k in WORKER_ENV_UNSET)  # else the workers inherit it from here
    with dask_client(None, 1) as client:
        got = client.run(_env, WORKER_ENV_UNSET)
    assert len(got) == 1 and all(v is None for v in next(iter(got.values())).values())
