"""Write the frozen container of the current format versions, once per version:

    .venv/bin/python tests/data/make_golden.py

tests/data/fields_vN.h5 (a 1.0 × 0.5 × 0.25 m box, six slabs, 4×4 uv, 2×2 st) and
tests/data/compressed_vN.h5 (a 0.1 m sphere, slabs +x and -z at K = 8, and +y raw; 4×4 uv,
2×2 st; from version 4 the sphere with its coverage in streams and context-coded indices),
N the version this lftools writes. A file that exists is never rewritten: it is the
frozen example of its version, and the tests check that it keeps opening and decoding to
the digest recorded when it was made (printed here). Procedural meshes, seeded codecs.

tests/data/fields_v2_render.npz: the numpy reference's frame of fields_v2.h5 (`render_golden`),
recorded before version 3 (boundary data) existed: a file without boundary data must keep
rendering exactly so (the paper's classic coverage).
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
            if getattr(sf, "boundary", None) is not None:
                h.update(sf.boundary.tobytes())
    return h.hexdigest()


def render_golden(path, engine: str = "numpy"):
    """(rgb (48, 64, 3) float32, object_id (48, 64) int16) of the frozen fields file `path`
    (the cube of `main`), posed and lit by a tiny scene, rendered with default options."""
    from lftools.fields.container import read_fields
    from lftools.render.reference import make_renderer
    from lftools.scene import tiny
    from lftools.scene.model import scene_from_dict

    doc = tiny.scene_doc({"cube": tiny.box((1.0, 0.5, 0.25))}, {"cube": {"model": "cube", "rotation": [20, 30, 0]}},
                         {"key": tiny.point_light([2.0, 3.0, 2.5])}, tiny.camera([0.8, 0.6, 1.0]))
    scene = scene_from_dict(doc)
    res = make_renderer(read_fields(path), scene.object_models, scene.ambient, engine=engine).render(scene.frames[0])
    return res.rgb.astype(np.float32), res.object_id.astype(np.int16)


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
    out = HERE / "fields_v2_render.npz"
    if not out.exists() and FIELDS_VERSION == 2:
        rgb, oid = render_golden(HERE / "fields_v2.h5")
        np.savez_compressed(out, rgb=rgb, object_id=oid)
        print(out.name, int((oid >= 0).sum()), "pixels of the cube")
    out = HERE / f"compressed_v{COMPRESSED_VERSION}.h5"
    if not out.exists():
        ball = {"kind": "sphere", "radius": 0.1}
        fields = Fields({"Ball": bake("Ball", ball, ("+x", "-z")), "Raw": bake("Raw", ball, ("+y",))}, scene_name="golden",
                        attrs={"ambient": np.array([0.2, 0.2, 0.2]), "scene_file": "golden.toml"})
        ball_codec = Codec("80", 8, coverage="stream", indices="context") if COMPRESSED_VERSION >= 4 else Codec("80", 8)
        write_compressed(out, compress_fields(fields, {"Ball": ball_codec, "Raw": Codec("80", 0)}))
        print(out.name, digest(decode_compressed(out)))
    out = HERE / "render_classic.npz"
    if not out.exists():
        np.savez_compressed(out, **classic_renders())
        print(out.name, sorted(np.load(out)))


CLASSIC_CASES = {"ball": ("ball_on_floor", "quadrilinear"), "ball_nearest": ("ball_on_floor", "nearest"),
                 "column": ("column_on_floor", "quadrilinear"), "column_dc": ("column_on_floor", "depth-corrected")}
"""render_classic.npz: case → (lftools.scene.tiny scene builder, interpolation), frame 0."""


def classic_renders() -> dict:
    """{case_layer: array} of the numpy reference's frame 0 for every CLASSIC_CASES entry
    with coverage and pinhole 'classic' (layers rgb, object_id, shadow, cast_shadow). The
    frozen file was written by the renderer before the [edges] modes existed (main 619901b):
    the classic options must keep reproducing it bit for bit."""
    from lftools.render.reference import LightFieldRenderer, RenderOptions
    from lftools.scene import tiny

    out = {}
    for case, (builder, interp) in CLASSIC_CASES.items():
        scene, fields, _ = tiny.bake_doc(getattr(tiny, builder)())
        r = LightFieldRenderer(fields, scene.object_models, scene.ambient,
                               RenderOptions(interp=interp, coverage="classic", pinhole="classic")).render(scene.frames[0])
        for k, v in (("rgb", r.rgb), ("object_id", r.object_id), ("shadow", r.shadow), ("cast_shadow", r.extra["cast_shadow"])):
            out[f"{case}_{k}"] = v
    return out


if __name__ == "__main__":
    main()
