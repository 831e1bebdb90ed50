"""What every stage shares: argparse from a Config dataclass, provenance, progress bars."""
from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import sys
import time
import typing
from pathlib import Path

from lftools import __version__
from lftools.atomic import atomic_write_text


def field_docs(cls) -> dict[str, str]:
    """The one-line docstring written under each dataclass field."""
    try:
        tree = ast.parse(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    docs, body = {}, tree.body[0].body
    for a, b in zip(body, body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and isinstance(b, ast.Expr) \
                and isinstance(getattr(b, "value", None), ast.Constant) and isinstance(b.value.value, str):
            docs[a.target.id] = b.value.value.strip().splitlines()[0]
    return docs


def add_config_args(parser: argparse.ArgumentParser, cls, positional: tuple = ()) -> None:
    """Options --name for every field of `cls` (positional for the names in `positional`)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        typ = hints[f.name]
        help_ = docs.get(f.name, "")
        if f.name in positional:
            parser.add_argument(f.name, type=_scalar(typ), help=help_)
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        flag = "--" + f.name.replace("_", "-")
        if typ is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=help_)
        elif typing.get_origin(typ) in (list, tuple):
            parser.add_argument(flag, nargs="+", type=_scalar(typing.get_args(typ)[0]), default=default, help=f"{help_} (default {default})")
        else:
            parser.add_argument(flag, type=_scalar(typ), default=default, help=f"{help_} (default {default})")


def _scalar(typ):
    if typing.get_origin(typ) is typing.Union or type(typ).__name__ == "UnionType":
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        typ = args[0]
    return {Path: Path, int: int, float: float, str: str}.get(typ, str)


def config_from_args(cls, ns: argparse.Namespace):
    return cls(**{f.name: getattr(ns, f.name) for f in dataclasses.fields(cls)})


def save_config(cfg, path, **extra) -> None:
    """Write the resolved config (plus tool version and `extra`) as JSON, atomically."""
    doc = {"stage": type(cfg).__module__.rsplit(".", 1)[-1], "tool": f"lftools {__version__}",
           "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
           "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(cfg).items()}, **extra}
    atomic_write_text(path, json.dumps(doc, indent=2, default=str) + "\n")


def progress(iterable=None, *, total=None, desc="", unit="it", **kw):
    """A tqdm bar on stderr over `iterable` or up to `total` (quiet when LFTOOLS_QUIET is set)."""
    import os

    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, unit_scale=True, dynamic_ncols=True, file=sys.stderr,
                disable=bool(os.environ.get("LFTOOLS_QUIET")), **kw)
