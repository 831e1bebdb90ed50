"""`lftools info` on a compressed container, and `lftools table` on the file `make table` names.

The corpus' valid containers (tests/data/bad/ok_compressed.h5, VQ; ok_compressed_raw.h5,
raw) hold one model, ball: one slab, uv 4x4, st 2x2, ratio diffuse (tests/data/bad/ok_scene.toml):
64 rays of 5 bytes. The expected figures are computed here from that configuration and from
the HDF5 file itself (its attributes and the bytes of its datasets), with the paper's
fixed-length formula (lftools.codec.table docstring), not from the table code.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import pytest

from lftools.cli import main
from lftools.codec.container import COMPRESSED_VERSION

BAD = Path(__file__).resolve().parents[1] / "data" / "bad"
RAYS, BYTES_PER_RAY = 4 * 4 * 2 * 2, 5


def info_json(path, capsys) -> dict:
    assert main(["info", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_info_on_a_vq_container(capsys):
    path = BAD / "ok_compressed.h5"
    d = info_json(path, capsys)
    assert d["format"] == "lftools-compressed" and d["version"] == COMPRESSED_VERSION and d["scene"] == "bad-corpus"
    (m,) = d["models"]
    with h5py.File(path) as f:
        assert d["version"] == int(f.attrs["version"])
        g = f["models/ball"]
        k, dim = int(g.attrs["codewords"]), int(g.attrs["dim"])
        slab = g["slabs/+z"]
        blocks, empty = int(slab.attrs["blocks"]), int(slab.attrs["empty_blocks"])
        stored = []
        g.visititems(lambda name, o: stored.append(o.nbytes) if isinstance(o, h5py.Dataset) else None)
    assert (m["object"], m["storage"], m["slabs"], m["uv"], m["st"]) == ("ball", "vq", 1, "4x4", "2x2")
    assert (m["codewords"], m["dim"], m["vectors"], m["empty_blocks"]) == (k, dim, blocks, empty)
    assert dim == 2 * 2 * 2 * 2 * 5 and blocks == RAYS // 16
    assert m["raw_mb"] == pytest.approx(RAYS * BYTES_PER_RAY / 1e6)
    fixed = k * dim + ((blocks - empty) * math.ceil(math.log2(k)) + (blocks if empty else 0)) / 8
    assert m["total_mb"] == pytest.approx(fixed / 1e6) and m["rate"] == pytest.approx(RAYS * BYTES_PER_RAY / fixed)
    assert m["total_coded_mb"] == pytest.approx(sum(stored) / 1e6)  # every byte the model stores
    assert d["total"]["raw_mb"] == m["raw_mb"] and d["total"]["total_coded_mb"] == m["total_coded_mb"]
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"{path}: lftools-compressed v{COMPRESSED_VERSION}, scene 'bad-corpus'")
    row = next(line for line in text.splitlines() if line.startswith("ball "))
    assert row.split()[:6] == ["ball", "vq", "1", "4x4", "2x2", str(k)]


def test_info_on_a_raw_container(capsys):
    (m,) = info_json(BAD / "ok_compressed_raw.h5", capsys)["models"]
    assert m["storage"] == "raw" and m["codewords"] == 0 and m["dim"] is None
    assert m["raw_mb"] == m["total_mb"] == pytest.approx(RAYS * BYTES_PER_RAY / 1e6)
    with h5py.File(BAD / "ok_compressed_raw.h5") as f:  # the raw arrays and the boundary codes' stream, as stored
        stored = []
        f["models/ball"].visititems(lambda name, o: stored.append(o.nbytes) if isinstance(o, h5py.Dataset) else None)
    assert m["total_coded_mb"] == pytest.approx(sum(stored) / 1e6)
    assert m["rate"] == 1.0 and m["psnr_field"] == "inf"  # stored as baked: lossless


def test_info_on_a_fields_container_is_unchanged(capsys):
    d = info_json(BAD / "ok_fields.h5", capsys)
    assert d["format"] == "lftools-fields" and d["models"][0]["rays"] == RAYS


def test_table_of_a_compressed_container(capsys):
    """`make table` runs `lftools table out/compressed.h5` (tests/stages/test_cli.py checks the recipe)."""
    assert main(["table", str(BAD / "ok_compressed.h5"), "--csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("object,slabs,uv,st,raw_mb") and lines[1].startswith("ball,1,4x4,2x2,0.00032,")
    assert lines[2].startswith("total,")
