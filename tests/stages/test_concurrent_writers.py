"""Two bakes writing the same output at once leave one complete file, never a mix.

Each writer builds its file under a private temporary name and renames it over the target
(lftools.atomic), so the target is always exactly one writer's whole output. The expected
bytes come from baking each scene alone; the two scenes differ (uv resolution), so a file
stitched from both would match neither.
"""
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LF = ROOT / ".venv" / "bin" / "lftools"
EXAMPLE = ROOT / "formats" / "examples" / "scene.toml"


def scene_with_uv(tmp_path, uv: int) -> Path:
    text = EXAMPLE.read_text().replace("uv = [32, 32]", f"uv = [{uv}, {uv}]", 1)
    assert f"uv = [{uv}, {uv}]" in text
    path = tmp_path / f"scene_uv{uv}.toml"
    path.write_text(text)
    return path


def test_two_bakes_racing_for_one_output_leave_one_whole_file(tmp_path):
    scenes = [scene_with_uv(tmp_path, 32), scene_with_uv(tmp_path, 48)]
    alone = []
    for i, s in enumerate(scenes):
        out = tmp_path / f"alone{i}.h5"
        subprocess.run([LF, "bake", s, "-o", out], check=True, capture_output=True)
        alone.append(out.read_bytes())
    assert alone[0] != alone[1]

    target = tmp_path / "race" / "fields.h5"
    for _ in range(3):
        procs = [subprocess.Popen([LF, "bake", s, "-o", target], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
                 for s in scenes]
        for p in procs:
            _, err = p.communicate(timeout=300)
            assert p.returncode == 0, err.decode()[-1000:]
        assert target.read_bytes() in alone
        assert not [p.name for p in target.parent.iterdir() if p.suffix == ".tmp"]
