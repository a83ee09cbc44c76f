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
    assert (snap.level, snap.message) == (WARN, "waiting for the first images")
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
