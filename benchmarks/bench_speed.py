"""CPU speed and peak memory of the baseline path, the optimised float32 path and the bf16 mode.

For MonSter++ (ViT-S, 32 iterations) and RT-MonSter++ at one size (default 384x1248) on N threads
(default 2), each configuration runs in its own subprocess, so its peak resident memory (ru_maxrss) is
its own:

* ``baseline``: the path before the speed/memory work, the model built with every inference option
  off (``fused_gru=False``: three gate convolutions; ``lean_inference=False``: out-of-place batch norm;
  ``release_volumes=False``: volumes kept to the end; see :mod:`monsterpp.models.parts`), float32;
* ``fp32``: the optimised float32 path (fused z/r gate convolution, in-place inference blocks, volumes
  released before the full-resolution refinement);
* ``bf16``: ``predict(..., precision="bf16")`` (bf16 autocast, channels-last).

It prints wall time and process CPU time (the sum over threads: on a machine shared with other jobs
CPU time is the steadier measure of the work done), peak RSS, every ratio against the baseline of the
same run, and the bf16-vs-fp32 disparity difference (mean / max px). Weights follow the parity tests'
deterministic rule (:mod:`monsterpp.testing`), the input is a random-texture pair shifted by 8 px.

    python benchmarks/bench_speed.py [--size 384x1248] [--repeats 1] [--threads 2] [--models monster,rt]
                                     [--configs baseline,fp32,bf16] [--iters 32]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from _args import size_arg

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, os, resource, sys, time
import numpy as np, torch
args = json.loads(sys.argv[1])
torch.set_num_threads(args["threads"])
import monsterpp
from monsterpp.inference import predict
from monsterpp.testing import parity_model
model = parity_model(args["layout"], 0)
if args["config"] == "baseline":
    model.set_inference_options(**model.baseline_options())
h, w = args["size"]
rng = np.random.default_rng(0)
left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
right = np.roll(left, -8, axis=1)
precision = "bf16" if args["config"] == "bf16" else "fp32"
walls, cpus = [], []
for _ in range(args["repeats"]):
    t, c = time.perf_counter(), time.process_time()
    disp = predict(model, left, right, iters=args["iters"], precision=precision)
    walls.append(time.perf_counter() - t)
    cpus.append(time.process_time() - c)
np.save(args["out"], disp)
print(json.dumps({"wall_s": min(walls), "cpu_s": min(cpus),
                  "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

LAYOUTS = {"monster": "monster_vits", "rt": "rt_vits"}


def measure(root: Path, **kw) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(kw["threads"]))
    res = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(dict(kw, root=str(root)))],
                         capture_output=True, text=True, env=env)
    if res.returncode != 0:
        raise SystemExit(f"benchmark child failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=lambda t: size_arg(t, multiple=32), default=(384, 1248), help="HxW (default 384x1248)")
    ap.add_argument("--repeats", type=int, default=1, help="timed runs per configuration (min is reported)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=32, help="MonSter++ iterations (RT runs its fixed schedule)")
    ap.add_argument("--models", default="monster,rt")
    ap.add_argument("--configs", default="baseline,fp32,bf16")
    args = ap.parse_args(argv)
    models = [m for m in args.models.split(",") if m]
    configs = [c for c in args.configs.split(",") if c]
    bad = [m for m in models if m not in LAYOUTS] + [c for c in configs if c not in ("baseline", "fp32", "bf16")]
    if bad:
        ap.error(f"unknown model or configuration: {', '.join(bad)}")
    h, w = args.size
    print(f"bench_speed: {h}x{w}, {args.threads} threads, MonSter++ ViT-S {args.iters} iters / RT fixed schedule, "
          f"repeats {args.repeats}", flush=True)
    tmp = Path(tempfile.mkdtemp())
    for model in models:
        results, disps = {}, {}
        for config in configs:
            out = tmp / f"{model}_{config}.npy"
            results[config] = measure(ROOT, layout=LAYOUTS[model], config=config, size=[h, w], threads=args.threads,
                                      iters=args.iters if model == "monster" else 4, repeats=args.repeats,
                                      out=str(out))
            disps[config] = np.load(out)
            r = results[config]
            print(f"  {model:8s} {config:8s} wall {r['wall_s']:8.2f} s  cpu {r['cpu_s']:8.2f} s  "
                  f"peak RSS {r['peak_rss_mib']:8.0f} MiB", flush=True)
        base = results.get("baseline")
        if base is not None:
            for config in configs:
                if config != "baseline":
                    r = results[config]
                    print(f"  {model:8s} {config:8s} vs baseline: wall x{r['wall_s'] / base['wall_s']:.3f}  "
                          f"cpu x{r['cpu_s'] / base['cpu_s']:.3f}  peak RSS x{r['peak_rss_mib'] / base['peak_rss_mib']:.3f}")
        ref = disps.get("fp32", disps.get("baseline"))
        if ref is not None:
            for config in configs:
                if disps[config] is not ref:
                    d = np.abs(disps[config] - ref)
                    print(f"  {model:8s} {config:8s} vs fp32 disparity: mean |diff| {d.mean():.4f} px, "
                          f"max {d.max():.4f} px (mean disparity {np.abs(ref).mean():.1f} px)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
