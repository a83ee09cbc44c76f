"""monsterpp.jobs.pairs: image pairs on disk into the files of ``predict``, a job over one stream."""

from __future__ import annotations

import os

import numpy as np
import pytest

import monsterpp
from _support.io import expected_fake_disparity, random_rgb
from _support.snapshot import SnapshotFake
from monsterpp.core.errors import InputError
from monsterpp.io.formats import read_kitti_disparity, read_pfm, write_image
from monsterpp.jobs.base import JobOptions
from monsterpp.jobs.pairs import PairsJob, check_no_overwrite, pair_complete
from monsterpp.stream import ExtraOptions


@pytest.fixture
def pairs(tmp_path):
    out = []
    for k in range(3):
        lp, rp = tmp_path / f"l{k}.png", tmp_path / f"r{k}.png"
        write_image(lp, random_rgb(20, 36, seed=k))
        write_image(rp, random_rgb(20, 36, seed=10 + k))
        out.append((f"n{k}", str(lp), str(rp)))
    return out


def test_every_pair_writes_its_files_with_the_pfm_as_marker(pairs, tmp_path):
    seen = []
    report = PairsJob.for_pairs(pairs, tmp_path / "out", save_npy=True).run(SnapshotFake(), progress=seen.append).report
    assert report.done == 3 and report.failed == [] and seen == [1, 2, 3]
    for k, (name, left, _) in enumerate(pairs):
        assert pair_complete(tmp_path / "out", name)
        want = expected_fake_disparity(random_rgb(20, 36, seed=k))
        np.testing.assert_allclose(read_pfm(tmp_path / "out" / f"{name}.pfm"), want, rtol=1e-6)
        np.testing.assert_allclose(np.load(tmp_path / "out" / f"{name}.npy"), want, rtol=1e-6)
        disp, valid = read_kitti_disparity(tmp_path / "out" / f"{name}.png")
        assert valid.all() and np.abs(disp - want).max() <= 1 / 256
    assert not pair_complete(tmp_path / "out", "other")


def test_a_bound_predictor_and_the_extra_options(pairs, tmp_path):
    predictor = monsterpp.Predictor(SnapshotFake())
    options = ExtraOptions(confidence=True, focal=50.0, baseline=0.2)
    report = PairsJob.for_pairs(pairs[:1], tmp_path / "out", options=options, color=False).run(predictor).report
    assert report.done == 1
    files = sorted(os.listdir(tmp_path / "out"))
    assert files == ["n0.pfm", "n0.ply", "n0.png", "n0_conf.pfm", "n0_conf.png", "n0_depth.pfm", "n0_depth.png"]
    depth = read_pfm(tmp_path / "out" / "n0_depth.pfm")
    disp = read_pfm(tmp_path / "out" / "n0.pfm")
    np.testing.assert_allclose(depth, 50.0 * 0.2 / disp, rtol=1e-5)


def test_no_output_replaces_an_input(pairs, tmp_path):
    sink = PairsJob.for_pairs([], tmp_path).sink
    check_no_overwrite(pairs, tmp_path / "elsewhere", sink.suffixes)
    clash = [("l0", pairs[0][1], pairs[0][2])]  # l0.png is both the input and the disparity PNG
    with pytest.raises(InputError, match=r"writing .*l0.png would overwrite an input image; choose another `out`"):
        check_no_overwrite(clash, tmp_path, sink.suffixes)
    with pytest.raises(InputError, match="would overwrite"):
        PairsJob.for_pairs(clash, tmp_path)  # refused when the job is built, before any model runs


def test_a_bad_pair_names_both_files_or_is_recorded(pairs, tmp_path):
    write_image(pairs[1][2], random_rgb(22, 36, seed=3))
    with pytest.raises(InputError) as e:
        PairsJob.for_pairs(pairs, tmp_path / "out").run(SnapshotFake())
    assert str(e.value).startswith(f"{pairs[1][1]} and {pairs[1][2]}: left and right images differ in size: left is "
                                   "20x36 (HxW), right is 22x36 (HxW)")
    report = PairsJob.for_pairs(pairs, tmp_path / "out2", job=JobOptions(keep_going=True)).run(SnapshotFake()).report
    assert report.done == 2 and [n for n, _ in report.failed] == ["n1"]
