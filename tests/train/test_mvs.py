"""Training the MVS model: the depth sequence loss by hand, recipes, and the trainer (exact resume)."""

import json
import math

import pytest
import torch

from monsterpp.train.losses import depth_sequence_loss, sequence_weights
from monsterpp.train.recipes import build_config
from monsterpp.train.recipes import recipe
from monsterpp.train.trainer import Trainer, find_checkpoints, load_checkpoint

PART = {"dataset": "synthetic_mvs", "root": ".", "repeat": 1, "sparse": False,
        "args": {"length": 3, "height": 64, "width": 64, "seed": 0, "n_views": 2}}
VAL = {"dataset": "synthetic_mvs", "root": ".", "repeat": 1, "sparse": False, "name": "heldout", "threshold": 3.0,
       "max_disp": None, "max_samples": 0, "args": {"length": 1, "height": 64, "width": 64, "seed": 9, "n_views": 2}}
TINY = ["train.max_steps=4", "train.batch_size=1", "train.threads=1", "train.train_iters=2", "val.iters=2",
        "log.every=1", "log.progress=false", "log.image_every=0", "val.every=0", "ckpt.every=0", "ckpt.keep=0",
        "ckpt.save_final_model=false", "augment.crop_size=64,64", "data.train=" + json.dumps([PART])]


def test_depth_sequence_loss_by_hand():
    gt = torch.tensor([[[[2.0, 4.0, 8.0]]]])
    valid = torch.tensor([[[1.0, 1.0, 0.0]]])                     # the third pixel is not supervised
    rng = torch.tensor([[1.0, math.e ** 2]])                       # ln range 2, 5 bins: 2 bins per unit ln
    p1 = torch.tensor([[[[2.0 * math.e ** 0.5, 4.0, 1.0]]]])       # errors 1 and 0 bins
    p2 = torch.tensor([[[[2.0, 4.0 * math.e ** -1.0, 1.0]]]])      # errors 0 and 2 bins
    init = torch.tensor([[[[2.0 * math.e ** 0.25, 4.0 * math.e ** 1.5, 1.0]]]])   # 0.5 and 3 bins
    loss, m = depth_sequence_loss([p1, p2], init, gt, valid, rng, 5, gamma=0.9, adjusted=True)
    w = sequence_weights(2, 0.9, True)
    smooth = (0.5 * 0.5 ** 2 + (3 - 0.5)) / 2
    assert loss.item() == pytest.approx(smooth + w[0] * 0.5 + w[1] * 1.0, rel=1e-5)
    assert m["train/abs_rel"].item() == pytest.approx((0 + (1 - math.e ** -1)) / 2, rel=1e-5)
    assert m["train/a1"].item() == 0.5
    lin, _ = depth_sequence_loss([p1, p2], None, gt, valid, rng, 5, space="depth", adjusted=False)
    expect = 0.9 * abs(2 * math.e ** 0.5 - 2) / 2 + 1.0 * abs(4 * math.e ** -1 - 4) / 2
    assert lin.item() == pytest.approx(expect, rel=1e-5)
    with pytest.raises(ValueError, match="depth_space"):
        depth_sequence_loss([p1], None, gt, valid, rng, 5, space="inverse")
    # no valid pixel: an exact zero that still reaches the parameters
    p = p1.clone().requires_grad_(True)
    zero, _ = depth_sequence_loss([p], p, gt, torch.zeros_like(valid), rng, 5)
    zero.backward()
    assert zero.item() == 0 and p.grad is not None


def test_mvs_recipes_follow_the_protocol():
    d, k, s = recipe("mvs_ddad"), recipe("mvs_kitti"), recipe("mvs_synthetic")
    assert d["model"]["name"] == k["model"]["name"] == "monsterpp_mvs_vitl"
    assert d["optim"]["lr"] == k["optim"]["lr"] == 1e-4
    assert d["augment"]["crop_size"] == [448, 768] and d["augment"]["mvs_color"] == "none"
    assert k["augment"]["crop_size"] == [352, 1216] and k["augment"]["mvs_color"] == "afnet"
    assert d["data"]["train"][0]["dataset"] == "ddad" and k["data"]["train"][0]["dataset"] == "kitti_eigen"
    assert d["train"]["max_steps"] == 30 * 75900 // 12 and k["train"]["max_steps"] == 60 * (22285 // 9)
    assert s["model"]["name"] == "monsterpp_mvs_tiny" and s["data"]["train"][0]["dataset"] == "synthetic_mvs"


def _same_state(a, b):
    assert a["step"] == b["step"]
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for i in a["optimizer"]["state"]:
        for key, v in a["optimizer"]["state"][i].items():
            assert torch.equal(torch.as_tensor(v), torch.as_tensor(b["optimizer"]["state"][i][key]))


def test_trainer_trains_the_mvs_model_and_resumes_exactly(tmp_path):
    full = str(tmp_path / "full")
    res = Trainer(build_config("mvs_synthetic", TINY + ["val.at_end=true", "val.datasets=" + json.dumps([VAL])]),
                  full).fit()
    assert res["step"] == 4 and res["stopped"] is None
    assert set(res["val"]) == {f"val/heldout/{k}" for k in ("abs_rel", "sq_rel", "rmse", "a1", "images")}
    assert res["val"]["val/heldout/images"] == 1 and 0 < res["val"]["val/heldout/abs_rel"] < 10
    with open(tmp_path / "full" / "metrics.jsonl") as f:
        rows = [json.loads(line) for line in f]
    train = [r for r in rows if "train/loss" in r]
    assert [r["step"] for r in train] == [1, 2, 3, 4]
    assert all(math.isfinite(r["train/loss"]) and 0 <= r["train/a1"] <= 1 for r in train)
    assert "train/loss_mono" in train[0]                       # mvs_synthetic trains the monocular branch

    part = str(tmp_path / "part")
    cfg = build_config("mvs_synthetic", TINY + ["val.at_end=false", "val.datasets=[]"])
    assert Trainer(cfg, part, stop_after=2).fit()["stopped"] == "stop_after"
    assert Trainer(cfg, part, resume=True).fit()["step"] == 4
    _same_state(load_checkpoint(find_checkpoints(full)[-1]), load_checkpoint(find_checkpoints(part)[-1]))


def test_mono_target_is_inverse_depth():
    """The optional monocular term compares the branch's output with 1 / depth up to scale and shift:
    a perfect relative inverse depth (any scale, shift) costs nothing, depth itself does not."""
    from monsterpp.train.mvs import forward_loss

    class Fake(torch.nn.Module):
        def __init__(self, mono):
            super().__init__()
            self.mono, self.p = mono, torch.nn.Parameter(torch.zeros(()))

        def forward(self, images, intrinsics, poses, depth_range, iters, test_mode):
            from monsterpp.models import MVSOutput
            d = gt + self.p
            return MVSOutput(depth=d, init_depth=d, depth_preds=[d], depth_mono=self.mono)

    gt = torch.rand(1, 1, 8, 8) * 5 + 1
    batch = {"images": torch.zeros(1, 2, 3, 8, 8), "intrinsics": torch.eye(3).repeat(1, 2, 1, 1),
             "poses": torch.eye(4).repeat(1, 2, 1, 1), "depth_range": torch.tensor([[1.0, 8.0]]), "depth": gt,
             "valid": torch.ones(1, 8, 8)}
    cfg = build_config("mvs_synthetic", [])
    for mono, expect_zero in ((3.0 / gt + 0.2, True), (gt, False)):
        _, metrics, _ = forward_loss(Fake(mono), batch, cfg, torch.device("cpu"), 48, lambda: torch.no_grad())
        assert (metrics["train/loss_mono"].item() < 1e-4) == expect_zero
