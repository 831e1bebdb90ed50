"""Loading either container as Fields (lftools.fields.load), and the description `lftools
info` prints. The golden files are tests/data/fields_v1.h5 and compressed_v1.h5."""
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from lftools.errors import ContainerError
from lftools.fields.container import read_fields
from lftools.fields.load import describe_fields, load_light_fields

DATA = Path(__file__).resolve().parents[1] / "data"
ROOT = DATA.parents[1]


def test_fields_container_loads_as_read():
    a, b = load_light_fields(DATA / "fields_v1.h5"), read_fields(DATA / "fields_v1.h5")
    assert list(a.models) == list(b.models)
    for n, m in a.models.items():
        for s, sf in m.slabs.items():
            for k in ("ambient", "diffuse", "depth"):
                np.testing.assert_array_equal(getattr(sf, k), getattr(b.models[n].slabs[s], k))


def test_compressed_container_loads_decoded():
    from lftools.codec.container import decode_compressed

    a, b = load_light_fields(DATA / "compressed_v1.h5"), decode_compressed(DATA / "compressed_v1.h5")
    assert list(a.models) == list(b.models) and a.attrs["format"] == "lftools-compressed"
    for n, m in a.models.items():
        for s, sf in m.slabs.items():
            np.testing.assert_array_equal(sf.depth, b.models[n].slabs[s].depth)


def test_other_files_are_one_line_container_errors(tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(ContainerError, match=r"other.h5: neither a fields nor a compressed container"):
        load_light_fields(other)
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(ContainerError, match="text.h5"):
        load_light_fields(tmp_path / "text.h5")
    with pytest.raises(ContainerError, match="missing.h5: no such file"):
        load_light_fields(tmp_path / "missing.h5")


def test_a_fields_container_loads_without_the_codec():
    code = ("import sys; from lftools.fields.load import load_light_fields; "
            f"load_light_fields({str(DATA / 'fields_v1.h5')!r}); print(sorted(m for m in sys.modules if m.startswith('lftools.codec')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": ""}).stdout
    assert out.strip() == "[]"


def test_describe_counts_rays_and_raw_megabytes():
    """Against the datasets' shapes as h5py reads them: rays = every (s, t, u, v) sample of
    every slab, raw MB = 5 bytes a ray (the paper's accounting), MB = 1e6 B."""
    path = DATA / "fields_v1.h5"
    with h5py.File(path, "r") as f:
        want = {n: sum(int(np.prod(h["depth"].shape)) for h in g["slabs"].values()) for n, g in f["models"].items()}
        slabs = {n: sorted(g["slabs"]) for n, g in f["models"].items()}
    d = describe_fields(read_fields(path))
    assert {m["name"]: m["rays"] for m in d["models"]} == want
    assert {m["name"]: sorted(m["slab_names"]) for m in d["models"]} == slabs
    assert {m["name"]: m["raw_mb"] for m in d["models"]} == {n: r * 5 / 1e6 for n, r in want.items()}
    assert d["total_raw_mb"] == pytest.approx(sum(want.values()) * 5 / 1e6)
    assert (d["format"], d["version"]) == ("lftools-fields", 1)
