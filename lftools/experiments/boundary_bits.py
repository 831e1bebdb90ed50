"""What the boundary codes cost in the compressed container at fewer bits (compress
`--boundary-bits`):

    python -m lftools.experiments.boundary_bits [FIELDS] [--bits 8 6 5 4]

Per model and in total, the bytes of its slabs' boundary streams as the compressed
container stores them (zstd, `lftools.codec.container.boundary_blob`) with the codes
requantized to each number of bits (`lftools.fields.boundary.requantize_boundary`). MB =
10^6 B. What the bits cost in rendered quality is docs/edges-study.md §4's sweep.
"""
from __future__ import annotations

import argparse
from pathlib import Path

FIELDS = Path("out/fields.h5")


def boundary_bytes(fields, bits: tuple) -> dict:
    """{model: {bits: stored bytes}} of every model's boundary streams at each of `bits`."""
    from lftools.codec.container import boundary_blob, with_boundary_bits

    return {n: {b: sum(len(boundary_blob(sf)) for sf in with_boundary_bits(mf, b).slabs.values()) for b in bits}
            for n, mf in fields.models.items()}


def main(argv=None) -> int:
    from lftools.fields.container import read_fields

    ap = argparse.ArgumentParser(prog="python -m lftools.experiments.boundary_bits", description=__doc__.split("\n\n")[0])
    ap.add_argument("fields", nargs="?", type=Path, default=FIELDS)
    ap.add_argument("--bits", type=int, nargs="+", default=[8, 6, 5, 4])
    args = ap.parse_args(argv)
    sizes = boundary_bytes(read_fields(args.fields), tuple(args.bits))
    print("| model | " + " | ".join(f"{b} bits (MB)" for b in args.bits) + " |")
    print("|---|" + "---:|" * len(args.bits))
    for n, row in list(sizes.items()) + [("**total**", {b: sum(r[b] for r in sizes.values()) for b in args.bits})]:
        print(f"| {n} | " + " | ".join(f"{row[b] / 1e6:.3f}" for b in args.bits) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
