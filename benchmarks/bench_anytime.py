"""Accuracy against time of the iterations chosen at run time: ``iters``, ``until`` and ``time_budget``.

One :class:`monsterpp.Predictor` per model (eager PyTorch fp32, or ``--runtime``), called on held-out
generated scenes with ground truth (``render_rich_pair``, seeds 7_000_000+, as
``benchmarks/bench_default_model.py``; never a benchmark image). Printed per setting: the refinement steps
run (mean), the time per pair (mean) and its ratio to the model's full schedule in the same run, and the
EPE and bad-2 against the ground truth and their ratios to the full schedule.

* ``--model default``: the shipped default model (6 iterations, 4 of them mutual: the anytime modes can
  only drop the 2 stereo-only steps, so there is little room on this model);
* ``--model vits``: MonSter++ ViT-S with the parity rule's weights (:func:`monsterpp.testing.parity_model`)
  at ``--iters`` (default 32): the step-time accounting of ``time_budget`` at many steps. Its weights are
  random, so its EPE is not an accuracy; the times and step counts are the point.

    python benchmarks/bench_anytime.py [--model default|vits] [--size 256x512] [--pairs 6] [--iters N]
        [--until 0.5,0.2,0.1,0.05] [--budgets 0.6,0.8] [--runtime torch] [--threads 2]

``--budgets`` are fractions of the full schedule's measured time per pair.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _args import size_arg


def _scenes(n: int, h: int, w: int):
    from monsterpp.data.scenes import render_rich_pair

    for i in range(n):
        seed = 7_000_000 + 1000 * (i % 3) + i // 3
        r = render_rich_pair(h, w, seed=seed, layout=("floating", "ground", "room")[i % 3],
                             max_disp=float(np.random.default_rng(seed).uniform(24, min(200, w / 3))))
        yield r["left"], r["right"], r["disp"], r["valid"]


def _run(predictor, scenes, **kw):
    epe, bad2, secs, steps = [], [], [], []
    for left, right, gt, valid in scenes:
        t = time.perf_counter()
        res = predictor(left, right, **kw)
        secs.append(time.perf_counter() - t)
        err = np.abs(res.disparity - gt)[valid]
        epe.append(float(err.mean()))
        bad2.append(float((err > 2).mean() * 100))
        steps.append(res.iterations)
    return dict(epe=np.mean(epe), bad2=np.mean(bad2), secs=np.mean(secs), steps=np.mean(steps))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", choices=("default", "vits"), default="default")
    ap.add_argument("--size", type=size_arg, default=(256, 512))
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--iters", type=int, default=None, help="the full schedule (default: 6 default, 32 vits)")
    ap.add_argument("--until", default="0.5,0.2,0.1,0.05", help="until thresholds, pixels at 1/4 resolution")
    ap.add_argument("--budgets", default="0.6,0.8", help="time budgets as fractions of the full schedule's time")
    ap.add_argument("--runtime", default="torch")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)

    import torch

    import monsterpp
    from monsterpp.testing import parity_model

    torch.set_num_threads(args.threads)
    model = monsterpp.load_model("default") if args.model == "default" else parity_model("monster_vits", 0)
    full = args.iters or (model.config.iters if args.model == "default" else 32)
    h, w = args.size
    cpu = open("/proc/cpuinfo").read()
    flags = [f for f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16") if f" {f}" in cpu]
    print(f"bench_anytime: {args.model}, {h}x{w}, {args.pairs} held-out generated scenes, runtime {args.runtime}, "
          f"{args.threads} threads; CPU flags: {' '.join(flags)}", flush=True)
    scenes = list(_scenes(args.pairs, h, w))
    predictor = monsterpp.Predictor(model, runtime=args.runtime, threads=args.threads).prepare(h, w)
    base = _run(predictor, scenes, iters=full)
    settings = [(f"iters {n}", dict(iters=n)) for n in sorted({1, 2, model.config.mutual_iters, full // 2, full})
                if 1 <= n <= full]
    settings += [(f"until {u} px", dict(iters=full, until=float(u))) for u in args.until.split(",") if u]
    settings += [(f"time_budget {float(b) * base['secs'] * 1000:.0f} ms ({b} of full)",
                  dict(iters=full, time_budget=float(b) * base["secs"] * 1000)) for b in args.budgets.split(",") if b]
    print(f"{'setting':40s} {'steps':>6s} {'s/pair':>7s} {'x full':>7s} {'EPE':>7s} {'x full':>7s} "
          f"{'bad2%':>6s} {'x full':>7s}")
    for label, kw in settings:
        r = base if kw == dict(iters=full) else _run(predictor, scenes, **kw)
        print(f"{label:40s} {r['steps']:6.1f} {r['secs']:7.3f} {r['secs'] / base['secs']:7.2f} {r['epe']:7.3f} "
              f"{r['epe'] / base['epe']:7.3f} {r['bad2']:6.1f} {r['bad2'] / max(base['bad2'], 1e-9):7.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
