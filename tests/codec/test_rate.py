"""Rate control by rendered quality (lftools.codec.rate, `lftools compress --max-loss-db`).

The search is checked against brute force on made-up losses; the stage's decision on a tiny
scene is checked by rendering both containers here (numpy reference engine, ground truth)
and computing each model's loss over its own pixels independently."""
import json
import math

import numpy as np
import pytest

from lftools.codec.blocks import BlockSpec
from lftools.codec.rate import RateOptions, Trial, loss_db, search_model
from lftools.scene import tiny as T

V80, S80, V20 = BlockSpec((2, 2, 2, 2)), BlockSpec((2, 2, 2, 2), "side"), BlockSpec((2, 2, 1, 1))


def drive(gen, trial):
    """Run a search generator with `trial(spec, k) -> Trial`; (result, the (spec, k) asked)."""
    asked, sent = [], None
    try:
        while True:
            spec, k, _ = gen.send(sent)
            asked.append((spec, k))
            sent = trial(spec, k)
    except StopIteration as stop:
        return stop.value, asked


def made_up(spec, k):
    """Loss falls as K grows (faster for the 20-dim block), size grows with K; the side-depth
    shape loses nothing to depth but carries a large side stream."""
    base = {V80: 6.0, V20: 3.0, S80: 0.3}[spec]
    size = {V80: 1000, V20: 3000, S80: 20000}[spec] + 10 * k
    return Trial(spec, k, size, base * 256 / k)


class Facts:
    """A stand-in for ShapeFacts: a million coded vectors, side streams of `side` bytes."""

    def __init__(self, side):
        self.side = side

    def coded_vectors(self, spec):
        return 10 ** 6

    def bound_bytes(self, spec):
        return self.side if spec.depth == "side" else 0


FACTS = Facts(20000)


@pytest.mark.parametrize("start_k", [256, 4096, 65536])
@pytest.mark.parametrize("bound", [0.5, 0.05, 1e-4])
def test_search_finds_the_smallest_passing_codec_of_a_brute_force_grid(start_k, bound):
    opts = RateOptions(max_loss_db=bound, k_min=64, k_max=65536, bisect_steps=0, max_trials=40)
    raw = Trial(None, 0, 500000, 0.0)
    (best, trials), asked = drive(search_model([V80, V20, S80], FACTS, start_k, raw, opts), made_up)
    # Brute force over every whole power-of-two step from start_k within [k_min, k_max].
    grid = [made_up(s, k) for s in (V80, V20, S80) for e in range(-12, 13)
            for k in [round(start_k * 2.0 ** e)] if 64 <= k <= 65536]
    passing = [t for t in grid if t.loss_db <= bound] + [raw]
    assert best.coded_bytes == min(t.coded_bytes for t in passing)
    assert best.loss_db <= bound
    assert trials[0] == raw and len(asked) == len(set(asked)) == len(trials) - 1
    assert len(asked) < len(grid)  # never the whole grid


def test_search_bisects_log_k_and_skips_shapes_whose_bound_is_no_better():
    opts = RateOptions(max_loss_db=0.5, k_min=64, k_max=65536, bisect_steps=2, max_trials=40)
    (best, _), asked = drive(search_model([V80, S80], Facts(2 * 10 ** 6), 1024, Trial(None, 0, 10 ** 6, 0.0), opts), made_up)
    # V80 needs K >= 6.0 * 256 / 0.5 = 3072: doubling gives 4096, two bisections 2896 (fails), 3444.
    assert [k for s, k in asked] == [1024, 2048, 4096, 2896, 3444]
    assert best.codewords == 3444 and best.coded_bytes == 1000 + 34440
    assert all(s == V80 for s, _ in asked)  # S80's side stream alone is above raw


def test_search_tries_every_shape_at_the_start_k_first():
    opts = RateOptions(max_loss_db=0.5, k_min=64, k_max=65536, bisect_steps=0, max_trials=40)
    (best, _), asked = drive(search_model([V80, V20, S80], FACTS, 1024, Trial(None, 0, 10 ** 6, 0.0), opts), made_up)
    assert asked[:3] == [(V80, 1024), (V20, 1024), (S80, 1024)]
    # S80 passes at 1024 (30240 B) and then at 256 (22560 B); V20 passes at 2048 (23480 B).
    assert (best.block, best.codewords) == (S80, 256)


def test_search_keeps_raw_when_nothing_passes_and_stops_at_its_trial_budget():
    opts = RateOptions(max_loss_db=1e-9, k_min=64, k_max=65536, max_trials=3)
    raw = Trial(None, 0, 10 ** 9, 0.0)
    (best, trials), asked = drive(search_model([V80, V20], FACTS, 256, raw, opts), made_up)
    assert best == raw and len(asked) == 3


def test_loss_db_is_the_psnr_drop():
    assert loss_db(200.0, 100.0) == pytest.approx(10 * math.log10(2))
    assert loss_db(0.0, 0.0) == 0.0 and loss_db(1.0, 0.0) == math.inf


# ---------------------------------------------------------------------------------------
# The stage on a tiny scene


def doc():
    models = {"ball": T.ball(0.5, uv=16, st=4), "floor": T.floor(3.0, uv=32)}
    models["ball"]["codec"] = {"codewords": 128}
    models["floor"]["codec"] = {"codewords": 64}
    objects = {"b": {"model": "ball", "translation": [0, 0.6, 0]}, "f": {"model": "floor", **T.FLOOR_POSE}}
    cam = T.camera((0, 1.2, 3.0), (0, 0.5, 0))
    frames = [{"camera": T.frame_camera((x, 1.2, 3.0 - abs(x)), (0, 0.5, 0))} for x in (-0.6, 0.0, 0.6)]
    return T.scene_doc(models, objects, {"lamp": T.point_light((1.5, 3, 1.5))}, cam, frames)


ARGS = ["--max-loss-db", "0.3", "--rate-frames", "2", "--rate-trials", "4", "--rate-train-size", "512"]


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    """The tiny scene baked and compressed twice with rate control, once without."""
    from lftools.cli import main
    from lftools.fields.container import write_fields
    from lftools.scene.model import write_scene

    d = tmp_path_factory.mktemp("rate")
    scene, fields, meshes = T.bake_doc(doc())
    write_scene(d / "scene.toml", doc())
    write_fields(d / "fields.h5", fields)
    for name, extra in (("a", ARGS), ("b", ARGS), ("plain", ["--max-loss-db", "0"])):
        assert main(["compress", str(d / "fields.h5"), "-o", str(d / f"{name}.h5"), "--scene", str(d / "scene.toml"),
                     "--table", str(d / f"{name}_table"), *extra]) == 0
    return d, scene, fields, meshes


def own_pixels_se(truth, lf, frame, model):
    """Sum of squared 8-bit sRGB errors over the truth pixels of `model`'s instances."""
    from lftools.render.frames import to_srgb8

    ids = [i for i, ob in enumerate(frame.objects) if ob.model == model]
    mask = np.isin(truth.object_id, ids)
    a, b = to_srgb8(truth.rgb).astype(np.float64), to_srgb8(lf.rgb).astype(np.float64)
    return float(((a - b) ** 2).sum(axis=-1)[mask].sum())


def test_the_decision_honours_the_bound_rendered_independently(staged):
    from lftools.codec.container import decode_compressed, read_compressed
    from lftools.fields.container import Fields
    from lftools.render.reference import RenderOptions, make_renderer
    from lftools.render.truth import TruthRenderer

    d, scene, fields, meshes = staged
    cf = read_compressed(d / "a.h5")
    dec = decode_compressed(d / "a.h5")
    truth = TruthRenderer(scene, meshes)
    for name, cm in cf.models.items():
        rc = cm.stats["rate_control"]
        assert rc["max_loss_db"] == 0.3 and rc["frames"]
        chosen = rc["chosen"]
        assert (chosen["codewords"] == 0) == cm.raw
        if not cm.raw:
            assert chosen["block"] == cm.codec.block.to_dict() and chosen["codewords"] == cm.codec.codewords
        swapped = Fields(models={**fields.models, name: dec.models[name]}, scene_name=fields.scene_name, attrs=fields.attrs)
        se = {}
        for key, fl in (("fields", fields), ("compressed", swapped)):
            r = make_renderer(fl, scene.object_models, scene.ambient, RenderOptions(), engine="numpy")
            se[key] = sum(own_pixels_se(truth.render(scene.frames[i]), r.render(scene.frames[i]), scene.frames[i], name)
                          for i in rc["frames"])
        loss = 10 * math.log10(se["compressed"] / se["fields"])
        assert loss <= 0.3 + 1e-6, (name, loss)
        assert loss == pytest.approx(rc["loss_db"], abs=1e-3)
        # Every passing search trial is at least as large as the choice's own search trial
        # (the choice is then retrained on more vectors, which moves its size a little).
        mine = [t for t in rc["trials"] if (t["block"], t["codewords"]) == (chosen["block"], chosen["codewords"])]
        assert mine, rc["trials"]
        assert all(t["coded_bytes"] >= min(m["coded_bytes"] for m in mine) for t in rc["trials"] if t["loss_db"] <= 0.3)


def test_rate_control_is_deterministic(staged):
    d = staged[0]
    assert (d / "a.h5").read_bytes() == (d / "b.h5").read_bytes()


def test_table_has_the_rendered_loss_per_model_and_for_the_scene(staged, capsys):
    from lftools.cli import main
    from lftools.codec.container import read_compressed
    from lftools.codec.table import read_table_csv

    d = staged[0]
    cf = read_compressed(d / "a.h5")
    rows = read_table_csv((d / "a_table.csv").read_text())
    scene_loss = json.loads(cf.attrs["rate_control"])["scene"]["loss_db"]
    assert [r["object"] for r in rows] == ["ball", "floor", "total"]
    for r in rows[:-1]:
        assert r["rendered_loss_db"] == pytest.approx(cf.models[r["object"]].stats["rate_control"]["loss_db"], abs=1e-6)
    assert rows[-1]["rendered_loss_db"] == pytest.approx(scene_loss, abs=1e-6)
    assert main(["table", str(d / "a.h5"), "--csv"]) == 0
    assert read_table_csv(capsys.readouterr().out)[0]["rendered_loss_db"] == rows[0]["rendered_loss_db"]
    plain = read_table_csv((d / "plain_table.csv").read_text())
    assert all(r["rendered_loss_db"] is None for r in plain)
    assert "rate_control" not in read_compressed(d / "plain.h5").attrs
    # Without rate control the codec is the scene's under the stage's defaults (nothing searched).
    from lftools.cli import parse_args
    from lftools.codec.blocks import block_spec
    from lftools.codec.compress import resolve_codecs

    _, scene, fields, _ = staged
    cfg = parse_args(["compress", "fields.h5"])[2]
    want = resolve_codecs(fields, {n: m.codec for n, m in scene.models.items()}, depth=cfg.depth, st_block=cfg.st_block,
                          min_codewords=cfg.min_codewords, pinhole_exact=cfg.pinhole_exact, coverage=cfg.coverage)
    for name, cm in read_compressed(d / "plain.h5").models.items():
        assert (cm.codec.block, cm.codec.codewords) == (want[name].block, want[name].codewords), name
    old = parse_args(["compress", "fields.h5", "--depth", "vector", "--st-block", "0", "--min-codewords", "0"])[2]
    given = resolve_codecs(fields, {n: m.codec for n, m in scene.models.items()}, depth=old.depth, st_block=old.st_block,
                           min_codewords=old.min_codewords)
    assert given["ball"].codewords == 128 and given["ball"].block == block_spec(scene.models["ball"].codec.block)  # as given
