"""Stage `table`: print Table 1 — the paper's configurations (`--paper`), or the table of a
compressed container or of a table CSV written by `lftools compress`."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

HELP = "print Table 1: the paper's accounting (--paper) or a compressed container's / table CSV's"


@dataclass
class Config:
    POSITIONAL = ("file",)
    FLAGS = ("paper", "csv")

    file: Path | None = None
    """Compressed container (.h5) or table CSV (not with --paper)."""
    paper: bool = False
    """The paper's configurations: formula accounting next to the printed values."""
    csv: bool = False
    """Print CSV (machine-readable column names) instead of Markdown."""


def main(cfg: Config) -> int:
    from lftools.errors import ConfigError
    from lftools.codec.table import (COLUMNS, PAPER_COLUMNS, TABLE_NOTES, container_table, format_csv, format_markdown,
                               paper_table, read_table_csv)

    if cfg.paper:
        if cfg.file is not None:
            raise ConfigError("--paper prints the paper's own configurations; give no file with it")
        rows, cols = paper_table(), PAPER_COLUMNS
        title, notes = "Table 1 of the paper: the fixed-length accounting of its configurations", (
            "raw = plane pairs x uv x st x 5 B; codebook = K x dim B; index = vectors x ceil(log2 K) bit "
            "(rays per vector: 16 for dim 80, 4 for 20 and 16); rate = raw / total at the printed precision. "
            "'Consistent' = every printed value follows from the printed configuration.")
    else:
        if cfg.file is None:
            raise ConfigError("give a compressed container or a table CSV, or --paper")
        if cfg.file.suffix == ".csv":
            rows, cols = read_table_csv(cfg.file.read_text()), COLUMNS
        else:
            from lftools.codec.container import read_compressed

            rows, cols = container_table(read_compressed(cfg.file)), COLUMNS
        title, notes = f"Table 1: {cfg.file.name}", TABLE_NOTES
    print(format_csv(rows, cols) if cfg.csv else format_markdown(rows, cols, title=title, notes=notes), end="")
    return 0
