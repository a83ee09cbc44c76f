"""Region splits (edges, occlusion, distance) and the paper-table suites, on synthetic data and fake predictors."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from monsterpp.cli import main
from monsterpp.data import datasets as D
from monsterpp.eval.metrics import StereoAccumulator
from monsterpp.eval.regions import RegionAccumulator, canny_edges, parse_regions
from monsterpp.methods import STEREO_METHODS
import monsterpp.testing.layouts as F
import monsterpp.testing.layouts_fts as G
from _support.evaluate import Oracle, _run


def _step_image(h=40, w=60, x0=30):
    img = np.zeros((h, w, 3), np.uint8)
    img[:, x0:] = 200
    return img


def test_canny_finds_exactly_the_step_edge():
    pytest.importorskip("skimage")
    e = canny_edges(_step_image())
    cols = np.unique(np.nonzero(e)[1])
    assert e[5:-5].any(axis=1).all()           # the edge is found on every row away from the border
    assert set(cols) <= {29, 30}               # and nowhere else (flat halves have no gradient)
    assert not canny_edges(np.full((40, 60, 3), 90, np.uint8)).any()
    wide = canny_edges(_step_image(), dilation=2)
    assert set(np.unique(np.nonzero(wide)[1])) <= set(range(27, 33)) and wide.sum() > e.sum()


def test_edge_regions_scores_by_hand():
    pytest.importorskip("skimage")
    left = _step_image()
    edges = canny_edges(left)
    gt = np.full(edges.shape, 5.0, np.float32)
    pred = np.where(edges, gt + 2.0, gt + 0.5).astype(np.float32)
    acc = RegionAccumulator(["edges"], lambda: StereoAccumulator((1.0,), "pooled", "per_image"))
    acc.update(pred, {"left": left, "disp": gt, "valid": np.ones_like(edges), "meta": {"name": "step"}})
    r = acc.result()
    assert r["edges"]["epe"] == pytest.approx(2.0) and r["edges"]["bad1"] == pytest.approx(100.0)
    assert r["non-edges"]["epe"] == pytest.approx(0.5) and r["non-edges"]["bad1"] == pytest.approx(0.0)
    assert acc.missing() == []
    with pytest.raises(ValueError, match="unknown region kind"):
        parse_regions("edges,corners")


def test_evaluate_regions_occlusion_and_distance(tmp_path, capsys):
    root, _ = F.make_kitti(str(tmp_path / "k"), 2015)
    ds = D.KITTI2015(root)
    noise = lambda g: np.where(np.arange(48)[None] < 4, g + 5.0, g).astype(np.float32)  # the occluded band
    out = tmp_path / "r.json"
    rc, text = _run(capsys, Oracle(ds, noise), ["--dataset", "kitti2015", "--root", root,
                                               "--regions", "occlusion,distance", "--distance-split", "4.25",
                                               "--out", str(out)])
    assert rc == 0
    r = json.loads(out.read_text())["regions"]
    occ = 4 * 24 - 4                  # columns 0-3, minus the 4 holes of row 0 there
    far = 24 * 24 - 5                 # d = 4 + 0.5 k / 47 < 4.25 for k < 23.5; 5 holes in row 0
    assert r["occluded"]["epe"] == pytest.approx(5.0) and r["occluded"]["bad3"] == pytest.approx(100.0)
    assert r["non-occluded"]["epe"] == pytest.approx(0.0) and r["non-occluded"]["bad3"] == 0.0
    assert r["far"]["epe"] == pytest.approx(5.0 * occ / far) and r["far"]["bad3"] == pytest.approx(100.0 * occ / far)
    assert r["near"]["epe"] == 0.0
    assert "occluded/bad3" in text and f"{100.0 * occ / far:.4f}" in text
    # a dataset without occlusion masks says so
    sf, _ = F.make_sceneflow(str(tmp_path / "sf"), "merged")
    rc, text = _run(capsys, Oracle(D.SceneFlow(sf, "TEST")), ["--dataset", "sceneflow", "--root", sf,
                                                            "--regions", "occlusion"])
    assert rc == 0 and "(no occlusion regions: the dataset has no masks for them)" in text


def _zero_shot_roots(tmp_path):
    k12, _ = F.make_kitti(str(tmp_path / "kitti12"), 2012)
    k15, _ = F.make_kitti(str(tmp_path / "kitti15"), 2015)
    midd, _ = F.make_middeval3(str(tmp_path / "midd"))
    return {"kitti2012": k12, "kitti2015": k15, "middlebury": midd}


def test_zero_shot_suite_prints_the_paper_table(tmp_path, capsys):
    roots = _zero_shot_roots(tmp_path)
    sets = [D.KITTI2012(roots["kitti2012"]), D.KITTI2015(roots["kitti2015"]),
            D.MiddEval3(roots["middlebury"], "training", "H")]
    tables = [Oracle(ds).table for ds in sets]
    lookup = {k: v for t in tables for k, v in t.items()}

    def predictor(left, right):
        g = np.where(np.isfinite(lookup[left.tobytes()]), lookup[left.tobytes()], 0).astype(np.float32)
        w = g.shape[1]
        if w == 48:  # KITTI: +4 px on columns 0-11 (the noc GT starts at column 4)
            return np.where(np.arange(w)[None] < 12, g + 4.0, g).astype(np.float32)
        return np.where((np.arange(w)[None] >= 3) & (np.arange(w)[None] < 6), g + 3.0, g).astype(np.float32)

    yml = tmp_path / "roots.yaml"
    pytest.importorskip("yaml")
    yml.write_text("".join(f"{k}: {os.path.relpath(v, tmp_path)}\n" for k, v in roots.items()) + "eth3d: missing_dir\n")
    out = tmp_path / "suite.json"
    rc, text = _run(capsys, predictor, ["--suite", "zero-shot", "--roots", str(yml), "--out", str(out)])
    assert rc == 0, text
    kitti = 100.0 * (8 * 24 - 1) / (24 * 44 - 1)     # noc pixels of columns 4-11 over all noc pixels (pooled)
    midd = 100.0 * 3 / 21                             # nocc columns 3-23: 3 of 21 columns off by 3 px (per image)
    res = json.loads(out.read_text())
    vals = {c["column"]: c["value"] for c in res["columns"]}
    assert vals["KITTI-12 (>3px)"] == pytest.approx(kitti) and vals["KITTI-15 (>3px)"] == pytest.approx(kitti)
    assert vals["Middlebury (>2px)"] == pytest.approx(midd) and vals["ETH3D (>1px)"] is None
    assert res["avg"] == pytest.approx((2 * kitti + midd) / 3) and res["avg_over"] == 3
    header = text.splitlines()[1]
    assert header.split("|")[1:] and [h.strip() for h in header.split("|")] == [
        "Method", "KITTI-12 (>3px)", "KITTI-15 (>3px)", "ETH3D (>1px)", "Middlebury (>2px)", "Avg."]
    row = [c.strip() for c in text.splitlines()[3].split("|")]
    assert row[1:] == [f"{kitti:.2f}", f"{kitti:.2f}", "-", f"{midd:.2f}", f"{(2 * kitti + midd) / 3:.2f} (3/4)"]
    assert "note: ETH3D (>1px): skipped:" in text and "missing_dir does not exist" in text


def test_drivingstereo_suite_and_json_roots(tmp_path, capsys):
    root, truth = G.make_drivingstereo(str(tmp_path / "ds"))
    roots = tmp_path / "roots.json"
    roots.write_text(json.dumps({"drivingstereo": root}))
    rc, text = _run(capsys, lambda l, r: np.full(l.shape[:2], 3.5, np.float32),
                    ["--suite", "drivingstereo", "--roots", str(roots)])
    assert rc == 0, text
    expect = {}
    for w in ("sunny", "cloudy", "rainy", "foggy"):
        ts = [t for k, t in truth.items() if k.startswith(f"{w}/half/")]
        bad = sum(int(((np.abs(3.5 - t["disp"]) > 3) & t["valid"] & (t["disp"] < 192)).sum()) for t in ts)
        n = sum(int((t["valid"] & (t["disp"] < 192)).sum()) for t in ts)
        expect[w] = 100.0 * bad / n
    lines = text.splitlines()
    assert [h.strip() for h in lines[1].split("|")] == ["Method", "Sunny", "Cloudy", "Rainy", "Foggy", "Avg."]
    row = [c.strip() for c in lines[3].split("|")]
    assert row[1:5] == [f"{expect[w]:.2f}" for w in ("sunny", "cloudy", "rainy", "foggy")]
    assert row[5] == f"{np.mean(list(expect.values())):.2f}"


def test_suite_argument_errors(tmp_path, capsys):
    bad = tmp_path / "r.yaml"
    bad.write_text("- just\n- a list\n")
    STEREO_METHODS.register("fake", lambda opts: (lambda l, r: l[..., 0].astype(np.float32)))
    try:
        assert main(["evaluate", "--method", "fake", "--suite", "zero-shot"]) == 2
        assert "--roots" in capsys.readouterr().err
        assert main(["evaluate", "--method", "fake", "--suite", "zero-shot", "--roots", str(bad)]) == 2
        assert "must map benchmark names to folders" in capsys.readouterr().err
        assert main(["evaluate", "--method", "fake"]) == 2
        assert "--dataset and --root" in capsys.readouterr().err
    finally:
        STEREO_METHODS.unregister("fake")
