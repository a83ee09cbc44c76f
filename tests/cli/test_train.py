"""``monsterpp train`` end to end on procedural scenes."""

import glob
import json
import os


from _support.train import TINY, VAL_PART
from monsterpp.cli import main


def test_train_end_to_end(tmp_path, capsys):
    run = str(tmp_path / "run")
    args = ["train", "--config", "synthetic_rt", "--run-dir", run] + TINY + [
        "max_steps=2", "log.image_every=1", "val.at_end=true", "val.datasets=" + json.dumps([VAL_PART]),
        "ckpt.save_final_model=true", "log.tensorboard=true"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "done: step 2" in out and "synthetic/epe" in out
    with open(os.path.join(run, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["recipe"] == "synthetic_rt" and cfg["train"]["max_steps"] == 2
    with open(os.path.join(run, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    train_rows = [r for r in rows if "train/loss" in r]
    assert [r["step"] for r in train_rows] == [1, 2]
    assert {"train/epe", "train/1px", "train/3px", "train/5px", "train/learning_rate"} <= set(train_rows[0])
    val = [r for r in rows if "val/synthetic/epe" in r]
    assert len(val) == 1 and val[0]["val/synthetic/images"] == 1.0 and val[0]["val/synthetic/epe"] >= 0
    assert os.listdir(os.path.join(run, "checkpoints")) == ["step_00000002.pt"]
    try:
        import tensorboard  # noqa: F401
        assert glob.glob(os.path.join(run, "tb", "events.out.tfevents.*"))
    except ImportError:
        pass
    import monsterpp
    model = monsterpp.load_model(os.path.join(run, "model.safetensors"))
    assert model.config.variant == "rt" and model.config.max_disp == 64

    # --resume without --config reads the run's config; the run is complete, so nothing more happens
    assert main(["train", "--run-dir", run, "--resume", "log.progress=false"]) == 0
    assert "resumed from" in capsys.readouterr().out


def test_list_print_and_errors(tmp_path, capsys):
    assert main(["train", "--list"]) == 0
    listing = capsys.readouterr().out
    for name in ("sceneflow", "kitti", "eth3d_stage1", "eth3d", "middlebury_stage1", "middlebury", "mix_all",
                 "rt_sceneflow", "rt_kitti", "rt_eth3d", "rt_middlebury", "rt_zero_shot", "synthetic_rt",
                 *(f"sceneflow_ablation_{row}" for row in ("baseline", "mono_conv", "mono_mgr", "mono_mgr_conv",
                                                           "mono_mgr_sga", "full"))):
        assert f"\n{name} " in "\n" + listing
    # One column of names, the descriptions aligned after the longest.
    starts = {len(line) - len(line.split("  ", 1)[1].lstrip()) for line in listing.splitlines()}
    assert len(starts) == 1
    assert main(["train", "--config", "rt_kitti", "--print-config", "optim.lr=3e-5"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["optim"]["lr"] == 3e-5 and cfg["augment"]["crop_size"] == [352, 1216]
    assert main(["train", "--config", "synthetic_rt", "optim.lrr=1"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'optim.lr'" in err and err.count("\n") == 1
    assert main(["train"]) == 2
    assert "--config" in capsys.readouterr().err
    # a recipe whose datasets are not on disk says where it looked
    assert main(["train", "--config", "sceneflow", "--run-dir", str(tmp_path / "r"),
                 "data.root=" + str(tmp_path / "nodata"), "log.tensorboard=false", "log.progress=false"]) == 2
    assert "sceneflow" in capsys.readouterr().err
