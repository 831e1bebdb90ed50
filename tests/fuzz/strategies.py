"""Hypothesis strategies for the structural fuzzer: valid inputs of every reader, then
mutations of them.

Valid inputs:
- `scene_docs`: scene documents (the parsed form of a scene file) with a few procedural
  models and their bake settings, posed objects, point and spot lights, a camera and frames;
- `fields_files`: tiny fields containers written with `write_fields` from synthetic
  `Fields` (the corpus' baked ball as the template: its slab and metadata, random arrays);
- `compressed_files`: tiny compressed containers, compressed once per session from that
  bake with `compress_model` (VQ training is slow) and cached, plus the corpus' own.

Mutations (each draws its `kind`, the name the run's counts use):
- of a document: drop a key, swap a value's type, scale a number by 10^k (or set it to
  ±inf, NaN, a huge or negative value), cut or grow a list;
- of a container, structurally with h5py on a copy and then sealed again, so that the
  mutation reaches the reader's checks behind the checksum: drop an attribute, dataset or
  group, swap an attribute's or a dataset's type, scale an attribute or a dataset's shape,
  cut a coded stream (its CRC made to match), flip bytes of a dataset's stored data;
- of a container's bytes, not sealed again (the checksum must catch them): flip bytes at
  random offsets, cut the file.
"""
from __future__ import annotations

import copy
import functools
import math
import shutil
import zlib
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

BAD = Path(__file__).resolve().parents[1] / "data" / "bad"

# ---------------------------------------------------------------------------------------
# Scene documents

# numbers in steps of 1/1000: exact enough for every check a valid file must pass
# (the scene reader refuses magnitudes that float32 would flush to zero)
finite = st.integers(-4000, 4000).map(lambda i: i / 1000)
positive = st.integers(60, 2000).map(lambda i: i / 1000)
vec3 = st.lists(finite, min_size=3, max_size=3)
color = st.lists(st.integers(0, 1000).map(lambda i: i / 1000), min_size=3, max_size=3)
names = st.text("abcdefgh", min_size=1, max_size=5)
SLABS = ("+x", "-x", "+y", "-y", "+z", "-z")


@st.composite
def procedural(draw):
    kind = draw(st.sampled_from(["sphere", "box", "plane", "cylinder", "capsule"]))
    spec = {"kind": kind, "resolution": draw(st.integers(4, 10))}
    if kind in ("sphere", "cylinder", "capsule"):
        spec["radius"] = draw(positive)
    if kind in ("cylinder", "capsule"):
        spec["length"] = draw(positive)
    if kind in ("box", "plane"):
        spec["size"] = draw(st.lists(positive, min_size=3 if kind == "box" else 2, max_size=3 if kind == "box" else 2))
    return spec


@st.composite
def model_doc(draw):
    m = {"procedural": draw(procedural()), "color": draw(color)}
    if draw(st.booleans()):
        res = st.lists(st.sampled_from([2, 4, 8]), min_size=2, max_size=2)
        m["bake"] = {"slabs": draw(st.lists(st.sampled_from(SLABS), min_size=1, max_size=3, unique=True)),
                     "uv": draw(res), "st": draw(res)}
    if draw(st.booleans()):
        m["codec"] = {"block": [2, 2, 2, 2], "codewords": draw(st.sampled_from([0, 4, 16]))}
    return m


@st.composite
def light_doc(draw):
    light = {"type": draw(st.sampled_from(["point", "spot"])), "position": draw(vec3), "color": draw(color)}
    if light["type"] == "spot":
        light["direction"] = draw(vec3.filter(lambda v: sum(x * x for x in v) > 1e-3))
        outer = draw(st.integers(5, 80))
        light["outer_deg"], light["inner_deg"] = float(outer), float(draw(st.integers(0, outer)))
    return light


@st.composite
def scene_docs(draw):
    """A valid scene document (read_scene's parsed form)."""
    models = draw(st.dictionaries(names, model_doc(), min_size=1, max_size=3))
    objects = {f"o{i}": {"model": draw(st.sampled_from(sorted(models))), "translation": draw(vec3),
                         "rotation": draw(st.lists(st.integers(-180, 180).map(float), min_size=3, max_size=3))}
               for i in range(draw(st.integers(1, 3)))}
    lights = {f"l{i}": draw(light_doc()) for i in range(draw(st.integers(0, 2)))}
    camera = {"position": [0.0, 0.5, 3.0 + draw(positive)], "target": [0.0, 0.0, 0.0],
              "fov_deg": float(draw(st.integers(10, 90))), "resolution": draw(st.lists(st.integers(2, 32), min_size=2, max_size=2))}
    doc = {"format": "lftools-scene", "version": 1, "name": "fuzz", "ambient": draw(color),
           "models": models, "objects": objects, "lights": lights, "camera": camera}
    frames = []
    for _ in range(draw(st.integers(0, 3))):
        fr = {"objects": {o: {"translation": draw(vec3)} for o in draw(st.lists(st.sampled_from(sorted(objects)), unique=True))}}
        if lights and draw(st.booleans()):
            fr["lights"] = {draw(st.sampled_from(sorted(lights))): {"on": draw(st.booleans()), "color": draw(color)}}
        frames.append(fr)
    if frames:
        doc["frames"] = frames
    return doc


def paths_of(doc, prefix=()):
    """Every (path, value) inside a document, depth first."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append((prefix + (k,), v))
        out += paths_of(v, prefix + (k,))
    return out


def _at(doc, path):
    for k in path:
        doc = doc[k]
    return doc


OTHER_VALUES = st.sampled_from(["x", "", 7, -1, 0, 2.5, True, None, [], [1, 2], {}, {"a": 1}, "NaN", [[0.0]] * 3])
SPECIAL = st.sampled_from([math.inf, -math.inf, math.nan, 1e308, -1e308, 3.5e38, 1e-320, 0.0, -0.0, 2 ** 63, -(2 ** 63) - 1])


@st.composite
def mutated_scene_docs(draw):
    """(kind, document): a valid document with one to three mutations."""
    doc = copy.deepcopy(draw(scene_docs()))
    kinds = []
    for _ in range(draw(st.integers(1, 3))):
        paths = paths_of(doc)
        kind = draw(st.sampled_from(["drop", "swap_type", "scale", "resize_list"]))
        if kind == "drop":
            path = draw(st.sampled_from([p for p, _ in paths]))
            del _at(doc, path[:-1])[path[-1]]
        elif kind == "swap_type":
            path = draw(st.sampled_from([p for p, _ in paths]))
            _at(doc, path[:-1])[path[-1]] = draw(OTHER_VALUES)
        elif kind == "scale":
            nums = [p for p, v in paths if isinstance(v, (int, float)) and not isinstance(v, bool)]
            if not nums:
                continue
            path = draw(st.sampled_from(nums))
            parent, v = _at(doc, path[:-1]), _at(doc, path)
            if draw(st.booleans()):
                parent[path[-1]] = draw(SPECIAL)
            else:
                k = draw(st.integers(-40, 40))
                parent[path[-1]] = v * 10.0 ** k if isinstance(v, float) or k < 0 else v * 10 ** k
        else:
            lists = [p for p, v in paths if isinstance(v, list)]
            if not lists:
                continue
            path = draw(st.sampled_from(lists))
            v = _at(doc, path)
            n = draw(st.integers(0, 6))
            _at(doc, path[:-1])[path[-1]] = (v * 3)[:n] if v else [draw(OTHER_VALUES)] * n
        kinds.append(kind)
    return "+".join(sorted(set(kinds))) or "none", doc


# ---------------------------------------------------------------------------------------
# Containers: valid ones


@functools.lru_cache(maxsize=None)
def template_fields():
    """The corpus' baked ball (one +z slab of 2x2x4x4 rays) as read from its fields container."""
    from lftools.fields.container import read_fields

    return read_fields(BAD / "ok_fields.h5")


@st.composite
def synthetic_fields(draw):
    """`Fields` with the template's slab geometry and random arrays: one to three models,
    diffuse as a ratio or a normal, 8- or 16-bit depth codes (some rays missing)."""
    from lftools.fields.container import Fields, ModelFields, SlabFields

    tm = template_fields().models["ball"]
    ts = tm.slabs["+z"]
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    models = {}
    for i in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["ratio", "normal"]))
        bits = draw(st.sampled_from([8, 12, 16]))
        shape = ts.ambient.shape[:4]
        depth = rng.integers(0, 1 << bits, shape, dtype=np.uint16 if bits > 8 else np.uint8)
        sf = SlabFields(ts.slab, rng.integers(0, 256, shape + (3,), dtype=np.uint8),
                        rng.integers(0, 256, shape + ((2,) if kind == "normal" else ()), dtype=np.uint8),
                        depth, float(ts.depth_offset), float(ts.depth_scale), bits)
        models[f"m{i}"] = ModelFields(f"m{i}", tm.bounds_min, tm.bounds_max, tm.center, tm.half, kind, {"+z": sf}, dict(tm.bake))
    return Fields(models, scene_name="fuzz", attrs={"ambient": np.array([0.2, 0.2, 0.2])})


def fields_file(fields, path: Path) -> Path:
    from lftools.fields.container import write_fields

    write_fields(path, fields)
    return path


@functools.lru_cache(maxsize=None)
def compressed_bases(folder: str) -> tuple:
    """Valid compressed containers, written once per session under `folder`: the template
    compressed with VQ (side depth and not) and raw, and the corpus' own."""
    from lftools.codec.container import Codec, CompressedFields, compress_model, write_compressed

    mf = template_fields().models["ball"]
    out = []
    for name, codec in (("vq.h5", Codec("80", 4)), ("vq_side.h5", Codec("16", 8)), ("raw.h5", Codec("80", 0))):
        try:
            cm = compress_model(mf, codec)
        except Exception:  # a codec this lftools has not: skip it (the corpus' files remain)
            continue
        p = Path(folder) / name
        write_compressed(p, CompressedFields({"ball": cm}, "fuzz", {}))
        out.append(p)
    for name in ("ok_compressed.h5", "ok_compressed_raw.h5"):
        shutil.copyfile(BAD / name, Path(folder) / name)
        out.append(Path(folder) / name)
    return tuple(out)


# ---------------------------------------------------------------------------------------
# Containers: mutations


def h5_members(path: Path) -> tuple[list, list]:
    """(attributes as (object path, name), datasets and groups as paths) of an HDF5 file."""
    import h5py

    attrs, members = [], []
    with h5py.File(path, "r") as f:
        attrs += [("/", k) for k in f.attrs]

        def visit(name, obj):
            members.append(name)
            attrs.extend((name, k) for k in obj.attrs)

        f.visititems(visit)
    return attrs, members


ATTR_VALUES = st.sampled_from(["x", "", "{}", "[1, 2]", "{\"kind\": 1}", 7, -1, 0, 2.5, np.nan, np.inf, -np.inf,
                               1e300, np.int64(2 ** 62), np.array([1, 2, 3]), np.array([0.5, np.nan]),
                               np.array([], np.float64), np.array([[1, 2], [3, 4]]), b"\xff\xfe", True])


def _replace_dataset(f, name, data=None, *, shape=None, dtype=None):
    import h5py

    ds = f[name]
    attrs = dict(ds.attrs)
    del f[name]
    if data is None:
        new = f.create_dataset(name, shape=shape, dtype=dtype)
    elif isinstance(data, np.ndarray) and data.dtype == object:
        new = f.create_dataset(name, data=data, dtype=h5py.string_dtype())
    else:
        new = f.create_dataset(name, data=data)
    for k, v in attrs.items():
        new.attrs[k] = v
    return new


STRUCTURAL = ("drop_attr", "drop_member", "swap_attr_type", "swap_dataset_type", "scale_attr", "scale_shape",
              "cut_stream", "flip_data")
RAW = ("flip_bytes", "truncate")


@st.composite
def container_mutation(draw, path: Path):
    """Mutate the container at `path` in place; returns the mutation's kind."""
    import h5py

    from lftools.containers import seal

    kind = draw(st.sampled_from(STRUCTURAL + RAW))
    attrs, members = h5_members(path)
    if not attrs and kind in ("drop_attr", "swap_attr_type", "scale_attr"):
        kind = "flip_bytes"
    if kind in RAW:
        b = bytearray(path.read_bytes())
        if kind == "truncate":
            del b[draw(st.integers(0, len(b) - 1)):]
        else:
            for _ in range(draw(st.integers(1, 4))):
                b[draw(st.integers(0, len(b) - 1))] ^= draw(st.integers(1, 255))
        path.write_bytes(bytes(b))
        return kind
    datasets = []
    with h5py.File(path, "r") as f:
        datasets = [m for m in members if isinstance(f[m], h5py.Dataset)]
    try:
        return _edit(draw, path, kind, attrs, members, datasets)
    finally:
        seal(path)  # a well-formed file with this content, not a damaged one


def _edit(draw, path, kind, attrs, members, datasets) -> str:
    import h5py

    with h5py.File(path, "r+") as f:
        if kind == "drop_attr":
            obj, k = draw(st.sampled_from(attrs))
            del f[obj].attrs[k]
        elif kind == "drop_member":
            del f[draw(st.sampled_from(members))]
        elif kind == "swap_attr_type":
            obj, k = draw(st.sampled_from(attrs))
            f[obj].attrs[k] = draw(ATTR_VALUES)
        elif kind == "scale_attr":
            num = [(o, k) for o, k in attrs if np.asarray(f[o].attrs[k]).dtype.kind in "iuf"]
            if not num:
                return "scale_attr(none)"
            obj, k = draw(st.sampled_from(num))
            v = np.asarray(f[obj].attrs[k])
            if draw(st.booleans()):
                f[obj].attrs[k] = np.full(v.shape, draw(st.sampled_from([np.inf, -np.inf, np.nan, 1e300, -1.0, 0.0])))
            else:
                factor = 10.0 ** draw(st.integers(-3, 12))
                f[obj].attrs[k] = v * factor if v.dtype.kind == "f" else (v.astype(np.float64) * factor).astype(np.int64)
        elif kind in ("swap_dataset_type", "scale_shape", "flip_data") and not datasets:
            return kind + "(none)"
        elif kind == "swap_dataset_type":
            name = draw(st.sampled_from(datasets))
            a = f[name][()]
            new_dtype = draw(st.sampled_from(["f8", "i8", "u2", "i1", "S4", "object"]))
            if new_dtype == "object":
                data = np.array([b"x"] * max(a.size, 1), dtype=object).reshape(a.shape or (1,))
            else:
                data = np.asarray(a).astype(new_dtype)
            _replace_dataset(f, name, data)
        elif kind == "scale_shape":
            name = draw(st.sampled_from(datasets))
            shape = list(f[name].shape) or [1]
            axis = draw(st.integers(0, len(shape) - 1))
            shape[axis] = max(0, int(shape[axis] * draw(st.sampled_from([0, 0.5, 2, 10, 1000]))))
            rng = np.random.default_rng(draw(st.integers(0, 1000)))
            size = int(np.prod(shape))
            if size > 4_000_000:  # declared without data: the reader must not allocate it
                _replace_dataset(f, name, shape=tuple(shape), dtype=f[name].dtype)
            else:
                _replace_dataset(f, name, rng.integers(0, 256, size).astype(f[name].dtype).reshape(shape))
        elif kind == "cut_stream":
            blobs = [d for d in datasets if "crc32" in f[d].attrs]
            if not blobs:
                return "cut_stream(none)"
            name = draw(st.sampled_from(blobs))
            data = f[name][()].tobytes()
            data = data[: draw(st.integers(0, max(len(data) - 1, 0)))] if draw(st.booleans()) else \
                data + bytes(draw(st.lists(st.integers(0, 255), min_size=1, max_size=8)))
            _replace_dataset(f, name, np.frombuffer(data, np.uint8)).attrs["crc32"] = zlib.crc32(data)
        else:  # flip_data: values a writer never wrote, in well-formed storage
            name = draw(st.sampled_from(datasets))
            a = np.array(f[name][()])
            if a.size == 0 or a.dtype.kind not in "iuf":
                return "flip_data(none)"
            flat = a.reshape(-1).view(np.uint8)
            for _ in range(draw(st.integers(1, 8))):
                flat[draw(st.integers(0, flat.size - 1))] ^= draw(st.integers(1, 255))
            f[name][...] = a
            if "crc32" in f[name].attrs and draw(st.booleans()):
                f[name].attrs["crc32"] = zlib.crc32(a.tobytes())
                kind = "flip_data+crc"
    return kind
