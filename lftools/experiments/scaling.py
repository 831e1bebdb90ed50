"""The bench's scaling section (`lftools bench --sections scaling`): bake and compress
throughput in process and on Dask LocalClusters of 1 and 2 workers, paired in one run (the
Dask overhead on one machine), the bytes each task moves, and what N machines would give.

Every mode bakes (compresses) the same models into its own file, interleaved round by
round with the order rotating, so that a change of the machine's load hits every mode
alike; each mode's output is checked byte for byte against the in-process one.
"""
from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

import numpy as np

LINK_BYTES_PER_S = 125e6
"""The network the N-machine note assumes: 1 Gbit/s between the writer and the workers."""



def wire_bytes(obj) -> int:
    """Dask's estimate of the bytes `obj` takes in memory and on the wire (dask.sizeof): what
    a task's arguments or result cost to move between processes."""
    from dask.sizeof import sizeof

    return int(sizeof(obj))

def _rounds(modes: dict, repeat: int, warm: dict | None = None) -> dict:
    """Run every mode (name → fn() returning the output's bytes) `repeat` times, interleaved,
    the order rotating; returns {name: {"seconds": median, "all_s": [...]}} and checks
    that every run of every mode gave the first mode's bytes ("identical"). warm: name → fn()
    run once each before, untimed (a small job that loads each worker's imports and numba
    kernels, so that the rounds time the steady state)."""
    for fn in (warm or {}).values():
        fn()
    names = list(modes)
    times = {n: [] for n in names}
    ref, same = None, True
    for r in range(max(1, repeat)):
        for n in names[r % len(names):] + names[:r % len(names)]:
            t = time.perf_counter()
            got = modes[n]()
            times[n].append(time.perf_counter() - t)
            ref = got if ref is None else ref
            same &= got == ref
    return {"modes": {n: {"seconds": float(np.median(v)), "all_s": v} for n, v in times.items()}, "identical": bool(same)}


@contextlib.contextmanager
def clusters(worker_counts):
    """{n: distributed.Client of a LocalCluster of n single-threaded workers}, all open at
    once (so that modes interleave), with each one's start-up seconds."""
    from lftools.cluster import dask_client

    with contextlib.ExitStack() as stack:
        out, start = {}, {}
        for n in worker_counts:
            t = time.perf_counter()
            out[n] = stack.enter_context(dask_client(None, n))
            start[n] = time.perf_counter() - t
        yield out, start


def bake_scaling(scene, models, meshes, work: Path, clients: dict, *, repeat: int = 2) -> dict:
    """Bake `models` in process and on each client (workers → Client); rays/s per mode,
    ratios to in process, and per chunk the task's bytes in (model and mesh, pickled) and
    out (its arrays)."""
    from lftools.cluster import DaskRunner
    from lftools.fields.bake import model_layout, st_chunks
    from lftools.fields.stream import SerialRunner, bake_to_file

    def mode(name, runner_fn, which=models):
        def run():
            path = work / f"scaling_bake_{name}.h5"
            bake_to_file(path, scene.name, {"ambient": scene.ambient}, which, meshes, runner=runner_fn())
            return path.read_bytes()
        return run

    runners = {"in_process": SerialRunner, **{f"dask_{n}": (lambda c=c: DaskRunner(c)) for n, c in clients.items()}}
    smallest = [min(models, key=lambda m: sum(s.rays for s in model_layout(m, meshes[m.name])[1].values()))]
    res = _rounds({n: mode(n, r) for n, r in runners.items()}, repeat,
                  warm={n: mode(n, r, smallest) for n, r in runners.items()})
    rays = chunks = out_bytes = in_bytes = 0
    for m in models:
        _, slabs = model_layout(m, meshes[m.name])
        per_ray = 3 + (1 if m.bake.diffuse == "ratio" else 2) + 4  # ambient, diffuse, float32 depth
        task_in = wire_bytes((m, meshes[m.name]))
        for slab in slabs.values():
            rays += slab.rays
            out_bytes += slab.rays * per_ray
            n = len(st_chunks(slab))
            chunks += n
            in_bytes += n * task_in
    _rates(res, rays, "rays")
    res.update(rays=rays, tasks=chunks, task_in_bytes=in_bytes / chunks, task_out_bytes=out_bytes / chunks,
               bytes_per_ray_moved=(in_bytes + out_bytes) / rays)
    return res


def compress_scaling(fields_path: Path, fields, codecs: dict, work: Path, clients: dict, *, repeat: int = 2) -> dict:
    """Compress the models of `fields` (read without arrays; codecs: name → Codec) in process
    (1 and 2 forked workers) and on each client; rays/s per mode, ratios, and per task
    (one model) the bytes it reads from the fields file and sends back (pickled)."""
    from lftools.cluster import compress_on_cluster
    from lftools.codec.compress import compress_models, compressed_fields, largest_first, only_models
    from lftools.codec.container import write_compressed

    sizes = {}

    def in_process(workers, which=fields):
        def run():
            path = work / f"scaling_compress_w{workers}.h5"
            write_compressed(path, compress_models(which, codecs, workers=workers, source=fields_path))
            return path.read_bytes()
        return run

    def on(n, client, which=fields):
        def run():
            path = work / f"scaling_compress_dask_{n}.h5"
            done = compress_on_cluster(client, fields_path, largest_first(which), codecs)
            if which is fields:
                sizes.update({k: wire_bytes(v) for k, v in done.items()})
            write_compressed(path, compressed_fields(which, done))
            return path.read_bytes()
        return run

    smallest = only_models(fields, largest_first(fields)[-max(clients, default=1):])  # a model per worker
    modes = {"in_process": in_process(1), "in_process_forked_2": in_process(2)}
    modes.update({f"dask_{n}": on(n, c) for n, c in clients.items()})
    warm = {f"dask_{n}": on(n, c, smallest) for n, c in clients.items()}
    res = _rounds(modes, repeat, warm={"in_process": in_process(1, smallest), **warm})
    rays = sum(mf.rays for mf in fields.models.values())
    _rates(res, rays, "rays")
    res.update(rays=rays, tasks=len(fields.models),
               task_in_bytes=float(np.mean([mf.rays * (3 + (1 if mf.diffuse_kind == "ratio" else 2) + 1)
                                            for mf in fields.models.values()])),
               task_out_bytes=float(np.mean(list(sizes.values()))) if sizes else None)
    return res


def _rates(res: dict, count: int, unit: str) -> None:
    base = res["modes"]["in_process"]["seconds"]
    for m in res["modes"].values():
        m[f"{unit}_per_s"] = count / m["seconds"]
        m["throughput_vs_in_process"] = base / m["seconds"]


def n_machines_note(bake: dict, compress: dict, cores_per_machine: int | None = None) -> dict:
    """What N machines would give, from the measured one-worker rates and the bytes per task
    (a model, not a measurement): N workers reach N × the one-worker rate until the single
    writer's link (LINK_BYTES_PER_S) carries all the results; compress cannot use more
    workers than it has models."""
    cores = cores_per_machine or os.cpu_count() or 1
    out = {"link_bytes_per_s": LINK_BYTES_PER_S, "cores_per_machine": cores}
    b1 = bake["modes"].get("dask_1")
    if b1:
        cap = LINK_BYTES_PER_S / bake["bytes_per_ray_moved"]
        out["bake"] = {"one_worker_rays_per_s": b1["rays_per_s"], "link_cap_rays_per_s": cap,
                       "machines_to_saturate_link": cap / (b1["rays_per_s"] * cores),
                       "note": (f"each chunk moves {bake['task_out_bytes'] / 1e6:.1f} MB back for "
                                f"{bake['rays'] / bake['tasks'] / 1e6:.2f} M rays; N machines of {cores} workers: about "
                                f"min(N x {cores} x {b1['rays_per_s'] / 1e6:.2f}, {cap / 1e6:.1f}) M rays/s, the second "
                                f"term the writer's 1 Gbit/s link")}
    c1 = compress["modes"].get("dask_1")
    if c1:
        out["compress"] = {"one_worker_rays_per_s": c1["rays_per_s"], "max_useful_workers": compress["tasks"],
                           "note": (f"one task per model ({compress['tasks']} here), each reading "
                                    f"{compress['task_in_bytes'] / 1e6:.1f} MB of fields and sending back "
                                    f"{(compress['task_out_bytes'] or 0) / 1e6:.2f} MB; throughput grows with workers "
                                    f"only up to the number of models, and the largest model bounds the time")}
    return out
