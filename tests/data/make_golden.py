"""Write the frozen container of the current format versions, once per version:

    .venv/bin/python tests/data/make_golden.py

tests/data/fields_vN.h5 (a 1.0 × 0.5 × 0.25 m box, six slabs, 4×4 uv, 2×2 st) and
tests/data/compressed_vN.h5 (a 0.1 m sphere, slabs +x and -z at K = 8, and +y raw; 4×4 uv,
2×2 st; from version 3 the sphere with its coverage in streams and context-coded indices),
N the version this lftools writes. A file that exists is never rewritten: it is the
frozen example of its version, and the tests check that it keeps opening and decoding to
the digest recorded when it was made (printed here). Procedural meshes, seeded codecs.
"""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))


def digest(fields) -> str:
    """sha256 over every model's, slab's and array's bytes, in sorted order."""
    h = hashlib.sha256()
    for n in sorted(fields.models):
        for s in sorted(fields.models[n].slabs):
            sf = fields.models[n].slabs[s]
            for k in ("ambient", "diffuse", "depth"):
                h.update(getattr(sf, k).tobytes())
    return h.hexdigest()


def main() -> None:
    from lftools.codec.container import COMPRESSED_VERSION, Codec, compress_fields, decode_compressed, write_compressed
    from lftools.fields.bake import bake_model
    from lftools.fields.container import FIELDS_VERSION, Fields, read_fields, write_fields
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import BakeSettings, Model

    def bake(name, proc, slabs):
        m = Model(name, procedural=proc, bake=BakeSettings(slabs=slabs, uv=(4, 4), st=(2, 2)))
        return bake_model(m, load_mesh(m))

    out = HERE / f"fields_v{FIELDS_VERSION}.h5"
    if not out.exists():
        box = bake("cube", {"kind": "box", "size": [1.0, 0.5, 0.25]}, ("+x", "-x", "+y", "-y", "+z", "-z"))
        write_fields(out, Fields({"cube": box}, scene_name="tiny", attrs={"ambient": np.array([0.1, 0.2, 0.3])}))
        print(out.name, digest(read_fields(out)))
    out = HERE / f"compressed_v{COMPRESSED_VERSION}.h5"
    if not out.exists():
        ball = {"kind": "sphere", "radius": 0.1}
        fields = Fields({"Ball": bake("Ball", ball, ("+x", "-z")), "Raw": bake("Raw", ball, ("+y",))}, scene_name="golden",
                        attrs={"ambient": np.array([0.2, 0.2, 0.2]), "scene_file": "golden.toml"})
        ball_codec = Codec("80", 8, coverage="stream", indices="context") if COMPRESSED_VERSION >= 3 else Codec("80", 8)
        write_compressed(out, compress_fields(fields, {"Ball": ball_codec, "Raw": Codec("80", 0)}))
        print(out.name, digest(decode_compressed(out)))


if __name__ == "__main__":
    main()
