"""A non-editable install works: a wheel built from the checkout, installed into a fresh
virtual environment, bakes the golden example scene with nothing from the checkout on its path.

The dependencies are borrowed from the running environment's site-packages through a `.pth`
line (a `.pth` in a directory named by another `.pth` is not processed, so the checkout's
editable-install hook stays out); `lftools` itself must come from the wheel.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parents[1]


def run(*argv, cwd):
    # PYTHONPATH (a developer's checkout) would put the source tree ahead of the wheel
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([str(a) for a in argv], cwd=cwd, capture_output=True, text=True, timeout=600, env=env)


def test_wheel_installs_and_bakes_the_example(tmp_path):
    wheels = tmp_path / "wheels"
    r = run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", wheels, ROOT, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = wheels.glob("lftools-*.whl")

    venv = tmp_path / "venv"
    r = run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    py = venv / "bin" / "python"
    site = Path(run(py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=tmp_path).stdout.strip())
    (site / "borrowed-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    r = run(sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "-q", wheel, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]

    where = run(py, "-c", "import json, lftools, lftools.scene.model as m; "
                "print(json.dumps([lftools.__file__, str(m.SCHEMA_PATH), m.SCHEMA_PATH.is_file()]))", cwd=tmp_path)
    assert where.returncode == 0, where.stderr
    pkg_file, schema, schema_is_file = json.loads(where.stdout)
    assert Path(pkg_file).is_relative_to(venv) and Path(schema).is_relative_to(venv) and schema_is_file

    out = tmp_path / "fields.h5"
    r = run(venv / "bin" / "lftools", "bake", ROOT / "formats" / "examples" / "scene.toml", "-o", out, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    with h5py.File(out) as f:
        assert f.attrs["format"] == "lftools-fields" and set(f["models"]) == {"ball", "ground"}
