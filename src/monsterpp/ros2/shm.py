"""Fast DDS's shared-memory segments that processes left behind (:func:`reclaim_stale_segments`).

A Fast DDS participant keeps its shared-memory segment as a file in ``/dev/shm`` (RAM), ``fastdds_<id>``, and
holds an exclusive lock on its companion ``fastdds_<id>_el`` while it lives. A process that ends without
closing them (SIGKILL, a crash) leaves both, and the next participants do not reclaim them: each node killed
so leaves 70 MB of this package's profile (its 64 MiB segment) in RAM, measured with Fast DDS 3.2. A segment
whose lock nobody holds belongs to no living process, and is removed (``fastdds shm clean`` does the same).
"""

from __future__ import annotations

import contextlib
import os
import re
import time
from pathlib import Path
from typing import Callable, Tuple

__all__ = ["reclaim_stale_segments", "SHM_FOLDER"]

SHM_FOLDER = "/dev/shm"
_SEGMENT = re.compile(r"^fastdds_[0-9a-f]{16}$")


def reclaim_stale_segments(folder: str = SHM_FOLDER, *, min_age: float = 10.0,
                           clock: Callable[[], float] = time.time) -> Tuple[int, int]:
    """Remove the Fast DDS segments in ``folder`` that no living process holds (module docstring): their
    lock files' lock is free, and they are at least ``min_age`` seconds old (a participant that is starting
    creates its files before it locks them). Returns ``(segments removed, their bytes)``; a folder that does
    not exist, or files of other users, are left alone."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no /dev/shm segments either
        return 0, 0
    base = Path(folder)
    if not base.is_dir():
        return 0, 0
    removed, freed, now = 0, 0, clock()
    for segment in sorted(p for p in base.iterdir() if _SEGMENT.match(p.name)):
        lock = segment.with_name(segment.name + "_el")
        try:
            stat = segment.stat()
            if stat.st_uid != os.getuid() or now - stat.st_mtime < min_age or not lock.exists():
                continue
            fd = os.open(lock, os.O_RDONLY)
        except OSError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # held: a living participant's
            with contextlib.suppress(OSError):
                segment.unlink()
                lock.unlink()
                removed, freed = removed + 1, freed + stat.st_size
        finally:
            os.close(fd)
    return removed, freed
