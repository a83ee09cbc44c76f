"""The MVS model and the MVS harness together (the other MVS tests use stand-ins on one side).

* ``monsterpp mvs`` runs a real :class:`~monsterpp.models.MonSterMVS` checkpoint (tiny, random
  weights) on a generated COLMAP scene: the harness's call matches the model's forward contract and
  the outputs it writes are the model's metric depth, inside the hypothesis range.
* The trainer trains the MVS model on the DDAD dataset class (the real per-frame layout, tiny
  generated frames), so the dataset's samples are what the MVS training path consumes.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import torch

import _support.mvs_factory as F
from monsterpp import create_model, save_model
from monsterpp.cli import main
from monsterpp.io.formats import read_pfm
from monsterpp.mvs.synthetic import write_synthetic_colmap
from monsterpp.train.recipes import build_config
from monsterpp.train.trainer import Trainer


@pytest.fixture(scope="module")
def tiny_mvs(tmp_path_factory):
    torch.manual_seed(0)
    model = create_model("monsterpp_mvs_tiny").eval()
    return model, str(save_model(model, tmp_path_factory.mktemp("w") / "mvs_tiny.safetensors"))


def test_monsterpp_mvs_runs_the_real_model(tiny_mvs, tmp_path, capsys):
    model, weights = tiny_mvs
    root = str(tmp_path / "scene")
    info = write_synthetic_colmap(root, 3, 70, 100, seed=4)
    out = str(tmp_path / "out")
    rc = main(["mvs", "--no-progress", "--colmap", info["colmap"], "--images", info["images"], "--weights", weights,
               "--ref", "000", "--num-views", "3", "--iters", "2", "--depth-range", "1.5", "12", "--out", out])
    err = capsys.readouterr().err
    assert rc == 0, err
    depth = read_pfm(os.path.join(out, "000.pfm"))
    assert depth.shape == (64, 96) and np.isfinite(depth).all()
    # the model's output is clamped to hypothesis indices [-2(D-1), 3(D-1)], i.e. depths within
    # [d_min (d_min/d_max)^2, d_max (d_max/d_min)^2]; a unit or contract mix-up would leave it
    lo, hi = 1.5 * (1.5 / 12) ** 2, 12 * (12 / 1.5) ** 2
    assert (depth > 0).mean() > 0.9 and depth[depth > 0].min() >= lo * 0.999 and depth.max() <= hi * 1.001
    assert os.path.isfile(os.path.join(out, "000.ply")) and os.path.isfile(os.path.join(out, "000_conf.png"))


def _gt(depth: np.ndarray) -> None:
    depth[::7, ::5] = 15.0  # sparse lidar-like GT, as DDAD's


def test_trainer_trains_the_mvs_model_on_ddad_samples(tmp_path):
    root = str(tmp_path / "ddad")
    F.make_ddad(root, split="train", times=(100, 200, 300),
                depth_fns={200: _gt})
    part = {"dataset": "ddad", "root": root, "repeat": 1, "sparse": True,
            "args": {"split": "train", "cameras": ["CAMERA_01"]}}
    cfg = build_config("mvs_ddad", [
        "model.name=monsterpp_mvs_tiny", "model.mono_weights=null", "model.train_mono=true",
        "train.max_steps=1", "train.batch_size=1", "train.threads=1", "train.train_iters=2", "train.precision=fp32",
        "log.every=1", "log.progress=false", "log.image_every=0", "val.every=0", "val.at_end=false",
        "val.datasets=[]", "ckpt.every=0", "ckpt.keep=0", "ckpt.save_final_model=false",
        "augment.crop_size=64,96", "data.num_workers=0", "data.train=" + json.dumps([part])])
    res = Trainer(cfg, str(tmp_path / "run")).fit()
    assert res["step"] == 1 and res["stopped"] is None
    with open(tmp_path / "run" / "metrics.jsonl") as f:
        (row,) = [json.loads(line) for line in f if "train/loss" in line]
    assert math.isfinite(row["train/loss"]) and row["train/loss"] > 0
