"""The bench's scaling section without a cluster (the Dask modes run in tests/stages/test_dask.py):
the paired rounds, the identity check, rates, bytes per task, the N-machine note."""
import pytest

from lftools.experiments import scaling as S


def test_rounds_interleave_and_check_identity():
    calls = []
    modes = {"in_process": lambda: calls.append("a") or b"x", "other": lambda: calls.append("b") or b"x"}
    res = S._rounds(modes, 3)
    assert calls == ["a", "b", "b", "a", "a", "b"]  # the order rotates round by round
    assert res["identical"] and set(res["modes"]) == {"in_process", "other"}
    assert len(res["modes"]["other"]["all_s"]) == 3
    assert not S._rounds({"in_process": lambda: b"x", "other": lambda: b"y"}, 1)["identical"]


def test_bake_and_compress_in_process_and_the_note(tmp_path):
    from lftools.codec.compress import resolve_codecs
    from lftools.fields.container import read_fields
    from lftools.fields.stream import bake_to_file
    from lftools.scene import tiny

    models = {"ball": tiny.ball(uv=8, st=4), "box": tiny.box(uv=8, st=4)}
    for m in models.values():
        m["codec"] = {"block": [2, 2, 2, 2], "codewords": 8}
    scene, _, meshes = tiny.bake_doc(tiny.scene_doc(models, {"ball": {"model": "ball"}}, {"lamp": tiny.point_light((1, 2, 1))},
                                                    tiny.camera((0, 0.5, 3))))
    ms = list(scene.models.values())
    bake = S.bake_scaling(scene, ms, meshes, tmp_path, {}, repeat=1)
    assert bake["identical"] and bake["rays"] == sum(6 * 8 * 8 * 4 * 4 for _ in ms)
    assert bake["task_out_bytes"] == pytest.approx(bake["rays"] * 8 / bake["tasks"])  # 3 + 1 + 4 bytes a ray
    assert bake["modes"]["in_process"]["throughput_vs_in_process"] == 1.0
    bake_to_file(tmp_path / "f.h5", scene.name, {}, ms, meshes)
    layout = read_fields(tmp_path / "f.h5", arrays=False)
    codecs = resolve_codecs(layout, {n: m.codec for n, m in scene.models.items()}, train_size=512)
    comp = S.compress_scaling(tmp_path / "f.h5", layout, codecs, tmp_path, {}, repeat=1)
    assert comp["identical"] and set(comp["modes"]) == {"in_process", "in_process_forked_2"} and comp["tasks"] == 2
    fake = {"modes": {"dask_1": {"rays_per_s": 1e6}}, "bytes_per_ray_moved": 8.0, "task_out_bytes": 8e6, "rays": 1e7,
            "tasks": 10}
    note = S.n_machines_note(fake, {"modes": {}}, cores_per_machine=2)
    assert note["bake"]["link_cap_rays_per_s"] == pytest.approx(125e6 / 8)
    assert note["bake"]["machines_to_saturate_link"] == pytest.approx(125e6 / 8 / 2e6)
