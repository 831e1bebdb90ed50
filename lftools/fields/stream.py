"""The streaming bake: every slab's st views baked in chunks (lftools.fields.bake.st_chunks)
and written as they come (lftools.fields.container.FieldsWriter), so that resident memory is bounded by a
chunk (BATCH_RAYS rays, at least one st view), not by the output.

Where a chunk is computed is the runner's business: `SerialRunner` here, in this process;
lftools.cluster.DaskRunner on a Dask cluster. Either yields the chunks in order, and this
process writes them, so the container's bytes do not depend on the runner.
"""
from __future__ import annotations

import time
from pathlib import Path

from lftools.fields.bake import bake_chunk, model_layout, raycasting_scene, st_chunks
from lftools.fields.container import FieldsWriter


class SerialRunner:
    """Bakes chunks in this process, one raycasting scene per model."""

    def __init__(self):
        self._scene = (None, None)

    def chunks(self, model, mesh, slab, chunks):
        """Yield ((s slice, t slice), (ambient, diffuse, depth_f)) for each chunk, in order."""
        if self._scene[0] is not mesh:
            self._scene = (mesh, raycasting_scene(mesh))
        for si, ti in chunks:
            yield (si, ti), bake_chunk(self._scene[1], mesh, model, slab, si, ti, diffuse=model.bake.diffuse)


def bake_to_file(path, scene_name: str, attrs: dict, models, meshes: dict, *, runner=None, progress=None) -> dict:
    """Bake `models` (meshes: model name → MeshData) into the fields container `path`,
    written atomically and sealed; attrs: its root attributes. progress(n_rays) after each
    chunk. Returns per model {seconds, rays, triangles}."""
    runner = runner or SerialRunner()
    stats = {}
    with FieldsWriter.open(path, scene_name, attrs) as w:
        for m in models:
            t0 = time.perf_counter()
            mesh = meshes[m.name]
            mf, slabs = model_layout(m, mesh)
            group = w.model(mf)
            for sname, slab in slabs.items():
                sw = w.slab(group, sname, slab, m.bake.diffuse, m.bake.depth_bits, scratch_dir=Path(path).parent)
                for (si, ti), arrays in runner.chunks(m, mesh, slab, st_chunks(slab)):
                    sw.write(si, ti, *arrays)
                    if progress is not None:
                        progress(arrays[2].size)
                sw.finish()
            stats[m.name] = {"seconds": time.perf_counter() - t0, "rays": sum(s.rays for s in slabs.values()),
                             "triangles": len(mesh.triangles)}
    return stats
