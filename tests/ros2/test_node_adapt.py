"""``monsterpp ros2 -p adapt:=true`` over real DDS: the node adapts after publishing each pair and saves the
weights when it stops; a graph runtime is refused before the model loads."""

from __future__ import annotations

import signal
import time

import pytest

pytest.importorskip("rosbags", reason="the inputs are built with rosbags (pip install 'monsterpp[ros]')")
pytest.importorskip("rclpy", reason="the node needs rclpy (pip install 'monsterpp[ros2]')")

from _support.ros2 import NodeProcess, Peer, domain_id, kill_all, ros_env  # noqa: E402
from monsterpp.testing.bags import stereo_frames  # noqa: E402

H, W = 64, 96


@pytest.fixture(autouse=True)
def _no_process_left():
    yield
    kill_all()


def test_the_node_adapts_as_pairs_stream_and_saves_the_weights_when_it_stops(tmp_path):
    domain = domain_id()
    env = ros_env(domain, tmp_path)
    weights = tmp_path / "adapted.safetensors"
    node = NodeProcess(["ros2", "--threads", "1", "--ros-args", "-r", "__ns:=/stereo", "-p", "adapt:=true",
                        "-p", "adapt_every:=1", "-p", f"adapt_out:={weights}"], env, tmp_path)
    peer = Peer(domain, tmp_path, outputs=("disparity",))
    frames = stereo_frames(3, H, W)
    try:
        peer.wait_subscribed(timeout=120)
        for k in range(3):
            stamp = time.time_ns()
            peer.publish_until(lambda: peer.publish_pair(*frames[k], stamp), "disparity", k + 1,
                               where=lambda: node.log)
        node.wait_log(f"adapting while streaming; the weights go to {weights}", timeout=1)
        rc = node.stop(signal.SIGINT)
    finally:
        peer.close()
        node.close()
    assert rc == 0 and "Traceback" not in node.log, node.log
    assert f"over 3 frames to {weights}" in node.log and "adapted in 3 steps over 3 frames" in node.log
    import monsterpp

    assert monsterpp.load_model(str(weights)).config.variant == "monster"


def test_a_graph_runtime_refuses_to_adapt_in_one_line(tmp_path):
    env = ros_env(domain_id(), tmp_path)
    node = NodeProcess(["ros2", "--ros-args", "-p", "adapt:=true", "-p", "runtime:=onnxruntime"], env, tmp_path)
    try:
        rc = node.proc.wait(120)
    finally:
        node.close()
    assert rc == 2 and "Traceback" not in node.log, node.log
    assert "adaptation while streaming runs on the eager runtime (torch); onnxruntime's graphs" in node.log
    assert "licensed under" not in node.log  # refused before the model loads
