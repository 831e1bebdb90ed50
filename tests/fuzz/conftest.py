"""The fuzzer's counts (tests/fuzz/test_fuzz.py COUNTS): by input kind, by mutation and by
outcome (ok: a valid object; user: a one-line user error), printed at the end of the run
and written as JSON to $LFTOOLS_FUZZ_RESULTS when it is set (`make fuzz`:
out/fuzz/results.json)."""
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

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
    return {"cases": sum(by_kind.values()), "seconds": round(time.perf_counter() - _T0, 1),
            "examples_setting": mod.TOTAL, "by_kind": dict(sorted(by_kind.items())),
            "by_outcome": dict(sorted(by_outcome.items())), "by_mutation": dict(sorted(by_mutation.items()))}


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    s = summary()
    if s is None:
        return
    tr = terminalreporter
    tr.section("fuzz counts")
    tr.write_line(f"{s['cases']} cases in {s['seconds']} s; by kind {s['by_kind']}; by outcome {s['by_outcome']}")
    for k, n in s["by_mutation"].items():
        tr.write_line(f"  {k:40s} {n:7d}")
    out = os.environ.get("LFTOOLS_FUZZ_RESULTS")
    if out:
        s["exit_status"] = int(exitstatus)
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(s, indent=2) + "\n")
        tr.write_line(f"written to {out}")
