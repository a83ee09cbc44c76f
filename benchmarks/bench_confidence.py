"""Does the models' confidence rank their errors? Sparsification AUCs on generated scenes.

Runs a checkpoint on procedural pairs with exact disparity (:class:`monsterpp.data.scenes.SyntheticStereo`,
never used for training with this seed), pools every valid pixel, ranks the pixels by the model's
confidence (``predict(..., confidence=True)``) and reports the area under the curve of error against
the fraction of pixels kept (:mod:`monsterpp.eval.sparsification`; lower is better) for:

* ``confidence``: the model's confidence (volume peak mass x stereo/mono agreement),
* ``volume`` and ``agreement``: each factor alone (recorded from the same forward pass),
* ``+lr``: with ``--lr-check``, the confidence times the left-right factor (a second forward pass),
* ``random``: a random ranking (its expected AUC: the mean error), ``oracle``: ranking by the error.

For EPE (absolute error, px) and bad-3 (% of pixels off by > 3 px). ``ratio`` is
(random - AUC) / (random - oracle): 0 = no better than random, 1 = as good as the oracle.

    python benchmarks/bench_confidence.py --weights RUN/model.safetensors [--pairs 12]
           [--height 128 --width 256 --scene-max-disp 40] [--lr-check] [--threads N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Dict, List


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True, help="checkpoint (ours .safetensors / trainer .pt, or official .pth)")
    p.add_argument("--pairs", type=int, default=12)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--scene-max-disp", type=float, default=40.0, help="largest disparity in the scenes (px)")
    p.add_argument("--seed", type=int, default=777, help="scene seed (the synthetic recipes train on seed 0)")
    p.add_argument("--iters", type=int, default=None)
    p.add_argument("--steps", type=int, default=20, help="points on the sparsification curve")
    p.add_argument("--lr-check", action="store_true", help="also score confidence x left-right check")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--json", metavar="OUT", help="write the numbers here")
    args = p.parse_args()

    import numpy as np
    import torch

    import monsterpp
    from monsterpp.data.scenes import SyntheticStereo
    from monsterpp.eval.sparsification import sparsification_auc, sparsification_report
    from monsterpp.inference.oneshot import predict
    from monsterpp.models import confidence as C
    from monsterpp.models import monster as monster_mod
    from monsterpp.models import rt as rt_mod

    if args.threads:
        torch.set_num_threads(args.threads)
    model = monsterpp.load_model(args.weights)
    # Record each factor of the confidence from the same forward pass (the models call
    # stereo_confidence by the name bound in their module).
    terms: Dict[str, torch.Tensor] = {}

    def recording(prob, disp, disp_mono, scale):
        terms["volume"] = C.volume_mass(prob, disp, scale)
        terms["agreement"] = C.agreement(disp, disp_mono)
        return terms["volume"] * terms["agreement"]

    monster_mod.stereo_confidence = recording
    rt_mod.stereo_confidence = recording

    data = SyntheticStereo(args.pairs, args.height, args.width, seed=args.seed, max_disp=args.scene_max_disp)
    pooled: Dict[str, List[np.ndarray]] = {k: [] for k in ("err", "confidence", "volume", "agreement", "+lr")}
    t0 = time.perf_counter()
    for i in range(len(data)):
        s = data[i]
        disp, conf = predict(model, s["left"], s["right"], iters=args.iters, confidence=True)
        valid = s["valid"]
        pooled["err"].append(np.abs(disp - s["disp"])[valid])
        pooled["confidence"].append(conf[valid])
        # the forward ran on the padded pair; crop the recorded factors the same way predict does
        h, w = s["left"].shape[:2]
        top, left = (terms["volume"].shape[-2] - h) // 2, (terms["volume"].shape[-1] - w) // 2
        for k in ("volume", "agreement"):
            pooled[k].append(terms[k][0, 0, top:top + h, left:left + w].float().numpy()[valid])
        if args.lr_check:
            _, conf_lr = predict(model, s["left"], s["right"], iters=args.iters, lr_check=True)
            pooled["+lr"].append(conf_lr[valid])
        print(f"pair {i + 1}/{len(data)}: EPE {pooled['err'][-1].mean():.2f} px ({time.perf_counter() - t0:.0f} s)",
              file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    err = np.concatenate(pooled["err"])
    bad = (err > 3.0).astype(np.float64) * 100.0
    scores = {k: np.concatenate(v) for k, v in pooled.items() if k != "err" and v}

    variant = "RT-MonSter++" if model.config.variant == "rt" else "MonSter++"
    print(f"{variant} from {args.weights}; {len(data)} generated pairs {args.height}x{args.width} (seed {args.seed}, "
          f"disparity up to {args.scene_max_disp:g} px), {err.size} valid pixels, {wall:.1f} s")
    print(f"mean EPE {err.mean():.3f} px, bad-3 {bad.mean():.2f} %; sparsification AUC over {args.steps} "
          "kept fractions (lower is better)")
    results: Dict[str, Dict[str, float]] = {}
    header = f"{'ranking':<12} {'AUC EPE':>9} {'ratio':>6} {'AUC bad3':>9} {'ratio':>6}"
    print(header)
    print("-" * len(header))
    rep = {m: sparsification_report(e, scores["confidence"], steps=args.steps) for m, e in (("epe", err), ("bad3", bad))}
    rows = [("random", {m: rep[m]["random"] for m in rep}), ("oracle", {m: rep[m]["oracle"] for m in rep})]
    for name, score in scores.items():
        rows.append((name, {m: sparsification_auc(e, score, steps=args.steps) for m, e in (("epe", err), ("bad3", bad))}))
    for name, auc in rows:
        ratio = {m: (rep[m]["random"] - auc[m]) / max(rep[m]["random"] - rep[m]["oracle"], 1e-12) for m in auc}
        results[name] = {"auc_epe": auc["epe"], "ratio_epe": ratio["epe"], "auc_bad3": auc["bad3"],
                         "ratio_bad3": ratio["bad3"]}
        print(f"{name:<12} {auc['epe']:>9.3f} {ratio['epe']:>6.2f} {auc['bad3']:>9.2f} {ratio['bad3']:>6.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"weights": os.path.abspath(args.weights), "variant": variant, "pairs": len(data),
                       "size": [args.height, args.width], "seed": args.seed, "mean_epe": float(err.mean()),
                       "bad3": float(bad.mean()), "results": results}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
