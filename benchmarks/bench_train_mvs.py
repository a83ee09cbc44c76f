"""Train MonSter++ MVS (tiny) from scratch on procedural multi-view scenes (CPU); held-out depth
accuracy before and after, beside the classical plane-sweep baseline on the same scenes.

Everything is randomly initialised, the monocular branch included (no Depth Anything V2 weights
offline; the ``mvs_synthetic`` recipe trains it jointly with the scale-and-shift-invariant loss).
Training samples: :class:`monsterpp.data.multiview.SyntheticMVS` (seed 0, 3 views at 96x128,
random 64x96 crops, colour jitter). Held-out scenes: the same generator with seed 12345 (never
trained on), 96x128, 3 views. Metrics per image over GT inside the depth range (1-16 scene units),
then averaged over images (AFNet's protocol): AbsRel and delta < 1.25 (plus SqRel, RMSE).
The baseline is ``monsterpp.volume.planesweep.plane_sweep_depth`` (ZNCC and census, 5x5
windows, 128 log-depth planes over the same range, winner-take-all, 3x3 median) on the same views.

    python benchmarks/bench_train_mvs.py [--steps N] [--batch-size 2] [--val-scenes 16]
                                         [--run-dir runs/bench_train_mvs] [KEY=VALUE ...]

Exit status 0 when the trained model beats the best baseline on both AbsRel and delta < 1.25.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time

DEFAULT_STEPS = 2000  # the recipe length; it beat plane-sweep from step 1332 on in the run of the README


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS)
    p.add_argument("--batch-size", type=int, default=2)
    p.add_argument("--val-scenes", type=int, default=16)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    p.add_argument("--run-dir", default="runs/bench_train_mvs")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE")
    args = p.parse_args()

    import numpy as np
    import torch

    from monsterpp.train.data import build_val_datasets
    from monsterpp.train.mvs import score_depth
    from monsterpp.train.recipes import build_config
    from monsterpp.train.trainer import Trainer
    from monsterpp.volume.planesweep import plane_sweep_depth

    if args.threads:
        torch.set_num_threads(args.threads)
    val = {"dataset": "synthetic_mvs", "root": ".", "repeat": 1, "sparse": False, "name": "heldout", "threshold": 3.0,
           "max_disp": None, "max_samples": 0,
           "args": {"length": args.val_scenes, "height": 96, "width": 128, "seed": 12345}}
    cfg = build_config("mvs_synthetic", [
        f"train.max_steps={args.steps}", f"train.batch_size={args.batch_size}", "val.at_start=true",
        "val.at_end=true", f"val.every={max(args.steps // 3, 1)}", "val.datasets=" + json.dumps([val]),
        "log.every=10", "log.progress=false", f"ckpt.every={max(args.steps // 6, 1)}", "ckpt.keep=1",
    ] + list(args.overrides))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; MonSter++ MVS {cfg['model']['name']} from "
          f"random init; {args.steps} steps, batch {args.batch_size}, crop {cfg['augment']['crop_size']}, "
          f"{cfg['train']['train_iters']} iterations, lr {cfg['optim']['lr']}", flush=True)

    # The baseline on the held-out scenes first (the same samples the trainer validates on).
    held = build_val_datasets(cfg)[0]
    base = {}
    t0 = time.perf_counter()
    for cost in ("zncc", "census"):
        rows = []
        for i in range(len(held)):
            s = held[i]
            depth, _ = plane_sweep_depth(s["images"][None], s["intrinsics"][None], s["poses"][None],
                                         s["depth_range"][None], num_depths=128, cost=cost, window=5)
            m = score_depth(depth[0, 0].numpy(), s)
            if m is not None:
                rows.append(m)
        base[cost] = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    print(f"plane-sweep baselines on {len(held)} held-out scenes: {time.perf_counter() - t0:.0f} s", flush=True)

    shutil.rmtree(args.run_dir, ignore_errors=True)
    t0 = time.perf_counter()
    from monsterpp.cli import log_to_stderr

    with log_to_stderr("monsterpp.train", "monsterpp train: ", stream=sys.stdout):  # the trainer's progress lines
        res = Trainer(cfg, args.run_dir).fit()
    wall = time.perf_counter() - t0
    with open(os.path.join(args.run_dir, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    keys = ("abs_rel", "sq_rel", "rmse", "a1")
    vals = [(r["step"], {k: r[f"val/heldout/{k}"] for k in keys}) for r in rows if "val/heldout/abs_rel" in r]
    train = [r for r in rows if "train/loss" in r]

    print(f"\nheld-out procedural MVS scenes ({len(held)} x 3 views, 96x128), per-image metrics averaged:")
    print(f"  {'method':34s} {'AbsRel':>8s} {'SqRel':>8s} {'RMSE':>8s} {'d<1.25':>8s}")
    for cost, m in base.items():
        print(f"  {'plane-sweep ' + cost + ' (128 planes)':34s} {m['abs_rel']:8.4f} {m['sq_rel']:8.4f} {m['rmse']:8.4f} "
              f"{m['a1']:8.4f}")
    for step, m in vals:
        print(f"  {'MonSter++ MVS tiny, step ' + str(step):34s} {m['abs_rel']:8.4f} {m['sq_rel']:8.4f} {m['rmse']:8.4f} "
              f"{m['a1']:8.4f}")
    first, last = train[0], train[-1]
    print(f"train loss (10-step means): {first['train/loss']:.3f} (step {first['step']}) -> "
          f"{last['train/loss']:.3f} (step {last['step']})")
    print(f"time: {res['seconds_per_step']:.3f} s/step (training loop incl. logging/validation), {wall:.0f} s total")
    (_, m0), (_, m1) = vals[0], vals[-1]
    best = min(base.values(), key=lambda m: m["abs_rel"])
    name = min(base, key=lambda c: base[c]["abs_rel"])
    beats = m1["abs_rel"] < best["abs_rel"] and m1["a1"] > max(b["a1"] for b in base.values())
    print(f"RESULT AbsRel {m0['abs_rel']:.4f} -> {m1['abs_rel']:.4f}, d<1.25 {m0['a1']:.4f} -> {m1['a1']:.4f}; "
          f"plane-sweep ({name}) AbsRel {best['abs_rel']:.4f}, best d<1.25 {max(b['a1'] for b in base.values()):.4f}: "
          f"{'the trained model beats the baseline' if beats else 'the baseline is not beaten'}")
    return 0 if beats else 1


if __name__ == "__main__":
    sys.exit(main())
