"""monsterpp.stream.options: what ExtraOptions ask for, the geometry a run resolves, and the refusals that name
the parameters (the command line shows them as flags: tests/cli/test_predict_outputs.py)."""

import logging

import pytest

from monsterpp.core.errors import InputError
from monsterpp.io.calib import calibration_from_focal_baseline
from monsterpp.stream import FileSink, SourceGeometry
from monsterpp.stream.options import ExtraOptions, resolve_geometry


def test_nothing_asked_means_no_extras():
    assert not ExtraOptions().requested and not resolve_geometry(ExtraOptions()).known
    options = ExtraOptions(focal=700.0, baseline=0.12, confidence=True)
    geometry = resolve_geometry(options)
    assert geometry.rectified is not None and geometry.raw is None and geometry.source == "focal/baseline"
    assert geometry.rectified.focal == 700.0 and geometry.rectified.baseline == pytest.approx(0.12)
    assert options.needs_confidence and options.writes_confidence
    sink = FileSink("out", options, geometry)
    assert set(sink.suffixes) == {".pfm", ".png", "_color.png", ".npy", "_conf.png", "_conf.pfm", "_depth.pfm",
                                  "_depth.png", ".ply"}
    threshold = ExtraOptions(min_confidence=0.5, focal=1.0, baseline=1.0)
    assert threshold.needs_confidence and not threshold.writes_confidence


@pytest.mark.parametrize("options, message", [
    (dict(focal=700.0), "`focal` and `baseline` go together (and `doffs` needs them): give both, or `calib` FILE"),
    (dict(preflight=True, no_preflight=True), "`preflight` and `no_preflight` contradict each other; give one"),
    (dict(max_depth=10.0), "`max_depth` applies to depth and point clouds: it needs `calib` FILE, `focal`/`baseline` "
                           "or `rectify` CALIB"),
    (dict(no_ply=True), "`no_ply` applies to depth and point clouds"),
    (dict(calib_unit="mm"), "`calib_unit` applies to `calib` or `rectify` files"),
    (dict(rectify_alpha=0.5), "`rectify_alpha` applies to `rectify` CALIB"),
])
def test_refusals_name_the_parameters(options, message):
    with pytest.raises(InputError) as e:
        resolve_geometry(ExtraOptions(**options))
    assert message in str(e.value)


CAMERA_INFO = calibration_from_focal_baseline(50.0, 0.2, 1.5)


def test_a_source_geometry_is_used_unless_the_options_give_one(caplog):
    source = SourceGeometry(CAMERA_INFO, owner="the bag's", what="/l/camera_info + /r/camera_info")
    assert resolve_geometry(ExtraOptions(), source).rectified is CAMERA_INFO
    with caplog.at_level(logging.WARNING, logger="monsterpp"):
        mine = resolve_geometry(ExtraOptions(focal=80.0, baseline=0.1), source)
    assert mine.rectified.focal == 80.0
    assert "the calibration given (focal/baseline) replaces the bag's camera_info (/l/camera_info + " \
           "/r/camera_info)" in caplog.text


@pytest.mark.parametrize("options, needed, message", [
    (dict(max_depth=5.0), False, "`max_depth` need the focal length and baseline, and NOWHERE"),
    (dict(), True, "this needs the focal length and baseline, and NOWHERE"),
    (dict(rectify_alpha=0.3), False, "`rectify_alpha` applies to raw cameras (`rectify` CALIB, or a camera_info"),
    (dict(calib_unit="m"), False, "`calib_unit` applies to `calib` or `rectify` files"),
])
def test_a_source_without_geometry_says_what_is_missing(options, needed, message):
    with pytest.raises(InputError) as e:
        resolve_geometry(ExtraOptions(**options), SourceGeometry(missing="NOWHERE"), needed=needed)
    assert message in str(e.value)


def test_an_unreadable_camera_info_is_raised_only_when_depth_is_asked_for():
    from monsterpp.io.formats import FormatError

    broken = SourceGeometry(error="/l/camera_info: K is all zeros", missing="NOWHERE")
    assert not resolve_geometry(ExtraOptions(), broken).known
    with pytest.raises(FormatError, match="K is all zeros"):
        resolve_geometry(ExtraOptions(max_depth=3.0), broken)


def test_alpha_is_refused_for_an_already_rectified_source():
    with pytest.raises(InputError, match="the bag's camera_info describe rectified images"):
        resolve_geometry(ExtraOptions(rectify_alpha=0.5), SourceGeometry(CAMERA_INFO, owner="the bag's"))
