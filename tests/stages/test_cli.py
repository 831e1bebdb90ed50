"""The command line of every stage is derived from its Config: the help lists every field
with its docstring and default, the command lines of README.md and the Makefile parse to the
Config a reader would write by hand, the saved *.config.json keeps its keys, and no stage
imports another stage.

Expected values here come from the documents (README.md, Makefile) and from the stage
options as they were declared by hand before the generator (commit 42c0cee), not from the
generator itself.
"""
from __future__ import annotations

import ast
import dataclasses
import importlib
import json
import re
import shlex
from pathlib import Path

import pytest

from lftools.cli import STAGES, main, parse_args

ROOT = Path(__file__).resolve().parents[2]
S = "out/scenes/benchmark/scene.toml"  # the Makefile's SCENE; README writes SCENE
P = Path


def stage(name):
    return importlib.import_module(f"pipelines.{name}")


def config(stage_name, /, **kw):
    return stage(stage_name).Config(**kw)


# ---------------------------------------------------------------------------------------
# --help


def docstrings(cls) -> dict[str, str]:
    """First line of the string literal under each annotated field of `cls`, read from its
    module's source (independently of pipelines.common.field_docs)."""
    tree = ast.parse(Path(importlib.import_module(cls.__module__).__file__).read_text())
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls.__name__)
    out = {}
    for a, b in zip(node.body, node.body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
            out[a.target.id] = b.value.value.strip().splitlines()[0]
    return out


def squeeze(text: str) -> str:
    return "".join(text.split())  # argparse wraps lines (at spaces and hyphens) to the terminal width


@pytest.mark.parametrize("name", STAGES)
def test_help_lists_every_field_with_its_docstring_and_default(name, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    with pytest.raises(SystemExit) as e:
        main([name, "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    flat = squeeze(text)
    cls = stage(name).Config
    docs = docstrings(cls)
    positional, flags = getattr(cls, "POSITIONAL", ()), getattr(cls, "FLAGS", ())
    for f in dataclasses.fields(cls):
        assert docs.get(f.name), f"{name}.Config.{f.name} has no docstring"
        assert squeeze(docs[f.name]) in flat, (f.name, docs[f.name])
        if f.name in positional:
            assert re.search(rf"^\s+{f.name}\s", text, re.M), f.name
        else:
            assert "--" + f.name.replace("_", "-") in text, f.name
        if f.type in ("bool",) and f.name not in flags:
            assert "--no-" + f.name.replace("_", "-") in text, f.name
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        if default is None or default == [] or f.name in flags:
            continue  # no value to show: the docstring says what none / off means
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else str(default)
        assert squeeze(f"(default: {shown})") in flat, (f.name, shown)


def test_output_has_short_alias_everywhere(capsys):
    for name in STAGES:
        if "output" in {f.name for f in dataclasses.fields(stage(name).Config)}:
            with pytest.raises(SystemExit):
                main([name, "--help"])
            assert "-o OUTPUT, --output OUTPUT" in capsys.readouterr().out, name


# ---------------------------------------------------------------------------------------
# README.md and Makefile command lines

README = [  # (text in README.md, with [..] optional parts; what it parses to with SCENE → S)
    ("lftools scene benchmark -o out/scenes/benchmark", config("scene", name="benchmark", output=P("out/scenes/benchmark"))),
    ("lftools bake SCENE -o out/fields.h5", config("bake", scene=P(S), output=P("out/fields.h5"))),
    ("lftools bake SCENE -o out/fields.h5 --bare-cast", config("bake", scene=P(S), output=P("out/fields.h5"), bare_cast=True)),
    ("lftools compress out/fields.h5 -o out/compressed.h5 --table out/table1",
     config("compress", fields=P("out/fields.h5"), output=P("out/compressed.h5"), table=P("out/table1"))),
    ("lftools render out/fields.h5 SCENE -o out/frames", config("render", container=P("out/fields.h5"), scene=P(S), output=P("out/frames"))),
    ("lftools truth SCENE -o out/truth", config("truth", scene=P(S), output=P("out/truth"))),
    ("lftools verify SCENE --fields out/fields.h5 --compressed out/compressed.h5 -o out/verify --table out/table1",
     config("verify", scene=P(S), fields=P("out/fields.h5"), compressed=P("out/compressed.h5"), output=P("out/verify"),
            table=P("out/table1"))),
    ("lftools render out/fields.h5 SCENE -o out/frames --animation out/frames/animation.webp",
     config("render", container=P("out/fields.h5"), scene=P(S), output=P("out/frames"),
            animation=P("out/frames/animation.webp"))),
    ("lftools table out/compressed.h5", config("table", file=P("out/compressed.h5"))),
    ("lftools info out/compressed.h5", config("info", file=P("out/compressed.h5"))),
    ("lftools info out/compressed.h5 --json", config("info", file=P("out/compressed.h5"), json=True)),
    ("lftools info out/fields.h5", config("info", file=P("out/fields.h5"))),
    ("lftools info out/fields.h5 --json", config("info", file=P("out/fields.h5"), json=True)),
    ("lftools table --paper", config("table", paper=True)),
    ("lftools table --paper --csv", config("table", paper=True, csv=True)),
    ("lftools plan SCENE --target-psnr 33.9 -o out/plan.json --scene-out out/scenes/planned/scene.toml",
     config("plan", scene=P(S), output=P("out/plan.json"), scene_out=P("out/scenes/planned/scene.toml"), target_psnr=33.9)),
    ("lftools resolutions", config("resolutions", scene=P(S), output=P("out/resolutions"))),
    ("lftools bench -o bench", config("bench", output=P("bench"))),
    ("lftools bench --charts-only", config("bench", charts_only=True)),
]
OPTION_LINES = [  # README names these options in prose ("`--sections rd render complexity throughput` picks sections")
    ("lftools bench -o bench --sections rd render", config("bench", output=P("bench"), sections=["rd", "render"])),
    ("lftools bench --sections rd render complexity throughput",
     config("bench", sections=["rd", "render", "complexity", "throughput"])),
]

MAKEFILE = {  # every `$(LF) ...` recipe of the Makefile → what it parses to (PLAN unset)
    "scene benchmark -o out/scenes/benchmark": config("scene", output=P("out/scenes/benchmark")),
    "scene benchmark -o $(dir $(SCENE))": config("scene", output=P("out/scenes/benchmark")),
    "scene benchmark -o $(dir $(PLAN_INPUT))": config("scene", output=P("out/scenes/benchmark")),
    "plan $(PLAN_INPUT) -o out/plan.json --scene-out $(SCENE) --target-psnr $(TARGET_PSNR)":
        config("plan", scene=P(S), output=P("out/plan.json"), scene_out=P(S), target_psnr=33.9),
    "plan $(PLAN_INPUT) -o out/plan.json --scene-out $(PLANNED) --target-psnr $(TARGET_PSNR)":
        config("plan", scene=P(S), output=P("out/plan.json"), scene_out=P("out/scenes/planned/scene.toml"), target_psnr=33.9),
    "bake $(SCENE) -o out/fields.h5": config("bake", scene=P(S), output=P("out/fields.h5")),
    "truth $(SCENE) -o out/truth": config("truth", scene=P(S), output=P("out/truth")),
    "render out/fields.h5 $(SCENE) -o out/frames": config("render", container=P("out/fields.h5"), scene=P(S), output=P("out/frames")),
    "verify $(SCENE) --fields out/fields.h5 --compressed out/compressed.h5 -o out/verify --table out/table1":
        config("verify", scene=P(S), fields=P("out/fields.h5"), compressed=P("out/compressed.h5"), output=P("out/verify"),
               table=P("out/table1")),
    "compress out/fields.h5 -o out/compressed.h5 --table out/table1":
        config("compress", fields=P("out/fields.h5"), output=P("out/compressed.h5"), table=P("out/table1")),
    "table out/compressed.h5": config("table", file=P("out/compressed.h5")),
    "bench -o bench": config("bench", output=P("bench")),
    "stability -o out/stability": config("stability", output=P("out/stability")),
    "export $(EXPORT_INPUT) -o out/export --models head wall":
        config("export", input=P("out/fields.h5"), output=P("out/export"), models=["head", "wall"]),
    "corpus -o out/corpus": config("corpus", output=P("out/corpus")),
}
MAKE_VARS = {"$(dir $(SCENE))": "out/scenes/benchmark/", "$(dir $(PLAN_INPUT))": "out/scenes/benchmark/", "$(SCENE)": S,
             "$(PLAN_INPUT)": S, "$(PLANNED)": "out/scenes/planned/scene.toml", "$(TARGET_PSNR)": "33.9",
             "$(EXPORT_INPUT)": "out/fields.h5"}


def expand_optional(text: str) -> list[str]:
    """'a [b]' → ['a', 'a b'] (README writes optional flags in brackets)."""
    m = re.search(r" \[([^\]]+)\]", text)
    if not m:
        return [text]
    return expand_optional(text[:m.start()] + text[m.end():]) + expand_optional(text[:m.start()] + " " + m.group(1) + text[m.end():])


def test_readme_commands_are_the_ones_tested():
    readme = (ROOT / "README.md").read_text()
    written = {c for snippet in re.findall(r"`([^`]*lftools [a-z]+[^`]*)`", readme) for c in expand_optional(snippet)}
    for cmd, _ in README:
        form = cmd.replace("--target-psnr 33.9", "--target-psnr DB")  # README leaves the number to the reader
        assert form in written, form


@pytest.mark.parametrize("cmd,want", README + OPTION_LINES, ids=[c for c, _ in README + OPTION_LINES])
def test_readme_command_parses_to_config(cmd, want):
    name, _, cfg = parse_args(shlex.split(cmd.replace("SCENE", S))[1:])
    assert cfg == want


def test_makefile_commands_parse_to_config():
    text = (ROOT / "Makefile").read_text()
    assert f"SCENE ?= {S}" in text and "TARGET_PSNR ?= 33.9" in text and "PLANNED ?= out/scenes/planned/scene.toml" in text
    recipes = {line.strip()[len("$(LF) "):] for line in text.splitlines() if line.strip().startswith("$(LF) ")}
    assert recipes == set(MAKEFILE)
    for raw, want in MAKEFILE.items():
        argv = raw
        for k, v in MAKE_VARS.items():
            argv = argv.replace(k, v)
        _, _, cfg = parse_args(shlex.split(argv))
        assert cfg == want, raw


def test_hand_written_options_parse_as_before():
    """Options the hand-written parsers had that no document uses."""
    got = parse_args(["compress", "f.h5", "--table", "", "--codewords", "32", "Cube=0", "--block", "Ball=20", "--workers", "1",
                      "--depth-weight", "2", "--models", "Ball", "Cube"])[2]
    assert got == config("compress", fields=P("f.h5"), table=None, codewords=["32", "Cube=0"], block=["Ball=20"], workers=1,
                         depth_weight=2.0, models=["Ball", "Cube"])
    assert parse_args(["truth", "S", "--half", "--no-png", "--frames", "0", "2"])[2] == \
        config("truth", scene=P("S"), half=True, png=False, frames=[0, 2])
    assert parse_args(["verify", "S", "--no-sheets"])[2] == config("verify", scene=P("S"), sheets=False)
    assert parse_args(["scene", "benchmark", "--resolution", "64", "48", "--frames", "5"])[2] == \
        config("scene", resolution=(64, 48), frames=5)
    assert parse_args(["stability", "--resolution", "32", "24", "--sweeps", "a", "b"])[2] == \
        config("stability", resolution=(32, 24), sweeps=["a", "b"])
    assert parse_args(["table", "t.csv", "--csv"])[2] == config("table", file=P("t.csv"), csv=True)
    assert parse_args(["bench", "--output", "b", "--rd-full-max", "1e3", "--frames", "1", "2"])[2] == \
        config("bench", output=P("b"), rd_full_max=1000.0, frames=[1, 2])
    assert parse_args(["resolutions", "S", "--variants", "paper"])[2] == config("resolutions", scene=P("S"), variants=["paper"])


@pytest.mark.parametrize("argv", [["scene", "nope"], ["scene", "--resolution", "1"], ["bake"], ["info", "f.h5", "--no-json"],
                                  ["render", "f.h5"], ["truth", "S", "--frames"]])
def test_bad_command_lines_are_refused(argv, capsys):
    with pytest.raises(SystemExit) as e:
        parse_args(argv)
    assert e.value.code == 2
    assert "error:" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------
# Provenance

CONFIG_KEYS = {  # the keys of each stage's saved *.config.json "config" (commit 42c0cee; new ones appended after them)
    "scene": ["name", "output", "frames", "resolution"],
    "bake": ["scene", "output", "models", "bare_cast", "scheduler", "workers"],
    "truth": ["scene", "output", "frames", "half", "png", "animation", "animation_fps", "animation_width"],
    "render": ["container", "scene", "output", "interp", "engine", "frames", "half", "animation", "animation_fps",
               "animation_width", "coverage", "pinhole", "cache_mb"],
    "verify": ["scene", "fields", "compressed", "output", "interp", "engine", "frames", "sheets", "table", "page", "charts",
               "coverage", "pinhole"],
    "compress": ["fields", "output", "table", "scene", "models", "block", "codewords", "quantizer", "search", "coder",
                 "depth_weight", "train_size", "beam", "seed", "workers", "scheduler", "max_loss_db", "rate_frames",
                 "rate_trials", "rate_train_size", "coverage", "indices", "boundary_bits", "chunk_blocks", "rate_near_deltas",
                 "depth", "st_block", "min_codewords", "pinhole_exact"],
    "plan": ["scene", "output", "scene_out", "target_psnr", "max_mb", "rounds"],
    "stability": ["output", "sweeps", "resolution", "engine"],
    "bench": ["output", "scene", "fields", "compressed", "work", "sections", "frames", "repeat", "rd_sweep", "rd_codewords",
              "rd_full_max", "train_size", "zstd_levels", "zstd_drop_bits", "webp_qualities", "scales", "interps",
              "numpy_interps", "complexity_levels", "complexity_frames", "complexity_models", "quick_train_size",
              "vq_time_sample", "charts_only", "speed_resolutions", "old_kernel", "scaling_models", "scaling_workers",
              "scaling_train_size", "avif_qualities", "chunk_sizes"],
}


@pytest.mark.parametrize("name", sorted(CONFIG_KEYS))
def test_saved_config_keeps_its_keys(name):
    assert [f.name for f in dataclasses.fields(stage(name).Config)] == CONFIG_KEYS[name]


def test_saved_config_values(tmp_path):
    from pipelines.common import save_config

    save_config(parse_args(["scene", "benchmark", "-o", "out/scenes/benchmark"])[2], tmp_path / "a.json")
    assert json.loads((tmp_path / "a.json").read_text())["config"] == {
        "name": "benchmark", "output": "out/scenes/benchmark", "frames": None, "resolution": None}
    save_config(parse_args(["compress", "out/fields.h5", "--table", ""])[2], tmp_path / "b.json")
    doc = json.loads((tmp_path / "b.json").read_text())
    assert doc["stage"] == "compress" and doc["config"]["table"] is None and doc["config"]["fields"] == "out/fields.h5"


# ---------------------------------------------------------------------------------------
# Stages never import stages


def imported_modules(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in `path`, a module of `package`;
    `from . import x` counts as importing package.x."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module
            if mod == "pipelines":  # from pipelines import x / from . import x: the modules x
                out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, mod))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("import_module", "__import__") \
                and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            out.append((node.lineno, node.args[0].value))
    return out


def test_no_stage_imports_another_stage():
    bad = []
    for path in sorted((ROOT / "pipelines").glob("*.py")):
        for line, mod in imported_modules(path, "pipelines"):
            if mod.startswith("pipelines.") and mod != "pipelines.common":
                bad.append(f"pipelines/{path.name}:{line} imports {mod}")
    assert bad == []


def test_library_does_not_import_the_stages():
    """Only the console script (lftools/cli.py) loads stages."""
    bad = [f"{p.relative_to(ROOT)}:{line} imports {mod}" for p in sorted((ROOT / "lftools").rglob("*.py")) if p.name != "cli.py"
           for line, mod in imported_modules(p, ".".join(p.relative_to(ROOT).with_suffix("").parts[:-1]))
           if mod == "pipelines" or mod.startswith("pipelines.")]
    assert bad == []


def test_import_check_sees_relative_and_absolute_stage_imports(tmp_path):
    """The checker itself, on a module with every form of import of a sibling stage."""
    p = tmp_path / "m.py"
    p.write_text("from . import bake\nfrom .render import x\nimport pipelines.info\nfrom pipelines import verify\n"
                 "from .common import progress\nimportlib.import_module('pipelines.plan')\n")
    mods = {m for _, m in imported_modules(p, "pipelines")}
    assert {"pipelines.bake", "pipelines.render", "pipelines.info", "pipelines.verify", "pipelines.plan",
            "pipelines.common"} <= mods
