"""Train RT-MonSter++ from scratch on procedural stereo scenes (CPU) and report EPE before / after.

Everything is randomly initialised: the stereo parts as training from scratch would be, and the
frozen monocular parts (ViT-S encoder, depth head) too, since no Depth Anything V2 weights are
available offline (``model.mono_weights=...`` would load them). So this measures that the trainer,
loss and schedule make a model learn, not the accuracy of the real recipe.

Training pairs: :class:`monsterpp.data.scenes.SyntheticStereo` (seed 0, 96x160, augmented and
cropped to 64x128 as the ``synthetic_rt`` recipe does). Validation: held-out pairs (seed 12345,
64x128, never trained on), EPE and % of pixels with error > 3 px, averaged over images.

    python benchmarks/bench_train_rt.py [--steps 600] [--batch-size 2] [--val-pairs 16]
                                        [--run-dir runs/bench_train_rt] [KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--batch-size", type=int, default=2)
    p.add_argument("--val-pairs", type=int, default=16)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    p.add_argument("--run-dir", default="runs/bench_train_rt")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE")
    args = p.parse_args()

    import torch

    from monsterpp.train.recipes import build_config
    from monsterpp.train.trainer import Trainer

    if args.threads:
        torch.set_num_threads(args.threads)
    val = {"dataset": "synthetic", "root": ".", "repeat": 1, "sparse": False, "name": "heldout", "threshold": 3.0,
           "max_disp": None, "max_samples": 0,
           "args": {"length": args.val_pairs, "height": 64, "width": 128, "seed": 12345, "max_disp": 40.0}}
    cfg = build_config("synthetic_rt", [
        f"train.max_steps={args.steps}", f"train.batch_size={args.batch_size}", "val.at_start=true",
        "val.at_end=true", f"val.every={max(args.steps // 3, 1)}", "val.datasets=" + json.dumps([val]),
        "log.every=10", "log.progress=false", f"ckpt.every={args.steps}", "ckpt.keep=1",
    ] + list(args.overrides))
    shutil.rmtree(args.run_dir, ignore_errors=True)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; RT-MonSter++ from random init "
          f"(frozen mono parts random too); {args.steps} steps, batch {args.batch_size}, crop "
          f"{cfg['augment']['crop_size']}, lr {cfg['optim']['lr']}", flush=True)
    t0 = time.perf_counter()
    from monsterpp.cli import log_to_stderr

    with log_to_stderr("monsterpp.train", "monsterpp train: ", stream=sys.stdout):  # the trainer's progress lines
        res = Trainer(cfg, args.run_dir).fit()
    wall = time.perf_counter() - t0
    with open(os.path.join(args.run_dir, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    vals = [(r["step"], r["val/heldout/epe"], r["val/heldout/bad3"]) for r in rows if "val/heldout/epe" in r]
    train = [r for r in rows if "train/loss" in r]
    print("\nvalidation on held-out procedural pairs (EPE px, bad3 %):")
    for step, epe, bad in vals:
        print(f"  step {step:5d}: EPE {epe:7.3f}   bad3 {bad:6.2f}")
    first, last = train[0], train[-1]
    print(f"train loss (10-step means): {first['train/loss']:.3f} (step {first['step']}) -> "
          f"{last['train/loss']:.3f} (step {last['step']})")
    print(f"time: {res['seconds_per_step']:.3f} s/step (training loop incl. logging/validation), {wall:.0f} s total")
    (s0, e0, b0), (s1, e1, b1) = vals[0], vals[-1]
    print(f"RESULT EPE {e0:.3f} -> {e1:.3f} ({100 * (1 - e1 / e0):.0f}% lower), bad3 {b0:.1f}% -> {b1:.1f}%")
    return 0 if e1 < e0 else 1


if __name__ == "__main__":
    sys.exit(main())
