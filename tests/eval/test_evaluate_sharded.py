"""monsterpp.jobs.evaluate in one process: per-image predictions kept in --work-dir, reused by --skip-existing,
and the same metrics as the plain harness."""

from __future__ import annotations

import json
import os

import monsterpp.testing.layouts as F
from _support.cli import one_error
from _support.evaluate import Oracle, _run
from monsterpp.data import datasets as D


def test_work_dir_results_are_reused_and_score_like_one_pass(tmp_path, capsys):
    root, _ = F.make_kitti(str(tmp_path / "k"), 2015, n=3)
    oracle = Oracle(D.KITTI2015(root), lambda g: g + 0.7)
    rc, _ = _run(capsys, oracle, ["--dataset", "kitti2015", "--root", root, "--out", str(tmp_path / "plain.json")])
    assert rc == 0
    work = tmp_path / "work"
    rc, _ = _run(capsys, oracle, ["--dataset", "kitti2015", "--root", root, "--out", str(tmp_path / "a.json"),
                                  "--work-dir", str(work)])
    assert rc == 0 and sorted(os.listdir(work)) == ["00000000.npz", "00000001.npz", "00000002.npz"]
    os.unlink(work / "00000001.npz")                          # as if killed before image 1 was stored

    calls = []

    def counting(left, right):
        calls.append(1)
        return oracle(left, right)

    rc, _ = _run(capsys, counting, ["--dataset", "kitti2015", "--root", root, "--out", str(tmp_path / "b.json"),
                                    "--work-dir", str(work), "--skip-existing"])
    assert rc == 0 and len(calls) == 1                          # only the missing image was predicted
    plain, a, b = (json.loads((tmp_path / n).read_text()) for n in ("plain.json", "a.json", "b.json"))
    for k, v in plain["metrics"].items():
        assert a["metrics"][k] == v and b["metrics"][k] == v, k
    assert [p["name"] for p in b["per_image"]] == [p["name"] for p in plain["per_image"]]


def test_skip_existing_needs_a_place_for_the_results(tmp_path, capsys):
    from monsterpp.cli import main

    root, _ = F.make_kitti(str(tmp_path / "k"), 2015, n=1)
    rc = main(["evaluate", "--method", "sgbm", "--dataset", "kitti2015", "--root", root, "--skip-existing"])
    assert rc == 2
    assert one_error(capsys.readouterr().err) == (
        "monsterpp: error: --skip-existing keeps per-image predictions: give --work-dir DIR (or --out JSON)")
