"""The streaming bake (lftools.fields.stream, lftools.fields.container.FieldsWriter) against the in-memory
bake, the preflight estimate against the container it predicts, and the refusals that
come before any work (lftools.fields.estimate, lftools.atomic.check_output_path)."""
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from lftools.fields import bake as B
from lftools.fields.container import Fields, read_fields, write_fields
from lftools.fields import estimate as E
from lftools.fields.estimate import bake_estimate
from lftools.fields.stream import bake_to_file
from lftools.scene import tiny
from lftools.scene.model import scene_from_dict, write_scene

ROOT = Path(__file__).resolve().parents[2]


def _doc():
    # A ball of six slabs (vertex-free: numba path) and a box with 16-bit depth, normals.
    box = tiny.box(uv=12, st=5, depth_bits=12)
    box["bake"]["diffuse"] = "normal"
    return tiny.scene_doc({"ball": tiny.ball(uv=16, st=6), "box": box},
                          {"ball": {"model": "ball"}, "box": {"model": "box", "translation": [1, 0, 0]}},
                          {"lamp": tiny.point_light((1, 2, 1))}, tiny.camera((0, 0.5, 3)))


def _contents(path) -> dict:
    """Every attribute and every dataset (dtype, chunks, bytes) of an HDF5 file."""
    out = {}
    with h5py.File(path, "r") as f:
        def take(name, obj):
            for k, v in obj.attrs.items():
                out[f"{name}@{k}"] = v.tolist() if hasattr(v, "tolist") else v
            if isinstance(obj, h5py.Dataset):
                out[name] = (str(obj.dtype), obj.chunks, obj[()].tobytes())
        take("/", f)
        f.visititems(take)
    return out


@pytest.mark.parametrize("chunk_rays", [1, 16 * 16 * 3, 10 ** 9])
def test_streamed_bake_equals_the_in_memory_bake(tmp_path, monkeypatch, chunk_rays):
    """Chunks of one view, of runs of t within a row, of whole slabs: the same arrays and
    metadata as bake_model + write_fields (the in-memory bake, quantised over whole slabs)."""
    doc = _doc()
    scene, fields, meshes = tiny.bake_doc(doc)
    attrs = {"ambient": scene.ambient, "scene_file": "x.toml"}
    write_fields(tmp_path / "mem.h5", Fields(fields.models, scene.name, attrs))
    monkeypatch.setattr(B, "BATCH_RAYS", chunk_rays)
    seen = []
    bake_to_file(tmp_path / "stream.h5", scene.name, attrs, list(scene.models.values()), meshes, progress=seen.append)
    assert sum(seen) == sum(mf.rays for mf in fields.models.values())
    assert _contents(tmp_path / "stream.h5") == _contents(tmp_path / "mem.h5")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mem.h5", "stream.h5"]  # no scratch file left


@pytest.mark.parametrize("shape", [(5, 7, 3, 2), (1, 1, 4, 4), (3, 9, 2, 2)])
@pytest.mark.parametrize("max_rays", [1, 5, 12, 50, 10 ** 6])
def test_st_chunks_cover_every_view_once(shape, max_rays):
    from lftools.fields.slabs import Slab

    slab = Slab("+z", (0, 0, 0), (1, 1, 1), 2.0, shape[2:], shape[:2])
    count = np.zeros(shape[:2], int)
    for si, ti in B.st_chunks(slab, max_rays):
        count[si, ti] += 1
        views = (si.stop - si.start) * (ti.stop - ti.start)
        assert views == 1 or views * shape[2] * shape[3] <= max_rays
    assert (count == 1).all()


def test_estimate_predicts_the_container(tmp_path):
    doc = _doc()
    scene = scene_from_dict(doc)
    models = list(scene.models.values())
    est = bake_estimate(models)
    _, fields, meshes = tiny.bake_doc(doc)
    bake_to_file(tmp_path / "f.h5", scene.name, {}, models, meshes)
    f = read_fields(tmp_path / "f.h5")
    assert est.rays == sum(mf.rays for mf in f.models.values())
    raw = sum(mf.raw_bytes for mf in f.models.values())
    assert raw < (tmp_path / "f.h5").stat().st_size <= est.output_bytes
    # the estimate's data term is every stored array's bytes (the boundary codes included:
    # a 1.97 G-ray bake estimated 9.9 GB without them wrote 11.9 GB), plus the chunk index and
    # container bounds
    slabs = [sf for mf in f.models.values() for sf in mf.slabs.values()]
    assert all(sf.boundary is not None for sf in slabs)
    arrays = [a for sf in slabs for a in (sf.ambient, sf.diffuse, sf.depth, sf.boundary)]
    chunks = sum(4 * sf.slab.shape[0] * sf.slab.shape[1] for sf in slabs)
    assert est.output_bytes == sum(a.nbytes for a in arrays) + chunks * E.CHUNK_INDEX_BYTES + E.CONTAINER_OVERHEAD_BYTES
    assert est.scratch_bytes == 4 * max(sf.slab.rays for mf in f.models.values() for sf in mf.slabs.values())


def _bake_cli(tmp_path, doc):
    write_scene(tmp_path / "s.toml", doc)
    return subprocess.run([sys.executable, "-m", "lftools.cli", "bake", str(tmp_path / "s.toml"), "-o",
                           str(tmp_path / "out" / "f.h5")], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={"PYTHONPATH": str(ROOT), "LFTOOLS_QUIET": "1", "PATH": "/usr/bin:/bin"})


def test_an_impossible_bake_is_refused_in_one_line_before_any_work(tmp_path):
    """uv 4096² and st 4096² on one model (schema-valid; 8.4 PB): one line, exit 2, nothing written."""
    doc = _doc()
    doc["models"]["ball"]["bake"].update(uv=[4096, 4096], st=[4096, 4096])
    p = _bake_cli(tmp_path, doc)
    assert p.returncode == 2, p.stderr
    err = [l for l in p.stderr.splitlines() if "error" in l]
    assert len(err) == 1 and "f.h5: output: not enough free space" in err[0], p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()


def test_check_output_path_refuses_what_cannot_fit(tmp_path, monkeypatch):
    import os

    from lftools.atomic import check_output_path
    from lftools.errors import OutputError

    check_output_path(tmp_path / "a" / "b" / "f.h5", need_bytes=1)  # missing folders are fine
    real = os.statvfs(tmp_path)

    class Full:  # 1000 bytes free for unprivileged writers
        f_bavail, f_frsize = 1000, 1
        def __getattr__(self, name):
            return getattr(real, name)

    monkeypatch.setattr(os, "statvfs", lambda p: Full())
    check_output_path(tmp_path / "f.h5", need_bytes=1000)
    with pytest.raises(OutputError, match=r"f.h5: output: not enough free space: .* has 1,000 bytes free, 1,001 needed"):
        check_output_path(tmp_path / "f.h5", need_bytes=1001)
    with pytest.raises(OutputError, match="is a directory"):
        check_output_path(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_the_in_process_path_imports_no_dask(tmp_path):
    """bake and compress without --scheduler/--workers: no dask or distributed module loaded."""
    doc = _doc()
    for m in doc["models"].values():
        m["codec"] = {"block": [2, 2, 2, 2], "codewords": 8}
    write_scene(tmp_path / "s.toml", doc)
    driver = ("import sys; from lftools.cli import main; "
              f"assert main(['bake', {str(tmp_path / 's.toml')!r}, '-o', {str(tmp_path / 'f.h5')!r}]) == 0; "
              f"assert main(['compress', {str(tmp_path / 'f.h5')!r}, '-o', {str(tmp_path / 'c.h5')!r}, '--table', '']) == 0; "
              "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    p = subprocess.run([sys.executable, "-c", driver], cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env={"PYTHONPATH": str(ROOT), "LFTOOLS_QUIET": "1", "PATH": "/usr/bin:/bin"})
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]"
