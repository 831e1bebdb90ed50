"""Compressing a model chunk by chunk from its fields container (lftools.codec.stream) gives
what compress_model gives for the model read whole: the same container bytes and stats,
with depth in the vector (coverage repair) or beside it, with a training sample smaller
than the model's vectors and chunks smaller than a slab; and the pieces it is built from
(CoverageStats and rechoose fed chunk by chunk, TreeVQ fitted on a gathered sample) give
the whole's answers."""
import numpy as np
import pytest

from lftools.codec import stream
from lftools.codec.blocks import BlockSpec, CoverageStats, enforce_coverage, rechoose
from lftools.codec.container import Codec, CompressedFields, compress_model, write_compressed
from lftools.codec.vq import TreeVQ
from lftools.fields.container import read_fields
from lftools.fields.stream import bake_to_file
from lftools.scene import tiny
from lftools.scene.meshes import load_mesh
from lftools.scene.model import scene_from_dict


@pytest.fixture(scope="module")
def fields_file(tmp_path_factory):
    """A baked container of a striped ball (st 6², two block rows of s per chunk below) and a box."""
    doc = tiny.scene_doc({"ball": tiny.ball(uv=16, st=6, slabs=["+z", "-x"]), "box": tiny.box(uv=12, st=4)},
                         {"ball": {"model": "ball"}}, {"lamp": tiny.point_light((1, 2, 1))}, tiny.camera((0, 0.5, 3)))
    scene = scene_from_dict(doc)
    path = tmp_path_factory.mktemp("stream") / "fields.h5"
    bake_to_file(path, scene.name, {}, list(scene.models.values()), {n: load_mesh(m) for n, m in scene.models.items()})
    return path


def _bytes(path, cm, tmp_path, name):
    out = tmp_path / f"{name}.h5"
    write_compressed(out, CompressedFields({cm.meta.name: cm}, "s", {}))
    return out.read_bytes()


@pytest.mark.parametrize("model,block,k,train", [("ball", (2, 2, 2, 2), 64, 300), ("ball", (2, 2, 1, 1), 32, 100000),
                                                 ("box", (2, 2, 2, 2), 16, 200)])
@pytest.mark.parametrize("depth,streams", [("vector", {}), ("side", {}),
                                           ("vector", {"coverage": "stream", "indices": "context", "boundary_bits": 5})])
def test_streamed_compress_is_the_in_memory_one(fields_file, tmp_path, monkeypatch, model, block, k, train, depth, streams):
    """Byte for byte and stat for stat, with the skip maps and static indices of version 3
    and with version 4's coverage and index streams and requantized boundary codes."""
    monkeypatch.setattr(stream, "CHUNK_RAYS", 2 * 6 * 16 * 16)  # a few chunks per slab
    codec = Codec(block=BlockSpec(block, depth), codewords=k, seed=3,
                  weights={"depth": 4.0}, params={"train_size": train, "beam": 2}, **streams)
    whole = compress_model(read_fields(fields_file, models=[model]).models[model], codec)
    streamed = stream.compress_streamed(fields_file, model, codec)
    assert _bytes(fields_file, streamed, tmp_path, "s") == _bytes(fields_file, whole, tmp_path, "w")
    drop = ("train_s", "encode_s", "decode_s")
    assert {k: v for k, v in streamed.stats.items() if k not in drop} == {k: v for k, v in whole.stats.items() if k not in drop}


def test_chunks_cover_the_slab_in_block_rows():
    for shape, bs, rays in (((7, 3, 4, 4), 2, 100), ((8, 1, 2, 2), 2, 1), ((5, 5, 8, 8), 1, 1 << 20)):
        cs = stream.s_chunks(shape, bs, rays)
        assert np.concatenate([np.arange(7 * 8)[c][: shape[0]] for c in cs]).tolist()[: shape[0]] == list(range(shape[0]))
        assert all(c.start % bs == 0 and (c.stop - c.start) % bs == 0 for c in cs[:-1])
        assert cs[-1].stop == shape[0]


def test_coverage_pieces_give_the_whole_answer():
    """enforce_coverage on all vectors = CoverageStats over chunks, then rechoose per chunk,
    on vectors whose patterns the codebook partly lacks (repairs replace and append)."""
    rng = np.random.default_rng(5)
    samples, channels = 4, 5
    x = rng.integers(0, 200, (600, samples * channels)).astype(np.uint8)
    depth = x.reshape(600, samples, channels)[:, :, -1]
    depth[rng.random(depth.shape) < 0.4] = 255  # MISS samples: many coverage patterns
    cb = x[rng.choice(600, 6, replace=False)].copy()
    idx = rng.integers(0, 6, 600)
    w = np.ones(samples * channels)
    want_cb, want_idx, want_rep = enforce_coverage(x, idx, cb, samples, channels, w)
    assert want_rep.patterns_added > 0 and want_rep.rechosen > 0
    stats = CoverageStats(cb, samples, channels)
    for a in range(0, 600, 170):
        stats.add(x[a:a + 170], idx[a:a + 170])
    got_cb, rep = stats.repaired()
    got = [rechoose(x[a:a + 170], idx[a:a + 170], got_cb, samples, channels, w) for a in range(0, 600, 170)]
    rep.rechosen = sum(n for _, n in got)
    assert np.array_equal(got_cb, want_cb) and np.array_equal(np.concatenate([i for i, _ in got]), want_idx)
    assert rep.to_dict() == want_rep.to_dict()


def test_fit_on_a_gathered_sample_is_the_fit_on_all():
    rng = np.random.default_rng(2)
    x = rng.integers(0, 255, (5000, 8)).astype(np.uint8)
    kw = dict(n_codewords=16, branching=4, levels=2, train_size=700, random_state=9, weights=np.r_[np.ones(7), 4.0])
    whole = TreeVQ(**kw).fit(x)
    part = TreeVQ(**kw)
    part.fit(x[part.training_rows(len(x))], sampled_from=len(x))
    assert np.array_equal(whole.codebook_, part.codebook_) and np.array_equal(whole.transform(x), part.transform(x))
