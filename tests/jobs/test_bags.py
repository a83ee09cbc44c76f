"""monsterpp.jobs.bags: the geometry of a bag run, its sinks and refusals, resuming, and the output bag's spool."""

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
from monsterpp.jobs.bags import (BagOutputOptions, bag_geometry, bag_sink, finish_out_bag, pair_complete, predict_bag,
                                 spool_folder, spool_path)
from monsterpp.testing.bags import stereo_sequence_bag  # noqa: E402

L, R = "/cam/left/image_raw", "/cam/right/image_raw"


@pytest.fixture
def bag(tmp_path):
    path, _ = stereo_sequence_bag(str(tmp_path / "drive"), "ros2", n=3, h=32, w=48)
    return StereoBag.open(path, L, R)


def test_the_geometry_comes_from_camera_info_unless_given(bag):
    geo = bag_geometry(bag, ExtraOptions())
    assert geo.rectified is not None and geo.rectified.focal == 50.0 and geo.rectified.baseline == pytest.approx(0.2)
    assert bag_geometry(bag, ExtraOptions(focal=80.0, baseline=0.5)).rectified.focal == 80.0


def test_a_bag_without_camera_info_needs_a_geometry_for_depth(tmp_path):
    path, _ = stereo_sequence_bag(str(tmp_path / "bare"), "ros2", n=2, h=32, w=48, camera_info=False)
    bare = StereoBag.open(path, L, R)
    assert not bag_geometry(bare, ExtraOptions()).known
    with pytest.raises(InputError, match=r"this needs the focal length and baseline, and .* has no camera_info beside"):
        bag_geometry(bare, ExtraOptions(), needed=True)


def test_the_sink_and_its_refusals(bag, tmp_path):
    geo = bag_geometry(bag, ExtraOptions())
    files = bag_sink(bag, geo, ExtraOptions(), BagOutputOptions(out=str(tmp_path / "f")), 64)
    assert isinstance(files, FileSink) and not files.original_frame and files.scale.range is None
    fixed = bag_sink(bag, geo, ExtraOptions(), BagOutputOptions(disp_range=(1, 9)), 64)
    assert fixed.scale.range == (1.0, 9.0)
    out_bag = bag_sink(bag, geo, ExtraOptions(), BagOutputOptions(out_bag=str(tmp_path / "o")), 64)
    assert isinstance(out_bag, BagSink) and out_bag.spool_folder == spool_folder(str(tmp_path / "o"))
    for outputs, extras, message in [
            (BagOutputOptions(out_points=True), ExtraOptions(), "`out_points` applies to `out_bag`"),
            (BagOutputOptions(out_bag="x"), ExtraOptions(no_ply=True), "`no_ply` applies to the files"),
            (BagOutputOptions(disp_range=(5, 5)), ExtraOptions(), "`disp_range` needs MIN < MAX, got 5.0 5.0")]:
        with pytest.raises(InputError, match=message):
            bag_sink(bag, geo, extras, outputs, 64)


def test_resuming_skips_complete_pairs_and_keeps_one_colour_scale(bag, tmp_path):
    outputs = BagOutputOptions(out=str(tmp_path / "out"), skip_existing=True)
    first = predict_bag(SnapshotFake(), bag, bag.pairs, outputs=outputs)
    assert first.summary.done == 3 and first.disp_range is not None
    os.remove(tmp_path / "out" / f"{bag.pairs[1].name}.pfm")
    assert [pair_complete(p, outputs) for p in bag.pairs] == [True, False, True]
    again = predict_bag(SnapshotFake(), bag, bag.pairs, outputs=outputs)
    assert (again.summary.done, again.summary.skipped) == (1, 2)
    np.testing.assert_array_equal(read_pfm(tmp_path / "out" / f"{bag.pairs[1].name}.pfm").shape, (32, 48))


def test_the_output_bag_needs_every_spool(bag, tmp_path):
    outputs = BagOutputOptions(out_bag=str(tmp_path / "disp"))
    run = predict_bag(SnapshotFake(), bag, bag.pairs[:2], outputs=outputs)
    assert run.summary.done == 2 and run.disp_range is None
    assert os.path.isfile(spool_path(outputs.out_bag, bag.pairs[0]))
    assert spool_path(outputs.out_bag, bag.pairs[2]).endswith("00000002.spool")
    with pytest.raises(FormatError, match="1 of 3 pairs have no spooled messages"):
        finish_out_bag(bag, bag.pairs, outputs)
    assert finish_out_bag(bag, bag.pairs[:2], outputs) == 4 and not os.path.exists(spool_folder(outputs.out_bag))
