"""SGBM baseline: the calibration's ndisp and left padding; short benchmark names."""

import json
import os

import numpy as np
import pytest

from monsterpp.cli import main
from monsterpp.data.scenes import render_stereo_pair
from monsterpp.eval import evaluate as EV
from monsterpp.io.formats import write_image, write_pfm
from monsterpp.methods import SGBMPredictor, load_method


def _middlebury2014_scene(root, h=160, w=320, max_disp=40.0, ndisp=48, seed=11):
    """One generated scene in the Middlebury 2014 layout, with its calib.txt (ndisp) and exact GT."""
    r = render_stereo_pair(h, w, seed=seed, max_disp=max_disp, low_texture_prob=0.0)
    sd = os.path.join(root, "Generated-perfect")
    os.makedirs(sd)
    write_image(os.path.join(sd, "im0.png"), r["left"])
    write_image(os.path.join(sd, "im1.png"), r["right"])
    write_pfm(os.path.join(sd, "disp0.pfm"), np.where(r["valid"], r["disp"], np.inf).astype(np.float32))
    with open(os.path.join(sd, "calib.txt"), "w") as f:
        f.write(f"cam0=[{r['focal']} 0 {(w - 1) / 2}; 0 {r['focal']} {(h - 1) / 2}; 0 0 1]\n"
                f"cam1=[{r['focal']} 0 {(w - 1) / 2}; 0 {r['focal']} {(h - 1) / 2}; 0 0 1]\n"
                f"doffs=0\nbaseline=1000\nwidth={w}\nheight={h}\nndisp={ndisp}\nisint=0\n")
    return r


def test_sgbm_uses_ndisp_and_pads_the_left_border(tmp_path):
    r = _middlebury2014_scene(str(tmp_path))
    assert r["disp"].max() < 48
    # before: OpenCV's 192-disparity search, no padding: the left 192 of 320 columns get no estimate
    before = EV.evaluate(SGBMPredictor(192, pad_left=False), "mb2014", str(tmp_path), progress=False)["metrics"]
    after = EV.evaluate(load_method("sgbm", {}), "mb2014", str(tmp_path), progress=False)["metrics"]
    assert before["invalid-all"] > 55.0
    assert after["invalid-all"] < 10.0
    assert after["bad2-all"] < before["bad2-all"] - 40.0
    # what each did: 48 disparities from calib.txt, and padding removes the dead band
    sgbm = SGBMPredictor()
    est = sgbm(r["left"], r["right"], ndisp=48)
    assert list(sgbm._matchers) == [48]
    unpadded = SGBMPredictor(pad_left=False)(r["left"], r["right"], ndisp=48)
    assert np.isinf(unpadded[:, :48]).all() and np.isfinite(est[:, 8:48]).mean() > 0.8
    # an explicit range (--max-disp) wins over the calibration
    explicit = SGBMPredictor(33)
    explicit(r["left"], r["right"], ndisp=48)
    assert list(explicit._matchers) == [48] and SGBMPredictor(50).num_disparities == 64


def test_sgbm_cli_and_short_dataset_names(tmp_path, capsys):
    _middlebury2014_scene(str(tmp_path / "mb"))
    out = tmp_path / "r.json"
    rc = main(["evaluate", "--dataset", "MB-2014", "--root", str(tmp_path / "mb"), "--method", "sgbm",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    res = json.loads(out.read_text())
    assert res["benchmark"] == "middlebury2014" and res["metrics"]["invalid-all"] < 10.0
    assert "middlebury2014 (official protocol" in capsys.readouterr().out
    for short, full in (("kitti15", "kitti2015"), ("KITTI_12", "kitti2012"), ("mb", "middlebury"),
                        ("middeval3", "middlebury"), ("eth3d", "eth3d"), ("sf", "sceneflow"), ("kitti2015", "kitti2015")):
        assert EV.resolve_benchmark(short) == full
    with pytest.raises(ValueError, match=r"unknown benchmark 'kitti'; known: .*eth3d, .*short names: .*kitti15"):
        EV.resolve_benchmark("kitti")
    with pytest.raises(SystemExit):
        main(["evaluate", "--dataset", "nope", "--root", str(tmp_path), "--method", "sgbm"])
    assert "unknown benchmark 'nope'" in capsys.readouterr().err
