"""The narrow stand-ins of the other priors (``dav1_vitt``, ``midas_beit_tiny``: the full-size classes on small
encoders) train with the same trainer and recipes, and export to ONNX; a prior trains alone and loads back."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from _support.train import TINY, TRAIN_PART
from monsterpp.core.config import tiny_config
from monsterpp.models.checkpoints import load_mono_weights
from monsterpp.models.factory import build_model
from monsterpp.mono import build_prior
from monsterpp.train.recipes import build_config
from monsterpp.train.trainer import Trainer, find_checkpoints, load_checkpoint


def _run(tmp_path, *extra):
    cfg = build_config("synthetic", TINY + ["model.name=monsterpp_tiny", "model.max_disp=64",
                                            "train.max_steps=2", "train.train_iters=5", *extra])
    res = Trainer(cfg, str(tmp_path)).fit()
    assert res["step"] == 2 and res["stopped"] is None
    return load_checkpoint(find_checkpoints(str(tmp_path))[-1])["model"]


@pytest.mark.parametrize("mono", ["dav1_vitt", "midas_beit_tiny"])
def test_stand_ins_train_with_the_prior_frozen(mono, tmp_path):
    torch.manual_seed(0)
    start = build_model(tiny_config(mono=mono, max_disp=64))
    prior = build_prior(mono)
    path = tmp_path / "prior.pth"
    torch.save(prior.official_state_dict(), path)
    trained = _run(tmp_path / "run", f"model.mono={mono}", f"model.mono_weights={path}", "ckpt.every=2")
    assert trained.keys() == start.state_dict().keys()
    loaded = build_model(tiny_config(mono=mono))
    load_mono_weights(loaded, path)
    frozen = {f"mono.{k}": v for k, v in loaded.mono.state_dict().items() if not k.startswith("feature_head.")}
    for k, v in frozen.items():  # the pretrained prior is exactly the file's, after training
        assert torch.equal(trained[k], v), k
    head = [k for k in trained if k.startswith("mono.feature_head.") and trained[k].is_floating_point()]
    moved = [k for k in head if not torch.equal(trained[k], loaded.state_dict()[k])]
    assert moved, "the feature head did not train"


def test_a_prior_trains_alone_and_loads_as_an_official_file(tmp_path):
    from monsterpp.train.prior import train_prior

    cfg = build_config("tiny_ablation_prior", ["train.max_steps=3", "train.batch_size=1", "data.num_workers=0",
                                               "train.threads=1", "log.every=1", "model.name=midas_beit_tiny",
                                               "augment.crop_size=64,96",
                                               "data.train=" + json.dumps([TRAIN_PART])])
    out = tmp_path / "prior.pth"
    result = train_prior(cfg, out)
    assert result["steps"] == 3 and np.isfinite(result["loss"])
    sd = torch.load(out, weights_only=True)
    assert all(k.startswith(("pretrained.", "scratch.")) for k in sd)  # MiDaS's own layout
    torch.manual_seed(1)
    fresh = build_prior("midas_beit_tiny")
    before = fresh.midas.scratch.output_conv[0].weight.clone()
    load_mono_weights(fresh, out)
    assert torch.equal(fresh.midas.scratch.output_conv[0].weight, sd["scratch.output_conv.0.weight"])
    assert not torch.equal(before, sd["scratch.output_conv.0.weight"])


def test_a_prior_run_refuses_resume(capsys, tmp_path):
    from monsterpp.cli import main

    assert main(["train", "--config", "tiny_ablation_prior", "--run-dir", str(tmp_path), "--resume"]) == 2
    assert "training a monocular prior runs in one go" in capsys.readouterr().err


def test_the_midas_stand_in_exports_to_onnx(tmp_path):
    """BEiT's relative position bias, resampled per window size, and MiDaS's readout in the graph."""
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    from monsterpp.export.onnx import export_onnx

    torch.manual_seed(0)
    model = build_model(tiny_config(mono="midas_beit_tiny", iters=2)).eval()
    path = export_onnx(model, tmp_path / "midas_tiny.onnx", 64, 96)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    g = torch.Generator().manual_seed(7)
    left = torch.rand(1, 3, 64, 96, generator=g) * 255
    right = torch.roll(left, shifts=-5, dims=-1)
    got = sess.run(["disparity"], {"left": left.numpy(), "right": right.numpy()})[0]
    with torch.inference_mode():
        ref = model(left, right).numpy()
    diff = np.abs(got - ref)
    assert got.shape == (1, 1, 64, 96) and diff.mean() < 1e-3 and diff.max() < 5e-2, (diff.mean(), diff.max())
