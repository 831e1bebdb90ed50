"""Dask for what outgrows one machine: the bake's slab chunks and the compress stage's models
as tasks on a Dask cluster (`lftools bake|compress --scheduler ADDRESS`, or `--workers N`
for a LocalCluster here). Workers compute and return arrays; this process writes the
container, taking results in submission order, so the output's bytes are those of the
in-process path. A worker that dies takes its running tasks with it and the scheduler runs
them again elsewhere (distributed's `allowed_failures`); tasks carry their inputs (a chunk:
the model and its mesh; a compressed model: the fields file's path and the model's name),
so no lost worker holds data that cannot be recomputed. Compress tasks read the fields file
themselves: on several machines it must be on a shared file system.

Only this module imports dask (and only when a cluster is asked for).
"""
from __future__ import annotations

import contextlib
import hashlib
from collections import deque

from lftools.errors import ConfigError

IN_FLIGHT_PER_WORKER = 4
"""Bake chunks submitted ahead per worker: enough to hide a task's round trip (about 0.1 s
on the loaded 2-core machine, against 10-30 ms of work for a 9,216-ray chunk), few enough
to bound the results waiting here (a chunk is at most ~BATCH_RAYS × 9 bytes, ~19 MB)."""
CONNECT_TIMEOUT_S = 20
"""Seconds to wait for a scheduler before giving up with a one-line error."""
WORKER_ENV_UNSET = ("MALLOC_TRIM_THRESHOLD_",)
"""Variables of distributed's `distributed.nanny.pre-spawn-environ` that the LocalCluster's
workers go without. MALLOC_TRIM_THRESHOLD_=65536 (distributed's default) turns off glibc's
dynamic mmap threshold: every array above 128 kB is then a fresh mmap, faulted in page by
page on each use. Measured on a bake of 13.1 M rays on one worker: 5x the page faults and
5.3 s of worker CPU against 3.6 s without it (3.6 s in process too)."""


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 0):
    """A distributed.Client of the scheduler at `scheduler`, or (scheduler None or 'local')
    of a LocalCluster of `workers` (at least 1) single-threaded worker processes started
    here, without WORKER_ENV_UNSET, and closed afterwards."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler and scheduler != "local":
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as e:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
        with client:
            yield client
        return
    unset = {f"distributed.nanny.pre-spawn-environ.{k}": None for k in WORKER_ENV_UNSET}
    with dask.config.set(unset), \
            LocalCluster(n_workers=max(1, int(workers)), threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        yield client


def mesh_token(model, mesh) -> str:
    """A short key for (model, mesh): what a worker's cached raycasting scene is for."""
    h = hashlib.sha1(model.name.encode())
    for a in (mesh.vertices, mesh.triangles):
        h.update(a.tobytes())
    return h.hexdigest()[:16]


_SCENE: dict = {}


def bake_chunk_task(token: str, model, mesh, slab, s_index, t_index):
    """On a worker: lftools.fields.bake.bake_chunk with the worker's cached raycasting scene."""
    from lftools.fields.bake import bake_chunk, raycasting_scene

    if token not in _SCENE:
        _SCENE.clear()  # one model's scene at a time
        _SCENE[token] = raycasting_scene(mesh)
    return bake_chunk(_SCENE[token], mesh, model, slab, s_index, t_index, diffuse=model.bake.diffuse,
                      boundary_bits=model.bake.boundary_bits)


class DaskRunner:
    """lftools.fields.stream's chunk runner on a Dask client."""

    def __init__(self, client):
        self.client = client
        self.window = IN_FLIGHT_PER_WORKER * max(1, len(client.scheduler_info().get("workers", {})))

    def chunks(self, model, mesh, slab, chunks):
        """Yield ((s slice, t slice), (ambient, diffuse, depth_f)) for each chunk, in order,
        at most `window` chunks in flight."""
        token = mesh_token(model, mesh)
        todo, pending = iter(chunks), deque()
        while True:
            while len(pending) < self.window:
                c = next(todo, None)
                if c is None:
                    break
                key = f"bake-{token}-{slab.name}-{'x'.join(map(str, slab.shape))}-{c[0].start}-{c[1].start}"
                pending.append((c, self.client.submit(bake_chunk_task, token, model, mesh, slab, *c, key=key)))
            if not pending:
                return
            c, fut = pending.popleft()
            yield c, fut.result()
            fut.release()


def compress_model_task(fields_path: str, name: str, codec):
    """On a worker: compress model `name` of the fields container, read chunk by chunk
    (lftools.codec.compress.compress_from_file), with one BLAS/OpenMP thread, as the
    in-process path's forked workers do (the same bytes)."""
    from lftools.codec.compress import compress_single_threaded, model_compressor

    return compress_single_threaded(model_compressor(None, fields_path), name, codec)


def worker_slots(client) -> int:
    """The threads of the client's workers now (at least 1): how many tasks can run at once."""
    return max(1, sum(int(w.get("nthreads", 1)) for w in client.scheduler_info().get("workers", {}).values()))


def compress_on_cluster(client, fields_path, names, codecs: dict, progress=None) -> dict:
    """Model name → CompressedModel, one task per model, handed out in the caller's order
    (`names`, largest first) as worker threads come free: at most `worker_slots` tasks are
    on the cluster at once, as in the in-process pool. (Submitted all at once, four tasks
    of 1.6, 1.2, 0.8 and 0.4 s on two single-threaded workers were all assigned up front, two
    a worker, and one worker ran 1.6 + 0.8 s while the other idled after 1.6: 2.1-2.5 s against
    2.2 handed out this way.) progress(name, None) as each arrives."""
    from distributed import as_completed

    todo, names_of, done = iter(names), {}, as_completed()

    def submit(n):
        fut = client.submit(compress_model_task, str(fields_path), n, codecs[n], key=f"compress-{n}-{codecs[n].seed}")
        names_of[fut] = n
        done.add(fut)

    for _ in range(worker_slots(client)):
        n = next(todo, None)
        if n is not None:
            submit(n)
    out = {}
    for fut in done:
        out[names_of[fut]] = fut.result()
        fut.release()
        n = next(todo, None)
        if n is not None:
            submit(n)
        if progress:
            progress(names_of[fut], None)
    return out
