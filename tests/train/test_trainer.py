"""Trainer: exact resume (stop_after and SIGTERM), atomic checkpoints, optimizer and schedule."""

import glob
import json
import os
import signal
import subprocess
import time

import pytest
import torch
import torch.nn as nn

from _support.train import PY, TINY, subprocess_env
from monsterpp.train.config import ConfigError
from monsterpp.train.recipes import build_config
from monsterpp.train.trainer import (Trainer, build_optimizer, build_scheduler, find_checkpoints, freeze_batchnorm,
                                     latest_checkpoint, load_checkpoint, save_checkpoint)


def _cfg(*extra):
    return build_config("synthetic_rt", TINY + list(extra))


def _final(run_dir):
    return load_checkpoint(find_checkpoints(run_dir)[-1])


def _assert_same_state(a, b):
    assert a["step"] == b["step"]
    assert a["model"].keys() == b["model"].keys()
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert sa.keys() == sb.keys()
    for i in sa:
        for k in sa[i]:
            assert torch.equal(torch.as_tensor(sa[i][k]), torch.as_tensor(sb[i][k])), (i, k)
    assert a["scheduler"]["last_epoch"] == b["scheduler"]["last_epoch"]
    assert a["scheduler"]["_last_lr"] == b["scheduler"]["_last_lr"]


def _losses(run_dir):
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        return {r["step"]: r["train/loss"] for r in map(json.loads, f) if "train/loss" in r}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    run = str(tmp_path_factory.mktemp("uninterrupted"))
    res = Trainer(_cfg(), run).fit()
    assert res["step"] == 4 and res["stopped"] is None
    return run


def test_resume_mid_epoch_is_bit_identical(uninterrupted, tmp_path):
    run = str(tmp_path / "run")
    # 3 samples, batch 1: 3 steps per epoch; stopping after 2 leaves the run inside epoch 0
    res = Trainer(_cfg(), run, stop_after=2).fit()
    assert res["stopped"] == "stop_after" and res["step"] == 2
    st = load_checkpoint(res["checkpoint"])
    assert (st["step"], st["epoch"], st["batch_in_epoch"]) == (2, 0, 2)
    assert {"model", "optimizer", "scheduler", "scaler", "rng", "config", "world_size"} <= set(st)
    assert st["config"]["train"]["max_steps"] == 4 and len(st["rng"]) == 1
    res = Trainer(_cfg(), run, resume=True).fit()
    assert res["step"] == 4
    _assert_same_state(_final(uninterrupted), _final(run))
    assert _losses(run) == _losses(uninterrupted)
    assert not glob.glob(os.path.join(run, "checkpoints", "*.tmp"))


def test_stop_at_keeps_the_schedule_of_the_full_run(uninterrupted, tmp_path, capsys):
    """--stop-at N: the run stops at global step N with the learning rate of a max_steps run at N (the
    losses up to N are the uninterrupted run's), unlike a run with max_steps=N (schedule squeezed)."""
    run = str(tmp_path / "run")
    res = Trainer(_cfg(), run, stop_at=3).fit()
    assert res["stopped"] == "stop_at" and res["step"] == 3
    st = load_checkpoint(res["checkpoint"])
    assert st["step"] == 3 and st["config"]["train"]["max_steps"] == 4
    full = _losses(uninterrupted)
    assert _losses(run) == {k: v for k, v in full.items() if k <= 3}
    short = str(tmp_path / "short")
    Trainer(_cfg("train.max_steps=3"), short).fit()
    lr = lambda d: load_checkpoint(find_checkpoints(d)[-1])["scheduler"]["_last_lr"]  # noqa: E731
    assert lr(run) != lr(short)
    from monsterpp.cli import main
    assert main(["train", "--config", "synthetic_rt", "--run-dir", str(tmp_path / "x"), "--stop-at", "0"]) == 2
    assert "--stop-at must be a positive step, got 0" in capsys.readouterr().err


def test_sigterm_saves_and_resume_matches(uninterrupted, tmp_path):
    run = str(tmp_path / "run")
    cmd = [PY, "-m", "monsterpp.train", "--config", "synthetic_rt", "--run-dir", run] + TINY
    proc = subprocess.Popen(cmd, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    metrics = os.path.join(run, "metrics.jsonl")
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if os.path.isfile(metrics) and os.path.getsize(metrics) > 0:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    assert "stopped by SIGTERM" in out, out
    ckpts = find_checkpoints(run)
    assert len(ckpts) == 1
    k = load_checkpoint(ckpts[0])["step"]
    assert 1 <= k < 4
    assert not glob.glob(os.path.join(run, "checkpoints", ".*"))
    # the same command line with --resume continues the run (config read back from the run dir)
    from monsterpp.cli import main
    assert main(["train", "--config", "synthetic_rt", "--run-dir", run, "--resume"] + TINY) == 0
    _assert_same_state(_final(uninterrupted), _final(run))


def test_interrupted_save_keeps_previous_checkpoint(tmp_path, monkeypatch):
    path = str(tmp_path / "checkpoints" / "step_00000001.pt")
    save_checkpoint(path, {"format": "monsterpp-train", "step": 1, "x": torch.arange(3)})

    def dying_save(obj, f, *a, **k):
        f.write(b"partial bytes")
        raise KeyboardInterrupt  # e.g. SIGINT in the middle of the write

    monkeypatch.setattr(torch, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, {"format": "monsterpp-train", "step": 2})
    monkeypatch.undo()
    assert load_checkpoint(path)["step"] == 1
    assert os.listdir(tmp_path / "checkpoints") == ["step_00000001.pt"]


def test_resume_skips_corrupt_newest_and_removes_stale_temporaries(uninterrupted, tmp_path):
    import shutil
    run = str(tmp_path / "run")
    shutil.copytree(uninterrupted, run)
    good = find_checkpoints(run)[-1]
    with open(good, "rb") as f:
        head = f.read(1000)
    corrupt = os.path.join(run, "checkpoints", "step_00000009.pt")
    with open(corrupt, "wb") as f:  # a truncated newest checkpoint (e.g. copied by hand, disk full)
        f.write(head)
    stale = os.path.join(run, "checkpoints", ".step_00000010.pt.0123456789ab.tmp")  # SIGKILL during a write
    with open(stale, "wb") as f:
        f.write(b"x")
    assert latest_checkpoint(run) == good
    res = Trainer(_cfg(), run, resume=True).fit()  # already at max_steps: nothing to do
    assert res["step"] == 4
    assert not os.path.exists(stale)


def test_run_dir_with_checkpoints_needs_resume(uninterrupted, capsys):
    with pytest.raises(ConfigError, match="pass `resume` to continue that run or choose another `run_dir`"):
        Trainer(_cfg(), uninterrupted).fit()
    from monsterpp.cli import main
    assert main(["train", "--config", "synthetic_rt", "--run-dir", uninterrupted] + TINY) == 2
    assert "pass --resume to continue that run or choose another --run-dir" in capsys.readouterr().err


def test_optimizer_groups_and_one_cycle_schedule():
    import monsterpp
    model = monsterpp.create_model("rt_monsterpp")
    opt = build_optimizer(model, {"lr": 2e-4, "feature_head_lr_scale": 0.5, "betas": [0.9, 0.999], "eps": 1e-8,
                                  "weight_decay": 1e-5})
    head = {id(p) for p in model.mono.feature_head.parameters()}
    g0, g1 = opt.param_groups
    assert {id(p) for p in g0["params"]} == head
    assert all(p.requires_grad for g in opt.param_groups for p in g["params"])
    frozen = {id(p) for m in (model.mono.encoder, model.mono.depth_head) for p in m.parameters()}
    assert not frozen & {id(p) for g in opt.param_groups for p in g["params"]}
    n_train = sum(p.requires_grad for p in model.parameters())
    assert len(g0["params"]) + len(g1["params"]) == n_train
    assert g0["weight_decay"] == 1e-5 and g0["eps"] == 1e-8 and g0["betas"] == (0.9, 0.999)
    sched = build_scheduler(opt, {"extra_schedule_steps": 100, "pct_start": 0.01, "anneal_strategy": "linear",
                                  "div_factor": 25.0, "final_div_factor": 1e4}, max_steps=900)
    assert sched.total_steps == 1000
    assert g0["lr"] == pytest.approx(1e-4 / 25) and g1["lr"] == pytest.approx(2e-4 / 25)
    lrs = []
    for _ in range(999):
        opt.step()
        sched.step()
        lrs.append(g1["lr"])
    assert max(lrs) == pytest.approx(2e-4) and lrs.index(max(lrs)) == 8  # peak after pct_start * total - 1 steps
    assert lrs[-1] == pytest.approx(2e-4 / 25 / 1e4, rel=1e-3)
    assert g0["lr"] == pytest.approx(g1["lr"] / 2)


def test_freeze_batchnorm_modes():
    m = nn.Sequential(nn.BatchNorm2d(2), nn.BatchNorm3d(2), nn.InstanceNorm2d(2))
    m.train()
    freeze_batchnorm(m, "official")  # the official freeze_bn: BatchNorm2d (and SyncBatchNorm) only
    assert (m[0].training, m[1].training, m[2].training) == (False, True, True)
    m.train()
    freeze_batchnorm(m, "all")
    assert (m[0].training, m[1].training) == (False, False)
    m.train()
    freeze_batchnorm(m, "none")
    assert m[0].training
    with pytest.raises(ConfigError):
        freeze_batchnorm(m, "some")


def test_sigkill_after_periodic_checkpoint_resumes_bit_identically(uninterrupted, tmp_path):
    """A hard kill (no handler runs) right after a periodic checkpoint, then ``--resume`` from another
    environment: a shell with another thread count. The resumed run adopts the checkpoint's CPU thread
    count (reductions split by thread, so 1 vs 2 threads drift by ~1e-4 within a few steps)."""
    run = str(tmp_path / "run")
    tiny = [o for o in TINY if not o.startswith("train.threads")] + ["ckpt.every=1"]
    cmd = [PY, "-m", "monsterpp.train", "--config", "synthetic_rt", "--run-dir", run] + tiny
    env = subprocess_env()  # OMP_NUM_THREADS=1
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first = os.path.join(run, "checkpoints", "step_00000002.pt")
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and not os.path.exists(first):
        time.sleep(0.005)
    proc.kill()  # SIGKILL
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, out
    steps = [load_checkpoint(p)["step"] for p in find_checkpoints(run)]
    assert steps and 2 <= steps[-1] < 4, (steps, out)
    assert load_checkpoint(find_checkpoints(run)[-1])["threads"] == 1
    env2 = dict(env, OMP_NUM_THREADS="2")
    res = subprocess.run(cmd + ["--resume"], env=env2, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout
    assert "using 1 CPU threads like the run being resumed" in res.stdout, res.stdout
    _assert_same_state(_final(uninterrupted), _final(run))
    assert _losses(run) == _losses(uninterrupted)


def test_bf16_training_on_a_cpu_without_native_bf16_warns(tmp_path, monkeypatch):
    import warnings

    import monsterpp.core.precision as prec
    monkeypatch.setattr(prec, "bf16_is_native", lambda device: False)
    with pytest.warns(prec.SlowPrecisionWarning, match="train.cpu_precision=fp32"):
        Trainer(_cfg("train.cpu_precision=bf16"), str(tmp_path / "a"))._setup()
    with warnings.catch_warnings():
        warnings.simplefilter("error", prec.SlowPrecisionWarning)
        t = Trainer(_cfg("train.cpu_precision=fp32"), str(tmp_path / "b"))
        t._setup()
    assert t.precision == "fp32"


def test_deadline_stops_after_the_current_step_with_a_checkpoint(tmp_path):
    t0 = time.monotonic()
    res = Trainer(_cfg(), str(tmp_path / "run"), deadline=t0).fit()  # already past: one step runs
    assert res["stopped"] == "deadline" and res["step"] == 1
    assert res["checkpoint"] and load_checkpoint(res["checkpoint"])["step"] == 1
    res = Trainer(_cfg(), str(tmp_path / "run2"), deadline=t0 + 3600).fit()
    assert res["stopped"] is None and res["step"] == 4  # a far deadline changes nothing
