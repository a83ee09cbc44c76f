"""The node's source without DDS: pairing by stamp, the latest pair wins, camera_info, bad input
(:class:`monsterpp.ros2.topics.TopicFrames`, fed the bag tests' messages directly)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the messages are built with rosbags (pip install 'monsterpp[ros]')")
from monsterpp.ros2.topics import TopicFrames, TopicNames  # noqa: E402
from monsterpp.stream.options import ExtraOptions  # noqa: E402
from monsterpp.testing.bags import camera_info_message, image_message  # noqa: E402

FX, B = 60.0, 0.12
H, W = 16, 24
S = 1_000_000_000  # one second in ns


def view(value: int, h: int = H, w: int = W) -> np.ndarray:
    rng = np.random.default_rng(value)
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def image(stamp, rgb, encoding="rgb8"):
    return image_message("ros2", stamp, "cam", rgb, encoding)[1]


def info(stamp=0, w=W, h=H, tx=-FX * B, D=(0.0,) * 5):
    return camera_info_message("ros2", stamp, "cam", w, h, fx=FX, cx=(w - 1) / 2, cy=(h - 1) / 2, tx=tx, D=D)[1]


class Log:
    def __init__(self):
        self.warnings, self.said = [], []

    def warn(self, key, message):
        self.warnings.append((key, message))

    def say(self, message):
        self.said.append(message)


def source(log=None, **kw):
    log = log or Log()
    return TopicFrames(TopicNames(), warn=log.warn, say=log.say, **kw), log


def with_info(src, w=W, h=H):
    src.camera_info(0, info(w=w, h=h, tx=0.0))
    src.camera_info(1, info(w=w, h=h))
    return src


def consume(src, until, timeout=10.0):
    """The frames the source yields until ``until(src)`` holds (then it is stopped)."""
    out = []
    thread = threading.Thread(target=lambda: out.extend(src), daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while not until(src) and time.monotonic() < deadline:
        time.sleep(0.01)
    src.stop()
    thread.join(5.0)
    assert not thread.is_alive()
    return out


def test_a_pair_of_equal_stamps_is_a_frame_with_the_left_header_and_the_camera_info_geometry():
    src, log = source()
    with_info(src)
    left, right = view(1), view(2)
    src.image(0, image(5 * S, left))
    src.image(1, image(5 * S, right))
    frames = consume(src, lambda s: s.delivered == 1)
    assert len(frames) == 1
    f = frames[0]
    assert (f.stamp, f.frame_id, f.name, f.index) == (5 * S, "cam", str(5 * S), 0)
    np.testing.assert_array_equal(f.left, left)
    np.testing.assert_array_equal(f.right, right)
    calib = f.geometry.rectified
    assert f.geometry.raw is None and calib.focal == FX and calib.baseline == pytest.approx(B)
    assert (src.paired, src.skipped, src.rejected) == (1, 0, 0) and not log.warnings


def test_the_latest_pair_wins_and_the_ones_it_replaced_count_as_skipped():
    src, _ = source()
    with_info(src)
    for k in range(4):
        src.image(0, image(k * S, view(10 + k)))
        src.image(1, image(k * S, view(20 + k)))
    frames = consume(src, lambda s: s.delivered == 1)
    assert [f.stamp for f in frames] == [3 * S]
    np.testing.assert_array_equal(frames[0].left, view(13))
    assert (src.paired, src.skipped) == (4, 3)


def test_nearest_within_the_tolerance_pairs_and_images_older_than_the_newest_pair_are_dropped():
    src, _ = source(tolerance=0.005)
    with_info(src)
    src.image(0, image(10 * S, view(1)))
    src.image(1, image(10 * S + 9_000_000, view(2)))  # 9 ms: too far
    src.image(1, image(10 * S + 3_000_000, view(3)))  # 3 ms: the nearest within 5 ms
    assert src.paired == 1
    src.image(0, image(10 * S - S // 2, view(4)))  # older than the pair just made: never used
    assert src.unmatched[0] == 1
    frames = consume(src, lambda s: s.delivered == 1)
    np.testing.assert_array_equal(frames[0].right, view(3))
    assert frames[0].stamp == 10 * S


def test_equal_stamps_only_without_a_tolerance_and_a_warning_says_why_nothing_pairs():
    clock = [0.0]
    src, log = source(clock=lambda: clock[0], quiet=1.0)
    with_info(src)
    src.image(0, image(10 * S, view(1)))
    src.image(1, image(10 * S + 1_000_000, view(2)))
    assert src.paired == 0
    clock[0] = 0.5  # no pair for half a second: too soon to say anything
    src._idle(tuple(src._infos))
    assert not log.warnings
    clock[0] = 1.5  # images keep coming, still none pairs
    src.image(0, image(11 * S, view(1)))
    src.image(1, image(11 * S + 1_000_000, view(2)))
    src._idle(tuple(src._infos))
    (key, message), = log.warnings
    assert key == "right/image_rect:match"
    assert "right/image_rect: no image matches the stamps of left/image_rect" in message
    assert "0.001 s apart" in message and "sync_tolerance is 0 s" in message


def test_a_silent_camera_is_named():
    clock = [0.0]
    src, log = source(clock=lambda: clock[0], quiet=1.0)
    src._idle((None, None))
    assert log.said == ["waiting for images on left/image_rect and right/image_rect"]
    src.image(0, image(1 * S, view(1)))
    clock[0] = 1.0
    src.image(0, image(2 * S, view(1)))
    src._idle((None, None))
    (key, message), = log.warnings
    assert key == "right/image_rect:none"
    assert message.startswith("right/image_rect: no images") and "left/image_rect has 2" in message


def test_no_camera_info_yet_waits_and_says_so_once_then_pairs_flow():
    src, log = source()
    for k in range(2):
        src.image(0, image(k * S, view(1)))
        src.image(1, image(k * S, view(2)))
        consume(src, lambda s, k=k: s.rejected == k + 1)
        src._stop.clear()
    assert log.said == ["waiting for camera_info on left/camera_info and right/camera_info (images are arriving; or "
                        "give the focal and baseline parameters, or calib)"]
    with_info(src)
    src.image(0, image(3 * S, view(1)))
    src.image(1, image(3 * S, view(2)))
    assert [f.stamp for f in consume(src, lambda s: s.delivered == 1)] == [3 * S]


def test_a_camera_info_without_a_baseline_is_a_warning_naming_the_topic_and_the_node_goes_on():
    src, log = source()
    src.camera_info(0, info(tx=0.0))
    src.camera_info(1, info(tx=0.0))  # the right camera's Tx = 0: no baseline
    src.image(0, image(1 * S, view(1)))
    src.image(1, image(1 * S, view(2)))
    consume(src, lambda s: s.rejected == 1)
    (key, message), = log.warnings
    assert key.startswith("right/camera_info:calibration:") and "has no baseline" in key  # the cause keys it
    assert "camera_info on right/camera_info (frame_id cam) has no baseline" in message
    assert "waiting for a camera_info that has it" in message
    src._stop.clear()
    src.camera_info(1, info())  # a good one: pairs flow again
    src.image(0, image(2 * S, view(1)))
    src.image(1, image(2 * S, view(2)))
    assert len(consume(src, lambda s: s.delivered == 1)) == 1


def test_an_unknown_encoding_is_rejected_with_the_topic_named_and_the_next_pair_passes():
    src, log = source()
    with_info(src)
    src.image(0, image(1 * S, view(1), "yuv422"))
    src.image(1, image(1 * S, view(2)))
    consume(src, lambda s: s.rejected == 1)
    (key, message), = log.warnings
    assert key.startswith("left/image_rect:decode:unknown image encoding 'yuv422'")  # the cause keys it
    assert message.startswith("left/image_rect (stamp 1.000000000, frame_id cam): unknown image encoding 'yuv422'")
    src._stop.clear()
    src.image(0, image(2 * S, view(1), "mono8"))  # grey: three equal channels, as the pair path reads it
    src.image(1, image(2 * S, view(2), "bgr8"))
    f, = consume(src, lambda s: s.delivered == 1)
    assert f.left.shape == (H, W, 3) and (f.left[..., 0] == f.left[..., 2]).all()
    np.testing.assert_array_equal(f.right, view(2))


def test_sizes_that_disagree_are_rejected_and_a_size_change_prepares_again():
    sizes = []
    src, log = source(on_size=lambda h, w: sizes.append((w, h)))
    with_info(src)
    src._idle(tuple(src._infos))  # the camera_info's size is prepared for before any pair
    assert sizes == [(W, H)]
    src.image(0, image(1 * S, view(1, 2 * H, 2 * W)))  # not the camera_info's size
    src.image(1, image(1 * S, view(2, 2 * H, 2 * W)))
    consume(src, lambda s: s.rejected == 1)
    assert log.warnings[-1] == (f"left/image_rect:info-size:{2 * W}x{2 * H}/{W}x{H}", f"left/image_rect is {2 * W}x{2 * H}, its camera_info on "
                                f"left/camera_info says {W}x{H}: are they of one camera and one resolution?")
    src._stop.clear()
    src.image(0, image(2 * S, view(1)))
    src.image(1, image(2 * S, view(2, H, W + 2)))
    consume(src, lambda s: s.rejected == 2)
    key, message = log.warnings[-1]
    assert key.startswith("right/image_rect:size:") and "a stereo pair has views of one size" in message
    src._stop.clear()
    with_info(src, w=2 * W, h=2 * H)  # the camera changed its resolution, with its camera_info
    src.image(0, image(3 * S, view(1, 2 * H, 2 * W)))
    src.image(1, image(3 * S, view(2, 2 * H, 2 * W)))
    f, = consume(src, lambda s: s.delivered == 1)
    assert sizes == [(W, H), (2 * W, 2 * H)] and f.left.shape == (2 * H, 2 * W, 3)
    assert any("the image size changed from 24x16 to 48x32" in m for m in log.said)


def test_given_focal_and_baseline_need_no_camera_info():
    src, log = source(options=ExtraOptions(focal=100.0, baseline=0.5))
    src.image(0, image(1 * S, view(1)))
    src.image(1, image(1 * S, view(2)))
    f, = consume(src, lambda s: s.delivered == 1)
    assert f.geometry.rectified.focal == 100.0 and f.geometry.rectified.baseline == 0.5 and not log.said


def test_image_rect_takes_the_rectified_geometry_of_p_and_rectify_the_raw_cameras():
    distorted = (0.1, -0.05, 0.0, 0.0, 0.0)
    for raw in (False, True):
        src, _ = source(raw=raw)
        src.camera_info(0, info(tx=0.0, D=distorted))
        src.camera_info(1, info(D=distorted))
        src.image(0, image(1 * S, view(1)))
        src.image(1, image(1 * S, view(2)))
        f, = consume(src, lambda s: s.delivered == 1)
        if raw:
            assert f.geometry.rectified is None and f.geometry.raw.D1[0] == pytest.approx(0.1)
        else:  # image_rect's camera_info is the raw camera's: only P describes the images
            assert f.geometry.raw is None and f.geometry.rectified.focal == FX


def test_topic_names_follow_stereo_image_proc():
    assert TopicNames.of() == TopicNames("left/image_rect", "right/image_rect")
    assert TopicNames.of(rectify=True, compressed=True).right_image == "right/image_raw/compressed"


def test_stamps_that_go_back_start_the_pairing_over():
    src, log = source()
    with_info(src)
    src.image(0, image(100 * S, view(1)))
    src.image(1, image(100 * S, view(2)))
    consume(src, lambda s: s.delivered == 1)
    src._stop.clear()
    src.image(0, image(100 * S - 1000, view(3)))  # a late image: dropped
    assert src.unmatched[0] == 1 and not log.said
    src.image(0, image(5 * S, view(3)))  # the camera restarted: its clock begins again
    src.image(1, image(5 * S, view(4)))
    f, = consume(src, lambda s: s.delivered == 2)
    assert f.stamp == 5 * S and f.index == 1
    assert log.said == ["left/image_rect: the stamps went back by 95.000 s (a camera restarted, or a recording "
                        "replayed again); pairing starts over"]


def _huge_declared(stamp, w=100_000, h=100_000):
    """An Image message that declares ``w`` x ``h`` rgb8 and carries a few bytes (what a bad driver sends)."""
    msg = image(stamp, view(1))
    msg.width, msg.height, msg.step = w, h, 3 * w
    return msg


def test_two_problems_of_one_kind_within_the_period_are_each_said():
    """The rate limiter's key carries the cause: an oversized image and an unknown encoding on one topic within
    the warning period are two lines, and a repeat of either is held back."""
    from monsterpp.ros2.status import RateLimited

    log = Log()
    lines = []
    src = TopicFrames(TopicNames(), warn=RateLimited(lines.append, period=5.0), say=log.say)
    with_info(src)
    src.image(0, _huge_declared(1 * S))
    src.image(1, image(1 * S, view(2)))
    consume(src, lambda s: s.rejected == 1)
    src._stop.clear()
    for k, encoding in ((2, "foo"), (3, "foo")):
        src.image(0, image(k * S, view(1), encoding))
        src.image(1, image(k * S, view(2)))
        consume(src, lambda s, k=k: s.rejected == k)
        src._stop.clear()
    assert len(lines) == 2, lines
    assert "declared size 100000x100000 exceeds the 67108864-pixel limit" in lines[0]
    assert "unknown image encoding 'foo'" in lines[1]


def test_a_camera_info_of_an_impossible_size_is_refused_before_anything_is_prepared():
    prepared, log = [], Log()
    src = TopicFrames(TopicNames(), warn=log.warn, say=log.say, on_size=lambda h, w: prepared.append((w, h)))
    src.camera_info(0, info(w=100_000, h=100_000))
    src.camera_info(1, info(w=100_000, h=100_000))
    consume(src, lambda s: len(log.warnings) >= 2, timeout=3)
    assert prepared == []
    assert all("declared size 100000x100000 exceeds the 67108864-pixel limit" in m for _, m in log.warnings)


def test_a_compressed_image_declaring_a_huge_size_is_refused_before_it_is_decoded():
    import io
    import struct
    import zlib

    from PIL import Image

    from monsterpp.io.formats import FormatError
    from monsterpp.io.ros.messages import decode_image

    buf = io.BytesIO()
    Image.fromarray(view(1)).save(buf, format="PNG")
    png = bytearray(buf.getvalue())
    struct.pack_into(">II", png, 16, 20_000, 20_000)  # IHDR's width and height
    struct.pack_into(">I", png, 29, zlib.crc32(bytes(png[12:29])) & 0xFFFFFFFF)
    msg = image(1 * S, view(1), "png")
    msg.data = np.frombuffer(bytes(png), np.uint8)
    with pytest.raises(FormatError, match=r"^cam: declared size exceeds the 67108864-pixel limit \(Image size "
                                          r"\(400000000 pixels\) exceeds limit"):
        decode_image(msg, "cam")  # Pillow itself refuses this one at open; a smaller excess is ours to refuse
    struct.pack_into(">II", png, 16, 9_000, 9_000)  # 81 Mpx: above our limit, below Pillow's
    struct.pack_into(">I", png, 29, zlib.crc32(bytes(png[12:29])) & 0xFFFFFFFF)
    msg.data = np.frombuffer(bytes(png), np.uint8)
    with pytest.raises(FormatError, match=r"^cam: declared size 9000x9000 exceeds the 67108864-pixel limit \(corrupt header\?\)$"):
        decode_image(msg, "cam")


def test_no_message_ends_the_source():
    """An error of any kind while a pair is taken (here the message's data cannot even be read) rejects that
    pair, says so, and the next pair passes."""

    class Broken:
        def __init__(self, msg):
            self._msg = msg

        def __getattr__(self, name):
            if name == "data":
                raise MemoryError("a buffer that cannot be had")
            return getattr(self._msg, name)

    src, log = source()
    with_info(src)
    src.image(0, Broken(image(1 * S, view(1))))  # the callback itself must not raise (the executor would stop)
    assert src.rejected == 1 and "a buffer that cannot be had" in log.warnings[-1][1]
    src._stop.clear()
    src.image(0, image(2 * S, view(1)))
    src.image(1, image(2 * S, view(2)))
    frames = consume(src, lambda s: s.delivered == 1)
    assert frames[0].stamp == 2 * S


def test_lost_images_are_told_from_a_wrong_topic_name():
    """A topic without a publisher gets the remap advice; one whose best-effort publisher sends images larger
    than Fast DDS's default segment, and of which few arrive, gets the cause and the fix instead."""
    from monsterpp.ros2.delivery import Publisher

    graph = {"left/image_rect": [Publisher("/cam", True)], "right/image_rect": [Publisher("/cam", True)]}
    clock = [0.0]
    log = Log()
    src = TopicFrames(TopicNames(), warn=log.warn, say=log.say, quiet=2.0, publishers=lambda t: graph.get(t, []),
                      clock=lambda: clock[0])
    big = view(1, 480, 640)
    for k in range(30):  # 15 Hz on the left for 2 s, one image on the right
        clock[0] = k / 15
        src.image(0, image(k * S // 15, big))
    src.image(1, image(0, big))
    clock[0] = 2.5
    src._check_delivery()
    (key, message), = log.warnings
    assert key == "right/image_rect:dds"
    assert "sends best effort and its images are 0.9 MB, larger than Fast DDS's default 512 KiB" in message
    assert "FASTDDS_DEFAULT_PROFILES_FILE=" in message and "-p qos:=reliable" in message
    graph["right/image_rect"] = [Publisher("/cam", False)]  # reliable: not this cause
    assert src.delivery.diagnose(2.5) is None
    graph["right/image_rect"] = []  # no publisher at all: the name advice
    for k in range(30):
        clock[0] = 8.0 + k / 15
        src.image(0, image(S * 8 + k * S // 15, big))
    clock[0] = 10.0
    src._idle((None, None))
    key, message = log.warnings[-1]
    assert key == "right/image_rect:none" and "is the topic's name right (remap it with --ros-args -r)?" in message
