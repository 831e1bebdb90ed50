"""Every defect the structural fuzzer (tests/fuzz/test_fuzz.py) found, as the input that
showed it, fixed in the reader: each must now give the documented one-line error."""
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from lftools.codec.container import decode_compressed
from lftools.containers import seal
from lftools.errors import ContainerError
from lftools.fields.container import read_fields
from lftools.fields.load import load_light_fields

BAD = Path(__file__).resolve().parents[1] / "data" / "bad"


def edited(tmp_path, base: str, edit) -> Path:
    p = tmp_path / "fuzz.h5"
    shutil.copyfile(BAD / base, p)
    with h5py.File(p, "r+") as f:
        edit(f)
    seal(p)  # well-formed, as the fuzzer's structural mutations are
    return p


def drop(path):
    def edit(f):
        del f[path]
    return edit


@pytest.mark.parametrize("base,reader", [("ok_fields.h5", read_fields), ("ok_compressed.h5", decode_compressed),
                                         ("ok_compressed_raw.h5", decode_compressed)])
@pytest.mark.parametrize("member,where", [("models/ball", "models"), ("models/ball/slabs/+z", "models/ball/slabs")])
def test_an_empty_models_or_slabs_group_is_refused(tmp_path, base, reader, member, where):
    """Found: fields/drop_member. The readers returned a container with no model, or a
    model with no slab (then ModelFields.bytes_per_ray and `lftools info` raised
    StopIteration); a scene file always has a model, and a model a slab."""
    p = edited(tmp_path, base, drop(member))
    for fn in (reader, load_light_fields):
        with pytest.raises(ContainerError, match=rf"^fuzz\.h5: {where}: empty \(at least one member expected\)$"):
            fn(p)


def depth_beyond_miss(slab_path):
    """Make the slab's depth 12-bit codes in 16-bit storage with one code above the miss
    code 4095 (a value no writer writes; the storage holds it)."""
    def edit(f):
        h = f[slab_path]
        a = h["depth"][()].astype(np.uint16)
        a[(0,) * a.ndim] = 4096 + 7
        del h["depth"]
        h["depth"] = a
        h.attrs["depth_bits"], h.attrs["depth_miss"] = 12, 4095
    return edit


@pytest.mark.parametrize("base,reader", [("ok_fields.h5", read_fields), ("ok_compressed_raw.h5", decode_compressed)])
def test_a_depth_code_beyond_the_miss_code_is_refused(tmp_path, base, reader):
    """Found: fields/flip_data. A 12-bit depth stored as uint16 with a code above 4095 was
    read as a hit at a depth beyond the slab's range; the reader now checks the codes."""
    p = edited(tmp_path, base, depth_beyond_miss("models/ball/slabs/+z"))
    for fn in (reader, load_light_fields):
        with pytest.raises(ContainerError, match=r"^fuzz\.h5: models/ball/slabs/\+z/depth: depth code 4103 beyond the "
                                                 r"miss code 4095 of 12-bit depth$"):
            fn(p)
