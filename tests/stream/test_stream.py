"""monsterpp.Stream and run_stream: order, warm start, failures named and recorded, nothing half-written on an
error or Ctrl-C, the reading and writing threads giving the same bytes as one thread."""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest

import monsterpp
from _support.io import expected_fake_disparity, random_rgb
from _support.snapshot import SnapshotFake
from monsterpp.core.errors import InputError
from monsterpp.io.formats import read_image, read_pfm, write_image
from monsterpp.stream import ArrayFrames, FileSink, PairFiles, StereoFrame, Stream


def _pairs(tmp_path, n=4, h=24, w=40):
    out = []
    for k in range(n):
        left, right = random_rgb(h, w, seed=k), random_rgb(h, w, seed=100 + k)
        lp, rp = tmp_path / "in" / f"l{k}.png", tmp_path / "in" / f"r{k}.png"
        lp.parent.mkdir(exist_ok=True)
        write_image(lp, left)
        write_image(rp, right)
        out.append((f"p{k}", str(lp), str(rp)))
    return out


def _digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_results_come_in_order_with_the_warm_start_of_the_previous_frame():
    frames = [(random_rgb(24, 40, seed=k), random_rgb(24, 40, seed=9)) for k in range(3)]
    stream = Stream(ArrayFrames(frames), SnapshotFake(), warm_start=True)
    results = list(stream)
    assert [r.frame.index for r in results] == [0, 1, 2] and stream.report.done == 0  # iterating writes nothing
    want = expected_fake_disparity(frames[0][0])
    np.testing.assert_allclose(results[0].disparity, want, rtol=1e-6)
    for k in (1, 2):  # the fake adds a quarter of the previous frame's disparity
        np.testing.assert_allclose(results[k].disparity, expected_fake_disparity(frames[k][0])
                                   + 0.25 * results[k - 1].disparity, rtol=1e-5)
    cold = list(Stream(ArrayFrames(frames), SnapshotFake()))
    np.testing.assert_allclose(cold[2].disparity, expected_fake_disparity(frames[2][0]), rtol=1e-6)


def test_a_gap_in_the_indices_restarts_cold():
    a, b = random_rgb(24, 40, seed=1), random_rgb(24, 40, seed=2)
    frames = [StereoFrame(0, "a", a, b), StereoFrame(2, "c", a, b)]
    r = list(Stream(frames, SnapshotFake(), warm_start=True))
    np.testing.assert_allclose(r[1].disparity, r[0].disparity)


class _FailingSink:
    """Writes through a FileSink, raising on one frame name (a full disk, say)."""

    suffixes = ()

    def __init__(self, inner, fail):
        self.inner, self.fail = inner, fail

    def write(self, result):
        if result.frame.name == self.fail:
            raise OSError(28, "No space left on device")
        self.inner.write(result)

    def close(self):
        pass

    abort = close


def test_a_failing_frame_stops_the_run_naming_it_and_keeps_what_is_complete(tmp_path):
    pairs = _pairs(tmp_path)
    out = tmp_path / "out"
    with pytest.raises(InputError) as e:
        Stream(PairFiles(pairs), SnapshotFake(), [_FailingSink(FileSink(out), "p1")]).run()
    assert f"{pairs[1][1]} and {pairs[1][2]}: [Errno 28] No space left on device" in str(e.value)
    assert sorted(os.listdir(out)) == ["p0.pfm", "p0.png", "p0_color.png"]
    report = Stream(PairFiles(pairs), SnapshotFake(), [_FailingSink(FileSink(out), "p1")], keep_going=True).run()
    assert report.done == 3 and [n for n, _ in report.failed] == ["p1"]
    assert {f for f in os.listdir(out) if f.endswith(".pfm")} == {"p0.pfm", "p2.pfm", "p3.pfm"}


def test_an_unreadable_image_is_a_failure_of_its_pair(tmp_path):
    pairs = _pairs(tmp_path, n=3)
    with open(pairs[1][2], "wb") as f:
        f.write(b"not a png")
    report = Stream(PairFiles(pairs), SnapshotFake(), [FileSink(tmp_path / "out")], keep_going=True).run()
    assert report.done == 2 and report.failed[0][0] == "p1" and pairs[1][2] in report.failed[0][1]


class _Interrupt:
    """A processor that raises KeyboardInterrupt on one frame (Ctrl-C arriving during its forward pass)."""

    def __init__(self, inner, at):
        self.inner, self.at = inner, at

    def __call__(self, frame, init):
        if frame.name == self.at:
            raise KeyboardInterrupt
        return self.inner(frame, init)


@pytest.mark.parametrize("overlap", [False, True])
def test_ctrl_c_writes_the_finished_frames_and_nothing_of_the_rest(tmp_path, overlap):
    from monsterpp.stream.run import run_stream

    pairs = _pairs(tmp_path, n=5)
    out = tmp_path / "out"
    stream = Stream(PairFiles(pairs), SnapshotFake(), [FileSink(out, color=False)])
    with pytest.raises(KeyboardInterrupt):
        run_stream(stream.source, _Interrupt(stream.processor, "p3"), stream.sinks, overlap=overlap)
    assert sorted(os.listdir(out)) == ["p0.pfm", "p0.png", "p1.pfm", "p1.png", "p2.pfm", "p2.png"]
    for k in range(3):
        np.testing.assert_array_equal(read_pfm(out / f"p{k}.pfm"), expected_fake_disparity(read_image(pairs[k][1])))


def test_overlap_writes_the_same_bytes_in_the_same_order(tmp_path):
    pairs = _pairs(tmp_path, n=5)
    options = monsterpp.stream.ExtraOptions(confidence=True, focal=40.0, baseline=0.1)
    serial = Stream(PairFiles(pairs), SnapshotFake(), [FileSink(tmp_path / "a", options,
                                                                monsterpp.stream.resolve_geometry(options))],
                    options=options).run()
    threaded = Stream(PairFiles(pairs), SnapshotFake(), [FileSink(tmp_path / "b", options,
                                                                  monsterpp.stream.resolve_geometry(options))],
                      options=options, overlap=True).run()
    assert serial.done == threaded.done == 5
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert threaded.reading > 0 and threaded.writing > 0 and threaded.network > 0


def test_a_bound_predictor_takes_no_second_set_of_options():
    predictor = monsterpp.Predictor(SnapshotFake())
    with pytest.raises(InputError, match="runtime, max_disp: a bound Predictor already has them"):
        Stream(ArrayFrames([]), predictor, runtime="openvino", max_disp=64)
    assert Stream(ArrayFrames([]), predictor).predictor is predictor


def test_a_frame_s_own_geometry_replaces_the_run_s_and_gives_its_depth():
    from monsterpp.io.calib import calibration_from_focal_baseline
    from monsterpp.stream import Geometry

    a, b = random_rgb(24, 40, seed=1), random_rgb(24, 40, seed=2)
    near = Geometry(rectified=calibration_from_focal_baseline(100.0, 0.5))
    far = Geometry(rectified=calibration_from_focal_baseline(100.0, 2.0))
    frames = [StereoFrame(0, "a", a, b, geometry=near), StereoFrame(1, "b", a, b), StereoFrame(2, "c", a, b,
                                                                                               geometry=far)]
    r = list(Stream(frames, SnapshotFake(), geometry=near))
    np.testing.assert_allclose(r[0].depth, 100.0 * 0.5 / r[0].disparity, rtol=1e-5)
    np.testing.assert_allclose(r[1].depth, r[0].depth)  # no geometry of its own: the run's
    np.testing.assert_allclose(r[2].depth, 4.0 * r[0].depth, rtol=1e-5)


def test_scale_shrinks_the_views_and_scales_the_geometry_with_them():
    from monsterpp.io.calib import calibration_from_focal_baseline
    from monsterpp.stream import Geometry

    a, b = random_rgb(24, 40, seed=1), random_rgb(24, 40, seed=2)
    geometry = Geometry(rectified=calibration_from_focal_baseline(100.0, 0.5, doffs=2.0))
    full, = Stream(ArrayFrames([(a, b)]), SnapshotFake(), geometry=geometry)
    half, = Stream(ArrayFrames([(a, b)]), SnapshotFake(), geometry=geometry, scale=0.5)
    assert half.disparity.shape == half.left.shape[:2] == (12, 20)
    c = half.calib
    assert (c.focal, c.doffs, c.baseline, c.width, c.height) == (50.0, 1.0, 0.5, 20, 12)
    np.testing.assert_allclose(c.K[:2, 2], [(19.5 + 0.5) * 0.5 - 0.5, (11.5 + 0.5) * 0.5 - 0.5])
    np.testing.assert_allclose(half.depth, 50.0 * 0.5 / (half.disparity + 1.0), rtol=1e-5)
    assert full.calib.focal == 100.0 and half.rectifier is None
    with pytest.raises(InputError, match=r"`scale` must be in \(0, 1\]"):
        Stream(ArrayFrames([(a, b)]), SnapshotFake(), scale=1.5)


def test_on_failure_hears_each_failed_frame_and_the_report_keeps_no_list():
    a, b = random_rgb(24, 40, seed=1), random_rgb(24, 40, seed=2)
    heard = []
    frames = [StereoFrame(0, "a", a, b, where="frame a"), StereoFrame(1, "b", a, b[:20], where="frame b"),
              StereoFrame(2, "c", a, b, where="frame c")]
    stream = Stream(frames, SnapshotFake(), keep_going=True, on_failure=lambda f, m: heard.append((f.name, m)))
    assert [r.frame.name for r in stream] == ["a", "c"]
    (name, message), = heard
    assert name == "b" and message.startswith("frame b: ") and "size" in message
    assert stream.report.failed == []


def test_a_warm_start_from_a_frame_of_another_size_starts_cold():
    small, big = random_rgb(24, 40, seed=1), random_rgb(32, 48, seed=2)
    frames = [StereoFrame(0, "a", small, small), StereoFrame(1, "b", big, big)]
    r = list(Stream(frames, SnapshotFake(), warm_start=True))
    np.testing.assert_allclose(r[1].disparity, expected_fake_disparity(big), rtol=1e-6)


class _Buggy(SnapshotFake):
    """A model whose forward hits a bug (not an input error) on frames of one width."""

    def forward(self, left, right, *args, **kw):
        if left.shape[-1] == 128:  # padded width
            raise ZeroDivisionError("a bug at this width")
        return super().forward(left, right, *args, **kw)


def test_any_error_makes_a_frame_s_bug_its_failure_and_the_stream_goes_on():
    a, wide = random_rgb(24, 40, seed=1), random_rgb(24, 100, seed=2)
    frames = [StereoFrame(0, "a", a, a, where="frame a"), StereoFrame(1, "b", wide, wide, where="frame b"),
              StereoFrame(2, "c", a, a, where="frame c")]
    heard = []
    stream = Stream(frames, _Buggy(), keep_going=True, any_error=True, on_failure=lambda f, m: heard.append(m))
    assert [r.frame.name for r in stream] == ["a", "c"]
    assert heard == ["frame b: ZeroDivisionError: a bug at this width"]
    with pytest.raises(ZeroDivisionError):  # without it a bug stays a bug, with its traceback
        list(Stream(frames, _Buggy(), keep_going=True))


def test_a_stream_is_complete_when_built(tmp_path):
    """The sinks and the failure policy are constructor options: a run needs nothing set afterwards."""
    sink = FileSink(tmp_path / "out")
    stream = Stream(ArrayFrames([(random_rgb(24, 40, seed=3), random_rgb(24, 40, seed=4))]), SnapshotFake(), [sink],
                    keep_going=True, any_error=True)
    assert stream.sinks == [sink] and stream.any_error and stream.processor.max_disp == stream.predictor.max_disparity
    assert stream.run().done == 1 and (tmp_path / "out" / "000000.pfm").is_file()


class _Starved(SnapshotFake):
    """A model whose allocator fails on frames of one width, as PyTorch's does (a RuntimeError)."""

    def forward(self, left, right, *args, **kw):
        if left.shape[-1] == 128:
            raise RuntimeError("[enforce fail at alloc_cpu.cpp:121] DefaultCPUAllocator: can't allocate memory: "
                               "you tried to allocate 29882744832 bytes")
        return super().forward(left, right, *args, **kw)


def test_an_allocation_that_fails_is_the_frame_s_failure_in_one_line():
    a, wide = random_rgb(24, 40, seed=1), random_rgb(24, 100, seed=2)
    frames = [StereoFrame(0, "a", a, a, where="frame a"), StereoFrame(1, "b", wide, wide, where="frame b"),
              StereoFrame(2, "c", a, a, where="frame c")]
    stream = Stream(frames, _Starved(), keep_going=True)
    assert [r.frame.name for r in stream] == ["a", "c"]
    (name, message), = stream.report.failed
    assert name == "b" and message.startswith("frame b: out of memory: [enforce fail at alloc_cpu.cpp:121] "
                                              "DefaultCPUAllocator: can't allocate memory")
    with pytest.raises(monsterpp.MonsterError, match=r"^frame b: out of memory: "):
        list(Stream(frames, _Starved()))  # without keep_going: one line naming the frame, not a RuntimeError
