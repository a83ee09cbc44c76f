"""Warm start on video: error, flicker and time per frame, from the cost volume (cold) or from the
previous frame's disparity (warm), on procedurally rendered stereo sequences with exact disparity.

Two sequences of one random scene (:func:`monsterpp.data.scenes.make_stereo_scene`):

* ``static``: the rig stands still; every frame gets fresh Gaussian sensor noise (sigma 2 grey levels),
  so any change between frames is the estimator's own flicker;
* ``pan``: the rig slides sideways by ``--pan`` baselines per frame (image motion ``pan * d`` px at
  disparity d: sub-pixel to ~1 px), plus the same noise.

Per setting it reports over frames 1..T-1 (frame 0 has no previous frame and is the same either way):
EPE against the exact disparity (px), flicker = mean |e_t - e_{t-1}| with e = estimate - truth (on the
static sequence that is mean |d_t - d_{t-1}|), and seconds per frame. For MonSter++ it sweeps the GRU
iterations and prints, for every cold setting, the fewest warm iterations that reach at least its
accuracy, with the time ratio. RT-MonSter++ runs its fixed test schedule, so only cold vs warm.
All settings run frame by frame in turn, so a change of the machine's load hits them alike; compare
times as ratios within one run, absolute seconds mean little.

    python benchmarks/bench_video.py --weights model.safetensors [--frames 8] [--height 128 --width 256]
                                     [--iters 1 2 4 8 12] [--pan 0.02] [--seed 3] [--threads 0]
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Dict, List, Tuple

import numpy as np


def render_sequence(kind: str, frames: int, height: int, width: int, seed: int, pan: float, max_disp: float
                    ) -> List[Dict[str, np.ndarray]]:
    """``frames`` rendered pairs (``left``, ``right``, ``disp``, ``valid``) of one scene, the rig moving
    along x by ``pan`` baselines per frame (``kind == "pan"``) or standing still, with sensor noise."""
    from monsterpp.data.scenes import Camera, make_stereo_scene

    scene = make_stereo_scene(height, width, seed=seed, max_disp=max_disp, min_disp=4.0)
    rng = np.random.default_rng(seed + 1)
    out = []
    for t in range(frames):
        x = (pan * scene.baseline * t) if kind == "pan" else 0.0
        # World-to-camera translations of a rig whose left camera sits at (x, 0, 0).
        scene.left_camera = Camera(scene.K, np.eye(3), np.array([-x, 0.0, 0.0]))
        scene.right_camera = Camera(scene.K, np.eye(3), np.array([-x - scene.baseline, 0.0, 0.0]))
        r = scene.render_pair()
        noisy = [np.clip(np.rint(r[k + "_f"] + rng.normal(0, 2.0, r[k + "_f"].shape)), 0, 255).astype(np.uint8)
                 for k in ("left", "right")]
        out.append({"left": noisy[0], "right": noisy[1], "disp": r["disp"], "valid": r["valid"]})
    return out


def run_lockstep(model, seq, settings: List[Tuple[object, bool]]) -> Dict[Tuple[object, bool], Tuple[float, float, float]]:
    """Every setting ``(iters, warm)`` on every frame, all settings frame by frame in turn (so a change of
    the machine's load hits them alike). Returns per setting (EPE, flicker, seconds per frame), frames 1..T-1."""
    import torch

    from monsterpp.inference.oneshot import predict

    prev: Dict[Tuple[object, bool], np.ndarray] = {}
    errs: Dict[Tuple[object, bool], List[np.ndarray]] = {k: [] for k in settings}
    secs: Dict[Tuple[object, bool], List[float]] = {k: [] for k in settings}
    for t, f in enumerate(seq):
        for key in settings:
            iters, warm = key
            t0 = time.perf_counter()
            d = predict(model, f["left"], f["right"], iters=iters, init_disp=prev.get(key) if warm else None)
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            if t:
                secs[key].append(time.perf_counter() - t0)
            prev[key] = d
            errs[key].append(np.where(f["valid"], d - f["disp"], 0.0))
    out = {}
    for key in settings:
        e = errs[key]
        epe = np.mean([np.abs(e[t][seq[t]["valid"]]).mean() for t in range(1, len(seq))])
        both = [seq[t]["valid"] & seq[t - 1]["valid"] for t in range(1, len(seq))]
        flicker = np.mean([np.abs(e[t] - e[t - 1])[both[t - 1]].mean() for t in range(1, len(seq))])
        out[key] = (float(epe), float(flicker), float(np.mean(secs[key])))
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True, help="a trained checkpoint (.safetensors / .pth)")
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--iters", type=int, nargs="+", default=[1, 2, 4, 8, 12], help="MonSter++ iterations to sweep")
    p.add_argument("--pan", type=float, default=0.02, help="rig motion per frame, in baselines")
    p.add_argument("--max-disp", type=float, default=40.0, help="largest disparity of the scene (px)")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()

    import torch

    import monsterpp

    if args.threads:
        torch.set_num_threads(args.threads)
    model = monsterpp.load_model(args.weights, device=args.device)
    variant = model.config.variant
    sweep = args.iters if variant == "monster" else [None]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}; {variant} from "
          f"{args.weights}; {args.frames} frames of {args.height}x{args.width}, scene seed {args.seed}, "
          f"pan {args.pan} baselines/frame", flush=True)
    seqs = {k: render_sequence(k, args.frames, args.height, args.width, args.seed, args.pan, args.max_disp)
            for k in ("static", "pan")}
    # One untimed pass first: the first forward pays for allocator and kernel set-up.
    predict_warmup = seqs["static"][0]
    monsterpp.predict(model, predict_warmup["left"], predict_warmup["right"], iters=sweep[0])

    results: Dict[Tuple[str, object, bool], Tuple[float, float, float]] = {}
    settings = [(it, warm) for it in sweep for warm in (False, True)]
    print(f"\n{'sequence':8s} {'iters':>5s} {'start':>5s} {'EPE px':>8s} {'flicker px':>10s} {'s/frame':>8s}")
    for kind, seq in seqs.items():
        for (it, warm), r in run_lockstep(model, seq, settings).items():
            results[(kind, it, warm)] = r
            print(f"{kind:8s} {str(it or 'fixed'):>5s} {'warm' if warm else 'cold':>5s} {r[0]:8.3f} {r[1]:10.3f} "
                  f"{r[2]:8.3f}", flush=True)

    print()
    for kind in seqs:
        for it in sweep:
            (ce, cf, ct), (we, wf, wt) = results[(kind, it, False)], results[(kind, it, True)]
            print(f"RESULT {kind} iters={it or 'fixed'}: warm/cold EPE {we / ce:.2f}x, flicker {wf / cf:.2f}x, "
                  f"time {wt / ct:.2f}x")
        if variant != "monster":
            continue
        for it in sweep:
            ce, _, ct = results[(kind, it, False)]
            fewer = [w for w in sweep if results[(kind, w, True)][0] <= ce]
            if fewer:
                w = min(fewer)
                print(f"RESULT {kind}: cold {it} iterations (EPE {ce:.3f}) <= warm {w} iterations "
                      f"(EPE {results[(kind, w, True)][0]:.3f}), time {results[(kind, w, True)][2] / ct:.2f}x")
            else:
                print(f"RESULT {kind}: cold {it} iterations (EPE {ce:.3f}): no warm setting of the sweep matches it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
