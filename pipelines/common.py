"""What every stage shares: the command line derived from a Config dataclass, provenance,
progress bars.

A stage declares each option once, as a field of its `Config` dataclass with a one-line
docstring under it; `add_config_args` turns the fields into arguments:

- a field is an option ``--name-with-dashes`` (its docstring's first line and its default are
  the help), or a positional argument when the class lists it in ``POSITIONAL`` (optional on
  the command line when the field has a default);
- ``list[T]`` takes one or more values, ``tuple[T, T]`` exactly that many, ``Literal[...]``
  gives the choices; for ``X | None`` an empty string means None (``--table ''``: no table);
- ``bool`` is a ``--name/--no-name`` pair, or a plain ``--name`` switch when the class lists
  it in ``FLAGS``;
- short aliases: ``SHORT`` below (``-o`` for ``--output`` in every stage), plus the class's
  own ``SHORT`` mapping; ``METAVAR`` names the values of a tuple (``{"resolution": ("W", "H")}``).

A stage that writes declares its outputs in ``OUTPUTS`` (field name → ``"file"``, ``"folder"``
or ``"stem"``, a stem being STEM.md and STEM.csv); `check_outputs` checks them all before the
stage's work starts (lftools.atomic.check_output_path), and lftools.cli calls it.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import sys
import time
import types
import typing
from pathlib import Path

from lftools import __version__
from lftools.atomic import atomic_write_text, check_output_path

OUTPUT_KINDS = ("file", "folder", "stem")
"""How a Config's OUTPUTS entry is written: one file, files in a folder, STEM.md and STEM.csv."""
STEM_SUFFIXES = (".md", ".csv")
"""The files of a "stem" output (Table 1: lftools.codec.table)."""

SHORT = {"output": "-o"}
"""Short aliases every stage shares (field name → flag); a Config's own SHORT adds to them."""


def field_docs(cls) -> dict[str, str]:
    """The first line of the docstring written under each dataclass field."""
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


def field_default(f: dataclasses.Field):
    """The field's default (its factory called), or dataclasses.MISSING when it has none."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def shown_default(value) -> str | None:
    """How the help shows a default: lists as their values joined by spaces; nothing for a
    field without one, None or an empty list (the docstring says what that means)."""
    if value is None or value is dataclasses.MISSING:
        return None
    if isinstance(value, (list, tuple)):
        return " ".join(map(str, value)) if value else None
    return str(value)


def _strip_none(typ):
    """(type without None, whether None was allowed) for `X | None` / Optional[X]."""
    if typing.get_origin(typ) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"a config field may be X or X | None, not {typ}")
        return args[0], True
    return typ, False


def _converter(item, optional: bool):
    conv = {Path: Path, int: int, float: float, str: str}.get(item)
    if conv is None:
        raise TypeError(f"no command-line conversion for {item!r}")
    if not optional:
        return conv

    def or_none(text: str):
        return None if text == "" else conv(text)

    or_none.__name__ = conv.__name__  # argparse names the type in its error messages
    return or_none


def add_config_args(parser: argparse.ArgumentParser, cls) -> None:
    """One argument per field of the dataclass `cls` (see the module docstring)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    positional, flags = tuple(getattr(cls, "POSITIONAL", ())), tuple(getattr(cls, "FLAGS", ()))
    short, metavars = {**SHORT, **getattr(cls, "SHORT", {})}, dict(getattr(cls, "METAVAR", {}))
    for what, given in (("POSITIONAL", positional), ("FLAGS", flags), ("METAVAR", metavars),
                        ("SHORT", getattr(cls, "SHORT", {})), ("OUTPUTS", getattr(cls, "OUTPUTS", {}))):
        unknown = [n for n in given if n not in names]
        if unknown:
            raise TypeError(f"{cls.__module__}.{cls.__qualname__}.{what} names no field {unknown[0]!r}")
    odd = {n: k for n, k in getattr(cls, "OUTPUTS", {}).items() if k not in OUTPUT_KINDS}
    if odd:
        raise TypeError(f"{cls.__module__}.{cls.__qualname__}.OUTPUTS: kinds are {OUTPUT_KINDS}, not {odd}")
    for f in dataclasses.fields(cls):
        where = f"{cls.__qualname__}.{f.name}"
        typ, optional = _strip_none(hints[f.name])
        default = field_default(f)
        help_ = docs.get(f.name, "")
        flag = "--" + f.name.replace("_", "-")
        if typ is bool:
            if f.name in positional:
                raise TypeError(f"{where}: a bool cannot be positional")
            if f.name in flags:
                if default is not False:
                    raise TypeError(f"{where}: a switch in FLAGS must default to False")
                parser.add_argument(flag, dest=f.name, action="store_true", help=_escape(help_))
            else:
                parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=default is True,
                                    help=_escape(_with_default(help_, default)))
            continue
        if f.name in flags:
            raise TypeError(f"{where}: FLAGS are for bool fields")
        kw = {}
        origin, item = typing.get_origin(typ), typ
        if origin is list:
            item, kw["nargs"] = typing.get_args(typ)[0], "+"
        elif origin is tuple:
            args = typing.get_args(typ)
            if len(set(args)) != 1 or Ellipsis in args:
                raise TypeError(f"{where}: only tuples of one type and a fixed length")
            item, kw["nargs"] = args[0], len(args)
        if typing.get_origin(item) is typing.Literal:
            kw["choices"] = typing.get_args(item)
            item = type(kw["choices"][0])
            if f.name in positional:  # the name, not {a,b}, heads its help line; the choices follow
                kw.setdefault("metavar", f.name)
                help_ += " (one of: " + ", ".join(map(str, kw["choices"])) + ")"
        kw["type"] = _converter(item, optional)
        if f.name in metavars:
            kw["metavar"] = tuple(metavars[f.name]) if "nargs" in kw else metavars[f.name]
        kw["help"] = _escape(_with_default(help_, default))
        if f.name in positional:
            if default is not dataclasses.MISSING:
                kw["nargs"] = "*" if "nargs" in kw else "?"
                kw["default"] = default
            parser.add_argument(f.name, **kw)
            continue
        if default is dataclasses.MISSING:
            kw["required"] = True
        else:
            kw["default"] = default
        parser.add_argument(*((short[f.name], flag) if f.name in short else (flag,)), dest=f.name, **kw)


def _with_default(help_: str, default) -> str:
    shown = shown_default(default)
    return help_ if shown is None else f"{help_} (default: {shown})".lstrip()


def _escape(help_: str) -> str:
    return help_.replace("%", "%%")  # argparse formats help strings with %


def config_from_args(cls, ns: argparse.Namespace):
    """The Config of a parsed command line (argparse gives lists: tuple fields become tuples)."""
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        v = getattr(ns, f.name)
        if typing.get_origin(_strip_none(hints[f.name])[0]) is tuple and isinstance(v, list):
            v = tuple(v)
        values[f.name] = v
    return cls(**values)


def output_paths(cfg) -> list[tuple[Path, bool]]:
    """(path, is a folder) of every output a stage's Config names (its class's OUTPUTS; a
    None or empty value writes nothing): a stem gives its STEM.md and STEM.csv."""
    out = []
    for name, kind in getattr(type(cfg), "OUTPUTS", {}).items():
        value = getattr(cfg, name)
        if value is None:
            continue
        if kind == "stem":
            out += [(Path(value).with_suffix(x), False) for x in STEM_SUFFIXES]
        else:
            out.append((Path(value), kind == "folder"))
    return out


def check_outputs(cfg) -> None:
    """Refuse, before the stage's work, any output of `cfg` that cannot be written: an
    OutputError naming the path (lftools.atomic.check_output_path)."""
    for path, folder in output_paths(cfg):
        check_output_path(path, folder=folder)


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
