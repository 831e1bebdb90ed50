"""Table 1: the paper's consistent rows to the printed digit (golden numbers from the paper's
Table 1 in the seed text), the inconsistent rows flagged, the scene total, and the tables
the `compress` and `table` stages write. Tiny fields are baked here (a sphere, 8×8 uv, 4×4
st); k-means results depend on the codec seed only."""
import json

import numpy as np
import pytest

from lftools.codec.table import (COLUMNS, PAPER_COLUMNS, PAPER_SCENE_TOTAL_MB, PAPER_TABLE1, format_csv, format_markdown,
                           index_bits, paper_accounting, paper_table, read_table_csv)


def _paper(name):
    return paper_accounting(next(r for r in PAPER_TABLE1 if r.object == name))


@pytest.mark.parametrize("name,raw,codebook,index,total,rate", [
    ("Upper body", 104.86, 1.31, 2.29, 3.60, 29.1),
    ("Lower body", 83.89, 1.31, 1.84, 3.15, 26.6),
    ("Foot", 1.97, 0.08, 0.15, 0.23, 8.6),
])
def test_consistent_rows_match_the_printed_digits(name, raw, codebook, index, total, rate):
    r = _paper(name)
    assert (round(r["raw_mb"], 2), round(r["codebook_mb"], 2), round(r["index_mb"], 2), round(r["total_mb"], 2),
            round(r["rate"], 1)) == (raw, codebook, index, total, rate)
    assert r["consistent"] and r["note"] == ""


def test_upper_body_accounting_in_bytes():
    r = _paper("Upper body")
    assert r["raw_mb"] * 1e6 == 5 * 64 * 64 * 32 * 32 * 5
    assert r["codebook_mb"] * 1e6 == 16384 * 80
    assert r["index_mb"] * 1e6 == 1310720 * 14 / 8
    assert index_bits(16384) == 14 and index_bits(8192) == 13 and index_bits(1) == 0 and index_bits(4097) == 13


def test_inconsistent_rows_are_flagged():
    head = _paper("Head")
    assert not head["consistent"] and "raw_mb" in head["note"] and "6 plane pairs" in head["note"]
    flagged = {r["object"] for r in paper_table()[:-1] if not r["consistent"]}
    assert {"Head", "Upper arm", "Wall", "Upper column"} <= flagged
    assert not flagged & {"Upper body", "Lower body", "Foot"}


def test_scene_total_is_the_sum_of_the_printed_totals():
    total = paper_table()[-1]
    assert round(total["paper_total_mb"], 2) == PAPER_SCENE_TOTAL_MB == 17.98
    assert len(PAPER_TABLE1) == 12


def test_paper_csv_has_the_machine_columns():
    text = format_csv(paper_table(), PAPER_COLUMNS)
    rows = read_table_csv(text)
    assert list(rows[0]) == list(PAPER_COLUMNS)
    assert rows[1]["object"] == "Upper body" and rows[1]["codewords"] == 16384 and rows[-1]["object"] == "total"
    assert "| Upper body |" in format_markdown(paper_table(), PAPER_COLUMNS)


def test_cli_table_paper_csv(capsys):
    from lftools.cli import main

    assert main(["table", "--paper", "--csv"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split(",")[:11] == list(COLUMNS[:11])
    assert "Lower body,4,64x64,32x32,83.88608,80,16384" in out


@pytest.fixture(scope="module")
def tiny_fields(tmp_path_factory):
    from lftools.fields.bake import bake_model
    from lftools.fields.container import Fields, write_fields
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import BakeSettings, Model

    d = tmp_path_factory.mktemp("t")
    models = {}
    for name, slabs in (("Ball", ("+x", "-x")), ("Cube", ("+z",))):
        proc = {"kind": "sphere", "radius": 0.1} if name == "Ball" else {"kind": "box", "size": [0.1, 0.2, 0.1]}
        m = Model(name=name, procedural=proc, bake=BakeSettings(slabs=slabs, uv=(8, 8), st=(4, 4)))
        models[name] = bake_model(m, load_mesh(m))
    path = d / "fields.h5"
    write_fields(path, Fields(models=models, scene_name="tiny", attrs={"ambient": np.zeros(3), "scene_file": str(d / "none.toml")}))
    return path


def test_compress_stage_writes_container_tables_and_config(tiny_fields, capsys, monkeypatch):
    from lftools.cli import main
    from lftools.codec.container import read_compressed
    from lftools.codec.table import container_table

    monkeypatch.setenv("LFTOOLS_QUIET", "1")
    d = tiny_fields.parent
    rc = main(["compress", str(tiny_fields), "-o", str(d / "c.h5"), "--table", str(d / "table1"),
               "--codewords", "32", "Cube=0", "--block", "Ball=20"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = read_table_csv((d / "table1.csv").read_text())
    assert [r["object"] for r in rows] == ["Ball", "Cube", "total"]
    ball, cube, total = rows
    assert ball["dim"] == 20 and ball["codewords"] == 32 and cube["codewords"] == 0 and cube["rate"] == 1.0
    assert total["raw_mb"] == pytest.approx(ball["raw_mb"] + cube["raw_mb"])
    assert total["total_coded_mb"] == pytest.approx(summary["total_coded_mb"], abs=1e-3)
    # Fixed-length accounting of the Ball row, from its own counts.
    vectors = 2 * 4 * 4 * 8 * 8 // 4
    assert ball["vectors"] == vectors
    bits = (vectors - ball["empty_blocks"]) * 5 + (vectors if ball["empty_blocks"] else 0)
    assert ball["index_mb"] == pytest.approx(bits / 8 / 1e6)
    assert ball["codebook_mb"] == pytest.approx(32 * 20 / 1e6)
    cfg = json.loads((d / "c.config.json").read_text())
    assert cfg["stage"] == "compress" and cfg["codecs"]["Ball"]["codewords"] == 32
    # The run's seconds are in the sidecar and the table, never in the container.
    assert cfg["stats"]["models"]["Ball"]["train_s"] == pytest.approx(ball["train_s"], abs=1e-3)
    assert not {"train_s", "encode_s", "decode_s"} & set(read_compressed(d / "c.h5").models["Ball"].stats)
    # verify's Table 1 (from the container, with rendered PSNR) takes them from the sidecar.
    from pipelines.verify import write_rendered_table

    write_rendered_table(d / "c.h5", d / "t_verify", {"Ball": 30.0})
    vball = read_table_csv((d / "t_verify.csv").read_text())[0]
    assert vball["rendered_psnr"] == 30.0 and vball["train_s"] == ball["train_s"]
    assert "| Ball |" in (d / "table1.md").read_text()
    # `lftools table` prints the same table from the container or from the CSV.
    assert main(["table", str(d / "c.h5"), "--csv"]) == 0
    again = read_table_csv(capsys.readouterr().out)
    assert again[0]["total_coded_mb"] == ball["total_coded_mb"]
    assert container_table(read_compressed(d / "c.h5"))[0]["empty_blocks"] == ball["empty_blocks"]
    assert main(["table", str(d / "table1.csv")]) == 0
    assert "| Ball |" in capsys.readouterr().out


def test_compress_stage_rejects_unknown_models(tiny_fields, capsys):
    from lftools.cli import main

    assert main(["compress", str(tiny_fields), "-o", str(tiny_fields.parent / "x.h5"), "--codewords", "Nope=3"]) == 2
    assert "no model named 'Nope'" in capsys.readouterr().err
