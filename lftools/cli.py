"""The `lftools` console script: one subcommand per pipeline stage.

Each stage lives in `pipelines/<name>.py` and exposes `HELP`, `Config`, `POSITIONAL` and
`main(cfg)`; a stage may instead expose `add_arguments(parser)` and `run(namespace)` when its
command line is not a plain config (e.g. `table --paper`).
"""
from __future__ import annotations

import argparse
import importlib
import sys

STAGES = ("scene", "bake", "info", "truth", "render", "verify", "compress", "table", "bench", "stability", "plan",
          "resolutions", "corpus")


def _load(name):
    try:
        return importlib.import_module(f"pipelines.{name}")
    except ModuleNotFoundError as e:
        if e.name == f"pipelines.{name}":
            return None
        raise


def main(argv=None) -> int:
    from pipelines.common import add_config_args, config_from_args

    parser = argparse.ArgumentParser(prog="lftools", description="Light fields of dynamic scenes: bake, compress, render, verify.")
    sub = parser.add_subparsers(dest="stage", required=True)
    mods = {}
    for name in STAGES:
        mod = _load(name)
        if mod is None:
            continue
        mods[name] = mod
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        if hasattr(mod, "add_arguments"):
            mod.add_arguments(p)
        else:
            add_config_args(p, mod.Config, getattr(mod, "POSITIONAL", ()))
            if "output" in mod.Config.__dataclass_fields__:  # `-o` as every stage has it
                p.add_argument("-o", dest="output", type=type(mod.Config.__dataclass_fields__["output"].default),
                               default=argparse.SUPPRESS, help="same as --output")
    ns = parser.parse_args(argv)
    mod = mods[ns.stage]
    from lftools.errors import USER_ERRORS

    try:
        if hasattr(mod, "run"):
            return int(mod.run(ns) or 0)
        return int(mod.main(config_from_args(mod.Config, ns)) or 0)
    except USER_ERRORS as e:
        print(f"lftools {ns.stage}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lftools {ns.stage}: interrupted; outputs already written are complete, none is half-written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
