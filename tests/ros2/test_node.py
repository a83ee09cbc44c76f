"""``monsterpp ros2`` over real DDS: the node as a subprocess (the embedded default model, one thread), a
publisher and a checker in the test, a ROS domain of its own per test (``_support/ros2.py``)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the inputs are built with rosbags (pip install 'monsterpp[ros]')")
pytest.importorskip("rclpy", reason="the node needs rclpy (pip install 'monsterpp[ros2]')")

from _support.cli import one_error, run_cli  # noqa: E402
from _support.ros2 import (B, FX, NodeProcess, Peer, domain_id, frames_bag, image32, kill_all,  # noqa: E402
                           ros_env, stamp_of)
from monsterpp.testing.bags import stereo_frames  # noqa: E402

S = 1_000_000_000
H, W = 64, 96
BASE = 1_800_000_000 * S
NODE = ["ros2", "--threads", "1", "--iters", "4"]


@pytest.fixture(autouse=True)
def _no_process_left():
    yield
    kill_all()  # a test that failed midway leaves no node running into the next test's domain


def _node(tmp_path: Path, env, *flags: str, ros=()) -> NodeProcess:
    return NodeProcess([*NODE, *flags, "--ros-args", "-r", "__ns:=/stereo", *ros], env, tmp_path)


def _read_bag(path: Path):
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([path]) as r:
        for c, _, raw in r.messages():
            out.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))
    return out


def _clean_exit(node: NodeProcess, rc: int, sig: str) -> None:
    log = node.log
    assert rc == 0, log
    assert "Traceback" not in log and f"{sig}: stopping" in log and "stopped: " in log, log


def test_a_paced_publisher_gets_what_predict_bag_writes(tmp_path, capsys):
    """Each pair is sent once the previous output arrived: no pair is skipped, so the outputs (warm start
    included) are predict --bag --warm-start's on the same frames, and SIGINT ends the node cleanly."""
    frames = stereo_frames(4, H, W)
    stamps = [BASE + k * 100_000_000 for k in range(len(frames))]
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    node = _node(tmp_path, env, "--publish-points", "--publish-confidence", ros=["-p", "diagnostics_period:=0.3"])
    peer = Peer(domain, tmp_path, outputs=("disparity", "depth", "depth/camera_info", "confidence", "points2",
                                           "/diagnostics"))
    try:
        peer.wait_subscribed(timeout=120)
        for k, (left, right) in enumerate(frames):
            peer.publish_until(lambda: peer.publish_pair(left, right, stamps[k]), "disparity", k + 1,
                               where=lambda: node.log)
            for topic in ("depth", "depth/camera_info", "confidence", "points2"):
                peer.wait_for(topic, k + 1, timeout=120, where=lambda: node.log)
        n_diag = len(peer.outputs["/diagnostics"])
        peer.wait_for("/diagnostics", n_diag + 1, timeout=10)
        rc = node.stop(signal.SIGINT)
    finally:
        peer.close()
        node.close()
    _clean_exit(node, rc, "SIGINT")
    got = peer.outputs
    bag = frames_bag(tmp_path / "in", frames, BASE, 100_000_000)
    out = tmp_path / "out"
    rc, _, err = run_cli(capsys, None, "predict", "--bag", bag, "--left-topic", "/stereo/left/image_raw",
                         "--right-topic", "/stereo/right/image_raw", "--out-bag", out, "--warm-start", "--iters", 4,
                         "--threads", 1, "--confidence", "--out-points")
    assert rc == 0, err
    want = _read_bag(out)
    for k, stamp in enumerate(stamps):
        d, wd = got["disparity"][k], want["/monsterpp/disparity"][k]
        assert stamp_of(d) == stamp_of(wd) == stamp and d.header.frame_id == "cam"
        assert (d.f, d.t, d.min_disparity, d.max_disparity, d.delta_d) == pytest.approx(
            (wd.f, wd.t, wd.min_disparity, wd.max_disparity, wd.delta_d))
        assert (d.f, d.t) == pytest.approx((FX, B))
        a, b = image32(d.image), image32(wd.image)
        assert a.shape == (H, W) and np.abs(a - b).mean() <= 1e-3 and np.abs(a - b).max() <= 5e-2
        for topic in ("depth", "confidence"):
            a, b = image32(got[topic][k]), image32(want[f"/monsterpp/{topic}"][k])
            assert stamp_of(got[topic][k]) == stamp and (np.isnan(a) == np.isnan(b)).mean() > 0.99
            both = ~(np.isnan(a) | np.isnan(b))
            assert np.abs(a[both] - b[both]).mean() <= 1e-3 * max(1.0, float(np.abs(b[both]).mean()))
        p, wp = got["points2"][k], want["/monsterpp/points2"][k]
        assert abs(p.width - wp.width) <= 0.01 * wp.width and p.point_step == 16 and stamp_of(p) == stamp
        info = got["depth/camera_info"][k]
        assert (info.width, info.height, info.k[0], info.p[3]) == (W, H, FX, 0.0)
    diag = got["/diagnostics"][-1].status[0]
    values = {v.key: v.value for v in diag.values}
    assert diag.name == "stereo/monsterpp: stereo depth" and diag.level == b"\x00", diag
    assert values["published"] == str(len(frames)) and values["skipped pairs"] == "0" and values["iterations"] == "4"
    assert float(values["latency, arrival to publish (s)"]) > 0


def test_the_latest_pair_wins_when_the_publisher_is_faster_than_the_network(tmp_path):
    """40 pairs at 100 Hz into a network of a few pairs per second: the node answers the newest pair it has
    when it is free and skips the rest (counted). No backlog: once the camera stops, at most the pair in
    progress and the newest one are still answered. SIGTERM ends it cleanly."""
    frames = stereo_frames(3, H, W)
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    node = _node(tmp_path, env, "--log-period", "0.5", ros=["-p", "qos:=sensor_data"])
    peer = Peer(domain, tmp_path, outputs=("disparity",), qos="sensor_data")
    packed = [peer.serialized_pair(*f) for f in frames]
    sent = []
    try:
        peer.wait_subscribed(timeout=120)
        # the first pair: the network is prepared and warm
        peer.publish_until(lambda: peer.publish_serialized(packed[0], BASE), "disparity", 1, where=lambda: node.log)
        for k in range(1, 41):
            sent.append(BASE + k * 10_000_000)
            peer.publish_serialized(packed[k % 3], sent[-1])
            time.sleep(0.01)
        stopped = time.monotonic()
        deadline = stopped + 60
        while stamp_of(peer.outputs["disparity"][-1]) != sent[-1] and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.6)  # a status line after the last output
        rc = node.stop(signal.SIGTERM)
    finally:
        peer.close()
        node.close()
    _clean_exit(node, rc, "SIGTERM")
    stamps = [stamp_of(m) for m in peer.outputs["disparity"]][1:]
    assert stamps[-1] == sent[-1], "the newest pair was answered"
    assert stamps == sorted(set(stamps)) and set(stamps) <= set(sent) and len(stamps) < len(sent)
    after = [t for t in peer.arrivals["disparity"] if t > stopped]
    assert len(after) <= 2, f"{len(after)} outputs after the camera stopped: a backlog was worked through"
    last = [ln for ln in node.log.splitlines() if "stopped: " in ln][-1]
    skipped = int(last.split(" skipped")[0].rsplit(" ", 1)[-1])
    assert skipped >= len(sent) - len(stamps) - 5, last  # a few pairs may be lost on the best-effort link


def test_bad_inputs_are_warnings_naming_the_topic_and_the_node_keeps_running(tmp_path):
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    node = _node(tmp_path, env, "--warn-period", "0", "--match-timeout", "0.5")
    peer = Peer(domain, tmp_path, outputs=("disparity",))
    frames = stereo_frames(2, H, W)
    small = stereo_frames(1, 48, 80)[0]
    done = [0]

    def good(k):
        done[0] += 1
        peer.publish_until(lambda: peer.publish_pair(*frames[k % 2], BASE + k * S), "disparity", done[0],
                           where=lambda: node.log)

    try:
        peer.wait_subscribed(timeout=120)
        for _ in range(30):  # the first message after discovery may be lost: send it until it is seen
            peer.publish_pair(*frames[0], BASE, info=False)
            try:
                node.wait_log("waiting for camera_info on left/camera_info and right/camera_info", timeout=2)
                break
            except AssertionError:
                continue
        node.wait_log("waiting for camera_info on left/camera_info and right/camera_info", timeout=1)
        good(1)
        peer.publish_pair(*frames[0], BASE + 2 * S, encoding="yuv422")
        node.wait_log("left/image_rect (stamp 1800000002.000000000, frame_id cam): unknown image encoding 'yuv422'")
        good(3)
        peer.publish_pair(*frames[0], BASE + 4 * S, tx=0.0)
        node.wait_log("camera_info on right/camera_info (frame_id cam) has no baseline")
        good(5)
        peer.publish("left", *__import__("monsterpp.testing.bags", fromlist=["x"]).image_message(
            "ros2", BASE + 6 * S, "cam", small[0]))  # a different size under the old camera_info
        peer.publish("right", *__import__("monsterpp.testing.bags", fromlist=["x"]).image_message(
            "ros2", BASE + 6 * S, "cam", small[1]))
        node.wait_log("left/image_rect is 80x48, its camera_info on left/camera_info says 96x64")
        done[0] += 1  # the camera changed its size, camera_info too
        peer.publish_until(lambda: peer.publish_pair(*small, BASE + 7 * S), "disparity", done[0],
                           where=lambda: node.log)
        assert image32(peer.outputs["disparity"][-1].image).shape == (48, 80)
        node.wait_log("the image size changed from 96x64 to 80x48")
        # cameras that are not synchronised, streaming at 10 Hz: the right stamps are 30 ms after the left
        text = "right/image_rect: no image matches the stamps of left/image_rect (the latest are 0.030 s apart"
        for k in range(100):
            t = BASE + 8 * S + k * 100_000_000
            peer.publish_pair(*small, t, right_stamp=t + 30_000_000)
            if text in node.log:
                break
            time.sleep(0.1)
        node.wait_log(text, timeout=1)
        good(19)
        rc = node.stop(signal.SIGINT)
    finally:
        peer.close()
        node.close()
    _clean_exit(node, rc, "SIGINT")
    assert [stamp_of(m) for m in peer.outputs["disparity"]] == [BASE + k * S for k in (1, 3, 5, 7, 19)]


def test_compressed_raw_images_from_the_replayer_are_rectified_as_predict_bag_rectifies_them(tmp_path, capsys):
    """ros2-play publishes a bag of JPEG images of distorted cameras as image_raw; the node (compressed,
    rectify) gives predict --bag's disparity on the same bag, pair by pair. The bag's first pair is a warm-up:
    a message sent just after discovery may be lost, so only the later pairs must all come out."""
    from monsterpp.testing.bags import camera_info_message, image_message, write_test_bag

    frames = stereo_frames(4, H, W)
    records = []
    D = (0.02, -0.01, 0.0, 0.0, 0.0)
    for k, (left, right) in enumerate(frames):
        t = BASE + k * 100_000_000
        for side, view, tx in (("left", left, 0.0), ("right", right, -FX * B)):
            records.append((f"/cam/{side}/image_raw/compressed", *image_message("ros2", t, "cam", view, "jpeg"), ))
            records.append((f"/cam/{side}/camera_info", *camera_info_message("ros2", t, "cam", W, H, fx=FX,
                                                                               cx=(W - 1) / 2, cy=(H - 1) / 2, tx=tx,
                                                                               D=D)))
    bag = tmp_path / "drive"
    write_test_bag(str(bag), "ros2-mcap", [(topic, mt, BASE + (k // 4) * 100_000_000, m)
                                          for k, (topic, mt, m) in enumerate(records)])
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    node = _node(tmp_path, env, "--compressed", "--rectify", "--no-warm-start")
    peer = Peer(domain, tmp_path, outputs=("disparity",), image="image_raw", compressed=True)
    try:
        peer.wait_subscribed(timeout=120)
        player = NodeProcess(["ros2-play", str(bag), "--left-topic", "/cam/left/image_raw/compressed",
                              "--right-topic", "/cam/right/image_raw/compressed", "--image-name", "image_raw",
                              "--rate", "0.05"], env, tmp_path, name="player")  # a pair every 2 s
        assert player.proc.wait(120) == 0, player.log
        last = BASE + (len(frames) - 1) * 100_000_000
        peer.wait_for("disparity", len(frames) - 1, timeout=60, where=lambda: node.log,
                      until=lambda got: any(stamp_of(m) == last for m in got))
        rc = node.stop(signal.SIGINT)
    finally:
        peer.close()
        node.close()
    _clean_exit(node, rc, "SIGINT")
    log = player.log
    assert "/cam/left/image_raw/compressed -> /stereo/left/image_raw/compressed" in log
    assert "published 16 messages" in log, log
    out = tmp_path / "out"
    rc, _, err = run_cli(capsys, None, "predict", "--bag", bag, "--left-topic", "/cam/left/image_raw/compressed",
                         "--right-topic", "/cam/right/image_raw/compressed", "--out-bag", out, "--iters", 4,
                         "--threads", 1, "--no-preflight")
    assert rc == 0, err
    want = {stamp_of(m): m for m in _read_bag(out)["/monsterpp/disparity"]}
    got = peer.outputs["disparity"]
    stamps = [stamp_of(m) for m in got]
    assert stamps[-3:] == sorted(want)[1:] and set(stamps) <= set(want)
    for a in got:
        b = want[stamp_of(a)]
        diff = np.abs(image32(a.image) - image32(b.image))
        assert diff.mean() <= 1e-3 and diff.max() <= 5e-2


def test_parameters_from_a_params_file_and_flags_and_one_line_errors(tmp_path, capsys):
    from monsterpp.ros2.params import params_yaml

    rc, out, err = run_cli(capsys, None, "ros2", "--write-params", "-", "--scale", "0.5")
    assert rc == 0 and out == params_yaml(values={"scale": 0.5})
    params = tmp_path / "p.yaml"
    params.write_text(params_yaml(values={"scael": 0.5}).replace("    weights:", "    scael: 0.5\n    weights:"))
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    for ros, message in ((["--params-file", str(params)], "unknown parameter scael; the node's: weights"),
                         (["-p", "scale:=2.0"], "parameter scale must be at most 1, got 2.0"),
                         (["-p", "runtime:=tensorrt"], "parameter runtime is one of onnxruntime, openvino, torch"),
                         (["-p", "max_disp:=eight"], "parameter max_disp takes a number (an integer), got 'eight'")):
        node = _node(tmp_path, env, ros=ros)
        try:
            rc = node.proc.wait(120)
        finally:
            node.close()
        lines = [ln for ln in node.log.splitlines() if ln.startswith("monsterpp: error: ")]
        assert rc == 2 and len(lines) == 1 and message in lines[0] and "Traceback" not in node.log, node.log
    node = _node(tmp_path, env, "--weights", str(tmp_path / "missing.pth"))
    try:
        assert node.proc.wait(120) == 2 and "missing.pth" in one_error(node.log.strip().splitlines()[-1]), node.log
    finally:
        node.close()
