#!/usr/bin/env python3
"""Fine-tune the shipped default model on one GPU within a time budget (the "GPU quarter-hour").

    python scripts/train_default_gpu.py --out DIR [--minutes 7] [--work DIR] [--probe-steps 40]
                                        [--reserve-s 60] [--min-steps 50] [--max-steps N] [KEY=VALUE ...]
    python scripts/train_default_gpu.py --join DIR
    python scripts/train_default_gpu.py --validate WEIGHTS [WEIGHTS ...] [--iters 6] [KEY=VALUE ...]

On a lent device machine (PyTorch there, nothing installed): ``PYTHONPATH=src python
scripts/train_default_gpu.py --out $OUT --minutes 7``.

1. **Probe**: the ``tiny_gpu`` recipe (``monsterpp.train.recipes``; ``KEY=VALUE`` overrides as for
   ``monsterpp train``) runs ``--probe-steps`` steps in a scratch run directory; the mean time of the
   steps after the first five (data workers warming up, kernels being picked) is the step rate.
2. **Size**: ``train.max_steps`` = what fits in the budget left (``--minutes`` from the start, less
   ``--reserve-s`` for the final validation and the export), clamped to ``[--min-steps, --max-steps]``.
   The one-cycle schedule then anneals over exactly the steps that will run, which stopping a longer
   run by the clock would not; only if the estimate was badly off does the run stop at a deadline (half
   the reserve before the budget ends), and then its last checkpoint is exported and the summary says
   ``"stopped": "deadline"``. ``data.num_workers`` defaults to the machine's cores less two: the
   procedural scenes are rendered on the CPUs (about 0.9 s per augmented training sample per core), so
   few cores starve the GPU.
3. **Train** that run from the recipe's ``model.init`` (the shipped default) into ``--work``.
4. **Export** it as ``scripts/export_default_weights.py`` does (float16, inference defaults, provenance)
   to ``DIR/monsterpp_tiny.safetensors``, split into parts of at most ``--part-mib`` MiB
   (``.part0``, ``.part1``, ...; the device tool returns files of at most 16 MiB), with
   ``DIR/summary.json``: steps, step time, budget use, the final validation and the file's size and
   sha256. Rejoin with ``cat DIR/monsterpp_tiny.safetensors.part* > monsterpp_tiny.safetensors`` and
   compare ``sha256sum`` with the summary (``--join DIR`` does both).

The result is a candidate: ``--validate DIR/monsterpp_tiny.safetensors default`` scores it and the
shipped file on the recipe's validation scenes (generated; float32, 6 iterations, every valid pixel:
the rule that chose every shipped file so far) before it replaces the shipped one. No real image takes
part in that choice.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any, Dict, List, Optional

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FILE = "monsterpp_tiny.safetensors"


def step_times(metrics_jsonl: str) -> List[float]:
    """Per-step seconds from a run's ``metrics.jsonl`` logged every step (each record holds the mean
    time per step since the run started, ``train/seconds_per_step``)."""
    means = [(int(r["step"]), float(r["train/seconds_per_step"]))
             for r in map(json.loads, open(metrics_jsonl)) if "train/seconds_per_step" in r]
    out, prev_step, prev_total = [], 0, 0.0
    for step, mean in means:
        total = mean * step
        if step > prev_step:
            out.append((total - prev_total) / (step - prev_step))
        prev_step, prev_total = step, total
    return out


def size_steps(step_s: float, budget_s: float, elapsed_s: float, reserve_s: float, min_steps: int,
               max_steps: Optional[int]) -> int:
    """The steps that fit in ``budget_s - elapsed_s - reserve_s`` at ``step_s`` each, clamped."""
    fit = int((budget_s - elapsed_s - reserve_s) / max(step_s, 1e-6))
    steps = max(min_steps, fit)
    return min(steps, max_steps) if max_steps else steps


def split(path: str, part_bytes: int) -> List[str]:
    """Cut ``path`` into ``path.part0``, ``.part1``, ... of at most ``part_bytes``; removes ``path``."""
    parts = []
    with open(path, "rb") as f:
        for i, chunk in enumerate(iter(lambda: f.read(part_bytes), b"")):
            parts.append(f"{path}.part{i}")
            with open(parts[-1], "wb") as g:
                g.write(chunk)
    os.unlink(path)
    return parts


def join(folder: str) -> str:
    """Rejoin ``folder``'s parts into ``folder/monsterpp_tiny.safetensors`` and check the summary's sha256."""
    try:
        summary = json.load(open(os.path.join(folder, "summary.json")))
    except (OSError, ValueError) as e:
        raise SystemExit(f"{folder}: no readable summary.json from train_default_gpu.py ({e})") from None
    parts = sorted(glob.glob(os.path.join(folder, FILE + ".part*")), key=lambda p: int(p.rsplit("part", 1)[1]))
    if len(parts) != summary["parts"]:
        raise SystemExit(f"{folder}: {len(parts)} parts found, the summary names {summary['parts']}")
    out = os.path.join(folder, FILE)
    with open(out + ".tmp", "wb") as g:
        for p in parts:
            with open(p, "rb") as f:
                g.write(f.read())
    from monsterpp.weights.hub import file_sha256
    digest = file_sha256(out + ".tmp")
    if digest != summary["sha256"]:
        os.unlink(out + ".tmp")
        raise SystemExit(f"{folder}: the joined file's sha256 {digest} is not the summary's {summary['sha256']}")
    os.replace(out + ".tmp", out)
    return out


def validate_files(paths: List[str], cfg: Dict[str, Any], iters: int = 6) -> Dict[str, Dict[str, float]]:
    """The selection rule for the default file: each weights file's mean EPE on every validation set of
    ``cfg`` (generated scenes), float32, ``iters`` iterations, every valid pixel (occluded ones too), and
    the mean over the sets (:func:`monsterpp.train.stereo.score`). Returns ``{path: {set name: EPE, ...,
    "mean": EPE}}``."""
    import torch

    import monsterpp
    from monsterpp.train.data import build_val_datasets
    from monsterpp.train.stereo import score
    sets = build_val_datasets(cfg)
    out: Dict[str, Dict[str, float]] = {}
    for path in paths:
        metrics = score(monsterpp.load_model(path, iters=iters), sets, iters, device=torch.device("cpu"),
                        include_occluded=True)
        scores = {vs.name: metrics[f"val/{vs.name}/epe"] for vs in sets}
        scores["mean"] = sum(scores.values()) / max(len(scores), 1)
        out[path] = scores
    return out


def _train(cfg: Dict[str, Any], run_dir: str, stop_after: Optional[int] = None,
           deadline: Optional[float] = None) -> Dict[str, Any]:
    from monsterpp.cli import log_to_stderr
    from monsterpp.train.trainer import Trainer

    with log_to_stderr("monsterpp.train", "monsterpp train: ", stream=sys.stdout):  # the trainer's progress lines
        return Trainer(cfg, run_dir, stop_after=stop_after, deadline=deadline).fit()


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", help="folder for the exported parts and summary.json")
    ap.add_argument("--join", metavar="DIR", help="only rejoin and check the parts in DIR, then exit")
    ap.add_argument("--validate", nargs="+", metavar="WEIGHTS",
                    help="only score these weights files (or names) on the recipe's validation scenes, then exit")
    ap.add_argument("--iters", type=int, default=6, help="with --validate: GRU iterations (default 6)")
    ap.add_argument("--minutes", type=float, default=7.0, help="wall-clock budget from the start (default 7)")
    ap.add_argument("--work", default=None, help="run folders (default: a temporary folder)")
    ap.add_argument("--probe-steps", type=int, default=40, help="(default 40: about three bursts of 14 workers)")
    ap.add_argument("--reserve-s", type=float, default=60.0, help="kept for validation and export (default 60)")
    ap.add_argument("--min-steps", type=int, default=50)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--part-mib", type=float, default=15.0)
    ap.add_argument("--recipe", default="tiny_gpu")
    ap.add_argument("overrides", nargs="*", metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    sys.path.insert(0, os.path.join(ROOT, "src"))  # runs from a checkout without the package installed
    if args.join:
        print(f"train_default_gpu: joined {join(args.join)}")
        return 0
    from monsterpp.train.recipes import build_config
    if args.validate:  # KEY=VALUE items after the weights are overrides, which nargs="+" collected too
        weights = [w for w in args.validate if "=" not in w]
        overrides = args.overrides + [w for w in args.validate if "=" in w]
        for path, scores in validate_files(weights, build_config(args.recipe, overrides), args.iters).items():
            print(f"{path}: " + ", ".join(f"{k} {v:.3f}" for k, v in scores.items()), flush=True)
        return 0
    if not args.out:
        ap.error("--out is required")
    t_start = time.monotonic()
    budget_s = 60.0 * args.minutes
    import tempfile

    work = args.work or tempfile.mkdtemp(prefix="monsterpp_gpu_")
    os.makedirs(args.out, exist_ok=True)
    workers = max(2, (os.cpu_count() or 4) - 2)
    overrides = [f"data.num_workers={workers}"] + list(args.overrides)  # later overrides win
    cfg = build_config(args.recipe, overrides)

    probe_cfg = build_config(None, ["log.every=1", "val.at_end=false", "ckpt.save_final_model=false",
                                    "log.tensorboard=false"], base=cfg)
    probe = _train(probe_cfg, os.path.join(work, "probe"), stop_after=args.probe_steps)
    times = step_times(os.path.join(work, "probe", "metrics.jsonl"))
    # the mean, not the median: a data-bound loader delivers in bursts (many quick steps, then a wait
    # for the workers' next batches), and the median would see only the quick ones
    steady = times[5:] if len(times) > 8 else times[1:] or times
    step_s = statistics.fmean(steady)
    elapsed = time.monotonic() - t_start
    steps = size_steps(step_s, budget_s, elapsed, args.reserve_s, args.min_steps, args.max_steps)
    print(f"train_default_gpu: probe {probe['step']} steps, {step_s:.3f} s/step steady; {elapsed:.0f} s used of "
          f"{budget_s:.0f}; training {steps} steps", flush=True)

    cfg = build_config(None, [f"train.max_steps={steps}"], base=cfg)
    t_train = time.monotonic()
    # should the estimate be off, stop by the clock with half the reserve left for the export
    result = _train(cfg, os.path.join(work, "run"), deadline=t_start + budget_s - args.reserve_s / 2)
    train_s = time.monotonic() - t_train
    model_file = os.path.join(work, "run", "model.safetensors")
    if result["stopped"]:  # the schedule did not finish: export the last checkpoint, and say so
        print(f"train_default_gpu: stopped by {result['stopped']} at step {result['step']} of {steps}; "
              "exporting that checkpoint", flush=True)
        model_file = result["checkpoint"]
    if not model_file or not os.path.isfile(model_file):
        raise SystemExit("train_default_gpu: the run left no model file; nothing exported")

    out_file = os.path.join(args.out, FILE)
    subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "export_default_weights.py"), model_file,
                    "--out", out_file], check=True, env={**os.environ, "PYTHONPATH": os.path.join(ROOT, "src")})
    from monsterpp.weights.hub import file_sha256
    size, digest = os.path.getsize(out_file), file_sha256(out_file)
    parts = split(out_file, int(args.part_mib * 2 ** 20))
    summary = {"recipe": args.recipe, "overrides": overrides, "steps": steps, "steps_run": result["step"],
               "stopped": result["stopped"], "probe_step_s": step_s,
               "train_s": train_s, "train_step_s": result["seconds_per_step"],
               "total_s": time.monotonic() - t_start, "budget_s": budget_s, "val": result["val"],
               "bytes": size, "sha256": digest, "parts": len(parts), "device": str(cfg["train"]["device"])}
    try:
        import torch
        if torch.cuda.is_available():
            summary["gpu"] = torch.cuda.get_device_name(0)
    except Exception:  # the summary is still worth writing without the GPU's name
        pass
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    print(f"train_default_gpu: {steps} steps in {train_s:.0f} s, total {summary['total_s']:.0f} s; val "
          + ", ".join(f"{k[4:]} {v:.3f}" for k, v in result["val"].items() if not k.endswith("/images"))
          + f"; wrote {len(parts)} parts of {FILE} ({size} bytes, sha256 {digest}) to {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
