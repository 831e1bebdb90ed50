"""The paper's Table 1 accounting, for the paper's own configurations and for a compressed
container (docs/design.md §6).

Fixed-length accounting (the paper's): raw = rays × 5 B (R, G, B, ratio, depth: 8 bits each;
bytes_per_ray of the model when it differs, e.g. 6 with a 2-byte normal); codebook = K × dim
B; index = N_vectors × ceil(log2 K) bit; total = codebook + index; rate = raw / total;
MB = 10^6 B. Beyond the paper, for a container:

- all-MISS blocks are not coded: the fixed-length index is
  ``coded_vectors × ceil(log2 K) + vectors × 1`` bit (a 1-bit skip map, counted only when the
  model has an all-MISS block at all); with ``depth='side'`` (preset "16") or ``'near'`` the
  depth codes are counted raw (depth_bits/8 B a ray) in the fixed-length index too;
- coded sizes are the bytes actually stored in the container: index_coded_mb = coded index
  streams + coded skip maps; model_mb = frequency table + tree shape; codebook_coded_mb =
  coded codebook; side_mb = coded side (or near-lossless) depth; total_coded_mb = their sum;
- bits_per_index = payload bits / coded vectors; entropy_bits = the zeroth-order entropy of
  that index stream (the limit of a memoryless code);
- psnr_rgb / psnr_diffuse / psnr_depth: PSNR of the decoded 8-bit codes over the hit rays
  (depth: peak 2**depth_bits − 1 on depth codes); psnr_field pools all channels of a ray;
- rendered_psnr is empty unless the caller passes per-model values;
- rendered_loss_db: the rate control's measured loss of the model's rendered pixels against
  its uncompressed fields (lftools.codec.rate; empty without rate control); on the total row
  the scene's: the mean over every frame of the whole-frame PSNR drop, all models compressed.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass

MB = 1e6

COLUMNS = ("object", "slabs", "uv", "st", "raw_mb", "dim", "codewords", "codebook_mb", "index_mb", "total_mb", "rate",
           "index_coded_mb", "model_mb", "total_coded_mb", "rate_coded", "bits_per_index", "entropy_bits",
           "psnr_rgb", "psnr_diffuse", "psnr_depth", "empty_blocks", "rendered_psnr", "train_s", "encode_s", "decode_s",
           "vectors", "codebook_coded_mb", "side_mb", "psnr_field", "coverage_rechosen", "rendered_loss_db", "boundary_mb")
"""Machine-readable columns of the container table (CSV header), the paper's first."""

PAPER_COLUMNS = ("object", "slabs", "uv", "st", "raw_mb", "dim", "codewords", "codebook_mb", "index_mb", "total_mb", "rate",
                 "paper_raw_mb", "paper_codebook_mb", "paper_index_mb", "paper_total_mb", "paper_rate", "consistent", "note")
"""Columns of `lftools table --paper`: the formula accounting of the paper's configuration,
then the values the paper printed, and which printed values the formula does not give."""

LABELS = {"object": "Object", "slabs": "Plane pairs", "uv": "uv", "st": "st", "raw_mb": "Raw (MB)", "dim": "Dim",
          "codewords": "Codewords", "codebook_mb": "Codebook (MB)", "index_mb": "Index (MB)", "total_mb": "Total (MB)",
          "rate": "Rate", "index_coded_mb": "Index coded (MB)", "model_mb": "Model (MB)",
          "total_coded_mb": "Total coded (MB)", "rate_coded": "Rate coded", "bits_per_index": "Bits/index",
          "entropy_bits": "Entropy (bits)", "psnr_rgb": "PSNR RGB", "psnr_diffuse": "PSNR diffuse",
          "psnr_depth": "PSNR depth", "empty_blocks": "Empty blocks", "rendered_psnr": "Rendered PSNR",
          "train_s": "Train (s)", "encode_s": "Encode (s)", "decode_s": "Decode (s)", "vectors": "Vectors",
          "codebook_coded_mb": "Codebook coded (MB)", "side_mb": "Side depth (MB)", "psnr_field": "PSNR field",
          "coverage_rechosen": "Coverage re-chosen", "rendered_loss_db": "Rendered loss (dB)", "boundary_mb": "Boundary (MB)", "paper_raw_mb": "Paper raw", "paper_codebook_mb": "Paper codebook",
          "paper_index_mb": "Paper index", "paper_total_mb": "Paper total", "paper_rate": "Paper rate",
          "consistent": "Consistent", "note": "Note"}


def index_bits(k: int) -> int:
    """Bits of a fixed-length index into K codewords: ceil(log2 K) (0 for K <= 1)."""
    return 0 if k <= 1 else math.ceil(math.log2(k))


# ---------------------------------------------------------------------------------------
# The paper's Table 1


@dataclass(frozen=True)
class PaperRow:
    """One column of the paper's Table 1: configuration and printed values (MB; rate)."""

    object: str
    slabs: int
    uv: tuple
    st: tuple
    dim: int | None  # None: stored raw
    codewords: int | None
    raw_mb: float
    codebook_mb: float | None
    index_mb: float | None
    total_mb: float
    rate: float


PAPER_TABLE1 = (
    PaperRow("Head", 5, (64, 64), (32, 32), 80, 16384, 125.83, 1.37, 2.29, 3.66, 34.4),
    PaperRow("Upper body", 5, (64, 64), (32, 32), 80, 16384, 104.86, 1.31, 2.29, 3.60, 29.1),
    PaperRow("Lower body", 4, (64, 64), (32, 32), 80, 16384, 83.89, 1.31, 1.84, 3.15, 26.6),
    PaperRow("Upper arm", 5, (64, 32), (16, 8), 20, 8192, 5.57, 0.16, 0.49, 0.65, 8.6),
    PaperRow("Forearm & hand", 5, (64, 32), (32, 16), 20, 16384, 21.10, 0.33, 1.84, 2.17, 9.7),
    PaperRow("Thigh", 5, (64, 32), (32, 16), 20, 16384, 21.10, 0.33, 1.84, 2.17, 9.7),
    PaperRow("Crus", 5, (64, 32), (16, 8), 20, 8192, 5.57, 0.16, 0.49, 0.65, 8.6),
    PaperRow("Foot", 6, (16, 16), (16, 16), 20, 4096, 1.97, 0.08, 0.15, 0.23, 8.6),
    PaperRow("Wall", 4, (1024, 512), (1, 1), 16, 16384, 2.10, 0.26, 0.17, 0.43, 4.9),
    PaperRow("Lower column", 4, (512, 64), (1, 1), None, None, 0.13, None, None, 0.13, 1.0),
    PaperRow("Upper column", 4, (32, 32), (16, 16), 20, 8192, 6.55, 0.16, 0.49, 0.65, 10.1),
    PaperRow("Ceiling & floor", 2, (1024, 1024), (1, 1), 16, 16384, 2.10, 0.26, 0.23, 0.49, 4.3),
)
"""Table 1 of the paper as printed (source: the seed text, §4). The Lower column has no
dimension or codewords (stored raw, rate 1). The paper's scene total is the sum of the twelve
printed totals: 17.98 MB."""

PAPER_SCENE_TOTAL_MB = 17.98
"""The paper's §4: "The total size of the light field data of all the objects … is 17.98 MB"."""

RAYS_PER_VECTOR = {80: 16, 20: 4, 16: 4}
"""Rays per vector of the paper's dimensions: 80 = 2×2 uv × 2×2 st × 5 channels; 20 = 2×2 uv
× 5; 16 = 2×2 uv × 4 channels (R, G, B, ratio; the flat parts' constant depth left out)."""


def paper_accounting(row: PaperRow) -> dict:
    """The fixed-length accounting of one paper configuration, next to its printed values.

    rate is computed as the paper evidently did: printed-precision raw over printed-precision
    total (Lower body: 83.89 / 3.15 = 26.6, whereas the unrounded ratio is 26.67)."""
    rays = row.slabs * row.uv[0] * row.uv[1] * row.st[0] * row.st[1]
    raw = rays * 5
    out = {"object": row.object, "slabs": row.slabs, "uv": f"{row.uv[0]}x{row.uv[1]}", "st": f"{row.st[0]}x{row.st[1]}",
           "raw_mb": raw / MB, "dim": row.dim, "codewords": row.codewords}
    if row.dim is None:
        out.update(codebook_mb=0.0, index_mb=0.0, total_mb=raw / MB)
    else:
        vectors = rays // RAYS_PER_VECTOR[row.dim]
        out.update(codebook_mb=row.codewords * row.dim / MB, index_mb=vectors * index_bits(row.codewords) / 8 / MB)
        out["total_mb"] = out["codebook_mb"] + out["index_mb"]
    out["rate"] = round(out["raw_mb"], 2) / round(out["total_mb"], 2)
    printed = {"raw_mb": row.raw_mb, "codebook_mb": row.codebook_mb, "index_mb": row.index_mb, "total_mb": row.total_mb,
               "rate": row.rate}
    out.update({f"paper_{k}": v for k, v in printed.items()})
    bad = []
    for k, v in printed.items():
        if v is None:
            continue
        got = round(out[k], 1 if k == "rate" else 2)
        if abs(got - v) > 1e-9:
            bad.append(f"{k} {got:g} vs printed {v:g}")
    out["consistent"] = not bad
    out["note"] = "; ".join(bad) + (_paper_hint(row) if bad else "")
    return out


def _paper_hint(row: PaperRow) -> str:
    rays = row.uv[0] * row.uv[1] * row.st[0] * row.st[1]
    if abs(round(rays * row.slabs * 5 / MB, 2) - row.raw_mb) > 1e-9:
        for pairs in range(1, 7):
            if abs(round(rays * pairs * 5 / MB, 2) - row.raw_mb) < 1e-9:
                return f" (printed raw = {pairs} plane pairs x 5 B)"
        if abs(round(rays * row.slabs / MB, 2) - row.raw_mb) < 1e-9:
            return " (printed raw = 1 B a ray)"
    return ""


def paper_table() -> list[dict]:
    """The paper's configurations in the accounting columns, plus a total row."""
    rows = [paper_accounting(r) for r in PAPER_TABLE1]
    tot = {"object": "total", "slabs": sum(r["slabs"] for r in rows), "uv": "", "st": "", "dim": None, "codewords": None}
    for k in ("raw_mb", "codebook_mb", "index_mb", "total_mb", "paper_raw_mb", "paper_codebook_mb", "paper_index_mb", "paper_total_mb"):
        tot[k] = sum(r[k] or 0.0 for r in rows)
    tot["rate"] = tot["raw_mb"] / tot["total_mb"]
    tot["paper_rate"] = tot["paper_raw_mb"] / tot["paper_total_mb"]
    tot["consistent"] = all(r["consistent"] for r in rows)
    tot["note"] = f"paper's scene total {PAPER_SCENE_TOTAL_MB} MB = sum of the printed totals"
    return rows + [tot]


# ---------------------------------------------------------------------------------------
# A compressed container's table


def model_row(cm, *, rendered_psnr: float | None = None) -> dict:
    """One row of the table for a lftools.codec.container.CompressedModel (sizes from its blobs)."""
    from lftools.codec.entropy import entropy_bits, unpack_counts

    meta = cm.meta
    first = next(iter(cm.slabs.values())).fields
    rays = sum(cs.fields.slab.rays for cs in cm.slabs.values())
    bpr = 3 + (1 if meta.diffuse_kind == "ratio" else 2) + (1 if first.depth_bits <= 8 else 2)
    raw = rays * bpr
    st = cm.stats
    row = {"object": meta.name, "slabs": len(cm.slabs), "uv": "x".join(map(str, first.slab.uv_res)),
           "st": "x".join(map(str, first.slab.st_res)), "raw_mb": raw / MB, "rendered_psnr": rendered_psnr,
           "train_s": st.get("train_s"), "encode_s": st.get("encode_s"), "decode_s": st.get("decode_s"),
           "psnr_rgb": st.get("psnr_rgb"), "psnr_diffuse": st.get("psnr_diffuse"), "psnr_depth": st.get("psnr_depth"),
           "psnr_field": st.get("psnr_field"), "rendered_loss_db": (st.get("rate_control") or {}).get("loss_db")}
    b = cm.stored_bytes()
    # The boundary codes' lossless stream: in the coded total (what the file stores), not in
    # the paper's fixed-length accounting (total_mb, rate), which has no such data.
    row["boundary_mb"] = b["boundary"] / MB
    if cm.raw:
        coded = raw + b["boundary"]
        row.update(dim=None, codewords=0, codebook_mb=0.0, index_mb=0.0, total_mb=raw / MB, rate=1.0, index_coded_mb=0.0,
                   model_mb=0.0, total_coded_mb=coded / MB, rate_coded=raw / coded, bits_per_index=None, entropy_bits=None,
                   empty_blocks=0, vectors=0, codebook_coded_mb=0.0, side_mb=0.0, coverage_rechosen=0)
        return row
    k, dim = cm.codewords, cm.dim
    vectors = sum(cs.blocks for cs in cm.slabs.values())
    empty = sum(cs.empty for cs in cm.slabs.values())
    coded = vectors - empty
    fixed_bits = coded * index_bits(k) + (vectors if empty else 0)
    if cm.codec.block.depth != "vector":  # side or near depth: counted raw
        fixed_bits += rays * 8 * (1 if first.depth_bits <= 8 else 2)
    # H0 of the indices: from the static model's counts, or as compress measured it (a context model's tables are not the counts)
    h0 = entropy_bits(unpack_counts(cm.counts_blob, k)) if cm.codec.indices == "static" else st.get("entropy_bits")
    total = k * dim + fixed_bits / 8
    total_coded = b["codebook"] + b["tree"] + b["counts"] + b["skip"] + b["index"] + b["side"] + b["boundary"]
    rep = st.get("coverage_repair") or {}
    row.update(dim=dim, codewords=k, codebook_mb=k * dim / MB, index_mb=fixed_bits / 8 / MB, total_mb=total / MB,
               rate=raw / total, index_coded_mb=(b["index"] + b["skip"]) / MB, model_mb=(b["counts"] + b["tree"]) / MB,
               total_coded_mb=total_coded / MB, rate_coded=raw / total_coded,
               bits_per_index=8 * b["index"] / coded if coded else None, entropy_bits=h0,
               empty_blocks=empty, vectors=vectors, codebook_coded_mb=b["codebook"] / MB, side_mb=b["side"] / MB,
               coverage_rechosen=rep.get("rechosen", 0))
    return row


def container_table(cf, *, rendered_psnr: dict | None = None) -> list[dict]:
    """Rows for every model of a CompressedFields, then a total row."""
    import json

    rows = [model_row(cm, rendered_psnr=(rendered_psnr or {}).get(n)) for n, cm in cf.models.items()]
    tot = total_row(rows)
    rc = cf.attrs.get("rate_control")
    tot["rendered_loss_db"] = json.loads(rc)["scene"]["loss_db"] if isinstance(rc, str) else None
    return rows + [tot]


def total_row(rows: list[dict]) -> dict:
    """The scene total: sizes, vectors, blocks and seconds summed; rates of the sums;
    bits_per_index weighted by coded vectors; PSNR left empty (it does not add up)."""
    tot = {"object": "total", "slabs": sum(r["slabs"] for r in rows), "uv": "", "st": "", "dim": None, "codewords": None}
    for k in ("raw_mb", "codebook_mb", "index_mb", "total_mb", "index_coded_mb", "model_mb", "total_coded_mb",
              "codebook_coded_mb", "side_mb", "boundary_mb", "train_s", "encode_s", "decode_s", "empty_blocks", "vectors",
              "coverage_rechosen"):
        vals = [r.get(k) for r in rows if r.get(k) is not None]
        tot[k] = sum(vals) if vals else None
    tot["rate"] = tot["raw_mb"] / tot["total_mb"] if tot["total_mb"] else None
    tot["rate_coded"] = tot["raw_mb"] / tot["total_coded_mb"] if tot["total_coded_mb"] else None
    coded = [(r["vectors"] - r["empty_blocks"], r) for r in rows if r.get("bits_per_index") is not None]
    n = sum(c for c, _ in coded)
    tot["bits_per_index"] = sum(c * r["bits_per_index"] for c, r in coded) / n if n else None
    tot["entropy_bits"] = sum(c * r["entropy_bits"] for c, r in coded) / n if n else None
    return tot


# ---------------------------------------------------------------------------------------
# Formatting


def _fmt(k: str, v, md: bool) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return ("yes" if v else "no") if md else str(int(v))
    if isinstance(v, float):
        if math.isinf(v):
            return "inf"
        if not md:
            return repr(round(v, 6))
        if k in ("rate", "rate_coded", "paper_rate") or k.startswith("psnr") or k == "rendered_psnr":
            return f"{v:.1f}" if k.endswith("rate") or k == "rate_coded" else f"{v:.2f}"
        if k.endswith("_s"):
            return f"{v:.1f}"
        if k in ("bits_per_index", "entropy_bits"):
            return f"{v:.3f}"
        return f"{v:.2f}" if abs(v) >= 0.005 or v == 0 else f"{v:.4f}"
    return str(v)


def format_csv(rows: list[dict], columns=COLUMNS) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(c, r.get(c), False) for c in columns])
    return buf.getvalue()


def format_markdown(rows: list[dict], columns=COLUMNS, *, title: str = "", notes: str = "") -> str:
    lines = [f"# {title}", ""] if title else []
    lines.append("| " + " | ".join(LABELS.get(c, c) for c in columns) + " |")
    lines.append("|" + "|".join("---" if c in ("object", "uv", "st", "note") else "---:" for c in columns) + "|")
    for r in rows:
        cells = [_fmt(c, r.get(c), True) for c in columns]
        if r.get("object") == "total":
            cells = [f"**{x}**" if x else x for x in cells]
        lines.append("| " + " | ".join(cells) + " |")
    if notes:
        lines += ["", notes.strip()]
    return "\n".join(lines) + "\n"


def read_table_csv(text: str) -> list[dict]:
    """Rows of a table CSV (as written by format_csv); numbers parsed, empty cells None."""
    out = []
    for r in csv.DictReader(io.StringIO(text)):
        row = {}
        for k, v in r.items():
            if v == "":
                row[k] = None
                continue
            try:
                row[k] = int(v)
            except ValueError:
                try:
                    row[k] = float(v)
                except ValueError:
                    row[k] = v
        out.append(row)
    return out


TABLE_NOTES = """Sizes in MB = 10^6 B. raw = rays x bytes per ray (5: R, G, B, ratio, depth). Fixed-length
(the paper's accounting): codebook = K x dim B; index = coded blocks x ceil(log2 K) bit + 1 skip bit a
block (all-MISS blocks are not coded); rate = raw / total. Coded: the bytes stored in the container
(ANS-coded indices + zstd skip maps; model = frequency table + tree shape; LZMA-coded codebook).
bits/index: coded payload per coded block, next to the zeroth-order entropy of the index stream.
PSNR on the decoded 8-bit codes over hit rays (depth: on depth codes). Times: seconds on this machine.
Rendered loss: PSNR over the model's pixels on its sample frames from its fields minus from its decoded
fields (rate control, `--max-loss-db`); total: the mean whole-frame PSNR drop over every frame."""
