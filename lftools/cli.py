"""The `lftools` console script: one subcommand per pipeline stage.

Each stage lives in `pipelines/<name>.py` and exposes `HELP`, `Config` (a dataclass whose
fields each carry a one-line docstring) and `main(cfg)`; the subcommand's arguments are
derived from `Config` by `pipelines.common.add_config_args`.
"""
from __future__ import annotations

import argparse
import importlib
import sys

STAGES = ("scene", "bake", "info", "truth", "render", "verify", "compress", "table", "bench", "stability", "plan",
          "resolutions", "export", "corpus")


def _load(name):
    try:
        return importlib.import_module(f"pipelines.{name}")
    except ModuleNotFoundError as e:
        if e.name == f"pipelines.{name}":
            return None
        raise


def build_parser(only: str | None = None) -> tuple[argparse.ArgumentParser, dict]:
    """The `lftools` parser and the stage modules it knows (name → module); `only`: just
    that stage's subcommand (a command line naming a stage imports no other stage module:
    `lftools bake` refuses an impossible scene well within a second)."""
    from pipelines.common import add_config_args

    parser = argparse.ArgumentParser(prog="lftools", description="Light fields of dynamic scenes: bake, compress, render, verify.")
    sub = parser.add_subparsers(dest="stage", required=True)
    mods = {}
    for name in (only,) if only in STAGES else STAGES:
        mod = _load(name)
        if mod is None:
            continue
        mods[name] = mod
        add_config_args(sub.add_parser(name, help=mod.HELP, description=mod.HELP), mod.Config)
    return parser, mods


def parse_args(argv=None):
    """(stage name, stage module, its Config) of a command line; argparse exits on a bad one."""
    from pipelines.common import config_from_args

    args = sys.argv[1:] if argv is None else list(argv)
    parser, mods = build_parser(args[0] if args else None)
    ns = parser.parse_args(args)
    mod = mods[ns.stage]
    return ns.stage, mod, config_from_args(mod.Config, ns)


def main(argv=None) -> int:
    stage, mod, cfg = parse_args(argv)
    from lftools.errors import USER_ERRORS
    from pipelines.common import check_outputs

    try:
        check_outputs(cfg)  # before any work: a path that cannot be written is refused now
        return int(mod.main(cfg) or 0)
    except USER_ERRORS as e:
        print(f"lftools {stage}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lftools {stage}: interrupted; outputs already written are complete, none is half-written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
