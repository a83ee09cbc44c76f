"""``monsterpp evaluate --dataset ddad|kitti_eigen`` on tiny real-layout folders, with fake predictors
whose errors are known, so every printed number is computed by hand here."""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest
import torch

import _support.mvs_factory as F
import _support.mvs as H
from monsterpp import methods as P
from monsterpp.cli import main

LN11, LN15 = math.log(1.1), math.log(1.5)


class Tagged:
    """Predicts a constant depth chosen by a tag the fixture wrote into the reference image."""

    multiple = 32

    def __init__(self, channel, table):
        self.channel, self.table, self.seen = channel, table, []

    def __call__(self, images, intrinsics, poses, depth_range):
        tag = int(images[0, 0, self.channel, 0, 0])
        self.seen.append({"shape": tuple(images.shape), "range": depth_range[0].tolist(),
                          "ref_pose": poses[0, 0].clone()})
        v = self.table[tag]
        d = torch.full_like(images[:, 0, :1], float(v[0] if isinstance(v, tuple) else v))
        if isinstance(v, tuple):            # (depth, column slice set to 0 = "no estimate")
            d[..., v[1]] = 0.0
        return d, torch.ones_like(d)


def _run(capsys, predictor, argv):
    P.MVS_METHODS.register("fake", lambda o: predictor)
    try:
        rc = main(["evaluate", "--method", "fake", "--no-progress"] + argv)
    finally:
        P.MVS_METHODS.unregister("fake")
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _ddad_gt(value):
    def fill(d):
        if value == 10:
            d[400:410, 600:610] = 10.0      # 100 counted pixels
            d[420, 600:610] = 90.0          # beyond the 80 m cap
            d[421, 600:610] = 0.5           # below 1 m
            d[10, 10:20] = 10.0             # outside the 448x768 centre crop
        else:
            d[500:510, 700:730] = 20.0      # 300 counted pixels
    return fill


@pytest.fixture(scope="module")
def ddad_root(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("ddad"))
    entries = [{"timestamp": t, "timestamp_back": t - 100, "timestamp_forward": t + 100, "Camera": "CAMERA_01"}
               for t in (200, 300)]
    return F.make_ddad(root, times=(100, 200, 300, 400), values={200: 1, 300: 2},
                       depth_fns={200: _ddad_gt(10), 300: _ddad_gt(20)}, json_entries=entries)


def test_ddad_per_image_then_mean(ddad_root, tmp_path, capsys):
    fake = Tagged(1, {21: 11.0, 22: 30.0})           # G = 20 + tag: image 1 -> 11 m, image 2 -> 30 m
    out = tmp_path / "r.json"
    rc, text, err = _run(capsys, fake, ["--dataset", "ddad", "--root", ddad_root, "--out", str(out)])
    assert rc == 0, err
    m = json.loads(out.read_text())["metrics"]
    # image 1: GT 10, pred 11 on 100 px; image 2: GT 20, pred 30 on 300 px; mean of the two images
    want = {"abs_rel": (0.1 + 0.5) / 2, "sq_rel": (1 / 10 + 100 / 20) / 2, "rmse": (1 + 10) / 2,
            "rmse_log": (LN11 + LN15) / 2, "a1": 0.5, "a2": 1.0, "a3": 1.0}
    for k, v in want.items():
        assert m[k] == pytest.approx(v, rel=1e-6), k
        assert f"{v:.4f}" in text
    assert m["abs_rel"] != pytest.approx((100 * 0.1 + 300 * 0.5) / 400)   # not pooled over pixels
    assert m["n_images"] == 2 and m["n_skipped"] == 0 and m["n_invalid_pred"] == 0
    assert "ddad (afnet protocol, split val, 2 pairs)" in text
    for s in fake.seen:
        assert s["shape"] == (1, 3, 3, 448, 768) and s["range"] == [1.0, 80.0]
        np.testing.assert_allclose(s["ref_pose"].numpy(), np.eye(4), atol=1e-6)   # world re-centred on the reference


def test_ddad_focal_normalisation_scales_sqrel_and_rmse_only(ddad_root, capsys, tmp_path):
    fake = Tagged(1, {21: 5.5, 22: 15.0})            # the same 10 % / 50 % errors in normalised units (s = 2)
    out = tmp_path / "r.json"
    rc, _, err = _run(capsys, fake, ["--dataset", "ddad", "--root", ddad_root, "--focal-norm", "1060",
                                     "--out", str(out)])
    assert rc == 0, err
    m = json.loads(out.read_text())["metrics"]
    # in normalised units (depth / 2) the caps move too: the 90 m pixels (45) now count, the 10 m ones are 5
    # image 1: 100 px (gt 5, pred 5.5) and 10 px (gt 45, pred 5.5); image 2: 300 px (gt 10, pred 15)
    a = {"abs_rel": (100 * 0.1 + 10 * 39.5 / 45) / 110, "sq_rel": (100 * 0.25 / 5 + 10 * 39.5 ** 2 / 45) / 110,
         "rmse": math.sqrt((100 * 0.25 + 10 * 39.5 ** 2) / 110), "a1": 100 / 110}
    b = {"abs_rel": 0.5, "sq_rel": 25 / 10, "rmse": 5.0, "a1": 0.0}
    for k in a:
        assert m[k] == pytest.approx((a[k] + b[k]) / 2, rel=1e-6), k


@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory):
    gt = {5: {**{(100, 100 + i): 10.0 for i in range(10)}, **{(101, 100 + i): 70.0 for i in range(5)}},
          7: {(200, 300 + i): 40.0 for i in range(20)},
          9: {(200, 300 + i): 40.0 for i in range(5)}}       # 5 valid pixels: skipped (AFNet needs more than 5)
    return F.make_kitti(str(tmp_path_factory.mktemp("kitti")), frames=(3, 5, 7, 9, 11), refs=(5, 7, 9), gt=gt)


def test_kitti_eigen_caps_skip_and_mean(kitti_root, tmp_path, capsys):
    fake = Tagged(2, {5: 11.0, 7: 60.0, 9: 1.0})     # B = frame number
    out = tmp_path / "r.json"
    rc, text, err = _run(capsys, fake, ["--dataset", "kitti_eigen", "--root", kitti_root, "--out", str(out)])
    assert rc == 0, err
    m = json.loads(out.read_text())["metrics"]
    want = {"abs_rel": 0.3, "sq_rel": (0.1 + 400 / 40) / 2, "rmse": (1 + 20) / 2, "rmse_log": (LN11 + LN15) / 2,
            "a1": 0.5, "a2": 1.0}
    for k, v in want.items():
        assert m[k] == pytest.approx(v, rel=1e-6), k
        assert f"{v:.4f}" in text
    assert m["n_images"] == 2 and m["n_skipped"] == 1
    assert all(s["shape"] == (1, 3, 3, 352, 1216) and s["range"] == [1.0, 60.0] for s in fake.seen)


def test_kitti_eigen_through_the_model_contract(kitti_root, tmp_path, capsys):
    fake = H.ContractModel(Tagged(2, {5: 11.0, 7: 60.0, 9: 1.0}))
    w = tmp_path / "w.safetensors"
    w.write_bytes(b"x")
    rc = main(["evaluate", "--dataset", "kitti_eigen", "--root", kitti_root, "--weights", str(w), "--no-progress",
               "--iters", "4", "--out", str(tmp_path / "r.json")], load_model=lambda path, device="cpu", **kw: fake)
    assert rc == 0
    assert json.loads((tmp_path / "r.json").read_text())["metrics"]["abs_rel"] == pytest.approx(0.3)
    assert len(fake.calls) == 3 and all(c["iters"] == 4 and c["return_confidence"] for c in fake.calls)


def test_invalid_predictions_are_counted_and_reported(kitti_root, capsys, tmp_path):
    # image 5's GT pixels sit at crop columns 87..96: columns 87..90 get no estimate, the rest 11 m
    fake = Tagged(2, {5: (11.0, slice(87, 91)), 7: 60.0, 9: 1.0})
    out = tmp_path / "r.json"
    rc, text, err = _run(capsys, fake, ["--dataset", "kitti_eigen", "--root", kitti_root, "--out", str(out)])
    assert rc == 0 and "4 ground-truth pixels had no valid prediction" in err
    m = json.loads(out.read_text())["metrics"]
    assert m["n_invalid_pred"] == 4 and m["abs_rel"] == pytest.approx(0.3)   # the other 6 pixels: 10 % each
    fake = Tagged(2, {5: 0.0, 7: 60.0, 9: 1.0})                                # nothing at all on image 5
    rc, _, err = _run(capsys, fake, ["--dataset", "kitti_eigen", "--root", kitti_root])
    assert rc == 2 and "0000000005: the method gave no positive finite depth" in err


def test_bad_options_are_named(kitti_root, ddad_root, capsys):
    fake = Tagged(2, {})
    for argv, match in ((["--dataset", "kitti_eigen", "--root", kitti_root, "--crop", "center"], "does not apply"),
                        (["--dataset", "ddad", "--root", ddad_root, "--crop", "kb"], "KITTI's"),
                        (["--dataset", "kitti_eigen", "--root", kitti_root, "--split", "val"], "MaGNet"),
                        (["--dataset", "ddad", "--root", ddad_root, "--submission", "x"], "no submission format")):
        rc, _, err = _run(capsys, fake, argv)
        assert rc == 2 and match in err, err
    if importlib.util.find_spec("monsterpp.volume.planesweep") is None:
        rc = main(["evaluate", "--dataset", "ddad", "--root", ddad_root, "--method", "planesweep", "--no-progress"])
        assert rc == 2 and "needs monsterpp.volume.planesweep" in capsys.readouterr().err
