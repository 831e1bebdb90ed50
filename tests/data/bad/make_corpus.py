"""Generate the bad-input corpus of tests/test_bad_input.py (run once; the outputs are committed).

    .venv/bin/python tests/data/bad/make_corpus.py

Every case is a tiny file beside this script plus a line in MANIFEST.json:

    {"file": ..., "reader": "scene" | "mesh" | "fields" | "compressed", "expect": "<fragment>", "what": "..."}

`expect` is a fragment the one-line error message must contain (besides the file's name);
`reader` says which reader must refuse it: read_scene, load_mesh (through a scene file
``mesh_<case>.toml`` that points at the mesh), read_fields, read_compressed /
decode_compressed. The valid files the malformed ones are made from are kept too
(``ok_*``); they must read cleanly, and the hypothesis tests mutate them.

Containers are sealed with their whole-file checksum (lftools.containers): a case made by
editing a valid container with h5py is sealed again after the edit (a well-formed file
whose content is wrong: only the check under test can refuse it); a case made by
damaging bytes is not (the checksum must catch it), except the `*_damaged_metadata` and
`*_damaged_links` cases, sealed again so that what h5py raises on them reaches the reader.
`ok_fields_v1.h5` and `ok_compressed_v1.h5` are frozen version-1 files (no checksum;
written by lftools 0.1.0 at commit 42c0cee): never regenerated, they keep the hypothesis
mutations reaching the readers' checks behind the checksum.

Deterministic: procedural meshes, fixed byte patterns; the random-bytes cases use
numpy's generator with seed 0.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

BASE_SCENE = """\
format = "lftools-scene"
version = 1
name = "bad-corpus"
ambient = [0.2, 0.2, 0.2]

[models.ball]
procedural = {{ kind = "sphere", radius = 0.5, resolution = 8 }}
color = [0.9, 0.6, 0.3]
bake = {{ slabs = ["+z"], uv = [4, 4], st = [2, 2] }}
codec = {{ block = [2, 2, 2, 2], codewords = 4 }}

[objects.ball]
model = "ball"
{objects}
[lights.lamp]
type = "point"
position = [1.5, 2.5, 1.0]
color = [0.8, 0.8, 0.8]
{lights}
[camera]
position = [0.0, 0.5, 3.0]
target = [0.0, 0.0, 0.0]
fov_deg = 45
resolution = [16, 12]
{camera}"""


def scene(objects="", lights="", camera="", replace=()) -> str:
    text = BASE_SCENE.format(objects=objects, lights=lights, camera=camera)
    for a, b in replace:
        assert a in text, a
        text = text.replace(a, b)
    return text


MESH_SCENE = """\
format = "lftools-scene"
version = 1
[models.part]
mesh = "{mesh}"
bake = {{ slabs = ["+z"], uv = [4, 4], st = [2, 2] }}
[objects.part]
model = "part"
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
resolution = [16, 12]
"""

# (file, text or bytes, expected fragment, what is wrong)
SCENES = [
    ("scene_missing_camera.toml", scene(replace=[("[camera]\nposition = [0.0, 0.5, 3.0]\ntarget = [0.0, 0.0, 0.0]\n"
                                                   "fov_deg = 45\nresolution = [16, 12]\n", "")]),
     "camera: missing required field", "required table missing"),
    ("scene_missing_models.toml", scene(replace=[("[models.ball]\nprocedural = { kind = \"sphere\", radius = 0.5, resolution = 8 }\n"
                                                   "color = [0.9, 0.6, 0.3]\nbake = { slabs = [\"+z\"], uv = [4, 4], st = [2, 2] }\n"
                                                   "codec = { block = [2, 2, 2, 2], codewords = 4 }\n", "")]),
     "models: missing required field", "required table missing"),
    ("scene_missing_light_position.toml", scene(replace=[("position = [1.5, 2.5, 1.0]\n", "")]),
     "lights.lamp.position: missing required field", "required field missing"),
    ("scene_missing_format.toml", scene(replace=[('format = "lftools-scene"\n', "")]),
     "format: missing required field", "format name missing"),
    ("scene_wrong_type_fov.toml", scene(replace=[("fov_deg = 45", 'fov_deg = "wide"')]),
     "camera.fov_deg: expected a number", "string for a number"),
    ("scene_wrong_type_translation.toml", scene(objects='translation = "here"\n'),
     "objects.ball.translation: expected an array", "string for a vector"),
    ("scene_wrong_type_resolution.toml", scene(replace=[("resolution = [16, 12]", "resolution = [16.5, 12]")]),
     "camera.resolution[0]: expected an integer", "float for an integer"),
    ("scene_wrong_type_models.toml", scene(replace=[("[models.ball]", "[models.ball.procedural.kind]")]),
     "models.ball", "a table where a field was wanted"),
    ("scene_wrong_length_position.toml", scene(replace=[("position = [1.5, 2.5, 1.0]", "position = [1.5, 2.5]")]),
     "lights.lamp.position: expected 3 numbers, got 2", "two numbers for a vector"),
    ("scene_out_of_range_fov.toml", scene(replace=[("fov_deg = 45", "fov_deg = 200")]),
     "camera.fov_deg: must be", "field of view beyond 180 degrees"),
    ("scene_out_of_range_uv.toml", scene(replace=[("uv = [4, 4]", "uv = [0, 4]")]),
     "models.ball.bake.uv[0]: must be >= 1", "zero uv samples"),
    ("scene_out_of_range_depth_bits.toml", scene(replace=[("st = [2, 2] }", "st = [2, 2], depth_bits = 99 }")]),
     "models.ball.bake.depth_bits: must be <= 16", "depth bits beyond 16"),
    ("scene_out_of_range_radius.toml", scene(replace=[("radius = 0.5", "radius = -1.0")]),
     "models.ball.procedural.radius: must be > 0", "negative radius"),
    ("scene_out_of_range_color.toml", scene(replace=[("color = [0.9, 0.6, 0.3]", "color = [0.9, 1.6, 0.3]")]),
     "models.ball.color[1]: must be <= 1", "albedo above 1"),
    ("scene_unknown_model.toml", scene(replace=[('model = "ball"', 'model = "nope"')]),
     "objects.ball.model: no model named 'nope'", "object of a model that does not exist"),
    ("scene_bad_slab_name.toml", scene(replace=[('slabs = ["+z"]', 'slabs = ["+w"]')]),
     "models.ball.bake.slabs[0]: expected one of", "unknown slab"),
    ("scene_unknown_field.toml", scene(camera="zoom = 2\n"),
     "camera.zoom: unknown field", "typo'd field"),
    ("scene_newer_version.toml", scene(replace=[("version = 1", "version = 2")]),
     "version: file is version 2", "a version this lftools cannot read"),
    ("scene_nan.toml", scene(replace=[("position = [1.5, 2.5, 1.0]", "position = [nan, 2.5, 1.0]")]),
     "lights.lamp.position[0]: must be a finite number", "NaN coordinate"),
    ("scene_inf.toml", scene(replace=[("target = [0.0, 0.0, 0.0]", "target = [0.0, inf, 0.0]")]),
     "camera.target[1]: must be a finite number", "infinite coordinate"),
    ("scene_camera_up_parallel.toml", scene(camera="up = [0.0, -0.5, -3.0]\n"),
     "camera.up: must not be parallel", "degenerate camera"),
    ("scene_camera_target_is_position.toml", scene(replace=[("target = [0.0, 0.0, 0.0]", "target = [0.0, 0.5, 3.0]")]),
     "camera.target: must differ from position", "degenerate camera"),
    ("scene_spot_inner_gt_outer.toml", scene(lights='[lights.spot]\ntype = "spot"\nposition = [0, 2, 0]\ncolor = [1, 1, 1]\n'
                                                    'direction = [0, -1, 0]\ninner_deg = 40\nouter_deg = 20\n'),
     "lights.spot.inner_deg: must be <= outer_deg", "inconsistent spot cone"),
    ("scene_zero_quaternion.toml", scene(objects="rotation = [0.0, 0.0, 0.0, 0.0]\n"),
     "objects.ball.rotation: quaternion has zero", "zero quaternion"),
    ("scene_not_toml.toml", "format = lftools-scene\n[[[ broken\n", "not a valid TOML file", "syntax error"),
    ("scene_binary.toml", bytes(np.random.default_rng(0).integers(0, 256, 64, dtype=np.uint8)),
     "not a valid TOML file", "random bytes"),
    ("scene_empty.toml", "", "format: missing required field", "empty file"),
    ("scene_not_json.json", '{"format": "lftools-scene", "version": 1,', "not a valid JSON file", "truncated JSON"),
    ("scene_top_level_array.json", "[1, 2, 3]", "(top level): expected a table", "JSON array for a document"),
    ("scene_mesh_missing.toml", MESH_SCENE.format(mesh="no_such_mesh.ply"),
     "models.part.mesh: file not found", "mesh file that does not exist"),
    ("scene_mesh_bad_suffix.toml", MESH_SCENE.format(mesh="part.txt"),
     "models.part.mesh: unsupported mesh format '.txt'", "mesh file of an unsupported kind"),
]

PLY_HEAD = ("ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
            "element face {nf}\nproperty list uchar int vertex_indices\nend_header\n")
TETRA_V = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
TETRA_F = "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"

MESHES = [
    ("mesh_empty.ply", PLY_HEAD.format(nv=0, nf=0), "cannot read the mesh", "PLY with no vertices"),
    ("mesh_empty.obj", "", "cannot read the mesh", "empty OBJ file"),
    ("mesh_points_only.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", "cannot read the mesh",
     "vertices but no faces"),
    ("mesh_nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite (NaN or infinite) vertex",
     "NaN vertex"),
    ("mesh_nan.ply", PLY_HEAD.format(nv=3, nf=1) + "nan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "non-finite",
     "NaN vertex in PLY"),
    ("mesh_inf.obj", "v inf 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite (NaN or infinite) vertex",
     "infinite vertex"),
    ("mesh_zero_area.obj", "v 0 0 0\nv 1 1 1\nv 2 2 2\nv 3 3 3\nf 1 2 3\nf 2 3 4\n", "every triangle has zero area",
     "only zero-area (collinear) faces"),
    ("mesh_zero_area.ply", PLY_HEAD.format(nv=3, nf=2) + "0 0 0\n0 0 0\n0 0 0\n3 0 1 2\n3 2 1 0\n",
     "every triangle has zero area", "all vertices coincide"),
    ("mesh_bad_index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n", "cannot read the mesh",
     "face refers to a vertex that does not exist"),
    ("mesh_bad_index.ply", PLY_HEAD.format(nv=3, nf=1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "triangle indices out of range",
     "PLY face refers to a vertex that does not exist"),
    ("mesh_truncated.ply", PLY_HEAD.format(nv=4, nf=4) + "0 0 0\n1 0 0\n", "cannot read the mesh",
     "PLY cut off after two vertices"),
    ("mesh_random.ply", bytes(np.random.default_rng(1).integers(0, 256, 200, dtype=np.uint8)), "cannot read the mesh",
     "random bytes"),
    ("mesh_garbage.obj", "hello\nthis is not an OBJ file\n", "mesh is empty", "text that is not OBJ"),
    ("mesh_not_utf8.off", b"\x80", "cannot read the mesh", "one byte that is not UTF-8 (open3d's logger failed on it)"),
]

# Inputs that look odd but are valid on purpose (documented in test_bad_input.py).
OK_MESHES = [
    ("ok_nonmanifold.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 1 4 2\nf 1 2 5\n",
     "three triangles on one edge: ray casting needs no manifold; baked as is"),
    ("ok_some_zero_area.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n",
     "one good face and one zero-area face: the zero-area face is dropped"),
    ("ok_tetra.ply", PLY_HEAD.format(nv=4, nf=4) + TETRA_V + TETRA_F, "a valid closed tetrahedron"),
]


def boundary_disagrees(f, slab: str = "models/ball/slabs/+z") -> None:
    """Edit an open compressed container (h5py, r+): the boundary stream of `slab` with the
    first hit ray's code made the nearest MISS code, 2^(bits-1) - 1 (its CRC made to match):
    a code whose sign disagrees with the depth stored beside it."""
    import zlib

    from lftools.codec.entropy import zstd_compress, zstd_decompress

    ds, h = f[f"{slab}/boundary"], f[slab]
    hit = f[f"{slab}/depth"][()].reshape(-1) != int(h.attrs["depth_miss"])
    codes = np.frombuffer(zstd_decompress(ds[()].tobytes(), hit.size), np.uint8).copy()
    codes[int(np.argmax(hit))] = (1 << (int(ds.attrs["bits"]) - 1)) - 1
    data = zstd_compress(codes.tobytes())
    attrs = dict(ds.attrs)
    del f[f"{slab}/boundary"]
    new = f.create_dataset(f"{slab}/boundary", data=np.frombuffer(data, np.uint8))
    for k, v in attrs.items():
        new.attrs[k] = v
    new.attrs["crc32"] = zlib.crc32(data)


def near_stream(edit):
    """An edit of an open compressed container (h5py, r+) that replaces the near-lossless
    depth stream of the ball's +z slab by edit(its bytes), its CRC made to match."""
    import zlib

    def apply(f) -> None:
        path = "models/ball/slabs/+z/near_depth"
        ds = f[path]
        data, attrs = edit(ds[()].tobytes()), dict(ds.attrs)
        del f[path]
        new = f.create_dataset(path, data=np.frombuffer(data, np.uint8))
        for k, v in attrs.items():
            new.attrs[k] = v
        new.attrs["crc32"] = zlib.crc32(data)
    return apply


def near_table(data: bytes) -> bytes:
    """A near-depth chunk whose table counts one symbol more than the chunk's hits."""
    import struct

    from lftools.codec.depthcode import ALPHABET, CONTEXTS
    from lftools.codec.entropy import pack_counts, unpack_counts

    tlen, words = struct.unpack_from("<II", data)
    counts = unpack_counts(data[8:8 + tlen], CONTEXTS * ALPHABET)
    counts[0] += 1
    table = pack_counts(counts)
    return struct.pack("<II", len(table), words) + table + data[8 + tlen:]


def write(name: str, data) -> None:
    (HERE / name).write_bytes(data.encode() if isinstance(data, str) else data)


def containers(manifest: list) -> None:
    import h5py

    from lftools.fields.bake import bake_model
    from lftools.codec.blocks import BlockSpec
    from lftools.codec.container import COMPRESSED_VERSION, Codec, CompressedFields, compress_model, write_compressed
    from lftools.containers import USERBLOCK, seal
    from lftools.fields.container import FIELDS_VERSION, Fields, write_fields
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import BakeSettings, Model

    m = Model("ball", procedural={"kind": "sphere", "radius": 0.5, "resolution": 8},
              bake=BakeSettings(slabs=("+z",), uv=(4, 4), st=(2, 2)))
    mf = bake_model(m, load_mesh(m))
    fields = Fields({"ball": mf}, scene_name="bad-corpus", attrs={"ambient": np.array([0.2, 0.2, 0.2])})
    ok_f, ok_c = HERE / "ok_fields.h5", HERE / "ok_compressed.h5"
    write_fields(ok_f, fields)
    write_compressed(ok_c, CompressedFields({"ball": compress_model(mf, Codec("80", 4))}, "bad-corpus", {}))
    write_compressed(HERE / "ok_compressed_raw.h5", CompressedFields({"ball": compress_model(mf, Codec("80", 0))},
                                                                     "bad-corpus", {}))
    near = Codec(BlockSpec((2, 2, 2, 2), "near", 2), 4, coverage="stream", indices="context")
    write_compressed(HERE / "ok_compressed_near.h5", CompressedFields({"ball": compress_model(mf, near)}, "bad-corpus", {}))

    def variant(src: Path, name: str, edit, expect: str, what: str, reader: str) -> None:
        dst = HERE / name
        shutil.copyfile(src, dst)
        if edit is not None:
            with h5py.File(dst, "r+") as f:
                edit(f)
            seal(dst)
        manifest.append({"file": name, "reader": reader, "expect": expect, "what": what})

    def raw_bytes(name: str, data: bytes, expect: str, what: str, reader: str) -> None:
        write(name, data)
        manifest.append({"file": name, "reader": reader, "expect": expect, "what": what})

    fb, cb = ok_f.read_bytes(), ok_c.read_bytes()
    slab = "models/ball/slabs/+z"

    def reshape(f):
        del f[f"{slab}/ambient"]
        f[f"{slab}/ambient"] = np.zeros((2, 2, 4, 3, 3), np.uint8)

    def object_dtype(f):
        a = f[f"{slab}/depth"][()]
        del f[f"{slab}/depth"]
        f.create_dataset(f"{slab}/depth", data=np.array([b"x"] * a.size, dtype=object).reshape(a.shape),
                         dtype=h5py.string_dtype())

    def float_dtype(f):
        a = f[f"{slab}/ambient"][()]
        del f[f"{slab}/ambient"]
        f[f"{slab}/ambient"] = a.astype(np.float64)

    def set_attr(path, key, value):
        def edit(f):
            f[path].attrs[key] = value
        return edit

    def delete(path):
        def edit(f):
            del f[path]
        return edit

    def flip_index(f):
        ds = f[f"{slab}/index"]
        a = ds[()]
        a[len(a) // 2] ^= 0xFF
        ds[...] = a

    def object_blob(f):
        ds = f[f"{slab}/index"]
        attrs = dict(ds.attrs)
        n = len(ds)
        del f[f"{slab}/index"]
        new = f.create_dataset(f"{slab}/index", data=np.array([b"y"] * n, dtype=object), dtype=h5py.string_dtype())
        for k, v in attrs.items():
            new.attrs[k] = v

    def raw_object(f):
        a = f[f"{slab}/diffuse"][()]
        del f[f"{slab}/diffuse"]
        f.create_dataset(f"{slab}/diffuse", data=np.array([b"z"] * a.size, dtype=object).reshape(a.shape),
                         dtype=h5py.string_dtype())

    # fields containers
    raw_bytes("fields_truncated.h5", fb[: len(fb) // 2], "not a readable HDF5 file", "cut in half", "fields")
    raw_bytes("fields_truncated_header.h5", fb[:100], "not a readable HDF5 file", "only the first 100 bytes", "fields")
    raw_bytes("fields_empty.h5", b"", "not a readable HDF5 file", "empty file", "fields")
    raw_bytes("fields_random.h5", bytes(np.random.default_rng(2).integers(0, 256, 4096, dtype=np.uint8)),
              "not a readable HDF5 file", "random bytes", "fields")
    raw_bytes("fields_text.h5", b"format = 'lftools-fields'\n", "not a readable HDF5 file", "a text file", "fields")
    variant(ok_f, "fields_newer_version.h5", set_attr("/", "version", FIELDS_VERSION + 1),
            f"lftools-fields version {FIELDS_VERSION + 1} is not supported",
            "a newer version", "fields")
    variant(ok_f, "fields_other_kind.h5", set_attr("/", "format", "something-else"), "not an lftools-fields container",
            "another kind of HDF5 file", "fields")
    def no_format(f):
        del f.attrs["format"]

    variant(ok_f, "fields_no_format.h5", no_format, "not an lftools-fields container", "no format attribute", "fields")
    variant(ok_c, "fields_is_compressed.h5", None, "not an lftools-fields container",
            "a compressed container given to a fields reader", "fields")
    variant(ok_f, "fields_wrong_shape.h5", reshape, "shape (2, 2, 4, 3, 3), expected (2, 2, 4, 4, 3)",
            "a dataset of the wrong shape", "fields")
    variant(ok_f, "fields_missing_dataset.h5", delete(f"{slab}/depth"), f"{slab}/depth: missing",
            "a dataset missing", "fields")
    variant(ok_f, "fields_object_dtype.h5", object_dtype, "depth: dtype object, expected uint8",
            "a dataset of object (string) dtype", "fields")
    variant(ok_f, "fields_float_dtype.h5", float_dtype, "ambient: dtype float64, expected uint8",
            "a dataset of the wrong dtype", "fields")
    variant(ok_f, "fields_bad_attr.h5", set_attr(slab, "depth_bits", "eight"),
            "attribute depth_bits: expected an integer, got 'eight'",
            "a numeric attribute that is a string", "fields")
    variant(ok_f, "fields_depth_bits_range.h5", set_attr(slab, "depth_bits", 40), "attribute depth_bits: 40 outside 1..16",
            "depth bits out of range", "fields")
    variant(ok_f, "fields_axis_mismatch.h5", set_attr(slab, "axis", 0), "axis/sign attributes disagree",
            "slab attributes that contradict its name", "fields")
    variant(ok_f, "fields_bad_bake_json.h5", set_attr("models/ball", "bake", "{not json"), "attribute bake: not valid JSON",
            "provenance JSON that does not parse", "fields")
    def flipped(data: bytes, pos: int) -> bytes:
        b = bytearray(data)
        b[pos] ^= 0x01
        return bytes(b)

    with h5py.File(ok_f, "r") as f:
        ambient_at = f[f"{slab}/ambient"].id.get_chunk_info(0).byte_offset  # absolute file offset
    raw_bytes("fields_flipped_byte.h5", flipped(fb, ambient_at), "checksum mismatch: the file is damaged",
              "one bit of the ambient data flipped (no HDF5 check sees it: a silently wrong ray)", "fields")
    raw_bytes("fields_damaged_header.h5", flipped(fb, 20), "damaged checksum header",
              "one bit of the checksum header flipped", "fields")
    raw_bytes("fields_no_header.h5", bytes(USERBLOCK) + fb[USERBLOCK:], "damaged checksum header",
              "the checksum header zeroed", "fields")
    raw_bytes("fields_truncated_to_header.h5", fb[:USERBLOCK], "not a readable HDF5 file (truncated",
              "only the checksum header", "fields")
    # compressed containers
    raw_bytes("compressed_flipped_byte.h5", flipped(cb, len(cb) // 2), "checksum mismatch: the file is damaged",
              "one bit in the middle flipped", "compressed")
    raw_bytes("compressed_truncated.h5", cb[: len(cb) // 2], "not a readable HDF5 file", "cut in half", "compressed")
    variant(ok_c, "compressed_newer_version.h5", set_attr("/", "version", COMPRESSED_VERSION + 1),
            f"lftools-compressed version {COMPRESSED_VERSION + 1} is not supported", "a newer version", "compressed")
    variant(ok_f, "compressed_is_fields.h5", None, "not an lftools-compressed container",
            "a fields container given to the compressed reader", "compressed")
    variant(ok_c, "compressed_checksum.h5", flip_index, "checksum mismatch", "a damaged index stream", "compressed")
    variant(ok_c, "compressed_codebook_shape.h5", set_attr("models/ball", "codewords", 3),
            "disagrees with the model attributes", "codebook shape disagrees with its attributes", "compressed")
    variant(ok_c, "compressed_missing_blob.h5", delete(f"{slab}/skip"), f"{slab}/skip: missing",
            "a stream missing", "compressed")
    variant(ok_c, "compressed_bad_codec_json.h5", set_attr("models/ball", "codec", "[1, 2"), "attribute codec: not valid JSON",
            "codec JSON that does not parse", "compressed")
    variant(ok_c, "compressed_object_blob.h5", object_blob, "models/ball/slabs/+z/index",
            "a coded stream of object (string) dtype", "compressed")
    variant(ok_c, "compressed_axis_mismatch.h5", set_attr(slab, "axis", 0), "axis/sign attributes disagree",
            "slab attributes that contradict its name", "compressed")
    variant(HERE / "ok_compressed_raw.h5", "compressed_raw_object_dtype.h5", raw_object, "dtype object",
            "a raw-stored dataset of object (string) dtype", "compressed")
    near_ok = HERE / "ok_compressed_near.h5"
    variant(near_ok, "compressed_near_cut.h5", near_stream(lambda b: b[:-4]), f"{slab}/near_depth: near depth: ",
            "a near-lossless depth stream one word short (its CRC matching)", "compressed")
    variant(near_ok, "compressed_near_padded.h5", near_stream(lambda b: b + bytes(8)), f"{slab}/near_depth: near depth: 8 bytes after",
            "a near-lossless depth stream with bytes after its last chunk", "compressed")
    variant(near_ok, "compressed_near_table.h5", near_stream(near_table), "near depth: the table counts",
            "a near-lossless depth table that counts more symbols than the slab has hits", "compressed")
    variant(near_ok, "compressed_near_header.h5", near_stream(lambda b: b"\xff\xff\xff\x7f" + b[4:]), "table bytes and",
            "a near-lossless depth chunk header that claims more bytes than there are", "compressed")
    variant(near_ok, "compressed_near_rows.h5", set_attr(f"{slab}/near_depth", "s_rows", 99), "attribute s_rows: 99",
            "chunks of more s rows than the slab has", "compressed")
    variant(near_ok, "compressed_near_delta.h5", set_attr("models/ball", "codec", json.dumps(
        {**near.to_dict(), "block": {"shape": [2, 2, 2, 2], "depth": "near", "delta": 99}})), "block delta must be 0",
            "a near depth delta beyond the largest", "compressed")
    variant(HERE / "ok_compressed_raw.h5", "compressed_raw_boundary_disagrees.h5", boundary_disagrees,
            f"{slab}/boundary: 1 of 64 samples disagree", "a raw model's boundary code that says MISS where its "
            "depth says hit (stored losslessly: a damaged file, not repaired as a VQ model's is)", "compressed")


def probe(path: Path) -> str:
    """What h5py does with a file, in a forked child (a segfault must not kill this script):
    'ok', the exception class name raised while walking every object, attribute and
    dataset, or 'signal N'."""
    import os

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(r)
        out = "ok"
        try:
            import h5py

            with h5py.File(path, "r") as f:
                def visit(name, obj):
                    dict(obj.attrs)
                    if isinstance(obj, h5py.Dataset):
                        obj[()]
                dict(f.attrs)
                f.visititems(visit)
        except Exception as e:  # noqa: BLE001 - the probe reports any exception
            out = type(e).__name__
        os.write(w, out.encode())
        os._exit(0)
    os.close(w)
    _, status = os.waitpid(pid, 0)
    got = os.read(r, 200).decode()
    os.close(r)
    return f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else got


def first_flip(src: Path, want, limit: int = 4000, mask: int = 0xFF) -> tuple[int, bytes] | None:
    """The first byte position whose XOR `mask` makes `probe` say something `want` accepts."""
    data = src.read_bytes()
    tmp = HERE / ".probe.h5"
    try:
        for i in range(min(limit, len(data))):
            b = bytearray(data)
            b[i] ^= mask
            tmp.write_bytes(bytes(b))
            if want(probe(tmp)):
                return i, bytes(b)
    finally:
        tmp.unlink(missing_ok=True)
    return None


def damaged(manifest: list, crashes: list) -> None:
    """Single-byte corruptions of the valid containers' HDF5 metadata that h5py itself trips
    over: one that raises RuntimeError (which a reader must turn into a ContainerError;
    sealed again, so that it reaches h5py) and one that kills the process (a segfault in the
    HDF5 C library; not sealed again: the whole-file checksum must refuse it before h5py
    parses the file)."""
    from lftools.containers import seal

    for src, kind in ((HERE / "ok_fields.h5", "fields"), (HERE / "ok_compressed.h5", "compressed")):
        hit = first_flip(src, lambda r: r == "RuntimeError")
        if hit is not None:
            name = f"{kind}_damaged_metadata.h5"
            write(name, hit[1])
            seal(HERE / name)
            manifest.append({"file": name, "reader": kind, "expect": f"damaged {kind} container" if kind == "compressed"
                             else "damaged", "what": f"byte {hit[0]} of the metadata flipped (h5py raises RuntimeError)"})
        # A flip of the lowest bit on which h5py raises RuntimeError (for the compressed
        # container: 'Link iteration failed'), which the reader of lftools 0.1.0 let escape.
        hit = first_flip(src, lambda r: r == "RuntimeError", mask=0x01) if kind == "compressed" else None
        if hit is not None:
            name = f"{kind}_damaged_links.h5"
            write(name, hit[1])
            seal(HERE / name)
            manifest.append({"file": name, "reader": kind, "expect": "damaged",
                             "what": f"lowest bit of byte {hit[0]} flipped (h5py raises RuntimeError)"})
        hit = first_flip(src, lambda r: r.startswith("signal"))
        if hit is not None:
            name = f"crash_{kind}.h5"
            write(name, hit[1])
            crashes.append({"file": name, "reader": kind, "what": f"byte {hit[0]} flipped: the HDF5 C library segfaults on "
                            "it (h5py alone); the reader must refuse it by its checksum before h5py parses it"})


FROZEN = ("make_corpus.py", "ok_fields_v1.h5", "ok_compressed_v1.h5")
"""Files main() keeps: this script and the frozen version-1 containers."""


def main() -> None:
    for p in HERE.iterdir():
        if p.name not in FROZEN and p.is_file():
            p.unlink()
    manifest = []
    for name, data, expect, what in SCENES:
        write(name, data)
        manifest.append({"file": name, "reader": "scene", "expect": expect, "what": what})
    for name, data, expect, what in MESHES:
        write(name, data)
        stem = Path(name).stem + "_" + Path(name).suffix[1:]
        write(f"{stem}.toml", MESH_SCENE.format(mesh=name))
        manifest.append({"file": f"{stem}.toml", "mesh": name, "reader": "mesh", "expect": expect, "what": what})
    ok = []
    for name, data, why in OK_MESHES:
        write(name, data)
        stem = Path(name).stem + "_" + Path(name).suffix[1:]
        write(f"{stem}.toml", MESH_SCENE.format(mesh=name))
        ok.append({"file": f"{stem}.toml", "mesh": name, "reader": "mesh", "why": why})
    write("ok_scene.toml", scene())
    containers(manifest)
    crashes = []
    damaged(manifest, crashes)
    ok += [{"file": "ok_scene.toml", "reader": "scene", "why": "the valid scene the scene cases are made from"},
           {"file": "ok_fields.h5", "reader": "fields", "why": "the valid fields container"},
           {"file": "ok_compressed.h5", "reader": "compressed", "why": "the valid compressed container"},
           {"file": "ok_compressed_raw.h5", "reader": "compressed", "why": "a compressed container with a raw model"},
           {"file": "ok_compressed_near.h5", "reader": "compressed",
            "why": "a compressed container with near-lossless depth (delta 2) and the coverage stream"},
           {"file": "ok_fields_v1.h5", "reader": "fields", "why": "a frozen version-1 fields container (no checksum)"},
           {"file": "ok_compressed_v1.h5", "reader": "compressed", "why": "a frozen version-1 compressed container"}]
    doc = {"note": "generated by make_corpus.py; see tests/test_bad_input.py", "bad": manifest, "ok": ok,
           "crash": crashes}
    (HERE / "MANIFEST.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{len(manifest)} bad inputs, {len(ok)} valid ones, {len(crashes)} that crash HDF5, in {HERE}")


if __name__ == "__main__":
    main()
