"""Accuracy of the shipped default model on held-out generated scenes, beside OpenCV SGBM, and its CPU time.

    python benchmarks/bench_default_model.py [--weights W] [--n 8] [--iters 12] [--threads 2]

Data (all generated here, none of it used in training: other seeds than the training and validation
sets): per kind ``--n`` pairs of

* ``floating``, ``ground``, ``room``: the varied scenes the model is trained on
  (:func:`monsterpp.data.scenes.render_rich_pair`, 320x576, seeds 7_000_000+), camera effects on;
* ``clean``: the same scenes without camera effects (photo-consistent views);
* ``simple``: the older value-noise scenes (:func:`monsterpp.data.scenes.render_stereo_pair`), a
  different generator than the training one;
* ``sample``: the shipped sample pair (assets/sample).

``--real`` adds the one real photograph pair a registry package ships with ground truth: Middlebury
2014 "Motorcycle" as scikit-image bundles it (741x500, ``skimage.data.stereo_motorcycle``). It is
held-out acceptance data: never used for training, hyper-parameters or checkpoint choice, only measured
here as a final number.

Metrics over valid GT pixels (occluded ones included): EPE and bad-1/2/3 (% of pixels with error > 1, 2,
3 px); SGBM's rejected pixels are filled by the KITTI devkit's background interpolation (and its
density is printed). Then the CPU time of one forward pass at 384x1248 (``--threads`` threads), and the
same for SGBM, as a ratio measured in this run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _default_weights() -> str:
    from monsterpp.weights import resolve_weights  # the registry's embedded default
    return str(resolve_weights("default"))


def _pairs(kind: str, n: int):
    from monsterpp.data.scenes import render_rich_pair, render_stereo_pair
    from monsterpp.io.formats import read_image, read_pfm
    if kind == "motorcycle":
        from skimage.data import stereo_motorcycle
        left, right, gt = stereo_motorcycle()
        yield left, right, gt, np.isfinite(gt)
        return
    if kind == "sample":
        d = os.path.join(ROOT, "assets", "sample")
        gt = read_pfm(os.path.join(d, "disp_gt.pfm"))
        yield read_image(os.path.join(d, "left.png")), read_image(os.path.join(d, "right.png")), gt, np.isfinite(gt)
        return
    for i in range(n):
        seed = 7_000_000 + 1000 * ("floating", "ground", "room", "clean", "simple").index(kind) + i
        if kind == "simple":
            r = render_stereo_pair(320, 576, seed=seed, max_disp=96.0)
        elif kind == "clean":
            r = render_rich_pair(320, 576, seed=seed, max_disp=float(np.random.default_rng(seed).uniform(24, 200)),
                                 effects=0.0)
        else:
            r = render_rich_pair(320, 576, seed=seed, layout=kind,
                                 max_disp=float(np.random.default_rng(seed).uniform(24, 200)))
        yield r["left"], r["right"], r["disp"], r["valid"]


def _score(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> np.ndarray:
    err = np.abs(pred - gt)[valid]
    return np.array([err.mean(), 100 * (err > 1).mean(), 100 * (err > 2).mean(), 100 * (err > 3).mean()])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", default=None, help="checkpoint (default: the shipped default model)")
    ap.add_argument("--n", type=int, default=8, help="pairs per generated kind")
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-timing", action="store_true")
    ap.add_argument("--real", action="store_true", help="also the held-out real pair (Middlebury Motorcycle, scikit-image)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    import monsterpp
    from monsterpp.eval.evaluate import _dense
    from monsterpp.inference.oneshot import predict
    from monsterpp.methods import SGBMPredictor

    weights = args.weights or _default_weights()
    model = monsterpp.load_model(weights)
    print(f"model: {weights} ({model.config.encoder}, {sum(p.numel() for p in model.parameters()) / 1e6:.1f}M params, "
          f"iters {args.iters or model.config.iters}, max_disp {model.config.max_disp})")
    print(f"{'data':10s} {'n':>3s} | {'model EPE':>9s} {'bad1':>6s} {'bad2':>6s} {'bad3':>6s} | "
          f"{'SGBM EPE':>9s} {'bad1':>6s} {'bad2':>6s} {'bad3':>6s} {'dens%':>6s}")
    kinds = ("floating", "ground", "room", "clean", "simple", "sample") + (("motorcycle",) if args.real else ())
    for kind in kinds:
        ours, base, dens, count = np.zeros(4), np.zeros(4), 0.0, 0
        for left, right, gt, valid in _pairs(kind, args.n):
            pred = predict(model, left, right, iters=args.iters)
            ours += _score(pred, gt, valid)
            md = int(np.ceil(max(float(gt[valid].max()) * 1.1, 16) / 16) * 16)
            raw = SGBMPredictor(md)(left, right)
            dens += 100 * np.isfinite(raw)[valid].mean()
            base += _score(_dense(raw), gt, valid)
            count += 1
        o, b = ours / count, base / count
        print(f"{kind:10s} {count:3d} | {o[0]:9.2f} {o[1]:6.1f} {o[2]:6.1f} {o[3]:6.1f} | "
              f"{b[0]:9.2f} {b[1]:6.1f} {b[2]:6.1f} {b[3]:6.1f} {dens / count:6.1f}", flush=True)

    if not args.no_timing:
        left = (np.random.default_rng(0).random((384, 1248, 3)) * 255).astype(np.uint8)
        right = np.roll(left, -20, axis=1)
        predict(model, left[:128, :256], right[:128, :256], iters=args.iters)   # warm-up
        # The median of three passes: one pass on a shared 2-core machine varied by +-30 % between runs.
        def median_time(fn) -> float:
            times = []
            for _ in range(3):
                t = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t)
            return float(np.median(times))
        t_model = median_time(lambda: predict(model, left, right, iters=args.iters))
        sgbm = SGBMPredictor(192)
        t_sgbm = median_time(lambda: sgbm(left, right))
        print(f"CPU time at 384x1248 ({args.threads} threads, median of 3): model {t_model:.2f} s, "
              f"SGBM {t_sgbm:.2f} s (model / SGBM = {t_model / t_sgbm:.1f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
