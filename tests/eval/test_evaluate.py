"""`monsterpp evaluate` end to end on tiny benchmark folders: fake predictors and SGBM."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from monsterpp.cli import main
from monsterpp.data import datasets as D
from monsterpp.eval import metrics as M
from monsterpp.io.formats import read_kitti_disparity, read_pfm
from monsterpp.methods import SGBMPredictor
import monsterpp.testing.layouts as F
from _support.evaluate import Oracle, _run


def test_kitti2015_official_numbers(tmp_path, capsys):
    root, _ = F.make_kitti(str(tmp_path / "k"), 2015)

    def noise(g):
        p = g + 0.5
        p[:, -1] += 10.0  # every pixel of the last column is a D1 outlier (10 px, > 5 %)
        return p

    out = tmp_path / "r.json"
    rc, text = _run(capsys, Oracle(D.KITTI2015(root), noise), ["--dataset", "kitti2015", "--root", root, "--out", str(out)])
    assert rc == 0
    m = json.loads(out.read_text())["metrics"]
    valid_all, valid_noc = 24 * 48 - 5, 24 * 44 - 1        # see make_kitti: 5 holes in row 0, noc drops 4 columns
    assert m["D1-all-All"] == pytest.approx(100 * 48 / (2 * valid_all))
    assert m["D1-fg-All"] == pytest.approx(100 * 12 / (12 * 24))   # fg = bottom-right quarter, 12 of its pixels bad
    assert m["D1-bg-All"] == pytest.approx(100 * 12 / (valid_all - 12 * 24))
    assert m["D1-all-Noc"] == pytest.approx(100 * 24 / valid_noc)
    assert f"{m['D1-all-All']:.4f}" in text and "D1-bg-Noc" in text
    # the MonSter++ validator: disp_noc_0, > 3 px (no 5 % rule), pooled
    rc, text = _run(capsys, Oracle(D.KITTI2015(root, gt="noc"), noise),
                    ["--dataset", "kitti2015", "--root", root, "--protocol", "monster"])
    assert f"{100 * 24 / valid_noc:.4f}" in text and f"{(0.5 * valid_noc + 10 * 24) / valid_noc:.4f}" in text


def test_kitti2012_per_image(tmp_path, capsys):
    root, _ = F.make_kitti(str(tmp_path / "k"), 2012)
    ds = D.KITTI2012(root)
    first = ds[0]["left"].tobytes()
    oracle = Oracle(ds)
    oracle.noise = lambda g: g
    bad_first = lambda l, r: oracle(l, r) + (2.5 if l.tobytes() == first else 0.0)
    out = tmp_path / "r.json"
    rc, _ = _run(capsys, bad_first, ["--dataset", "kitti2012", "--root", root, "--out", str(out)])
    m = json.loads(out.read_text())["metrics"]
    assert m["Out-2-All"] == pytest.approx(50.0)   # image 1: 100 %, image 2: 0 % -> mean 50 % (per image)
    assert m["Avg-All"] == pytest.approx(1.25)


def test_middlebury_official_full_resolution_and_monster(tmp_path, capsys):
    base, _ = F.make_middeval3(str(tmp_path / "m"))
    oracle = Oracle(D.MiddEval3(base, "training", "H"))   # exact H-res disparity, 0 where GT unknown
    out = tmp_path / "r.json"
    rc, text = _run(capsys, oracle, ["--dataset", "middlebury", "--root", base, "--split", "trainingH", "--out", str(out)])
    m = json.loads(out.read_text())["metrics"]
    # H pixel (0, 0) (GT inf, predicted 0) covers F pixels (0..1, 0..1): 3 known ones are off by 4 px
    assert m["bad2-all"] == pytest.approx(100 * 3 / (24 * 48 - 1))
    assert m["bad2-nonocc"] == 0.0 and m["avgerr-all"] == pytest.approx(12 / (24 * 48 - 1))
    rc, text = _run(capsys, oracle, ["--dataset", "middlebury", "--root", base, "--protocol", "monster"])
    assert "bad2" in text and " 0.0000" in text


def test_sceneflow_and_max_samples(tmp_path, capsys):
    root, _ = F.make_sceneflow(str(tmp_path / "s"))
    out = tmp_path / "r.json"
    oracle = Oracle(D.SceneFlow(root, "TEST"), lambda g: g + 2.0)
    rc, text = _run(capsys, oracle, ["--dataset", "sceneflow", "--root", root, "--out", str(out), "--max-samples", "2"])
    r = json.loads(out.read_text())
    assert r["n_samples"] == 2 and r["metrics"]["epe"] == pytest.approx(2.0)
    assert r["metrics"]["bad1"] == 100.0 and r["metrics"]["bad3"] == 0.0
    # The ablation table's columns: EPE, >1px and the run time per pair.
    lines = dict(ln.split(None, 1) for ln in text.splitlines() if ln.split()[:1] in (["epe"], ["bad1"], ["s/pair"]))
    assert float(lines["epe"]) == pytest.approx(2.0) and float(lines["bad1"]) == 100.0
    assert float(lines["s/pair"]) == pytest.approx(r["runtime_s"], abs=1e-4) and r["runtime_s"] > 0


def test_sgbm_cli_subprocess_matches_in_process(tmp_path):
    pytest.importorskip("cv2")
    root, _ = F.make_eth3d(str(tmp_path / "e"), h=48, w=96, d=6)
    out = tmp_path / "sgbm.json"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [os.path.join(os.getcwd(), "src"), os.environ.get("PYTHONPATH")])))
    proc = subprocess.run([sys.executable, "-m", "monsterpp.cli", "evaluate", "--dataset", "eth3d", "--root", root,
                           "--method", "sgbm", "--max-disp", "16", "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(out.read_text())["metrics"]
    sgbm, acc, ds = SGBMPredictor(16), M.ETH3DAccumulator(), D.ETH3D(root)
    for i in range(len(ds)):
        s = ds[i]
        acc.update(sgbm(s["left"], s["right"]), np.where(s["valid"], s["disp"], np.inf), s["nocc"])
    want = acc.result()
    for k in ("bad1-nocc", "avgerr-all", "coverage-all", "rms-nocc"):
        assert got[k] == pytest.approx(want[k]), k
        assert f"{want[k]:.4f}" in proc.stdout
    assert got["bad1-nocc"] < 5.0 and got["coverage-all"] > 60.0  # SGBM solves a textured plane


def test_submissions(tmp_path, capsys):
    const = lambda l, r: np.full(l.shape[:2], 3.0, np.float32)
    kroot, _ = F.make_kitti(str(tmp_path / "k"), 2015)
    sub = tmp_path / "sub"
    rc, text = _run(capsys, const, ["--dataset", "kitti2015", "--root", kroot, "--split", "testing", "--submission", str(sub / "kitti")])
    assert rc == 0 and "nothing scored" in text
    d, v = read_kitti_disparity(sub / "kitti" / "disp_0" / "000001_10.png")
    assert v.all() and np.allclose(d, 3.0)
    mbase, _ = F.make_middeval3(str(tmp_path / "m"))
    _run(capsys, const, ["--dataset", "middlebury", "--root", mbase, "--split", "testH", "--submission", str(sub / "mb")])
    folder = sub / "mb" / "testH" / "Adirondack"
    assert np.allclose(read_pfm(folder / "disp0MonSterpp.pfm"), 3.0)
    float((folder / "timeMonSterpp.txt").read_text())
    eroot, _ = F.make_eth3d(str(tmp_path / "e"))
    _run(capsys, const, ["--dataset", "eth3d", "--root", eroot, "--split", "test", "--submission", str(sub / "eth")])
    txt = (sub / "eth" / "low_res_two_view" / "delivery_area_1l_test.txt").read_text()
    assert txt.startswith("runtime ") and np.allclose(read_pfm(sub / "eth" / "low_res_two_view" / "delivery_area_1l_test.pfm"), 3.0)


def test_sparse_middlebury_submission_name(tmp_path):
    from monsterpp.eval.submission import write_middlebury_submission
    p = write_middlebury_submission(str(tmp_path), "Scene", np.array([[1.0, np.inf]]), 0.5)
    assert p.endswith("disp0MonSterpp_s.pfm") and np.isinf(read_pfm(p)[0, 1])


def test_errors_are_one_line(tmp_path, capsys):
    rc = main(["evaluate", "--dataset", "eth3d", "--root", str(tmp_path / "none"), "--method", "sgbm"])
    assert rc == 2 and "two_view_training" in capsys.readouterr().err
    rc = main(["evaluate", "--dataset", "eth3d", "--root", str(tmp_path)])
    assert rc == 2 and "--weights" in capsys.readouterr().err
