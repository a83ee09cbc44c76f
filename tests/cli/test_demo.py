"""``monsterpp demo`` and ``scripts/demo.sh``: the sample pair through a model, the outputs and the numbers."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import torch

import monsterpp
from _support.io import REPO_ROOT, SAMPLE_DIR, FakeStereoModel, expected_fake_disparity
from monsterpp import cli
from monsterpp.app.demo import disparity_metrics
from monsterpp.io.formats import read_image, read_kitti_disparity, read_pfm, write_image, write_pfm
from monsterpp.io.viz import colorize_disparity

LABEL = 22  # labelled_grid's default strip height


@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    monkeypatch.delenv(cli.WEIGHTS_ENV, raising=False)
    monkeypatch.setenv("MONSTERPP_CACHE", str(tmp_path / "state"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    return tmp_path


def run_cli(capsys, *argv, load=None):
    rc = cli.main([str(a) for a in argv], load_model=load)
    out, err = capsys.readouterr()
    return rc, out, err


def printed_metrics(out: str) -> dict:
    m = re.search(r"EPE ([\d.]+) px, bad-1 ([\d.]+)%, bad-2 ([\d.]+)%, bad-3 ([\d.]+)%", out)
    assert m, out
    return dict(zip(("epe", "bad1", "bad2", "bad3"), map(float, m.groups())))


def test_disparity_metrics_values():
    gt = np.full((4, 5), 10.0, dtype=np.float32)
    gt[0, 0] = np.inf  # no ground truth there
    gt[0, 1] = 0.0
    pred = gt.copy()
    pred[1, :] += np.array([0.5, 1.5, 2.5, 3.5, 0.0])  # errors 0.5, 1.5, 2.5, 3.5, 0 on 5 of 18 valid pixels
    pred[0, :2] = 99.0  # ignored: invalid ground truth
    m = disparity_metrics(pred, gt)
    assert m["epe"] == pytest.approx(8.0 / 18)
    assert (m["bad1"], m["bad2"], m["bad3"]) == pytest.approx((300 / 18, 200 / 18, 100 / 18))
    assert m["valid_fraction"] == pytest.approx(18 / 20)


def test_demo_with_a_random_weight_tiny_model(capsys, clean_env, monkeypatch):
    """The real embedded-default path (a float16 safetensors file) on a 64x128 crop of the sample."""
    tmp = clean_env
    torch.manual_seed(0)
    weights = monsterpp.save_model(monsterpp.create_model("monsterpp_tiny"), tmp / "tiny.safetensors",
                                   dtype=torch.float16)
    monkeypatch.setenv("MONSTERPP_DEFAULT_WEIGHTS", str(weights))
    left, right = (read_image(os.path.join(SAMPLE_DIR, f)) for f in ("left.png", "right.png"))
    gt = read_pfm(os.path.join(SAMPLE_DIR, "disp_gt.pfm"))[:64, :128]
    write_image(tmp / "l.png", left[:64, :128])
    write_image(tmp / "r.png", right[:64, :128])
    write_pfm(tmp / "gt.pfm", gt)

    rc, out, err = run_cli(capsys, "demo", "--left", tmp / "l.png", "--right", tmp / "r.png", "--gt", tmp / "gt.pfm",
                           "--out", tmp / "demo", "--iters", 1, "--device", "cpu")
    assert rc == 0, err
    assert "Apache License 2.0" in err  # the default's licence, first use
    disp = read_pfm(tmp / "demo" / "disparity.pfm")
    assert disp.shape == (64, 128) and disp.dtype == np.float32 and np.isfinite(disp).all()
    kitti, valid = read_kitti_disparity(tmp / "demo" / "disparity.png")
    ok = np.isfinite(disp) & (disp > 0)
    assert np.array_equal(valid, ok)
    assert np.abs(kitti[valid] - disp[valid]).max() <= 0.5 / 256 + 1e-6 or (disp[valid] > 255.99).any()
    expected_color = colorize_disparity(disp, min_disp=float(gt.min()), max_disp=float(gt.max()))
    assert np.array_equal(read_image(tmp / "demo" / "disparity_color.png"), expected_color)
    side = read_image(tmp / "demo" / "side_by_side.png")
    assert side.shape == (2 * (64 + LABEL), 2 * 128, 3)
    assert np.array_equal(side[LABEL:LABEL + 64, :128], left[:64, :128])  # top left: the left image
    assert np.array_equal(side[LABEL:LABEL + 64, 128:], expected_color)  # top right: the prediction

    want = disparity_metrics(disp, gt)
    got = printed_metrics(out)
    for k in got:
        assert got[k] == pytest.approx(want[k], abs=0.006), k
    record = json.loads((tmp / "demo" / "metrics.json").read_text())
    assert record["epe"] == pytest.approx(want["epe"]) and record["iters"] == 1 and record["weights"] == "default"
    assert record["model"]["encoder"] == "vitt"


def test_demo_defaults_to_the_sample_pair(capsys, clean_env, monkeypatch):
    tmp = clean_env
    fake = FakeStereoModel(iters=4)
    weights = tmp / "fake.safetensors"
    weights.write_bytes(b"read by the fake loader only")
    rc, out, err = run_cli(capsys, "demo", "--weights", weights, "--out", tmp / "demo", "--device", "cpu",
                           load=lambda path, **kw: fake)
    assert rc == 0, err
    left = read_image(os.path.join(SAMPLE_DIR, "left.png"))
    gt = read_pfm(os.path.join(SAMPLE_DIR, "disp_gt.pfm"))
    expected = expected_fake_disparity(left)
    disp = read_pfm(tmp / "demo" / "disparity.pfm")
    np.testing.assert_allclose(disp, expected, atol=1e-4)
    side = read_image(tmp / "demo" / "side_by_side.png")
    assert side.shape == (2 * (256 + LABEL), 2 * 512, 3)  # left | prediction over ground truth | error
    gt_color = colorize_disparity(gt, min_disp=float(gt.min()), max_disp=float(gt.max()))
    assert np.array_equal(side[2 * LABEL + 256:, :512], gt_color)
    assert side[:LABEL].mean() < 80 and side[:LABEL].max() == 255  # a dark strip with white label text
    want = disparity_metrics(disp, gt)
    got = printed_metrics(out)
    assert got["epe"] == pytest.approx(want["epe"], abs=0.006) and got["bad3"] == pytest.approx(want["bad3"], abs=0.06)
    assert f"on {os.path.join(SAMPLE_DIR, 'left.png')} (512x256)" in out
    assert sorted(os.listdir(tmp / "demo")) == ["disparity.pfm", "disparity.png", "disparity_color.png",
                                                "metrics.json", "side_by_side.png"]


def test_demo_without_the_default_file_says_which(capsys, clean_env, monkeypatch):
    tmp = clean_env
    monkeypatch.setenv("MONSTERPP_DEFAULT_WEIGHTS", str(tmp / "monsterpp_tiny.safetensors"))
    rc, _, err = run_cli(capsys, "demo", "--out", tmp / "demo")
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"monsterpp: error: the default weights file is missing: {tmp / 'monsterpp_tiny.safetensors'}")
    assert not (tmp / "demo").exists()


def test_demo_option_errors_are_one_line(capsys, clean_env):
    rc, _, err = run_cli(capsys, "demo", "--left", os.path.join(SAMPLE_DIR, "left.png"))
    assert rc == 2 and err.strip() == "monsterpp: error: --left and --right go together (with --gt optionally)"


@pytest.mark.skipif(os.path.realpath(sys.prefix) != os.path.realpath(os.path.join(REPO_ROOT, ".venv")),
                    reason="scripts/demo.sh sets up and uses the repository's .venv")
def test_demo_script_names_the_missing_default_file(tmp_path):
    env = dict(os.environ, MONSTERPP_DEFAULT_WEIGHTS=str(tmp_path / "absent.safetensors"),
               MONSTERPP_DEMO_OUT=str(tmp_path / "demo"), MONSTERPP_CACHE=str(tmp_path / "state"))
    env.pop(cli.WEIGHTS_ENV, None)
    proc = subprocess.run(["bash", os.path.join(REPO_ROOT, "scripts", "demo.sh")], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith(
        f"monsterpp: error: the default weights file is missing: {tmp_path / 'absent.safetensors'}")
    assert not (tmp_path / "demo").exists()
