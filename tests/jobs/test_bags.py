"""monsterpp.jobs.bags: the geometry of a bag job, its sinks and refusals, resuming, and the output bag's spool."""

from __future__ import annotations

import os

import numpy as np
import pytest

from _support.snapshot import SnapshotFake
from monsterpp.core.errors import InputError
from monsterpp.io.formats import FormatError, read_pfm
from monsterpp.stream import BagSink, ExtraOptions, FileSink

pytest.importorskip("rosbags")
from monsterpp.io.ros.bags import StereoBag  # noqa: E402
from monsterpp.jobs.bags import (BagJob, BagOutputOptions, finish_out_bag, pair_complete, spool_folder,  # noqa: E402
                                 spool_path)
from monsterpp.jobs.base import JobOptions  # noqa: E402
from monsterpp.testing.bags import stereo_sequence_bag  # noqa: E402

L, R = "/cam/left/image_raw", "/cam/right/image_raw"


@pytest.fixture
def path(tmp_path):
    return stereo_sequence_bag(str(tmp_path / "drive"), "ros2", n=3, h=32, w=48)[0]


@pytest.fixture
def bag(path):
    return StereoBag.open(path, L, R)


def test_the_geometry_comes_from_camera_info_unless_given(path):
    geo = BagJob(path, L, R).prepare().geometry
    assert geo.rectified is not None and geo.rectified.focal == 50.0 and geo.rectified.baseline == pytest.approx(0.2)
    assert BagJob(path, L, R, options=ExtraOptions(focal=80.0, baseline=0.5)).prepare().geometry.rectified.focal == 80.0


def test_a_bag_without_camera_info_needs_a_geometry_for_depth(tmp_path):
    bare, _ = stereo_sequence_bag(str(tmp_path / "bare"), "ros2", n=2, h=32, w=48, camera_info=False)
    assert not BagJob(bare, L, R).prepare().geometry.known
    with pytest.raises(InputError, match=r"this needs the focal length and baseline, and .* has no camera_info beside"):
        BagJob(bare, L, R, out_bag=str(tmp_path / "o")).prepare()


def test_the_sink_and_its_refusals(path, tmp_path):
    files = BagJob(path, L, R, out=str(tmp_path / "f")).sink(64)
    assert isinstance(files, FileSink) and not files.original_frame and files.scale.range is None
    fixed = BagJob(path, L, R, disp_range=(1, 9)).sink(64)
    assert fixed.scale.range == (1.0, 9.0)
    out_bag = BagJob(path, L, R, out_bag=str(tmp_path / "o")).sink(64)
    assert isinstance(out_bag, BagSink) and out_bag.spool_folder == spool_folder(str(tmp_path / "o"))
    for kw, message in [
            (dict(out_points=True), "`out_points` applies to `out_bag`"),
            (dict(out_bag="x", options=ExtraOptions(no_ply=True)), "`no_ply` applies to the files"),
            (dict(disp_range=(5, 5)), "`disp_range` needs MIN < MAX, got 5.0 5.0")]:
        with pytest.raises(InputError, match=message):
            BagJob(path, L, R, **kw)  # before the bag is read


def test_resuming_skips_complete_pairs_and_keeps_one_colour_scale(path, bag, tmp_path):
    resume = JobOptions(skip_existing=True)
    first = BagJob(path, L, R, out=str(tmp_path / "out"), job=resume).run(SnapshotFake())
    assert first.summary.done == 3 and first.disp_range is not None
    os.remove(tmp_path / "out" / f"{bag.pairs[1].name}.pfm")
    outputs = BagOutputOptions(out=str(tmp_path / "out"))
    assert [pair_complete(p, outputs) for p in bag.pairs] == [True, False, True]
    again = BagJob(path, L, R, out=str(tmp_path / "out"), job=resume).run(SnapshotFake())
    assert (again.summary.done, again.summary.skipped) == (1, 2)
    np.testing.assert_array_equal(read_pfm(tmp_path / "out" / f"{bag.pairs[1].name}.pfm").shape, (32, 48))


def test_the_output_bag_needs_every_spool(path, bag, tmp_path):
    outputs = BagOutputOptions(out_bag=str(tmp_path / "disp"))
    job = BagJob(path, L, R, out_bag=outputs.out_bag, end=2)
    run = job.run(SnapshotFake())
    assert run.summary.done == 2 and run.disp_range is None and run.messages == 4
    assert not os.path.exists(spool_folder(outputs.out_bag))  # merged into the bag, then removed
    spooled = BagOutputOptions(out_bag=str(tmp_path / "part"))
    sink = BagJob(path, L, R, out_bag=spooled.out_bag).sink(64)
    from monsterpp.stream.sources import BagFrames
    from monsterpp.stream.stream import Stream

    report = Stream(BagFrames(bag, bag.pairs[:2]), SnapshotFake(), [sink],
                    geometry=BagJob(path, L, R).prepare().geometry).run()
    assert report.done == 2
    assert os.path.isfile(spool_path(spooled.out_bag, bag.pairs[0]))
    assert spool_path(spooled.out_bag, bag.pairs[2]).endswith("00000002.spool")
    with pytest.raises(FormatError, match="1 of 3 pairs have no spooled messages"):
        finish_out_bag(bag, bag.pairs, spooled)
    assert finish_out_bag(bag, bag.pairs[:2], spooled) == 4 and not os.path.exists(spool_folder(spooled.out_bag))
