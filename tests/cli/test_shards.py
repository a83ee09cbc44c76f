"""monsterpp.cli.shards in one process: --skip-existing for image pairs and mvs (resumed runs equal whole ones,
failures listed), and what cannot be sharded."""

from __future__ import annotations

import os

import pytest

from _support.cli import one_error, run_cli
from _support.io import FakeLoader, FakeStereoModel, random_rgb
from monsterpp.io.formats import write_image


@pytest.fixture
def fake(tmp_path, monkeypatch):
    monkeypatch.delenv("MONSTERPP_WEIGHTS", raising=False)
    return FakeLoader(tmp_path / "w.pth", lambda: FakeStereoModel(iters=4))


def test_pairs_skip_existing_keeps_complete_ones_and_lists_failures(capsys, fake, tmp_path):
    for side in ("l", "r"):
        os.makedirs(tmp_path / side)
    for k in range(4):
        h = 30 if k == 2 else 40
        write_image(tmp_path / "l" / f"{k}.png", random_rgb(40, 50, k))
        write_image(tmp_path / "r" / f"{k}.png", random_rgb(h, 50, k + 9))    # pair 2: sizes differ
    out = tmp_path / "o"
    argv = ["predict", "--weights", fake[0], "--left", tmp_path / "l", "--right", tmp_path / "r", "--out", out]
    rc, _, err = run_cli(capsys, fake.load, *argv)
    assert rc == 2 and "differ in size" in one_error(err)                     # stops at the bad pair
    done = {p: os.stat(out / p).st_mtime_ns for p in os.listdir(out)}
    assert sorted(p for p in done if p.endswith(".pfm")) == ["0.pfm", "1.pfm"]
    rc, text, err = run_cli(capsys, fake.load, *argv, "--skip-existing")
    assert rc == 2
    assert "monsterpp: done 1, skipped 2 (complete already), failed 1 of 4 pairs" in text
    assert "monsterpp: failed: 2: " in text and "differ in size" in text
    assert one_error(err).startswith("monsterpp: error: 1 of 4 pairs failed (listed above; rerun with "
                                     "--skip-existing to retry them); the first: ")
    assert (out / "3.pfm").is_file()
    assert all(os.stat(out / p).st_mtime_ns == t for p, t in done.items())  # complete pairs untouched


def test_mvs_resumed_with_skip_existing_fuses_like_one_run(capsys, tmp_path):
    from monsterpp.cli import main
    from monsterpp.mvs.synthetic import write_synthetic_colmap

    scene = write_synthetic_colmap(str(tmp_path / "scene"), 4, 70, 100, seed=2)
    base = ["mvs", "--colmap", scene["colmap"], "--images", scene["images"], "--method", "planesweep",
            "--num-views", "3", "--num-depths", "12", "--max-dim", "48", "--no-progress"]
    assert main(base + ["--all", "--fuse", "--out", str(tmp_path / "whole")]) == 0
    assert main(base + ["--ref", "000", "--ref", "002", "--out", str(tmp_path / "part")]) == 0   # "killed" after two
    capsys.readouterr()
    assert main(base + ["--all", "--fuse", "--skip-existing", "--out", str(tmp_path / "part")]) == 0
    out = capsys.readouterr().out
    assert "monsterpp: done 2, skipped 2 (complete already), failed 0 of 4 views" in out
    assert (tmp_path / "part" / "fused.ply").read_bytes() == (tmp_path / "whole" / "fused.ply").read_bytes()


def test_video_is_not_sharded_or_resumed(capsys, fake, tmp_path, monkeypatch):
    rc, _, err = run_cli(capsys, fake.load, "predict", "--video", "a.mp4", "b.mp4", "--skip-existing")
    assert rc == 2 and one_error(err) == "monsterpp: error: --skip-existing applies to image pairs and bags, not --video"
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    rc, _, err = run_cli(capsys, fake.load, "predict", "--video", "a.mp4", "b.mp4")
    assert rc == 2 and one_error(err).startswith("monsterpp: error: --video runs in one process")
    rc, _, err = run_cli(capsys, None, "evaluate", "--suite", "zero-shot", "--roots", "r.yaml")
    assert rc == 2 and one_error(err).startswith("monsterpp: error: --suite and the multi-view benchmarks run in one")
