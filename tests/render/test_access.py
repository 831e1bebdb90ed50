"""Rendering from a chunked compressed container (lftools.codec.access, lftools.render.access):
the numba engine decodes only the chunks a frame reads, and renders exactly what it renders
from the fully decoded fields. The arrays outside the decoded chunks are poisoned, so a
lookup that read an undecoded (or dropped) chunk would change the pixels."""
import numpy as np
import pytest

from lftools.codec.access import open_chunked
from lftools.codec.blocks import BlockSpec
from lftools.codec.container import Codec, compress_fields, decode_compressed, write_compressed
from lftools.errors import ContainerError
from lftools.fields.load import load_light_fields
from lftools.render.numba_engine import FastRenderer
from lftools.render.reference import RenderOptions
from lftools.scene import tiny


def scene_doc():
    """A floor (one chunk), a ball with 16 × 16 st samples (64 chunks a slab) and a box; frame
    0 has the lamp inside the ball's box (every chunk of the ball is read), frame 2 looks at
    the ball from close by with the lamp far away, frame 3 turns the ball."""
    models = {"floor": tiny.floor(4.0, uv=32, texture=None), "ball": tiny.ball(0.5, uv=16, st=16, texture=tiny.CHECKER),
              "block": tiny.box((0.6, 0.8, 0.6), uv=8, st=8)}
    objects = {"floor": {"model": "floor", **tiny.FLOOR_POSE},
               "ball": {"model": "ball", "translation": [1.3, 1.0, -0.6]},
               "block": {"model": "block", "translation": [0.75, 0.9, 1.6]}}
    lights = {"lamp": tiny.point_light([1.7, 1.4, -0.2]),
              "spot": tiny.spot_light([-1.0, 3.0, 1.0], [0.3, -1.0, -0.4], [0.4, 0.5, 1.2], inner_deg=20, outer_deg=35)}
    cam = tiny.camera([0.2, 1.4, 1.8], [0.1, 0.9, -1.0], fov_deg=70, resolution=(48, 36))
    frames = [{}, {"objects": {"ball": {"translation": [-1.2, 0.7, -1.4]}},
                   "camera": tiny.frame_camera([1.5, 1.8, 1.5], [-0.5, 0.5, -1.0], fov_deg=60)},
              {"camera": tiny.frame_camera([3.2, 0.9, -0.6], [1.3, 1.0, -0.6], fov_deg=30),
               "lights": {"lamp": {"position": [4.0, 1.5, 3.0]}}},
              {"objects": {"ball": {"translation": [0.0, 0.6, 0.3], "rotation": [30.0, 45.0, 0.0]}},
               "lights": {"lamp": {"position": [-3.0, 2.0, 3.0]}},
               "camera": tiny.frame_camera([-1.5, 2.5, 2.5], [0.0, 0.5, 0.0], fov_deg=50)}]
    return tiny.scene_doc(models, objects, lights, cam, frames)


@pytest.fixture(scope="module")
def baked():
    return tiny.bake_doc(scene_doc())[:2]


STREAMS = {"coverage": "stream", "indices": "context"}


@pytest.fixture(scope="module", params=[{"chunk_blocks": 1}, {"chunk_blocks": 1, **STREAMS}, {"chunk_blocks": 16, **STREAMS},
                                        {"chunk_blocks": 16, **STREAMS, "block": BlockSpec((2, 2, 2, 2), "near", 2)}],
                ids=["static", "streams", "streams-s-rows", "near-depth"])
def built(request, baked, tmp_path_factory):
    """The scene compressed in chunks of one st block (skip maps and static indices, or
    coverage streams and context-coded indices), or of two s block rows of the ball's 8 × 8
    st blocks (streams; also with the depth beside the vectors in the near-lossless stream,
    which a chunk reads whole); every slab with boundary codes."""
    scene, fields = baked
    path = tmp_path_factory.mktemp("access") / "c.h5"
    kw = dict(request.param)
    block = kw.pop("block", "80")
    write_compressed(path, compress_fields(fields, {n: Codec(block, 16, **kw) for n in fields.models}))
    return scene, path, decode_compressed(path)


def test_the_chunking_changes_no_decoded_ray(baked, tmp_path):
    """Chunks of one st block, of two s block rows and one chunk a slab: the same VQ, so the
    same decoded fields and boundary codes; the ball's slabs get the chunks asked for."""
    _, fields = baked
    out = {}
    for cb in (1, 16, 0):
        path = tmp_path / f"c{cb}.h5"
        write_compressed(path, compress_fields(fields, {n: Codec("80", 16, chunk_blocks=cb, **STREAMS) for n in fields.models}))
        ball = open_chunked(path).source.models["ball"]
        assert {len(cs.chunks) for cs in ball.slabs.values()} == {64 if cb == 1 else 4 if cb == 16 else 1}
        out[cb] = decode_compressed(path)
    for cb in (16, 0):
        for m, mf in out[1].models.items():
            for n, sf in mf.slabs.items():
                other = out[cb].models[m].slabs[n]
                for key in ("ambient", "diffuse", "depth", "boundary"):
                    np.testing.assert_array_equal(getattr(other, key), getattr(sf, key))


def _assert_same(a, b):
    """Every output of two renders bit for bit: colour, object id, shadows, hit distance."""
    for x, y in ((a.rgb, b.rgb), (a.object_id, b.object_id), (a.shadow, b.shadow),
                 (a.extra["cast_shadow"], b.extra["cast_shadow"]), (a.extra["t"], b.extra["t"])):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("cache_bytes,interp,coverage", [(None, "quadrilinear", "auto"), (1, "depth-corrected", "auto"),
                                                          (None, "quadrilinear", "classic")])
def test_chunked_render_is_the_decoded_render_and_reads_only_decoded_chunks(built, cache_bytes, interp, coverage):
    """Every frame, pixel for pixel, with the undecoded chunks poisoned; with a 1-byte cache
    every chunk of an earlier frame is dropped (and poisoned again) before the next."""
    scene, path, dec = built
    chunked = open_chunked(path)
    chunked.poison = True
    if cache_bytes is not None:
        chunked.cache_bytes = cache_bytes
    assert all(sf.boundary is not None for m in dec.models.values() for sf in m.slabs.values())
    opts = RenderOptions(interp=interp, coverage=coverage)
    full = FastRenderer(dec, scene.object_models, scene.ambient, opts)
    lazy = FastRenderer(chunked, scene.object_models, scene.ambient, opts)
    ball = [k for k, c in enumerate(lazy.cache.chunks) if c[0] == "ball"]
    needs = []
    for fr in scene.frames:
        needs.append(int(lazy.cache.needed(lazy, fr)[ball].sum()))
        _assert_same(lazy.render(fr), full.render(fr))
    assert needs[0] > 0.9 * len(ball)  # the lamp inside the ball's box: (nearly) every chunk of the ball
    assert min(needs[2:]) <= len(ball) / 2  # frames 2 and 3 read at most half
    st = lazy.cache.stats
    assert st["decoded"] > 0 and (st["dropped"] > 0) == (cache_bytes is not None)
    if cache_bytes is not None:  # only the last frame's chunks remain
        assert st["resident_bytes"] == lazy.cache.nbytes[lazy.cache.filled].sum() > 0


def test_load_light_fields_opens_version_4_chunked_and_older_versions_whole(built):
    from pathlib import Path

    _, path, _ = built
    assert hasattr(load_light_fields(path, chunked=True), "spans")
    assert not hasattr(load_light_fields(path), "spans")
    old = Path(__file__).parents[1] / "data" / "compressed_v3.h5"
    assert open_chunked(old) is None
    assert not hasattr(load_light_fields(old, chunked=True), "spans")


def test_a_damaged_chunk_is_a_one_line_error_when_a_frame_reads_it(built, tmp_path):
    """A chunk whose index stream bytes changed, the file sealed again with matching
    checksums: the container opens, and the frame that needs the chunk stops with
    FILE: WHERE: WHAT."""
    import zlib

    import h5py

    from lftools.containers import seal

    scene, path, _ = built
    bad = tmp_path / "bad.h5"
    bad.write_bytes(path.read_bytes())
    with h5py.File(bad, "r+") as f:
        where = "models/ball/slabs/+z/index"
        data = bytearray(f[where][()].tobytes())
        data[:] = bytes(len(data))  # every chunk's stream zeroed: none decodes to its symbols
        attrs = dict(f[where].attrs)
        del f[where]
        new = f.create_dataset(where, data=np.frombuffer(bytes(data), np.uint8))
        for k, v in attrs.items():
            new.attrs[k] = v
        new.attrs["crc32"] = zlib.crc32(bytes(data))
    seal(bad)
    r = FastRenderer(open_chunked(bad), scene.object_models, scene.ambient)
    with pytest.raises(ContainerError) as e:
        for fr in scene.frames:
            r.render(fr)
    msg = str(e.value)
    assert msg.startswith("bad.h5: models/ball/slabs/+z/index: chunk ") and "\n" not in msg, msg


def test_a_pinhole_models_fallback_slabs_are_decoded_for_the_frames_that_read_them(tmp_path):
    """A column baked the paper's way (four pinhole slabs, st 1 × 1), compressed in chunks:
    with pinhole 'march' a line that misses in the chosen slab is looked up in the model's
    other pinhole slabs that face it, slabs the view's cone may never choose. Seen from
    several sides and heights, every frame renders what the decoded fields render with the
    undecoded chunks poisoned."""
    doc = tiny.column_on_floor()
    cams = [([0.4, 1.2, 3.2], [0.0, 0.3, 0.0]), ([3.0, 0.8, 0.1], [0.0, 0.6, 0.0]), ([2.2, 2.6, 2.2], [0.0, 0.4, 0.0]),
            ([-0.2, 0.5, -3.0], [0.0, 0.7, 0.0])]
    doc["frames"] = [{"camera": tiny.frame_camera(p, t, fov_deg=40)} for p, t in cams]
    scene, fields = tiny.bake_doc(doc)[:2]
    path = tmp_path / "c.h5"
    write_compressed(path, compress_fields(fields, {n: Codec("80", 16, chunk_blocks=1, **STREAMS) for n in fields.models}))
    chunked = open_chunked(path)
    chunked.poison = True
    opts = RenderOptions()
    assert opts.pinhole == "march"
    full = FastRenderer(decode_compressed(path), scene.object_models, scene.ambient, opts)
    lazy = FastRenderer(chunked, scene.object_models, scene.ambient, opts)
    for fr in scene.frames:
        _assert_same(lazy.render(fr), full.render(fr))
