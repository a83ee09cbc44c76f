"""What a new process pays before its first disparity, per runtime, with the export cache already warm.

    python benchmarks/bench_first_call.py [--size 256x512] [--runtimes torch,onnxruntime,openvino]
        [--repeats 2] [--threads 2] [--cache-dir DIR]

The model is the shipped default on a generated pair (no benchmark image). A preparation process fills the
cache (export, conversion, OpenVINO's compiled blobs) first, so the timed processes only load. Then, per
runtime, in turns (A/B interleaved, best of ``--repeats``):

* a new Python process opening a :class:`monsterpp.Predictor` and calling it three times: its first call
  (which opens the graphs) against the better of its later calls, and the difference;
* the whole command ``monsterpp predict --left L --right R`` on one pair, wall time against eager's
  (``--runtime torch``) in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _args import size_arg

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import monsterpp
a = json.loads(sys.argv[1])
p = monsterpp.Predictor("default", runtime=a["runtime"], threads=a["threads"])
rng = np.random.default_rng(0)
h, w = a["size"]
left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
right = np.roll(left, -8, axis=1)
t1 = time.perf_counter()
calls = []
for _ in range(3):
    t = time.perf_counter()
    p(left, right)
    calls.append(time.perf_counter() - t)
print(json.dumps({"open_s": t1 - t0, "first_s": calls[0], "later_s": min(calls[1:])}))
"""


def _env(cache: str, threads: int) -> dict:
    return dict(os.environ, MONSTERPP_CACHE=cache, OMP_NUM_THREADS=str(threads), PYTHONPATH=str(ROOT / "src"))


def _calls(runtime: str, size, threads: int, cache: str) -> dict:
    res = subprocess.run([sys.executable, "-c", _CHILD, json.dumps({"runtime": runtime, "size": size,
                                                                     "threads": threads})],
                         capture_output=True, text=True, env=_env(cache, threads))
    if res.returncode != 0:
        raise SystemExit(f"{runtime}: {(res.stderr.strip().splitlines() or ['failed'])[-1]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _predict(runtime: str, pair, threads: int, cache: str, out: str) -> float:
    cmd = [sys.executable, "-m", "monsterpp", "predict", "--left", pair[0], "--right", pair[1], "--runtime", runtime,
           "--threads", str(threads), "--out", out]
    t = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=_env(cache, threads))
    wall = time.perf_counter() - t
    if res.returncode != 0:
        raise SystemExit(f"predict --runtime {runtime}: {(res.stderr.strip().splitlines() or ['failed'])[-1]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=size_arg, default=(256, 512), help="HxW of the pair (default 256x512)")
    ap.add_argument("--runtimes", default="torch,onnxruntime,openvino")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cache-dir", help="the state folder ($MONSTERPP_CACHE; default: a new temporary one)")
    args = ap.parse_args()
    runtimes = args.runtimes.split(",")
    if "torch" not in runtimes:
        runtimes.insert(0, "torch")  # the baseline of every ratio
    h, w = args.size

    import numpy as np

    from monsterpp.data.scenes import render_rich_pair
    from monsterpp.io.formats import write_image

    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache_dir or str(Path(tmp) / "state")
        r = render_rich_pair(h, w, seed=9_300_000, max_disp=min(64.0, w / 5))
        pair = (str(Path(tmp) / "left.png"), str(Path(tmp) / "right.png"))
        write_image(pair[0], r["left"])
        write_image(pair[1], np.ascontiguousarray(r["right"]))
        for rt in runtimes:  # fill the cache (and show the licence notice) outside the timed runs
            _calls(rt, [h, w], args.threads, cache)
            _predict(rt, pair, args.threads, cache, str(Path(tmp) / "out"))
        calls = {rt: [] for rt in runtimes}
        walls = {rt: [] for rt in runtimes}
        for _ in range(args.repeats):
            for rt in runtimes:
                calls[rt].append(_calls(rt, [h, w], args.threads, cache))
                walls[rt].append(_predict(rt, pair, args.threads, cache, str(Path(tmp) / "out")))
    cpu = sorted({f for f in ("avx2", "avx512_bf16", "amx_bf16") if f in Path("/proc/cpuinfo").read_text()}) \
        if Path("/proc/cpuinfo").exists() else []
    print(f"bench_first_call: default model, {h}x{w}, {args.threads} threads, best of {args.repeats}, "
          f"cache warm; CPU flags: {' '.join(cpu)}")
    print(f"{'runtime':<12} {'open s':>7} {'first s':>8} {'later s':>8} {'first - later':>14} "
          f"{'predict 1 pair s':>17} {'x eager':>8}")
    base = min(walls["torch"])
    for rt in runtimes:
        best = min(calls[rt], key=lambda c: c["first_s"])
        later = min(c["later_s"] for c in calls[rt])
        wall = min(walls[rt])
        print(f"{rt:<12} {best['open_s']:>7.2f} {best['first_s']:>8.2f} {later:>8.2f} "
              f"{best['first_s'] - later:>+14.2f} {wall:>17.2f} {wall / base:>8.2f}")


if __name__ == "__main__":
    main()
