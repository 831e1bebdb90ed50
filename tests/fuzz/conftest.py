"""The fuzzer's counts (tests/fuzz/test_fuzz.py COUNTS): by input kind, by mutation and by
outcome (ok: a valid object; user: a one-line user error; checksum: a one-line user error
from the whole-file checksum, before HDF5 parsed anything) and cases/s, printed at the end of the run
and written as JSON to $LFTOOLS_FUZZ_RESULTS when it is set (`make fuzz`:
out/fuzz/results.json; formats/reports.md)."""
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

from lftools.atomic import atomic_write_text

_T0 = time.perf_counter()


def summary() -> dict | None:
    mod = sys.modules.get("test_fuzz")
    if mod is None or not mod.COUNTS:
        return None
    by_kind, by_mutation, by_outcome = Counter(), Counter(), Counter()
    for (kind, mutation, outcome), n in mod.COUNTS.items():
        by_kind[kind] += n
        by_mutation[f"{kind}/{mutation}"] += n
        by_outcome[f"{kind}/{outcome}"] += n
    seconds, cases = time.perf_counter() - _T0, sum(by_kind.values())
    return {"format": "lftools-fuzz", "version": 1, "cases": cases, "seconds": round(seconds, 1), "cases_per_second": round(cases / seconds, 2),
            "load_average": [round(x, 2) for x in os.getloadavg()],
            "examples_setting": mod.TOTAL, "by_kind": dict(sorted(by_kind.items())),
            "by_outcome": dict(sorted(by_outcome.items())), "by_mutation": dict(sorted(by_mutation.items()))}


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    s = summary()
    if s is None:
        return
    tr = terminalreporter
    tr.section("fuzz counts")
    tr.write_line(f"{s['cases']} cases in {s['seconds']} s ({s['cases_per_second']}/s, load {s['load_average']}); "
                  f"by kind {s['by_kind']}; by outcome {s['by_outcome']}")
    for k, n in s["by_mutation"].items():
        tr.write_line(f"  {k:40s} {n:7d}")
    out = os.environ.get("LFTOOLS_FUZZ_RESULTS")
    if out:
        s["exit_status"] = int(exitstatus)
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(Path(out), json.dumps(s, indent=2, allow_nan=False) + "\n")
        tr.write_line(f"written to {out}")
