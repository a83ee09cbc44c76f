"""``scripts/train_default_gpu.py``: the prepared GPU fine-tune of the default model, run here on the CPU
at a toy size (the sizing from a probe, the run, the export in parts, rejoining them)."""

from __future__ import annotations

import importlib.util
import json
import os

import pytest
import torch

import monsterpp

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("train_default_gpu",
                                                  os.path.join(REPO_ROOT, "scripts", "train_default_gpu.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_step_times_from_cumulative_means_and_sizing(script, tmp_path):
    log = tmp_path / "metrics.jsonl"
    # steps taking 3, 1, 1, 2 s: the logged value is the mean since the start
    with open(log, "w") as f:
        for step, mean in ((1, 3.0), (2, 2.0), (3, 5 / 3), (4, 7 / 4)):
            f.write(json.dumps({"step": step, "train/seconds_per_step": mean, "train/loss": 1.0}) + "\n")
        f.write(json.dumps({"step": 4, "val/x/epe": 1.0}) + "\n")  # validation records carry no time
    assert script.step_times(str(log)) == pytest.approx([3.0, 1.0, 1.0, 2.0])
    assert script.size_steps(0.5, 420, 60, 60, 50, None) == 600
    assert script.size_steps(0.5, 420, 60, 60, 50, 500) == 500
    assert script.size_steps(0.5, 100, 90, 60, 50, None) == 50  # budget already spent: the minimum


def _toy_overrides():
    part = {"dataset": "synthetic_rich", "root": ".", "repeat": 1, "sparse": False,
            "args": {"length": 20, "seed": 1, "height": [72, 72], "width": [144, 144], "max_disp": [4, 24]}}
    return ["train.device=cpu", "train.cpu_precision=fp32", "train.batch_size=1", "train.threads=1",
            "augment.crop_size=64,128", "log.progress=false", "data.num_workers=0", "data.train=" + json.dumps([part]),
            "val.datasets=[]"]


def test_cpu_run_is_sized_exported_in_parts_and_rejoins(script, tmp_path, capsys):
    out, work = tmp_path / "out", tmp_path / "work"
    rc = script.main(["--out", str(out), "--work", str(work), "--minutes", "10", "--probe-steps", "3",
                      "--max-steps", "2", "--part-mib", "8"] + _toy_overrides())
    assert rc == 0
    summary = json.load(open(out / "summary.json"))
    # ten minutes would fit many steps: the cap, and the run's schedule is that many steps long
    assert summary["steps"] == summary["steps_run"] == 2 and summary["stopped"] is None
    assert json.load(open(work / "run" / "config.json"))["train"]["max_steps"] == 2
    assert summary["overrides"][0].startswith("data.num_workers=") and "data.num_workers=0" in summary["overrides"]
    parts = sorted(p for p in os.listdir(out) if ".part" in p)
    assert parts == [f"monsterpp_tiny.safetensors.part{i}" for i in range(3)] == parts[:summary["parts"]]
    assert all(os.path.getsize(out / p) <= 8 * 2 ** 20 for p in parts)
    assert not (out / "monsterpp_tiny.safetensors").exists()

    joined = script.join(str(out))
    assert os.path.getsize(joined) == summary["bytes"]
    model = monsterpp.load_model(joined)
    assert model.config.encoder == "vitt" and model.config.iters == 6 and model.config.max_disp == 256
    shipped = monsterpp.load_model("default")
    changed = [k for k, v in model.state_dict().items() if not torch.equal(v, shipped.state_dict()[k])]
    assert changed  # two steps of training moved the weights away from the shipped ones

    with open(out / parts[1], "r+b") as f:  # a corrupted part is caught by the summary's checksum
        f.seek(100)
        f.write(b"\x00" * 16)
    with pytest.raises(SystemExit, match="sha256"):
        script.join(str(out))
    os.unlink(out / "summary.json")
    with pytest.raises(SystemExit, match="no readable summary.json"):
        script.join(str(out))


def test_validate_scores_match_predict_on_the_same_scenes(script, capsys):
    from monsterpp.inference.oneshot import predict
    from monsterpp.train.data import build_val_datasets
    from monsterpp.train.recipes import build_config
    vset = {"dataset": "synthetic_rich", "root": ".", "repeat": 1, "sparse": None, "name": "tiny_val",
            "threshold": 3.0, "max_disp": None, "max_samples": 0,
            "args": {"length": 2, "seed": 77, "height": [64, 64], "width": [128, 128], "max_disp": [4, 20]}}
    overrides = ["val.datasets=" + json.dumps([vset])]
    assert script.main(["--validate", "default", "--iters", "3"] + overrides) == 0
    printed = capsys.readouterr().out
    vs = build_val_datasets(build_config("tiny_gpu", overrides))[0]
    model = monsterpp.load_model("default")
    epes = []
    for i in range(len(vs)):
        s = vs[i]
        pred = predict(model, s["left"][None], s["right"][None], iters=3)[0]
        mask = s["valid"].numpy() >= 0.5
        epes.append(float(abs(pred - s["disp"][0].numpy())[mask].mean()))
    expected = sum(epes) / len(epes)
    assert printed.startswith("default: tiny_val ")
    got = float(printed.split("tiny_val ")[1].split(",")[0])
    assert got == pytest.approx(expected, abs=2e-3) and expected > 0.01


def test_a_run_past_its_deadline_still_exports_its_last_checkpoint(script, tmp_path):
    out, work = tmp_path / "out", tmp_path / "work"
    # a 3 s budget is spent by the probe: the minimum of 500 steps is planned, the deadline cuts it short
    rc = script.main(["--out", str(out), "--work", str(work), "--minutes", "0.05", "--reserve-s", "0",
                      "--probe-steps", "3", "--min-steps", "500"] + _toy_overrides())
    assert rc == 0
    summary = json.load(open(out / "summary.json"))
    assert summary["steps"] == 500 and summary["stopped"] == "deadline" and 1 <= summary["steps_run"] < 500
    model = monsterpp.load_model(script.join(str(out)))
    assert model.config.encoder == "vitt"
