#!/usr/bin/env python3
"""Write the shipped default model file from a training run of the ``tiny`` recipes.

    python scripts/export_default_weights.py runs/tiny/model.safetensors \
        [--out src/monsterpp/weights/monsterpp_tiny.safetensors] [--iters 6] [--max-disp 256]

The input is a run's ``model.safetensors`` or one of its ``checkpoints/step_*.pt``. The output holds
the weights in float16 (about 21 MB; the loader restores float32) with the inference defaults and the
provenance (recipe, step, training data, licence) in the file header.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("src", help="run's model.safetensors or checkpoints/step_*.pt")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "src", "monsterpp", "weights",
                                                  "monsterpp_tiny.safetensors"))
    # 6 (the training iteration count) scored best on the tiny_stage1 validation scenes of 6/8/12/24
    ap.add_argument("--iters", type=int, default=6, help="default GRU iterations at inference")
    ap.add_argument("--max-disp", type=int, default=256, help="default cost-volume range at inference")
    args = ap.parse_args()

    import monsterpp
    from monsterpp.core.config import MonsterConfig
    from monsterpp.models.factory import build_model

    info = {}
    if args.src.endswith(".pt"):
        from monsterpp.train.trainer import load_checkpoint
        st = load_checkpoint(args.src)
        run_cfg = st["config"]
        import monsterpp.weights.catalogue as reg
        overrides = dict(run_cfg["model"].get("config") or {})
        cfg = reg.model_config(run_cfg["model"]["name"], **overrides)
        model = build_model(cfg)
        model.load_state_dict(st["model"], strict=True)
        info = {"recipe": run_cfg.get("recipe", ""), "step": str(st["step"]),
                "last_validation": json.dumps(st.get("val") or {})}  # the run's latest, at or before "step"
    else:
        model = monsterpp.load_model(args.src)
        run_dir = os.path.dirname(os.path.abspath(args.src))
        cfg_path = os.path.join(run_dir, "config.json")
        if os.path.isfile(cfg_path):
            run_cfg = json.load(open(cfg_path))
            info = {"recipe": run_cfg.get("recipe", ""), "step": str(run_cfg["train"]["max_steps"])}
    cfg: MonsterConfig = model.config.replace(iters=args.iters, max_disp=args.max_disp)
    model.config = cfg
    meta = {"licence": "Apache-2.0 (weights trained by the monsterpp project)",
            "training_data": "procedural scenes only (monsterpp.data.scenes.rich); no real images",
            **info}
    path = monsterpp.save_model(model.eval(), args.out, dtype=torch.float16, metadata=meta)
    side = path.with_suffix(".json")
    if side.exists():
        side.unlink()   # the package file carries its config in the header; no loose JSON beside it
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): {meta}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
