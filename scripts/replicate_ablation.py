"""The paper's module ablation at CPU scale, on generated scenes (docs/priors.md, "A replication at CPU scale").

1. ``tiny_ablation_prior``: a ViT-T Depth Anything V2 prior trained alone on generated monocular data
   (written to ``runs/tiny_ablation_prior/prior.pth``; skipped when the file exists).
2. ``tiny_ablation_ROW`` for each row: trained with the prior frozen (the baseline has none); a row with
   checkpoints and no final model is resumed, a row with its final model is skipped.
3. Every row's final model scored on held-out generated scenes (seeds no training run reads), at the
   training iteration count and at 32 (the paper's), with the run time per pair.

Prints the table and writes ``runs/tiny_ablation/results.json`` (steps, training minutes, the CPU).
``--steps`` / ``--prior-steps`` shorten a trial run (the recipes' counts otherwise); times are only
comparable between rows trained on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Dict, List

import torch

ROWS = ("baseline", "mono_mgr", "mono_mgr_sga", "full")
LAYOUTS = ("floating", "ground", "room")


def _cpu() -> str:
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown CPU"
    name = next((ln.split(":", 1)[1].strip() for ln in info.splitlines() if ln.startswith("model name")), "unknown")
    flags = next((ln for ln in info.splitlines() if ln.startswith("flags")), "")
    return f"{name}, {os.cpu_count()} cores, {'AMX' if 'amx_bf16' in flags else 'no AMX'}"


def _train(args: List[str]) -> float:
    from monsterpp import cli

    start = time.monotonic()
    code = cli.main(["train", *args])
    if code != 0:
        raise SystemExit(f"monsterpp train {' '.join(args)} exited with {code}")
    return time.monotonic() - start


def _held_out(samples: int) -> List[Any]:
    from monsterpp.train.data import build_val_datasets
    from monsterpp.train.recipes import part

    sets = []
    for i, layout in enumerate(LAYOUTS):
        d = part("synthetic_rich", ".", 1, None, length=samples, seed=970 + i, height=[256, 256], width=[448, 448],
                 max_disp=[16, 160], layouts=[layout])
        d.update(name=layout, threshold=1.0, max_disp=None, max_samples=0)
        sets.append(d)
    return build_val_datasets({"data": {"root": "."}, "val": {"datasets": sets}})


def _score(path: str, sets: List[Any], iters: int) -> Dict[str, float]:
    import monsterpp
    from monsterpp.train.stereo import score

    model = monsterpp.load_model(path).eval()
    start = time.monotonic()
    with torch.inference_mode():
        res = score(model, sets, iters, device=torch.device("cpu"))
    n = sum(res[f"val/{s.name}/images"] for s in sets)
    epe = sum(res[f"val/{s.name}/epe"] * res[f"val/{s.name}/images"] for s in sets) / n
    bad = sum(res[f"val/{s.name}/bad1"] * res[f"val/{s.name}/images"] for s in sets) / n
    layouts = {s.name: res[f"val/{s.name}/epe"] for s in sets}
    return {"epe": epe, "bad1": bad, "images": n, "seconds_per_pair": (time.monotonic() - start) / n,
            "epe_per_layout": layouts}


def main(argv: Any = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", default=",".join(ROWS), help=f"comma-separated rows (default all: {','.join(ROWS)})")
    p.add_argument("--steps", type=int, help="training steps per row (default: the recipes')")
    p.add_argument("--prior-steps", type=int, help="steps of the prior's training (default: the recipe's)")
    p.add_argument("--samples", type=int, default=16, help="held-out scenes per layout (default 16)")
    p.add_argument("--iters", default="6,32", help="refinement iterations to score at (default 6,32)")
    p.add_argument("--out", default="runs/tiny_ablation/results.json")
    args = p.parse_args(argv)
    from monsterpp.train.recipes import ABLATION_PRIOR_FILE

    rows = [r.strip() for r in args.rows.split(",") if r.strip()]
    unknown = [r for r in rows if r not in ROWS]
    if unknown:
        p.error(f"unknown rows {unknown}; known: {', '.join(ROWS)}")
    out = Path(args.out)
    results: Dict[str, Any] = json.loads(out.read_text()) if out.is_file() else {}
    results["cpu"] = _cpu()
    results.setdefault("rows", {})
    if any(r != "baseline" for r in rows) and not os.path.isfile(ABLATION_PRIOR_FILE):
        extra = [f"max_steps={args.prior_steps}"] if args.prior_steps else []
        results["prior_minutes"] = _train(["--config", "tiny_ablation_prior", *extra]) / 60
    for row in rows:
        run = Path("runs") / f"tiny_ablation_{row}"
        if (run / "model.safetensors").is_file():
            continue
        extra = [f"max_steps={args.steps}"] if args.steps else []
        resume = ["--resume"] if any(run.glob("checkpoint_*")) else []
        minutes = _train(["--config", f"tiny_ablation_{row}", *resume, *extra]) / 60
        entry = results["rows"].setdefault(row, {})
        entry["train_minutes"] = entry.get("train_minutes", 0.0) + minutes
        with open(run / "config.json") as f:
            entry["steps"] = json.load(f)["train"]["max_steps"]
    sets = _held_out(args.samples)
    iters = [int(i) for i in args.iters.split(",")]
    for row in rows:
        entry = results["rows"].setdefault(row, {})
        for it in iters:
            entry[f"iters{it}"] = _score(str(Path("runs") / f"tiny_ablation_{row}" / "model.safetensors"), sets, it)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"CPU: {results['cpu']}; held-out: {args.samples} generated scenes per layout ({', '.join(LAYOUTS)}), "
          "256x448, disparities 16-160 px")
    head = f"{'row':14s} {'steps':>6s} {'train min':>9s}" + "".join(
        f" {'EPE@' + str(i):>8s} {'>1px@' + str(i):>8s} {'s/pair@' + str(i):>9s}" for i in iters)
    print(head)
    for row in rows:
        e = results["rows"][row]
        line = f"{row:14s} {e.get('steps', 0):6d} {e.get('train_minutes', float('nan')):9.1f}"
        for i in iters:
            s = e[f"iters{i}"]
            line += f" {s['epe']:8.3f} {s['bad1']:7.2f}% {s['seconds_per_pair']:9.2f}"
        print(line)
    for row in rows:
        s = results["rows"][row][f"iters{iters[-1]}"]["epe_per_layout"]
        print(f"EPE@{iters[-1]} per layout, {row}: " + ", ".join(f"{k} {v:.3f}" for k, v in s.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
