"""Tiny training settings shared by the training tests (RT model, 64x128 crops, batch 1, CPU)."""

import json
import os
import sys

TRAIN_PART = {"dataset": "synthetic", "root": ".", "repeat": 1, "sparse": False,
              "args": {"length": 3, "height": 72, "width": 144, "seed": 0, "max_disp": 24.0}}
VAL_PART = {"dataset": "synthetic", "root": ".", "repeat": 1, "sparse": False, "name": "synthetic",
            "threshold": 3.0, "max_disp": None, "max_samples": 0,
            "args": {"length": 1, "height": 64, "width": 128, "seed": 99, "max_disp": 24.0}}

TINY = [
    "train.max_steps=4", "train.batch_size=1", "train.threads=1", "log.every=1", "log.progress=false",
    "log.image_every=0", "val.every=0", "val.at_end=false", "ckpt.every=0", "ckpt.keep=0",
    "ckpt.save_final_model=false", "augment.crop_size=64,128",
    "data.train=" + json.dumps([TRAIN_PART]), "val.datasets=[]",
]

REPO_SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "src")


def subprocess_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = REPO_SRC + os.pathsep + env.get("PYTHONPATH", "")
    env["OMP_NUM_THREADS"] = "1"
    env.pop("WORLD_SIZE", None)
    return env


PY = sys.executable
