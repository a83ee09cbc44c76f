"""Adaptation without labels, measured on generated scenes: the default model before and after
``monsterpp adapt`` on a domain it never saw, and on its own training domain (forgetting); then adaptation
while streaming a recording of the new domain.

    python benchmarks/bench_adapt.py [--pairs 64] [--eval 8] [--minutes 30 | --steps N] [--out DIR]
                                     [--online] [--frames 160] [--share 0.4] [--skip-offline]
                                     [--set KEY=VALUE ...]

Data (all generated here, none of it real):

* target domain, :mod:`monsterpp.data.scenes.night` (tunnels and yards at night, one lamp on the rig, a noisy
  monochrome sensor): ``--pairs`` unlabelled pairs to adapt on (seeds 9_200_000+, their ground truth dropped
  before ``adapt`` sees them) and ``--eval`` held-out pairs with ground truth (seeds 9_500_000+), 320x512;
* the default's training domain, :mod:`monsterpp.data.scenes.rich`: ``--eval`` held-out pairs (seeds
  9_500_000+, disparities 24-200 px), 320x512, to measure forgetting.

The recipe's numbers were chosen on other seeds (9_000_000+); the pairs scored here took no part in it.

Scores over valid ground-truth pixels (occluded ones included): EPE (px) and bad-2 (% of pixels off by more
than 2 px), at the model's own iterations, float32; SGBM (OpenCV, holes filled as the KITTI devkit does) for
reference. ``--online``: a ``--frames`` long recording of one tunnel (:func:`render_night_sequence`), streamed
once without and once with ``Stream(adapt=OnlineAdapter(share=--share))``; bad-2 over the last quarter of the
frames, and the output rate of each run (frames per second, as a ratio).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np
import torch


EVAL_SEED = 9_500_000


def _score(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> np.ndarray:
    err = np.abs(pred - gt)[valid]
    return np.array([err.mean(), 100 * (err > 2).mean()])


def _pairs(kind: str, seeds: range):
    from monsterpp.data.scenes import render_rich_pair
    from monsterpp.data.scenes.night import render_night_pair

    for s in seeds:
        if kind == "night":
            yield render_night_pair(320, 512, seed=s)
        else:
            yield render_rich_pair(320, 512, seed=s, max_disp=float(np.random.default_rng(s).uniform(24, 200)))


def _evaluate(model, pairs) -> np.ndarray:
    from monsterpp.inference.oneshot import predict

    return np.mean([_score(predict(model, p["left"], p["right"]), p["disp"], p["valid"]) for p in pairs], axis=0)


def _sgbm(pairs) -> np.ndarray:
    from monsterpp.eval.evaluate import _dense
    from monsterpp.methods import SGBMPredictor

    out = []
    for p in pairs:
        md = int(np.ceil(max(float(p["disp"][p["valid"]].max()) * 1.1, 16) / 16) * 16)
        out.append(_score(_dense(SGBMPredictor(md)(p["left"], p["right"])), p["disp"], p["valid"]))
    return np.mean(out, axis=0)


def _offline(args, night_eval, rich_eval) -> None:
    import monsterpp
    from monsterpp.train.adapt import adapt

    t0 = time.perf_counter()
    frames = [(p["left"], p["right"]) for p in _pairs("night", range(9_200_000, 9_200_000 + args.pairs))]
    print(f"rendered {len(frames)} unlabelled night pairs in {time.perf_counter() - t0:.0f} s", flush=True)
    out = args.out or tempfile.mkdtemp(prefix="bench_adapt_")
    t0 = time.perf_counter()
    result = adapt(frames, out, steps=args.steps, minutes=None if args.steps else args.minutes,
                   overrides=args.set, description=f"night pairs 9_200_000+{args.pairs}", say=lambda line: print(line, flush=True))
    total = time.perf_counter() - t0
    print(result.message)
    s = result.summary
    print(f"adaptation: {s['steps']} steps in {s['seconds_training'] / 60:.1f} min of training "
          f"({s['steps_per_hour']:.0f} steps/h, {s['precision']}, CPU {s['cpu']}); {total / 60:.1f} min from the "
          f"first frame to the result")
    base = monsterpp.load_model("default")
    adapted = monsterpp.load_model(result.path) if result.path else base
    rows = [("night (target)", night_eval), ("rich (training domain)", rich_eval)]
    print(f"{'data':24s} | {'default EPE':>11s} {'bad-2':>6s} | {'adapted EPE':>11s} {'bad-2':>6s} | "
          f"{'bad-2 change':>12s} | {'SGBM EPE':>8s} {'bad-2':>6s}")
    for name, pairs in rows:
        b, a, g = _evaluate(base, pairs), _evaluate(adapted, pairs), _sgbm(pairs)
        print(f"{name:24s} | {b[0]:11.2f} {b[1]:6.1f} | {a[0]:11.2f} {a[1]:6.1f} | "
              f"{100 * (a[1] - b[1]) / b[1]:+11.1f}% | {g[0]:8.2f} {g[1]:6.1f}", flush=True)


def _stream(frames, adapter=None):
    import monsterpp
    from monsterpp.stream.sources import ArrayFrames

    stream = monsterpp.Stream(ArrayFrames([(f["left"], f["right"]) for f in frames]), monsterpp.load_model("default"),
                              adapt=adapter)
    t0 = time.perf_counter()
    preds = [r.disparity for r in stream]
    return preds, time.perf_counter() - t0


def _online(args) -> None:
    from monsterpp.data.scenes.night import render_night_sequence
    from monsterpp.train.online import OnlineAdapter, OnlineOptions

    t0 = time.perf_counter()
    frames = list(render_night_sequence(320, 512, seed=9_300_000, frames=args.frames, step=0.01))
    print(f"rendered a {len(frames)}-frame night recording in {time.perf_counter() - t0:.0f} s", flush=True)
    plain, t_plain = _stream(frames)
    adapter = OnlineAdapter(OnlineOptions(share=args.share))
    adapted, t_adapted = _stream(frames, adapter)
    q = len(frames) - len(frames) // 4
    last = [_score(p, f["disp"], f["valid"]) for p, f in zip(plain[q:], frames[q:])]
    last_a = [_score(p, f["disp"], f["valid"]) for p, f in zip(adapted[q:], frames[q:])]
    b, a = np.mean(last, axis=0), np.mean(last_a, axis=0)
    print(f"online ({adapter.describe()}): last quarter ({len(frames) - q} frames) bad-2 {b[1]:.1f} -> {a[1]:.1f} % "
          f"(EPE {b[0]:.2f} -> {a[0]:.2f}); output rate {len(frames) / t_plain:.2f} -> {len(frames) / t_adapted:.2f} "
          f"frames/s = {t_plain / t_adapted:.2f}x of the run without adaptation")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", type=int, default=64, help="unlabelled night pairs to adapt on")
    ap.add_argument("--eval", type=int, default=8, help="held-out pairs per domain")
    ap.add_argument("--minutes", type=float, default=25.0, help="training budget (frames and scoring come on top)")
    ap.add_argument("--steps", type=int, default=None, help="a step budget instead of --minutes")
    ap.add_argument("--out", default=None, help="adapt's output folder (default: a new temporary one)")
    ap.add_argument("--online", action="store_true", help="also stream a night recording with --adapt")
    ap.add_argument("--skip-offline", action="store_true")
    ap.add_argument("--frames", type=int, default=160, help="frames of the online recording")
    ap.add_argument("--share", type=float, default=0.4, help="the online adapter's share of the time")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="settings of the adapt recipe, e.g. loss.rehearse_weight=0")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from monsterpp.core.precision import cpu_isa

    print(f"CPU: {cpu_isa()} ({os.cpu_count()} cores, {args.threads} threads), torch {torch.__version__}")
    if not args.skip_offline:
        night_eval = list(_pairs("night", range(EVAL_SEED, EVAL_SEED + args.eval)))
        rich_eval = list(_pairs("rich", range(EVAL_SEED, EVAL_SEED + args.eval)))
        _offline(args, night_eval, rich_eval)
    if args.online:
        _online(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
