"""monsterpp.jobs from Python: a resumable folder job, a bag job into an output bag, their counts and refusals
(the same objects under torchrun: tests/jobs/test_shards.py runs them through the command line on two ranks)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from _support.io import expected_fake_disparity, random_rgb
from _support.snapshot import SnapshotFake
from monsterpp.core.distributed import ShardEnv
from monsterpp.core.errors import InputError
from monsterpp.io.formats import read_pfm, write_image
from monsterpp.jobs.bags import BagJob
from monsterpp.jobs.base import Job, JobOptions
from monsterpp.jobs.pairs import PairsJob
from monsterpp.stream import ExtraOptions


@pytest.fixture
def folders(tmp_path):
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
    for k in range(4):
        write_image(tmp_path / "left" / f"f{k}.png", random_rgb(24, 40, seed=k))
        write_image(tmp_path / "right" / f"f{k}.png", random_rgb(24, 40, seed=50 + k))
    return tmp_path


def test_a_folder_job_resumes_and_counts(folders):
    out = folders / "out"
    first = PairsJob(folders / "left", folders / "right", out, options=ExtraOptions(confidence=True)).run(SnapshotFake())
    assert first.summary.done == 4 and first.summary.skipped == 0 and first.report.done == 4 and first.is_main
    for k in range(4):
        np.testing.assert_allclose(read_pfm(out / f"f{k}.pfm"),
                                   expected_fake_disparity(random_rgb(24, 40, seed=k)), rtol=1e-6)
    os.remove(out / "f2.pfm")  # as a killed run leaves it: the marker of that pair missing
    job = PairsJob(folders / "left", folders / "right", out, options=ExtraOptions(confidence=True),
                   job=JobOptions(skip_existing=True))
    assert [name for name, _, _ in job.todo] == ["f2"]
    again = job.run(SnapshotFake())
    assert (again.summary.done, again.summary.skipped, again.summary.failed) == (1, 3, [])
    assert again.summary.line("pair") == "done 1, skipped 3 (complete already), failed 0 of 4 pairs"


def test_a_resumable_job_records_a_bad_pair_and_goes_on(folders):
    (folders / "right" / "f1.png").write_bytes(b"broken")
    result = PairsJob(folders / "left", folders / "right", folders / "out",
                      job=JobOptions(skip_existing=True)).run(SnapshotFake())
    assert result.summary.done == 3 and [n for n, _ in result.summary.failed] == ["f1"]
    assert str(folders / "right" / "f1.png") in result.summary.failed[0][1]
    with pytest.raises(InputError, match="f1.png"):
        PairsJob(folders / "left", folders / "right", folders / "out2").run(SnapshotFake())


def test_the_job_refuses_to_overwrite_an_input(folders):
    with pytest.raises(InputError, match="would overwrite an input image"):
        PairsJob(folders / "left", folders / "right", folders / "left", options=ExtraOptions()).todo  # noqa: B018
    # "f0.png" is both an input and the disparity PNG of pair f0 when out is the left folder


def test_options_are_checked_before_any_work(folders):
    with pytest.raises(InputError, match="`max_depth` applies to depth and point clouds"):
        PairsJob(folders / "left", folders / "right", folders / "out", options=ExtraOptions(max_depth=3.0))


def test_job_options_and_the_rank_block():
    assert not JobOptions().continues and JobOptions(skip_existing=True).continues
    assert not JobOptions(skip_existing=True, keep_going=False).continues
    with Job(JobOptions()) as one:
        assert one.select(list(range(5)), lambda i: i == 4) == [0, 1, 2, 3, 4] and not one.reports
    with Job(JobOptions(skip_existing=True), env=ShardEnv.from_environ({})) as resumed:
        assert resumed.select(list(range(5)), lambda i: i in (1, 4)) == [0, 2, 3] and resumed.summary.skipped == 2
        assert resumed.reports


def test_a_bag_job_writes_an_output_bag_and_then_is_complete(tmp_path):
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader

    from monsterpp.testing.bags import stereo_sequence_bag

    bag, truth = stereo_sequence_bag(str(tmp_path / "drive"), "ros2", n=3, h=32, w=48)
    out_bag = tmp_path / "disp"
    job = BagJob(bag, "/cam/left/image_raw", "/cam/right/image_raw", out_bag=out_bag, out_points=True,
                 options=ExtraOptions(confidence=True))
    assert job.describe().endswith("3 matched pairs (equal stamps) of 3 /cam/left/image_raw and 3 "
                                   "/cam/right/image_raw frames; unmatched: 0 left, 0 right; running 3")
    result = job.run(SnapshotFake())
    assert result.summary.done == 3 and result.messages == 12
    with AnyReader([out_bag]) as r:
        topics = sorted({c.topic for c in r.connections})
        stamps = sorted({t for _, t, _ in r.messages()})
    assert topics == ["/monsterpp/confidence", "/monsterpp/depth", "/monsterpp/disparity", "/monsterpp/points2"]
    assert stamps == [s for s, _, _ in truth] and not os.path.exists(str(out_bag) + ".parts")
    done = BagJob(bag, "/cam/left/image_raw", "/cam/right/image_raw", out_bag=out_bag, job=JobOptions(skip_existing=True))
    assert done.prepare().finished and done.run(SnapshotFake()).summary.total == 0


def test_a_bag_job_refuses_what_does_not_apply(tmp_path):
    pytest.importorskip("rosbags")
    from monsterpp.testing.bags import stereo_sequence_bag

    bag, _ = stereo_sequence_bag(str(tmp_path / "drive"), "ros2", n=2, h=32, w=48)
    with pytest.raises(InputError, match="`save_mono` applies to image pairs and videos"):
        BagJob(bag, "/cam/left/image_raw", "/cam/right/image_raw", options=ExtraOptions(save_mono=True))
    job = BagJob(bag, "/cam/left/image_raw", "/cam/right/image_raw", start=1, end=2)
    assert len(job.selected) == 1
    apart, _ = stereo_sequence_bag(str(tmp_path / "apart"), "ros2", n=2, h=32, w=48, right_delay_ns=5_000_000)
    unmatched = BagJob(apart, "/cam/left/image_raw", "/cam/right/image_raw")
    assert "unmatched: 2 left, 2 right; running 0" in unmatched.describe()
    with pytest.raises(InputError, match="no pairs to run .*: 0 matched; no stamps match: give `sync_tolerance`"):
        unmatched.prepare()
