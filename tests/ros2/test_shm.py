"""monsterpp.ros2.shm: Fast DDS segments that no living process holds are removed; held, young and other
files stay."""

from __future__ import annotations

import fcntl
import os

from monsterpp.ros2.shm import reclaim_stale_segments


def _segment(folder, name, size, age, now):
    seg, lock = folder / name, folder / f"{name}_el"
    seg.write_bytes(b"\0" * size)
    lock.write_bytes(b"")
    for p in (seg, lock):
        os.utime(p, (now - age, now - age))
    return seg, lock


def test_stale_segments_go_and_living_or_young_ones_stay(tmp_path):
    now = 1_000_000.0
    stale = _segment(tmp_path, "fastdds_00000000deadbeef", 4096, 60, now)
    held = _segment(tmp_path, "fastdds_1111111111111111", 1024, 60, now)
    young = _segment(tmp_path, "fastdds_2222222222222222", 512, 2, now)
    port = _segment(tmp_path, "fastdds_port7400", 100, 60, now)  # a port's queue: not a segment
    fd = os.open(held[1], os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a living participant holds its lock
    try:
        assert reclaim_stale_segments(str(tmp_path), min_age=10.0, clock=lambda: now) == (1, 4096)
    finally:
        os.close(fd)
    assert not any(p.exists() for p in stale)
    assert all(p.exists() for p in (*held, *young, *port))
    assert reclaim_stale_segments(str(tmp_path / "missing")) == (0, 0)
