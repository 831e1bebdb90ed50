"""Scene numbers the float32 renderers cannot carry are refused with the field's name.

Finite as float64 is not enough: 1e39 overflows float32 outright, 1e20 overflows as soon as
the renderer squares it, and 1e-30 squares to 0. The expected limits come from float32
itself (numpy.finfo), not from the reader's constants.
"""
import copy

import numpy as np
import pytest

from lftools.errors import SceneError
from lftools.scene.model import scene_from_dict

F32 = np.finfo(np.float32)

DOC = {
    "format": "lftools-scene", "version": 1, "name": "f32", "ambient": [0.2, 0.2, 0.2],
    "models": {"ball": {"procedural": {"kind": "sphere", "radius": 0.5, "resolution": 8},
                        "bake": {"uv": [8, 8], "st": [2, 2]}}},
    "objects": {"ball": {"model": "ball"}},
    "lights": {"lamp": {"type": "point", "position": [0.0, 3.0, 0.0], "color": [1.0, 1.0, 1.0]}},
    "camera": {"resolution": [32, 24], "fov_deg": 50.0, "position": [0.0, 0.0, 4.0], "target": [0.0, 0.0, 0.0],
               "up": [0.0, 1.0, 0.0]},
    "frames": [{}],
}


def with_value(path, value):
    doc = copy.deepcopy(DOC)
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return doc


def test_the_base_document_is_valid():
    scene_from_dict(copy.deepcopy(DOC), name="f32.toml")


@pytest.mark.parametrize("path", [("objects", "ball", "translation"), ("lights", "lamp", "position")])
@pytest.mark.parametrize("value", [1e39, -1e39, 1e20, 1e-30])
def test_numbers_float32_cannot_carry_are_refused_by_name(path, value):
    # the value or its square is not a finite, normal float32
    with np.errstate(over="ignore", under="ignore"):
        v32 = np.float32(value)
        sq = v32 * v32
    assert not (np.isfinite(sq) and abs(sq) >= F32.tiny)
    doc = with_value(path, [value, 0.0, 0.0])
    with pytest.raises(SceneError) as e:
        scene_from_dict(doc, name="f32.toml")
    msg = str(e.value)
    assert msg.startswith("f32.toml: " + ".".join(path) + "[0]: ") and "float32" in msg and "\n" not in msg


@pytest.mark.parametrize("value", [1e6, -250.0, 1e-6, 0.0])
def test_ordinary_magnitudes_pass(value):
    with np.errstate(over="raise", under="raise"):
        assert np.isfinite(np.float32(value) ** 2)
    scene_from_dict(with_value(("objects", "ball", "translation"), [value, 0.0, 0.0]), name="f32.toml")
