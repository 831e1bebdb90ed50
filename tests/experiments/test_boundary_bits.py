"""lftools.experiments.boundary_bits on a tiny baked ball: the stored bytes at each bit depth."""
import numpy as np

from lftools.codec.entropy import zstd_compress
from lftools.experiments.boundary_bits import boundary_bytes, main
from lftools.fields.container import write_fields
from lftools.scene import tiny


def test_stored_bytes_per_bit_depth(tmp_path, capsys):
    doc = tiny.scene_doc({"ball": tiny.ball(0.4, uv=16, st=3, slabs=["+x", "-y"], resolution=16)}, {"ball": {"model": "ball"}},
                         {"key": tiny.point_light([1.0, 2.0, 1.0])}, tiny.camera([0.0, 1.0, 2.0]))
    _, fields, _ = tiny.bake_doc(doc)
    sizes = boundary_bytes(fields, (8, 4, 1))["ball"]
    slabs = fields.models["ball"].slabs.values()
    # 8 bits: the baked codes as they are; 1 bit: nothing but the hit flags (the depth's)
    assert sizes[8] == sum(len(zstd_compress(np.ascontiguousarray(sf.boundary).tobytes())) for sf in slabs)
    assert sizes[1] == sum(len(zstd_compress(sf.hit.astype(np.uint8).tobytes())) for sf in slabs)
    assert sizes[8] > sizes[4] > sizes[1]
    write_fields(tmp_path / "f.h5", fields)
    assert main([str(tmp_path / "f.h5"), "--bits", "8", "4"]) == 0
    out = capsys.readouterr().out
    assert "| ball |" in out and "| **total** |" in out
