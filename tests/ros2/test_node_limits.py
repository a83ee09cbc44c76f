"""``monsterpp ros2`` over real DDS against what no message may do: sizes above the pixel limit, problems of one
kind within the warning period, stamps ahead of the node's clock, images lost on the way (a camera driver
without this package's Fast DDS profile), and the shared memory a killed node leaves."""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rosbags", reason="the inputs are built with rosbags (pip install 'monsterpp[ros]')")
pytest.importorskip("rclpy", reason="the node needs rclpy (pip install 'monsterpp[ros2]')")

from _support.ros2 import FX, NodeProcess, Peer, domain_id, kill_all, ros_env  # noqa: E402
from monsterpp.testing.bags import camera_info_message, image_message, stereo_frames  # noqa: E402

S = 1_000_000_000
H, W = 64, 96
NODE = ["ros2", "--threads", "1", "--iters", "4"]


@pytest.fixture(autouse=True)
def _no_process_left():
    yield
    kill_all()


def _node(tmp_path: Path, env, *flags: str, ros=()) -> NodeProcess:
    return NodeProcess([*NODE, *flags, "--ros-args", "-r", "__ns:=/stereo", *ros], env, tmp_path)


def _clean_exit(node: NodeProcess, rc: int) -> None:
    assert rc == 0 and "Traceback" not in node.log and "stopped: " in node.log, node.log


def test_no_message_knocks_the_node_over_and_each_problem_is_its_own_line(tmp_path):
    """A camera_info claiming 100000x100000 on a fresh node, then a good pair answered; an image declaring that
    size on the prepared node and an unknown encoding within one warning period, each said; a pair stamped
    100 s ahead of the node's clock answered but left out of the latency, said once."""
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    node = _node(tmp_path, env, "--warn-period", "5", ros=["-p", "log_period:=0.5"])
    peer = Peer(domain, tmp_path, outputs=("disparity",))
    frames = stereo_frames(2, H, W)
    done = [0]

    def good(stamp):
        done[0] += 1
        peer.publish_until(lambda: peer.publish_pair(*frames[done[0] % 2], stamp), "disparity", done[0],
                           where=lambda: node.log)

    try:
        peer.wait_subscribed(timeout=120)
        huge = "declared size 100000x100000 exceeds the 67108864-pixel limit"
        for _ in range(30):  # the first messages after discovery may be lost: until the node says it
            for key in ("left_info", "right_info"):
                peer.publish(key, *camera_info_message("ros2", 0, "cam", 100_000, 100_000, fx=FX, cx=0.0, cy=0.0,
                                                      tx=-FX * 0.12 if key == "right_info" else 0.0))
            if huge in node.log:
                break
            time.sleep(0.2)
        node.wait_log(f"camera_info on left/camera_info (frame_id cam): {huge}", timeout=1)
        now = time.time_ns()
        good(now - 2 * S)  # the node prepares for the good camera_info's size and answers
        _, giant = image_message("ros2", now - S, "cam", frames[0][0])
        giant.width, giant.height, giant.step = 100_000, 100_000, 300_000
        peer.publish("left", "sensor_msgs/msg/Image", giant)
        peer.publish("right", *image_message("ros2", now - S, "cam", frames[0][1]))
        node.wait_log(f"left/image_rect (stamp {(now - S) // S}.{(now - S) % S:09d}, frame_id cam): {huge}")
        peer.publish_pair(*frames[0], now - S // 2, encoding="foo")  # another problem of the same kind, at once
        node.wait_log("unknown image encoding 'foo'")
        good(time.time_ns() + 100 * S)  # a camera whose clock runs 100 s ahead of the node's
        node.wait_log("s ahead of this node's clock; the stamp-to-publish latency leaves out such pairs")
        node.wait_log("1 left out: stamped ahead of this clock or over 60 s old")
        good(time.time_ns())
        rc = node.stop(signal.SIGINT)
    finally:
        peer.close()
        node.close()
    _clean_exit(node, rc)
    assert node.log.count("s ahead of this node's clock") == 1  # said once
    assert len(peer.outputs["disparity"]) == 3


def test_large_best_effort_images_from_a_driver_without_the_profile_are_named_with_the_fix(tmp_path):
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    node = _node(tmp_path, env, "--scale", "0.25")
    camera_env = dict(env)
    camera_env.pop("FASTDDS_DEFAULT_PROFILES_FILE")  # as a driver runs by default
    camera = subprocess.Popen([sys.executable, str(Path(__file__).parents[1] / "_support" / "plain_camera.py"), "90"],
                              env=camera_env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        log = node.wait_log("sends best effort and its images are 0.9 MB, larger than Fast DDS's default 512 KiB "
                            "shared-memory segment", timeout=120)
        rc = node.stop(signal.SIGINT)
    finally:
        camera.kill()
        camera.wait(10)
        node.close()
    _clean_exit(node, rc)
    assert "FASTDDS_DEFAULT_PROFILES_FILE=" in log and "-p qos:=reliable" in log
    assert "is the topic's name right" not in log  # the topics have a publisher: no remap advice


def test_a_killed_node_s_shared_memory_is_reclaimed_at_the_next_start(tmp_path):
    """SIGKILL leaves a node's Fast DDS segments in /dev/shm (RAM); the next node's start removes them."""
    if not os.path.isdir("/dev/shm"):
        pytest.skip("no /dev/shm on this system")
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    before = set(glob.glob("/dev/shm/fastdds_*"))
    first = _node(tmp_path, env)
    first.wait_log("ready: ", timeout=120)
    left = sorted(set(glob.glob("/dev/shm/fastdds_*")) - before)
    first.proc.send_signal(signal.SIGKILL)
    first.proc.wait(10)
    first.close()
    stale = [p for p in left if os.path.exists(p) and not p.endswith("_el") and "port" not in p]
    assert stale, "the killed node left no segment to reclaim"  # what this test exists to see
    time.sleep(max(0.0, 11.0 - (time.time() - min(os.path.getmtime(p) for p in stale))))  # old enough to be stale
    second = NodeProcess([*NODE, "--ros-args", "-r", "__ns:=/stereo"], env, tmp_path, name="second")
    try:
        second.wait_log("ready: ", timeout=120)
        assert not any(os.path.exists(p) for p in stale), second.log
        rc = second.stop(signal.SIGINT)
    finally:
        second.close()
    _clean_exit(second, rc)
