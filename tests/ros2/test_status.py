"""The node's status and its rate-limited warnings (:mod:`monsterpp.ros2.status`)."""

from __future__ import annotations

import pytest

from monsterpp.ros2.status import OK, WARN, NodeStatus, RateLimited


def test_a_repeated_warning_is_logged_once_per_period_and_says_how_many_were_held_back():
    clock, lines = [0.0], []
    warn = RateLimited(lines.append, period=5.0, clock=lambda: clock[0])
    assert warn("left:decode", "bad encoding") is True
    clock[0] = 1.0
    assert warn("left:decode", "bad encoding") is False
    assert warn("right:size", "bad size") is True  # another key is not held back
    clock[0] = 2.0
    warn("left:decode", "bad encoding")
    clock[0] = 6.0
    assert warn("left:decode", "bad encoding") is True
    assert lines == ["bad encoding", "bad size", "bad encoding (2 more like it in the last 6 s)"]


def test_rates_latency_and_counts_over_the_window():
    clock = [100.0]
    status = NodeStatus(window=10.0, clock=lambda: clock[0])
    snap = status.snapshot()
    assert (snap.level, snap.message) == (WARN, "waiting for images")
    for k in range(10):  # 10 pairs in, 5 out over 5 s
        clock[0] = 100.0 + 0.5 * (k + 1)
        status.pair_in()
        if k % 2:
            status.output(latency=0.4, processing=0.3, network=0.25, iterations=8)
    status.count("skipped", 5)
    status.count("rejected")
    snap = status.snapshot()
    assert snap.input_rate == pytest.approx(2.0) and snap.output_rate == pytest.approx(1.0)
    assert (snap.latency, snap.processing, snap.network) == pytest.approx((0.4, 0.3, 0.25))
    assert (snap.outputs, snap.skipped, snap.failed, snap.rejected, snap.iterations) == (5, 5, 0, 1, 8)
    assert (snap.level, snap.message) == (OK, "publishing")
    assert snap.line() == ("2.00 pairs/s in, 1.00 out; latency 400 ms (stamp to publish), 300 ms (arrival to "
                           "publish), network 250 ms; 5 published, 5 skipped, 0 failed, 1 rejected; 8 iterations")
    assert dict(snap.values())["skipped pairs"] == "5"
    clock[0] += 11.0  # nothing for longer than the window
    snap = status.snapshot()
    assert snap.output_rate == 0.0 and snap.latency is None and snap.level == WARN
    assert snap.message == "no output in the last 10 s"
    status.set_waiting("waiting for camera_info on left/camera_info")
    assert status.snapshot().message == "waiting for camera_info on left/camera_info"


def test_stamps_ahead_of_the_clock_or_too_old_are_left_out_of_the_latency_and_said_once():
    clock = [0.0]
    status = NodeStatus(window=10.0, clock=lambda: clock[0])
    assert status.output(latency=0.2, processing=0.1, network=0.1, iterations=4) is None
    said = status.output(latency=-224638.0, processing=0.1, network=0.1, iterations=4)  # stamped in the future
    assert said is not None and "224638.000 s ahead of this node's clock" in said
    assert status.output(latency=3e8, processing=0.1, network=0.1, iterations=4) is None  # stamped 0: said once
    snap = status.snapshot()
    assert snap.latency == pytest.approx(0.2) and snap.latency_left_out == 2
    assert "latency 200 ms (stamp to publish; 2 left out: stamped ahead of this clock or over 60 s old)" in snap.line()
    assert dict(snap.values())["latency left out (pairs)"] == "2"


def test_the_status_says_what_the_node_does_and_a_problem_for_a_while():
    clock = [0.0]
    status = NodeStatus(window=10.0, clock=lambda: clock[0])
    status.image_in()
    assert status.snapshot().message != "waiting for images"
    status.set_waiting("preparing the network for 640x480 images")
    assert status.snapshot().message == "preparing the network for 640x480 images"
    status.set_waiting("waiting for camera_info", only="something else")  # not what it waits for: unchanged
    assert status.snapshot().message == "preparing the network for 640x480 images"
    status.set_waiting(None, only="preparing the network for 640x480 images")
    status.output(latency=0.2, processing=0.1, network=0.1, iterations=4)
    status.note("right/image_rect: images lost on the way")
    snap = status.snapshot()
    assert (snap.level, snap.message) == (WARN, "right/image_rect: images lost on the way")
    clock[0] = 10.5
    status.output(latency=0.2, processing=0.1, network=0.1, iterations=4)
    assert status.snapshot().message == "publishing"
