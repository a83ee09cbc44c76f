"""ROS bag throughput: frames per second of ``monsterpp predict --bag ... --out-bag ...`` on a generated bag,
in one process and sharded over 1 and 2 torchrun ranks (one CPU thread each).

It writes a ROS 1 bag of ``--pairs`` textured stereo pairs with ``camera_info`` (or ROS 2 with
``--kind ros2-mcap`` / ``ros2-sqlite3``), then times three runs of the real command line, each as its
own process so start-up is included the way a user pays it:

* ``1 process``: ``python -m monsterpp predict --bag ... --out-bag ...`` (one thread);
* ``torchrun 1``: ``torchrun --nproc_per_node 1 -m monsterpp predict ...`` (one thread);
* ``torchrun 2``: ``torchrun --nproc_per_node 2 -m monsterpp predict ...`` (one thread per rank).

Per run it prints the wall time, pairs per second over the whole command, and the speed-up of 2 ranks
over 1. The output bags of the three runs are checked to hold one disparity message per pair. Times
mean something on an otherwise idle machine only; compare them as ratios within one run.

    python benchmarks/bench_bags.py --weights W [--pairs 32] [--height 256 --width 320] [--iters 4]
                                    [--kind ros1|ros2-mcap|ros2-sqlite3] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List

REPO = Path(__file__).resolve().parents[1]


def _env(threads: int) -> Dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env["OMP_NUM_THREADS"] = str(threads)
    env["MONSTERPP_THREADS"] = str(threads)
    for k in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "LOCAL_WORLD_SIZE"):
        env.pop(k, None)
    return env


def _count_disparities(path: str) -> int:
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)]) as r:
        return sum(1 for c, _, _ in r.messages() if c.topic.endswith("/disparity"))


def main(argv: List[str] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--weights", default=str(REPO / "src" / "monsterpp" / "weights" / "monsterpp_tiny.safetensors"),
                   help="checkpoint (default: the embedded default model)")
    p.add_argument("--pairs", type=int, default=32)
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--iters", type=int, default=4)
    p.add_argument("--kind", default="ros1", choices=("ros1", "ros2-mcap", "ros2-sqlite3"))
    p.add_argument("--keep", metavar="DIR", help="work here and keep the bags (default: a temporary folder)")
    args = p.parse_args(argv)

    from monsterpp.testing.bags import stereo_sequence_bag

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_bags_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        name = "in.bag" if args.kind == "ros1" else "in"
        bag, _ = stereo_sequence_bag(str(work / name), args.kind, n=args.pairs, h=args.height, w=args.width,
                                     cx=(args.width - 1) / 2, cy=(args.height - 1) / 2, fx=0.8 * args.width)
        common = ["predict", "--weights", args.weights, "--iters", str(args.iters), "--bag", bag,
                  "--left-topic", "/cam/left/image_raw", "--right-topic", "/cam/right/image_raw"]
        runs = [("1 process", [sys.executable, "-m", "monsterpp"]),
                ("torchrun 1", [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "1",
                                "-m", "monsterpp"]),
                ("torchrun 2", [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                                "-m", "monsterpp"])]
        print(f"bag: {args.kind}, {args.pairs} pairs of {args.width}x{args.height}, {args.iters} iterations, "
              f"weights {os.path.basename(args.weights)}; one CPU thread per process")
        print(f"{'run':<12} {'seconds':>8} {'pairs/s':>8}")
        seconds = {}
        for label, prefix in runs:
            out = work / f"out_{label.replace(' ', '_')}{'.bag' if args.kind == 'ros1' else ''}"
            if out.exists():
                shutil.rmtree(out) if out.is_dir() else out.unlink()
            cmd = prefix + common + ["--out-bag", str(out)]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, env=_env(1), capture_output=True, text=True)
            dt = time.perf_counter() - t0
            if proc.returncode != 0:
                print(proc.stdout + proc.stderr, file=sys.stderr)
                return proc.returncode
            n = _count_disparities(str(out))
            if n != args.pairs:
                print(f"{label}: {n} disparity messages for {args.pairs} pairs", file=sys.stderr)
                return 1
            seconds[label] = dt
            print(f"{label:<12} {dt:8.2f} {args.pairs / dt:8.2f}")
        print(f"2 ranks vs 1: {seconds['torchrun 1'] / seconds['torchrun 2']:.2f}x the throughput")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
