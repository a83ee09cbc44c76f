"""Peak memory of stereo inference on CPU: today's path vs the lean one, growth with image size, a
large pair under a budget (row strips), and what the strips cost in accuracy.

Every measurement runs in its own subprocess. After the model is loaded the memory freed while making
it is returned to the OS (``malloc_trim``) and the peak-RSS mark is reset (Linux ``clear_refs``), so
"peak RSS" is the process's peak during the forward pass and "working" memory is that peak minus the
resident memory just before it (runtime, weights and inputs). Weights follow the parity tests' deterministic rule (:mod:`monsterpp.testing`) for the
MonSter++ / RT-MonSter++ layouts; ``default`` is the shipped trained model. Inputs are random-texture
pairs shifted by 8 px; memory does not depend on the iteration count in test mode, so a few iterations
are run (``--iters``).

Sections (``--sections``, default all):

* ``ratio``: ``baseline`` (the model's inference options off: out-of-place batch norm, volumes kept to
  the end, unfused GRU gates: the path before this work) vs ``lean`` (the model changes) vs ``lean+heap`` (plus
  :func:`monsterpp.inference.hostmem.limit_heap_retention`, which a memory budget applies) at ``--size``
  (default 384x1248), per model, with the process CPU time of the forward.
* ``sizes``: ``lean`` at three sizes (``--sizes``), working memory per megapixel.
* ``budget``: MonSter++ at ``--big`` (default 773x2560) in one pass (``lean``, ``lean+heap``) and with
  ``max_memory=--budget`` (row strips), peak and working memory against the budget.
* ``strips``: the shipped default model on generated scenes with ground truth (``--strip-size``) in one
  pass and in strips: mean |difference| and EPE of both.
* ``--calibrate``: working bytes per pixel (slope between two heights at one width) per layout, the
  figures ``monsterpp.models.memory.BYTES_PER_PIXEL`` holds.

    python benchmarks/bench_memory.py [--threads 2] [--iters 4] [--sections ratio,sizes,budget,strips]
    python benchmarks/bench_memory.py --calibrate [--layouts monster_vits,monster_vitb,monster_vitl,rt_vits]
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
if args["config"] == "lean+heap":  # what predict(max_memory=...) and --max-memory do
    from monsterpp.inference.hostmem import limit_heap_retention
    assert limit_heap_retention()
if args["layout"] == "default":
    from monsterpp.weights.hub import resolve_weights
    model = monsterpp.load_model(resolve_weights("monsterpp_tiny"))
else:
    from monsterpp.testing import parity_model
    model = parity_model(args["layout"], 0)
if args["config"] == "baseline":  # every inference option off (monsterpp.models.parts)
    model.set_inference_options(**model.baseline_options())
h, w = args["size"]
if args.get("scene"):
    left, right, gt = (np.load(args["scene"])[k] for k in ("left", "right", "disp"))
else:
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    right = np.roll(left, -8, axis=1)
def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024  # kB -> MiB
# Make the forward's peak its own: hand the memory freed while making and loading the weights back to
# the OS, then reset the high-water mark (Linux: "5" to clear_refs resets VmHWM).
import ctypes
try:
    ctypes.CDLL("libc.so.6").malloc_trim(0)
except OSError:
    pass
try:
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    reset = True
except OSError:
    reset = False
before = status("VmRSS")
t, c = time.perf_counter(), time.process_time()
disp = predict(model, left, right, iters=args["iters"], max_memory=args.get("max_memory"),
               strip_rows=args.get("strip_rows"))
wall, cpu = time.perf_counter() - t, time.process_time() - c
np.save(args["out"], disp)
peak = status("VmHWM") if reset else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"before_mib": before, "peak_rss_mib": peak, "wall_s": wall, "cpu_s": cpu}))
"""


def measure(**kw) -> dict:
    out = tempfile.NamedTemporaryFile(suffix=".npy", delete=False).name
    env = dict(os.environ, OMP_NUM_THREADS=str(kw["threads"]))
    res = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(dict(kw, root=str(ROOT), out=out))],
                         capture_output=True, text=True, env=env)
    if res.returncode != 0:
        raise SystemExit(f"measurement {kw} failed:\n{res.stderr[-3000:]}")
    row = json.loads(res.stdout.strip().splitlines()[-1])
    row["working_mib"] = row["peak_rss_mib"] - row["before_mib"]
    row["disp"] = np.load(out)
    os.remove(out)
    return row


def _mpx(size) -> float:
    h, w = size
    return (-(-h // 32) * 32) * (-(-w // 32) * 32) / 1e6  # padded, as the model sees it


def section_ratio(a) -> None:
    print(f"\n== peak memory at {a.size[0]}x{a.size[1]}: baseline path vs lean path ({a.iters} iterations, "
          f"{a.threads} threads, float32)")
    print(f"  {'model':14s} {'config':9s} {'peak RSS':>10s} {'working':>10s} {'peak ratio':>11s} {'working ratio':>14s}"
          f" {'max |diff|':>11s} {'time':>13s}")
    for layout in a.layouts:
        rows = [(c, measure(layout=layout, size=a.size, iters=a.iters, threads=a.threads, config=c))
                for c in ("baseline", "lean", "lean+heap")]
        base = rows[0][1]
        for name, r in rows:
            diff = float(np.abs(r["disp"] - base["disp"]).max())
            print(f"  {layout:14s} {name:9s} {r['peak_rss_mib']:8.0f} M {r['working_mib']:8.0f} M "
                  f"{r['peak_rss_mib'] / base['peak_rss_mib']:10.2f}x {r['working_mib'] / base['working_mib']:13.2f}x"
                  f" {diff:11.2e} {r['cpu_s']:7.1f} s CPU")


def section_sizes(a) -> None:
    print(f"\n== working memory vs size, lean path ({a.iters} iterations)")
    print(f"  {'model':14s} {'size':>10s} {'Mpx':>6s} {'peak RSS':>10s} {'working':>10s} {'MiB/Mpx':>8s} {'s':>7s}")
    for layout in a.layouts:
        for size in a.sizes:
            r = measure(layout=layout, size=size, iters=a.iters, threads=a.threads, config="lean")
            print(f"  {layout:14s} {size[0]:>4d}x{size[1]:<5d} {_mpx(size):6.2f} {r['peak_rss_mib']:8.0f} M "
                  f"{r['working_mib']:8.0f} M {r['working_mib'] / _mpx(size):8.0f} {r['wall_s']:7.1f}")


def section_budget(a) -> None:
    from monsterpp.inference.tiling import parse_memory

    budget = parse_memory(a.budget)
    layout = a.layouts[0]
    print(f"\n== {layout} at {a.big[0]}x{a.big[1]} ({a.iters} iterations): one pass vs max_memory={a.budget}")
    rows = [("one pass", measure(layout=layout, size=a.big, iters=a.iters, threads=a.threads, config="lean")),
            ("one pass, heap", measure(layout=layout, size=a.big, iters=a.iters, threads=a.threads,
                                       config="lean+heap")),
            (f"max_memory {a.budget}", measure(layout=layout, size=a.big, iters=a.iters, threads=a.threads,
                                               config="lean+heap", max_memory=budget))]
    if a.baseline_big:
        rows.insert(0, ("baseline", measure(layout=layout, size=a.big, iters=a.iters, threads=a.threads,
                                            config="baseline")))
    for name, r in rows:
        print(f"  {name:18s} peak RSS {r['peak_rss_mib']:7.0f} MiB, working {r['working_mib']:7.0f} MiB, "
              f"{r['wall_s']:6.1f} s")
    r = rows[-1][1]
    # The budget counts weights + working memory; the weights are in `before`, so compare the working
    # memory plus the weights' share against it via the process peak minus the bare runtime.
    print(f"  budget {budget / 2 ** 20:.0f} MiB vs the strip run's peak RSS {r['peak_rss_mib']:.0f} MiB "
          f"(runtime and weights included): {'within' if r['peak_rss_mib'] * 2 ** 20 <= budget else 'OVER'} the budget")


def section_strips(a) -> None:
    from monsterpp.data.scenes import render_rich_pair

    h, w = a.strip_size
    print(f"\n== the shipped default model on {a.scenes} generated scenes at {h}x{w}: one pass vs strips "
          f"of {a.strip_rows} rows")
    diffs, epes = [], []
    for seed in range(a.scenes):
        # seeds 8_000_000+: not among the training (0..) or validation scenes of the default model
        scene = render_rich_pair(h, w, seed=8_000_000 + seed, max_disp=float(np.random.default_rng(seed).uniform(48, 200)))
        path = tempfile.NamedTemporaryFile(suffix=".npz", delete=False).name
        np.savez(path, left=scene["left"], right=scene["right"], disp=np.where(scene["valid"], scene["disp"], np.nan))
        one = measure(layout="default", size=(h, w), iters=None, threads=a.threads, config="lean+heap", scene=path)
        tiled = measure(layout="default", size=(h, w), iters=None, threads=a.threads, config="lean+heap", scene=path,
                        strip_rows=a.strip_rows)
        os.remove(path)
        gt, valid = scene["disp"], scene["valid"]
        e = [float(np.abs(r["disp"] - gt)[valid].mean()) for r in (one, tiled)]
        diffs.append(float(np.abs(tiled["disp"] - one["disp"]).mean()))
        epes.append(e)
        print(f"  scene {seed}: EPE one pass {e[0]:.3f} px, strips {e[1]:.3f} px; mean |strips - one pass| "
              f"{diffs[-1]:.3f} px; peak RSS {one['peak_rss_mib']:.0f} vs {tiled['peak_rss_mib']:.0f} MiB")
    epes = np.array(epes)
    print(f"  mean: EPE {epes[:, 0].mean():.3f} -> {epes[:, 1].mean():.3f} px, mean |difference| {np.mean(diffs):.3f} px")


def calibrate(a) -> None:
    w = a.calib_width
    print(f"\n== working bytes per pixel (slope between 192x{w} and 384x{w}, {a.iters} iterations, lean path)")
    for layout in a.layouts:
        lo = measure(layout=layout, size=(192, w), iters=a.iters, threads=a.threads, config="lean")
        hi = measure(layout=layout, size=(384, w), iters=a.iters, threads=a.threads, config="lean")
        slope = (hi["working_mib"] - lo["working_mib"]) * 2 ** 20 / ((384 - 192) * w)
        corr = 6.0 / 64.0 * w if layout.startswith("monster") or layout == "default" else 0.0
        print(f"  {layout:14s} {slope:7.0f} B/px at width {w} (of which the all-pairs correlation ~{corr:.0f}): "
              f"{slope - corr:7.0f} B/px without it")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--iters", type=int, default=4)
    p.add_argument("--size", type=size_arg, default=(384, 1248))
    p.add_argument("--sizes", type=lambda t: [size_arg(s) for s in t.split(",")],
                   default=[(192, 624), (384, 1248), (768, 2496)])
    p.add_argument("--big", type=size_arg, default=(773, 2560))
    p.add_argument("--budget", default="3G")
    p.add_argument("--baseline-big", action="store_true", help="also run the baseline path at --big")
    p.add_argument("--strip-size", type=size_arg, default=(512, 960))
    p.add_argument("--strip-rows", type=int, default=256)
    p.add_argument("--scenes", type=int, default=2)
    p.add_argument("--layouts", type=lambda t: t.split(","), default=["monster_vits", "rt_vits"])
    p.add_argument("--sections", type=lambda t: t.split(","), default=["ratio", "sizes", "budget", "strips"])
    p.add_argument("--calibrate", action="store_true")
    p.add_argument("--calib-width", type=int, default=640)
    a = p.parse_args()
    import torch

    print(f"torch {torch.__version__}, {a.threads} threads, layouts {', '.join(a.layouts)}")
    if a.calibrate:
        calibrate(a)
        return 0
    for name in a.sections:
        {"ratio": section_ratio, "sizes": section_sizes, "budget": section_budget, "strips": section_strips}[name](a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
