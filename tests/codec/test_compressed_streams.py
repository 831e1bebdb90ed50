"""Compressed container version 4: lossless coverage streams and context-coded indices.

Against independent answers: the coverage decodes to the baked hit flags exactly (with no
coverage repair); context-coded indices decode to the very fields the static coder gives
for the same training; the file is byte-deterministic; damage is a one-line error."""
import zlib

import h5py
import numpy as np
import pytest

from lftools.codec.container import Codec, compress_fields, compress_model, decode_compressed, decode_model, write_compressed
from lftools.containers import seal
from lftools.fields.container import ContainerError, Fields

from test_compressed import baked


@pytest.fixture(scope="module")
def fields():
    models = {"Ball": baked(), "Flat": baked("Flat", kind="plane", slabs=("+z",), uv=(16, 8), st=(1, 1))}
    return Fields(models=models, scene_name="tiny", attrs={"ambient": np.array([0.1, 0.2, 0.3])})


def codecs(**kw):
    return {"Ball": Codec("80", 32, **kw), "Flat": Codec("20", 8, **kw)}


@pytest.fixture(scope="module")
def both(tmp_path_factory, fields):
    cf = compress_fields(fields, codecs(coverage="stream", indices="context"))
    path = tmp_path_factory.mktemp("v4") / "both.h5"
    write_compressed(path, cf)
    return path, cf


def test_lossless_coverage_is_the_baked_coverage_without_repair(both, fields):
    path, cf = both
    dec = decode_compressed(path)
    for n, mf in fields.models.items():
        assert cf.models[n].stats["coverage_repair"] is None
        for s, sf in mf.slabs.items():
            d = dec.models[n].slabs[s]
            np.testing.assert_array_equal(d.hit, sf.hit)
            assert (d.ambient[~d.hit] == 0).all() and (d.diffuse[~d.hit] == 0).all()
            m = decode_model(cf.models[n]).slabs[s]
            for k in ("ambient", "diffuse", "depth"):
                np.testing.assert_array_equal(getattr(d, k), getattr(m, k))
            assert sf.boundary is not None  # the bake's boundary codes, stored apart, come back exactly
            np.testing.assert_array_equal(d.boundary, sf.boundary)


@pytest.mark.parametrize("coverage", ["vq", "stream"])
def test_context_indices_decode_to_what_the_static_coder_gives(fields, coverage):
    for n, mf in fields.models.items():
        static = compress_model(mf, codecs(coverage=coverage)[n])
        ctx = compress_model(mf, codecs(coverage=coverage, indices="context")[n], fitted=static.quantizer)
        a, b = decode_model(static), decode_model(ctx)
        for s in mf.slabs:
            for k in ("ambient", "diffuse", "depth"):
                np.testing.assert_array_equal(getattr(a.slabs[s], k), getattr(b.slabs[s], k))


def test_version_4_file_is_byte_deterministic(both, fields, tmp_path):
    path, cf = both
    again = tmp_path / "again.h5"
    write_compressed(again, compress_fields(fields, codecs(coverage="stream", indices="context")))
    assert again.read_bytes() == path.read_bytes()
    with h5py.File(path, "r") as f:
        assert f.attrs["version"] == 4
        g = f["models/Ball"]
        assert "coverage_model" in g and "coverage" in g["slabs/+x"] and "skip" not in g["slabs/+x"]
        assert g["slabs/+x/index"].attrs["codec"] == "context-ans"


@pytest.mark.parametrize("stream", ["coverage", "index"])
def test_a_damaged_stream_is_a_one_line_error(both, tmp_path, stream):
    path, _ = both
    bad = tmp_path / "bad.h5"
    bad.write_bytes(path.read_bytes())
    name = f"models/Ball/slabs/+x/{stream}"
    with h5py.File(bad, "r+") as f:  # the last chunk's stream cut by one word, its chunk table row,
        # the CRC-32s and the file's checksum made to match
        table = np.frombuffer(f["models/Ball/slabs/+x/chunks"][()].tobytes(), "<u4").reshape(-1, 3).copy()
        table[-1, 1 if stream == "index" else 2] -= 4
        for key, data in ((name, f[name][()][:-4]), ("models/Ball/slabs/+x/chunks", np.frombuffer(table.tobytes(), np.uint8))):
            attrs = dict(f[key].attrs)
            del f[key]
            ds = f.create_dataset(key, data=data)
            ds.attrs.update({**attrs, "crc32": zlib.crc32(data.tobytes())})
    seal(bad)
    last = len(table) - 1
    with pytest.raises(ContainerError, match=rf"^bad.h5: models/Ball/slabs/\+x/{stream}: chunk {last}: {stream} stream: [^\n]*$"):
        decode_compressed(bad)


def test_codec_combinations_that_cannot_work_are_refused():
    with pytest.raises(ValueError, match="side depth"):
        Codec("16", 8, coverage="stream")
    with pytest.raises(ValueError, match="ANS"):
        Codec("80", 8, indices="context", coder="range")
    with pytest.raises(ValueError, match="coverage must be"):
        Codec("80", 8, coverage="lossless")


def test_table_reports_the_indices_entropy_and_the_coverage_bytes(both):
    from lftools.codec.table import container_table

    _, cf = both
    rows = {r["object"]: r for r in container_table(cf)[:-1]}
    for n, cm in cf.models.items():
        b = cm.stored_bytes()
        assert rows[n]["entropy_bits"] == cm.stats["entropy_bits"]
        assert b["skip"] == sum(len(cs.coverage) for cs in cm.slabs.values()) + len(cm.coverage_blob)
        assert rows[n]["total_coded_mb"] * 1e6 == pytest.approx(sum(v for k, v in b.items() if k != "raw"))


def test_a_stream_codec_in_an_older_version_file_is_refused(both, tmp_path):
    """Coverage and index streams exist since version 4: a version-3 file naming them is
    damaged or forged, refused with the model named (not decoded as version 3 would be)."""
    path, _ = both
    bad = tmp_path / "old.h5"
    bad.write_bytes(path.read_bytes())
    with h5py.File(bad, "r+") as f:
        f.attrs["version"] = 3
    seal(bad)
    with pytest.raises(ContainerError, match=r"old.h5: models/Ball: attribute codec: coverage 'stream', indices 'context' "
                                             r"in a version-3 file"):
        decode_compressed(bad)


def test_fewer_boundary_bits_requantize_the_distance_never_the_hit_flags(fields, both, tmp_path):
    """Codec.boundary_bits 5 on 8-bit codes: the file stores 5-bit codes (attribute bits),
    the hit flags are the baked ones exactly and every distance is the baked one to within
    half a 5-bit step; the stream is smaller than the 8-bit one."""
    from lftools.fields.boundary import dequantize_boundary

    path = tmp_path / "b5.h5"
    write_compressed(path, compress_fields(fields, codecs(coverage="stream", indices="context", boundary_bits=5)))
    dec = decode_compressed(path)
    with h5py.File(path, "r") as f, h5py.File(both[0], "r") as g:
        assert f["models/Ball/slabs/+x/boundary"].attrs["bits"] == 5
        assert f["models/Ball/slabs/+x/boundary"].size < g["models/Ball/slabs/+x/boundary"].size
    for n, mf in fields.models.items():
        for s, sf in mf.slabs.items():
            d = dec.models[n].slabs[s]
            assert d.boundary_bits == 5 and sf.boundary_bits == 8
            np.testing.assert_array_equal(d.boundary >= 16, sf.hit)
            r = sf.boundary_radius_cells
            err = np.abs(dequantize_boundary(d.boundary, bits=5, radius_cells=r) - dequantize_boundary(sf.boundary, bits=8, radius_cells=r))
            assert err.max() <= r / 31 + 1e-6

