"""Stage `table`: print Table 1 — the paper's configurations (`--paper`), or the table of a
compressed container or of a table CSV written by `lftools compress`."""
from __future__ import annotations

from pathlib import Path

HELP = "print Table 1: the paper's accounting (--paper) or a compressed container's / table CSV's"


def add_arguments(p):
    p.add_argument("file", type=Path, nargs="?", default=None, help="compressed container (.h5) or table CSV (not with --paper)")
    p.add_argument("--paper", action="store_true", help="the paper's configurations: formula accounting next to the printed values")
    p.add_argument("--csv", action="store_true", help="print CSV (machine-readable column names) instead of Markdown")


def run(ns):
    from lftools.errors import ConfigError
    from lftools.codec.table import (COLUMNS, PAPER_COLUMNS, TABLE_NOTES, container_table, format_csv, format_markdown,
                               paper_table, read_table_csv)

    if ns.paper:
        if ns.file is not None:
            raise ConfigError("--paper prints the paper's own configurations; give no file with it")
        rows, cols = paper_table(), PAPER_COLUMNS
        title, notes = "Table 1 of the paper: the fixed-length accounting of its configurations", (
            "raw = plane pairs x uv x st x 5 B; codebook = K x dim B; index = vectors x ceil(log2 K) bit "
            "(rays per vector: 16 for dim 80, 4 for 20 and 16); rate = raw / total at the printed precision. "
            "'Consistent' = every printed value follows from the printed configuration.")
    else:
        if ns.file is None:
            raise ConfigError("give a compressed container or a table CSV, or --paper")
        if ns.file.suffix == ".csv":
            rows, cols = read_table_csv(ns.file.read_text()), COLUMNS
        else:
            from lftools.codec.container import read_compressed

            rows, cols = container_table(read_compressed(ns.file)), COLUMNS
        title, notes = f"Table 1: {ns.file.name}", TABLE_NOTES
    print(format_csv(rows, cols) if ns.csv else format_markdown(rows, cols, title=title, notes=notes), end="")
    return 0
