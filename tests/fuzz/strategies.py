"""Hypothesis strategies for the structural fuzzer: valid inputs of every reader, then
mutations of them.

Hypothesis draws one 64-bit seed per example (`SEEDS`); the input is built from it by a
seeded generator (random.Random, numpy's default_rng), so that an example is the same
for the same seed and costs what building it costs: drawing each of a scene document's
hundred-odd numbers through hypothesis made generation most of the fuzzer's time.

Valid inputs:
- `scene_docs` (`scene_doc`): scene documents (the parsed form of a scene file) with a few
  procedural models and their bake settings, posed objects, point and spot lights, a camera
  and frames;
- `synthetic_fields` (`fields_from_seed`), written with `fields_file` (as `write_fields`):
  tiny fields containers (the corpus' baked ball as the template: its slab and metadata,
  random arrays);
- `compressed_bases`: tiny compressed containers, compressed once per session from that
  bake with `compress_model` (VQ training is slow), plus the corpus' own.

Mutations (each returns its `kind`, the name the run's counts use):
- of a document (`mutate_scene_doc`): drop a key, swap a value's type, scale a number by
  10^k (or set it to ±inf, NaN, a huge or negative value), cut or grow a list;
- of a container (`mutate_container`), structurally with h5py on a copy and then sealed
  again, so that the mutation reaches the reader's checks behind the checksum: drop an
  attribute, dataset or group, swap an attribute's or a dataset's type, scale an attribute
  or a dataset's shape, cut a coded stream (its CRC made to match), flip bytes of a
  dataset's stored data;
- of a container's bytes, not sealed again (the checksum must catch them): flip bytes at
  random offsets, cut the file.
"""
from __future__ import annotations

import copy
import functools
import math
import random
import shutil
import zlib
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

BAD = Path(__file__).resolve().parents[1] / "data" / "bad"

# ---------------------------------------------------------------------------------------
# Scene documents

SEEDS = st.integers(0, 2 ** 64 - 1)
"""What hypothesis draws for one example; the example is built from it with a seeded
random.Random (drawing every number of a scene document through hypothesis took 31 ms a
document at load 7, most of a scene example's time; a seed and the seeded generator, 1 ms
at load 5, about hypothesis' cost of one example of one integer)."""
SLABS = ("+x", "-x", "+y", "-y", "+z", "-z")


# numbers in steps of 1/1000: exact enough for every check a valid file must pass
# (the scene reader refuses magnitudes that float32 would flush to zero)
def _finite(r: random.Random) -> float:
    return r.randint(-4000, 4000) / 1000


def _positive(r: random.Random) -> float:
    return r.randint(60, 2000) / 1000


def _vec3(r: random.Random) -> list:
    return [_finite(r) for _ in range(3)]


def _color(r: random.Random) -> list:
    return [r.randint(0, 1000) / 1000 for _ in range(3)]


def _names(r: random.Random, n: int) -> list:
    """`n` distinct names of 1 to 5 letters a-h."""
    out = []
    while len(out) < n:
        name = "".join(r.choice("abcdefgh") for _ in range(r.randint(1, 5)))
        if name not in out:
            out.append(name)
    return out


def procedural(r: random.Random) -> dict:
    kind = r.choice(["sphere", "box", "plane", "cylinder", "capsule"])
    spec = {"kind": kind, "resolution": r.randint(4, 10)}
    if kind in ("sphere", "cylinder", "capsule"):
        spec["radius"] = _positive(r)
    if kind in ("cylinder", "capsule"):
        spec["length"] = _positive(r)
    if kind in ("box", "plane"):
        spec["size"] = [_positive(r) for _ in range(3 if kind == "box" else 2)]
    return spec


def model_doc(r: random.Random) -> dict:
    m = {"procedural": procedural(r), "color": _color(r)}
    if r.random() < 0.5:
        m["bake"] = {"slabs": r.sample(SLABS, r.randint(1, 3)),
                     "uv": [r.choice([2, 4, 8]) for _ in range(2)], "st": [r.choice([2, 4, 8]) for _ in range(2)]}
    if r.random() < 0.5:
        m["codec"] = {"block": [2, 2, 2, 2], "codewords": r.choice([0, 4, 16])}
    return m


def light_doc(r: random.Random) -> dict:
    light = {"type": r.choice(["point", "spot"]), "position": _vec3(r), "color": _color(r)}
    if light["type"] == "spot":
        direction = _vec3(r)
        while sum(x * x for x in direction) <= 1e-3:
            direction = _vec3(r)
        outer = r.randint(5, 80)
        light["direction"], light["outer_deg"], light["inner_deg"] = direction, float(outer), float(r.randint(0, outer))
    return light


def scene_doc(r: random.Random) -> dict:
    """A valid scene document (read_scene's parsed form): one to three procedural models with
    or without bake and codec settings, one to three posed objects, up to two point or spot
    lights, a camera, and up to three frames that move objects and switch lights."""
    models = {n: model_doc(r) for n in _names(r, r.randint(1, 3))}
    objects = {f"o{i}": {"model": r.choice(sorted(models)), "translation": _vec3(r),
                         "rotation": [float(r.randint(-180, 180)) for _ in range(3)]}
               for i in range(r.randint(1, 3))}
    lights = {f"l{i}": light_doc(r) for i in range(r.randint(0, 2))}
    camera = {"position": [0.0, 0.5, 3.0 + _positive(r)], "target": [0.0, 0.0, 0.0],
              "fov_deg": float(r.randint(10, 90)), "resolution": [r.randint(2, 32) for _ in range(2)]}
    doc = {"format": "lftools-scene", "version": 1, "name": "fuzz", "ambient": _color(r),
           "models": models, "objects": objects, "lights": lights, "camera": camera}
    frames = []
    for _ in range(r.randint(0, 3)):
        moved = r.sample(sorted(objects), r.randint(0, len(objects)))
        fr = {"objects": {o: {"translation": _vec3(r)} for o in moved}}
        if lights and r.random() < 0.5:
            fr["lights"] = {r.choice(sorted(lights)): {"on": r.random() < 0.5, "color": _color(r)}}
        frames.append(fr)
    if frames:
        doc["frames"] = frames
    return doc


def scene_docs():
    """Valid scene documents (`scene_doc`)."""
    return SEEDS.map(lambda seed: scene_doc(random.Random(seed)))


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


OTHER_VALUES = ("x", "", 7, -1, 0, 2.5, True, None, [], [1, 2], {}, {"a": 1}, "NaN", [[0.0]] * 3)
SPECIAL = (math.inf, -math.inf, math.nan, 1e308, -1e308, 3.5e38, 1e-320, 0.0, -0.0, 2 ** 63, -(2 ** 63) - 1)


def _other(r: random.Random):
    """A value of another type (a copy: a later mutation may edit it in place)."""
    return copy.deepcopy(r.choice(OTHER_VALUES))


def mutate_scene_doc(r: random.Random, doc: dict) -> tuple[str, dict]:
    """(kind, document): `doc` with one to three mutations, each one of: drop a key or an
    item, swap a value for one of another type, scale a number by 10^k (k in -40..40) or set
    it to a special value (±inf, NaN, huge, subnormal, ±0, beyond int64), cut or grow a list
    (0 to 6 items); kind: the mutations' names, sorted, joined by '+'."""
    kinds = []
    for _ in range(r.randint(1, 3)):
        paths = paths_of(doc)
        kind = r.choice(["drop", "swap_type", "scale", "resize_list"])
        if kind == "drop":
            path = r.choice(paths)[0]
            del _at(doc, path[:-1])[path[-1]]
        elif kind == "swap_type":
            path = r.choice(paths)[0]
            _at(doc, path[:-1])[path[-1]] = _other(r)
        elif kind == "scale":
            nums = [p for p, v in paths if isinstance(v, (int, float)) and not isinstance(v, bool)]
            if not nums:
                continue
            path = r.choice(nums)
            parent, v = _at(doc, path[:-1]), _at(doc, path)
            if r.random() < 0.5:
                parent[path[-1]] = r.choice(SPECIAL)
            else:
                k = r.randint(-40, 40)
                parent[path[-1]] = v * 10.0 ** k if isinstance(v, float) or k < 0 else v * 10 ** k
        else:
            lists = [p for p, v in paths if isinstance(v, list)]
            if not lists:
                continue
            path = r.choice(lists)
            v = _at(doc, path)
            n = r.randint(0, 6)
            _at(doc, path[:-1])[path[-1]] = copy.deepcopy((v * 3)[:n]) if v else [_other(r) for _ in range(n)]
        kinds.append(kind)
    return "+".join(sorted(set(kinds))) or "none", doc


def mutated_scene_docs():
    """(kind, document): a valid document (`scene_doc`) with one to three mutations
    (`mutate_scene_doc`)."""
    def build(seed):
        r = random.Random(seed)
        return mutate_scene_doc(r, scene_doc(r))
    return SEEDS.map(build)


# ---------------------------------------------------------------------------------------
# Containers: valid ones


@functools.lru_cache(maxsize=None)
def template_fields():
    """The corpus' baked ball (one +z slab of 2x2x4x4 rays) as read from its fields container."""
    from lftools.fields.container import read_fields

    return read_fields(BAD / "ok_fields.h5")


def fields_from_seed(seed: int):
    """`Fields` with the template's slab geometry and random arrays: one to three models,
    diffuse as a ratio or a normal, 8-, 12- or 16-bit depth codes (some rays missing)."""
    from lftools.fields.container import Fields, ModelFields, SlabFields

    tm = template_fields().models["ball"]
    ts = tm.slabs["+z"]
    rng = np.random.default_rng(seed)
    shape = ts.ambient.shape[:4]
    models = {}
    for i in range(int(rng.integers(1, 4))):
        kind = ("ratio", "normal")[int(rng.integers(2))]
        bits = (8, 12, 16)[int(rng.integers(3))]
        depth = rng.integers(0, 1 << bits, shape, dtype=np.uint16 if bits > 8 else np.uint8)
        sf = SlabFields(ts.slab, rng.integers(0, 256, shape + (3,), dtype=np.uint8),
                        rng.integers(0, 256, shape + ((2,) if kind == "normal" else ()), dtype=np.uint8),
                        depth, float(ts.depth_offset), float(ts.depth_scale), bits)
        models[f"m{i}"] = ModelFields(f"m{i}", tm.bounds_min, tm.bounds_max, tm.center, tm.half, kind, {"+z": sf}, dict(tm.bake))
    return Fields(models, scene_name="fuzz", attrs={"ambient": np.array([0.2, 0.2, 0.2])})


def synthetic_fields():
    """Synthetic `Fields` (`fields_from_seed`)."""
    return SEEDS.map(fields_from_seed)


def fields_file(fields, path: Path) -> Path:
    """`fields` written to `path` as `write_fields` writes it (the same bytes,
    tests/fuzz/test_fuzz.py checks): a copy of a file that write_fields wrote for Fields of
    the same layout (`_layout_file`), its arrays overwritten in place and sealed again (a
    fifth of write_fields' time: most of that is creating groups, datasets and attributes)."""
    import h5py

    from lftools.containers import seal

    path.write_bytes(_layout_file(_layout(fields), fields))
    with h5py.File(path, "r+") as f:
        for mname, mf in fields.models.items():
            for sname, sf in mf.slabs.items():
                h = f[f"models/{mname}/slabs/{sname}"]
                for key in ("ambient", "diffuse", "depth"):
                    h[key][...] = getattr(sf, key)
    seal(path)
    return path


def _layout(fields) -> tuple:
    """What a fields file's bytes depend on besides its arrays, for `fields_from_seed`'s
    Fields (whose other metadata is the template's): per model its name, diffuse kind and
    per slab its name and depth bits."""
    return tuple((n, mf.diffuse_kind, tuple((s, sf.depth_bits) for s, sf in mf.slabs.items())) for n, mf in fields.models.items())


_LAYOUT_FILES: dict = {}


def _layout_file(layout: tuple, fields) -> bytes:
    """The bytes of a file `write_fields` wrote for `fields` the first time `layout` was seen."""
    import tempfile

    from lftools.fields.container import write_fields

    if layout not in _LAYOUT_FILES:
        with tempfile.TemporaryDirectory() as d:
            write_fields(Path(d) / "layout.h5", fields)
            _LAYOUT_FILES[layout] = (Path(d) / "layout.h5").read_bytes()
    return _LAYOUT_FILES[layout]


@functools.lru_cache(maxsize=None)
def compressed_bases(folder: str) -> tuple:
    """Valid compressed containers, written once per session under `folder`: the template
    compressed with VQ (side depth, near-lossless depth and in the vector) and raw, and the corpus' own."""
    from lftools.codec.blocks import BlockSpec
    from lftools.codec.container import Codec, CompressedFields, compress_model, write_compressed

    mf = template_fields().models["ball"]
    out = []
    near = Codec(BlockSpec((2, 2, 2, 2), "near", 1), 4, coverage="stream", indices="context")
    for name, codec in (("vq.h5", Codec("80", 4)), ("vq_side.h5", Codec("16", 8)), ("vq_near.h5", near),
                        ("raw.h5", Codec("80", 0))):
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


ATTR_VALUES = ("x", "", "{}", "[1, 2]", "{\"kind\": 1}", 7, -1, 0, 2.5, np.nan, np.inf, -np.inf,
               1e300, np.int64(2 ** 62), np.array([1, 2, 3]), np.array([0.5, np.nan]),
               np.array([], np.float64), np.array([[1, 2], [3, 4]]), b"\xff\xfe", True)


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


def _h5_members(f) -> tuple[list, list, list]:
    """(attributes as (object path, name), groups and datasets as paths, datasets as paths)
    of an open HDF5 file, in visiting order."""
    import h5py

    attrs, members, datasets = [("/", k) for k in f.attrs], [], []

    def visit(name, obj):
        members.append(name)
        attrs.extend((name, k) for k in obj.attrs)
        if isinstance(obj, h5py.Dataset):
            datasets.append(name)

    f.visititems(visit)
    return attrs, members, datasets


def mutate_container(path: Path, seed: int) -> str:
    """Mutate the container at `path` in place with one of STRUCTURAL + RAW, chosen and
    shaped by a random.Random(seed); returns the mutation's kind. A structural mutation is
    sealed again (`seal`): a well-formed file with this content, not a damaged one."""
    import h5py

    from lftools.containers import seal

    r = random.Random(seed)
    kind = r.choice(STRUCTURAL + RAW)
    if kind in STRUCTURAL:
        with h5py.File(path, "r+") as f:
            attrs, members, datasets = _h5_members(f)
            if attrs or kind not in ("drop_attr", "swap_attr_type", "scale_attr"):
                kind = _edit(r, f, kind, attrs, members, datasets)
                structural = True
            else:
                kind, structural = "flip_bytes", False
        if structural:
            seal(path)
            return kind
    b = bytearray(path.read_bytes())
    if kind == "truncate":
        del b[r.randint(0, len(b) - 1):]
    else:
        for _ in range(r.randint(1, 4)):
            b[r.randint(0, len(b) - 1)] ^= r.randint(1, 255)
    path.write_bytes(bytes(b))
    return kind


def _edit(r: random.Random, f, kind, attrs, members, datasets) -> str:
    """One structural mutation of the open file `f` (h5py, r+); returns its kind, with
    '(none)' when the file has nothing it applies to."""
    import h5py

    if kind == "drop_attr":
        obj, k = r.choice(attrs)
        del f[obj].attrs[k]
    elif kind == "drop_member":
        del f[r.choice(members)]
    elif kind == "swap_attr_type":
        obj, k = r.choice(attrs)
        f[obj].attrs[k] = r.choice(ATTR_VALUES)
    elif kind == "scale_attr":
        num = [(o, k) for o, k in attrs if np.asarray(f[o].attrs[k]).dtype.kind in "iuf"]
        if not num:
            return "scale_attr(none)"
        obj, k = r.choice(num)
        v = np.asarray(f[obj].attrs[k])
        if r.random() < 0.5:
            f[obj].attrs[k] = np.full(v.shape, r.choice([np.inf, -np.inf, np.nan, 1e300, -1.0, 0.0]))
        else:
            factor = 10.0 ** r.randint(-3, 12)
            f[obj].attrs[k] = v * factor if v.dtype.kind == "f" else (v.astype(np.float64) * factor).astype(np.int64)
    elif kind in ("swap_dataset_type", "scale_shape", "flip_data", "cut_stream") and not datasets:
        return kind + "(none)"
    elif kind == "swap_dataset_type":
        name = r.choice(datasets)
        a = f[name][()]
        new_dtype = r.choice(["f8", "i8", "u2", "i1", "S4", "object"])
        if new_dtype == "object":
            data = np.array([b"x"] * max(a.size, 1), dtype=object).reshape(a.shape or (1,))
        else:
            data = np.asarray(a).astype(new_dtype)
        _replace_dataset(f, name, data)
    elif kind == "scale_shape":
        name = r.choice(datasets)
        shape = list(f[name].shape) or [1]
        axis = r.randint(0, len(shape) - 1)
        shape[axis] = max(0, int(shape[axis] * r.choice([0, 0.5, 2, 10, 1000])))
        rng = np.random.default_rng(r.randint(0, 1000))
        size = int(np.prod(shape))
        if size > 4_000_000:  # declared without data: the reader must not allocate it
            _replace_dataset(f, name, shape=tuple(shape), dtype=f[name].dtype)
        else:
            _replace_dataset(f, name, rng.integers(0, 256, size).astype(f[name].dtype).reshape(shape))
    elif kind == "cut_stream":
        blobs = [d for d in datasets if "crc32" in f[d].attrs]
        if not blobs:
            return "cut_stream(none)"
        name = r.choice(blobs)
        data = f[name][()].tobytes()
        data = data[: r.randint(0, max(len(data) - 1, 0))] if r.random() < 0.5 else \
            data + bytes(r.randint(0, 255) for _ in range(r.randint(1, 8)))
        _replace_dataset(f, name, np.frombuffer(data, np.uint8)).attrs["crc32"] = zlib.crc32(data)
    else:  # flip_data: values a writer never wrote, in well-formed storage
        name = r.choice(datasets)
        a = np.array(f[name][()])
        if a.size == 0 or a.dtype.kind not in "iuf":
            return "flip_data(none)"
        flat = a.reshape(-1).view(np.uint8)
        for _ in range(r.randint(1, 8)):
            flat[r.randint(0, flat.size - 1)] ^= r.randint(1, 255)
        f[name][...] = a
        if "crc32" in f[name].attrs and r.random() < 0.5:
            f[name].attrs["crc32"] = zlib.crc32(a.tobytes())
            kind = "flip_data+crc"
    return kind
