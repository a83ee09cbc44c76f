"""DDP on CPU: two torchrun processes (gloo) train a few steps and end with identical parameters."""

import json
import os
import subprocess

import torch

from _support.train import PY, TINY, subprocess_env

HERE = os.path.dirname(os.path.abspath(__file__))


def test_two_processes_stay_in_sync(tmp_path):
    run = str(tmp_path / "run")
    part = {"dataset": "synthetic", "root": ".", "repeat": 1, "sparse": False,
            "args": {"length": 6, "height": 72, "width": 144, "seed": 0, "max_disp": 24.0}}
    overrides = TINY + ["train.max_steps=3", "train.batch_size=2", "data.train=" + json.dumps([part])]
    cmd = [PY, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           os.path.join(HERE, "..", "_support", "ddp_worker.py"), run] + overrides
    proc = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "2 process(es) x batch 1" in proc.stdout
    r0 = torch.load(os.path.join(run, "rank0.pt"), weights_only=False)
    r1 = torch.load(os.path.join(run, "rank1.pt"), weights_only=False)
    assert r0["result"]["step"] == r1["result"]["step"] == 3
    # gradients were averaged: every parameter is identical on both ranks (BatchNorm3d running
    # statistics, which keep training as in the official recipes, are re-broadcast from rank 0 by DDP
    # at the start of every forward)
    assert r0["params"].keys() == r1["params"].keys()
    for k in r0["params"]:
        assert torch.equal(r0["params"][k], r1["params"][k]), k
    # the loss was finite at every step
    with open(os.path.join(run, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    losses = [r["train/loss"] for r in rows if "train/loss" in r]
    assert len(losses) == 3 and all(torch.isfinite(torch.tensor(losses)))
    # each rank read its own half of every epoch
    assert len(r0["shard"]) == len(r1["shard"]) == 3
    assert sorted(r0["shard"] + r1["shard"]) == list(range(6))
    ckpts = sorted(os.listdir(os.path.join(run, "checkpoints")))
    assert ckpts == ["step_00000003.pt"]
    st = torch.load(os.path.join(run, "checkpoints", ckpts[0]), weights_only=True)
    assert st["world_size"] == 2 and len(st["rng"]) == 2
