"""Fuzz every file reader at length (the suite runs a seeded sample: tests/io/test_fuzz_readers.py).

    python benchmarks/fuzz_readers.py --cases-per-reader 1000 --seeds 0,1,2

Runs ``benchmarks/_fuzz_cases.py`` in a subprocess per seed (address-space limit and per-case alarm
inside), prints the number of cases, how many loaded / were refused with a FormatError, every
failure (reader, strategy, outcome, the first input bytes) and the cases per second. Exit status 1
if any case failed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ENGINE = os.path.join(HERE, "_fuzz_cases.py")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases-per-reader", type=int, default=1000)
    ap.add_argument("--seeds", default="0", help="comma-separated seeds, one run each")
    ap.add_argument("--only", default="", help="readers whose name contains this")
    a = ap.parse_args()
    total = {"cases": 0, "loaded": 0, "format_errors": 0, "failures": 0, "seconds": 0.0}
    for seed in [int(x) for x in a.seeds.split(",")]:
        out = subprocess.run([sys.executable, ENGINE, "--cases-per-reader", str(a.cases_per_reader),
                              "--seed", str(seed), "--only", a.only], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True, check=False)
        if out.returncode != 0:
            print(f"seed {seed}: the fuzz process died with status {out.returncode}")
            return 1
        s = json.loads(out.stdout.strip().splitlines()[-1])
        for f in s["failures"]:
            print(f"FAIL seed {seed} {f['reader']} case {f['case']} ({f['strategy']}): {f['outcome']} "
                  f"[input {f['input_head']}]")
        print(f"seed {seed}: {s['readers']} readers, {s['cases']} cases: {s['loaded']} loaded, "
              f"{s['format_errors']} FormatError, {len(s['failures'])} failures, {s['seconds']:.1f} s")
        for k in ("cases", "loaded", "format_errors", "seconds"):
            total[k] += s[k]
        total["failures"] += len(s["failures"])
    print(f"total: {total['cases']} cases, {total['loaded']} loaded, {total['format_errors']} FormatError, "
          f"{total['failures']} failures ({total['cases'] / max(total['seconds'], 1e-9):.0f} cases/s)")
    return 1 if total["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
