"""MVSNet / DTU camera folders: ``cams/NNNNNNNN_cam.txt`` and ``pair.txt``, read and written.

``cam.txt`` (MVSNet README, "Camera Files")::

    extrinsic
    R11 R12 R13 t1          4x4 world-to-camera [R | t; 0 0 0 1]
    ...
    0 0 0 1

    intrinsic
    fx 0 cx                 3x3 K, integer pixel centres (MVSNet's warping uses the pixel grid as is)
    0 fy cy
    0 0 1

    DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM DEPTH_MAX]

With two depth values the range ends at ``DEPTH_MIN + interval_scale * DEPTH_INTERVAL * (depth_num - 1)``
(the README's rule; MVSNet's DTU defaults ``depth_num = 192``, ``interval_scale = 1.06`` are ours too);
with four (what ``colmap2mvsnet.py`` writes) ``DEPTH_MAX`` is used directly. Caveat: in Yao's
preprocessed DTU *training* cams ``K`` is for the 1/4-size feature map; the harness notices that
from a principal point outside the image and says so.

``pair.txt``: the number of views, then per reference view a line with its id and a line
``M id score id score ...`` listing its best source views, best first.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.core.types import PathLike
from monsterpp.io.formats import atomic_write

from .common import CameraFormatError, check_intrinsics, check_pose


__all__ = ["MVSNetCamera", "read_cam_txt", "write_cam_txt", "read_pair_txt", "write_pair_txt", "read_cams_folder",
           "cam_file_name", "DEPTH_NUM", "INTERVAL_SCALE"]

#: MVSNet's DTU defaults for a two-value depth line
DEPTH_NUM = 192
INTERVAL_SCALE = 1.06
_CAM_NAME = re.compile(r"^(\d+)_cam\.txt$")


@dataclass
class MVSNetCamera:
    """One ``cam.txt``: ``pose`` (4, 4) world-to-camera, ``K`` (3, 3), the raw depth line values."""

    pose: np.ndarray
    K: np.ndarray
    depth: Tuple[float, ...] = ()

    def depth_range(self, depth_num: int = DEPTH_NUM, interval_scale: float = INTERVAL_SCALE
                    ) -> Optional[Tuple[float, float]]:
        """``(d_min, d_max)`` from the depth line (``None`` without one)."""
        if not self.depth:
            return None
        if len(self.depth) == 4:
            return float(self.depth[0]), float(self.depth[3])
        d0, step = self.depth[:2]
        return float(d0), float(d0 + interval_scale * step * (depth_num - 1))


def cam_file_name(index: int) -> str:
    """MVSNet's file name for view ``index``: ``%08d_cam.txt``."""
    return f"{index:08d}_cam.txt"


def _floats(tokens: Sequence[str], path: str, lineno: int) -> List[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError:
        raise CameraFormatError(f"{path}:{lineno}: expected numbers, got {' '.join(tokens)!r}") from None


def read_cam_txt(path: PathLike) -> MVSNetCamera:
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"camera file not found: {p}")
    with open(p, "r", encoding="utf-8", errors="replace") as f:
        lines = [(i + 1, ln.strip()) for i, ln in enumerate(f)]
    content = [(n, s) for n, s in lines if s]
    keys = [s.lower() for _, s in content]

    def block(key: str, rows: int, cols: int) -> Tuple[np.ndarray, int]:
        if key not in keys:
            raise CameraFormatError(f"{p}: no '{key}' line; an MVSNet cam.txt has 'extrinsic' (4x4), "
                                    "'intrinsic' (3x3) and a depth line")
        at = keys.index(key)
        got = content[at + 1: at + 1 + rows]
        if len(got) < rows:
            raise CameraFormatError(f"{p}: the '{key}' block has {len(got)} rows, expected {rows}")
        mat = []
        for j, (n, s) in enumerate(got):
            if s.lower() in ("extrinsic", "intrinsic"):
                raise CameraFormatError(f"{p}:{n}: the '{key}' block has {j} rows, expected {rows}")
            vals = _floats(s.split(), p, n)
            if len(vals) != cols:
                raise CameraFormatError(f"{p}:{n}: a row of the '{key}' block has {len(vals)} values, expected {cols}")
            mat.append(vals)
        return np.array(mat, np.float64), at + rows

    E, e_end = block("extrinsic", 4, 4)
    K, k_end = block("intrinsic", 3, 3)
    depth: Tuple[float, ...] = ()
    rest = content[max(e_end, k_end) + 1:]
    if rest:
        n, s = rest[0]
        vals = _floats(s.split(), p, n)
        if len(vals) not in (2, 4):
            raise CameraFormatError(f"{p}:{n}: the depth line has {len(vals)} values; expected 2 "
                                    "(DEPTH_MIN DEPTH_INTERVAL) or 4 (... DEPTH_NUM DEPTH_MAX)")
        if vals[0] <= 0 or vals[1] <= 0 or (len(vals) == 4 and vals[3] <= vals[0]):
            raise CameraFormatError(f"{p}:{n}: depth line {vals} does not give a positive range "
                                    "(need DEPTH_MIN > 0, DEPTH_INTERVAL > 0, DEPTH_MAX > DEPTH_MIN)")
        depth = tuple(vals)
    return MVSNetCamera(check_pose(E, f"{p} extrinsic"), check_intrinsics(K, f"{p} intrinsic"), depth)


def write_cam_txt(path: PathLike, pose: np.ndarray, K: np.ndarray, depth: Sequence[float] = ()) -> None:
    """Write an MVSNet ``cam.txt``; ``depth`` is the depth line (2 or 4 values, or empty for none)."""
    if len(depth) not in (0, 2, 4):
        raise CameraFormatError(f"the depth line takes 2 or 4 values, got {len(depth)}")
    r = lambda row: " ".join(repr(float(v)) for v in row)  # noqa: E731 (shortest exact float text)
    out = ["extrinsic"] + [r(row) for row in np.asarray(pose, np.float64)] + ["", "intrinsic"]
    out += [r(row) for row in np.asarray(K, np.float64)]
    if len(depth):
        out += ["", r(depth)]
    with atomic_write(path) as f:
        f.write(("\n".join(out) + "\n").encode("utf-8"))


def read_pair_txt(path: PathLike) -> Dict[int, List[Tuple[int, float]]]:
    """``{ref_id: [(src_id, score), ...]}`` in the file's order (best source first)."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"pair file not found: {p}")
    with open(p, "r", encoding="utf-8", errors="replace") as f:
        tok = f.read().split()
    pos = 0

    def take(kind: type, what: str) -> float:
        nonlocal pos
        if pos >= len(tok):
            raise CameraFormatError(f"{p} is truncated: expected {what} after token {pos}")
        try:
            v = kind(tok[pos])
        except ValueError:
            raise CameraFormatError(f"{p}: token {pos + 1} ({tok[pos]!r}) should be {what}") from None
        pos += 1
        return v

    n = int(take(int, "the number of views"))
    pairs: Dict[int, List[Tuple[int, float]]] = {}
    for _ in range(n):
        ref = int(take(int, "a reference view id"))
        m = int(take(int, f"the number of source views of view {ref}"))
        if m < 0:
            raise CameraFormatError(f"{p}: view {ref} lists {m} source views")
        pairs[ref] = [(int(take(int, f"a source id of view {ref}")), float(take(float, "a score"))) for _ in range(m)]
    if pos != len(tok):
        raise CameraFormatError(f"{p}: {len(tok) - pos} values after the {n} views the header announces")
    return pairs


def write_pair_txt(path: PathLike, pairs: Dict[int, Sequence[Tuple[int, float]]]) -> None:
    out = [str(len(pairs))]
    for ref, srcs in pairs.items():
        out.append(str(int(ref)))
        out.append(" ".join([str(len(srcs))] + [f"{int(s)} {float(sc):g}" for s, sc in srcs]))
    with atomic_write(path) as f:
        f.write(("\n".join(out) + "\n").encode("utf-8"))


def read_cams_folder(path: PathLike) -> Dict[int, MVSNetCamera]:
    """All ``NNNNNNNN_cam.txt`` of a folder by view index."""
    d = os.fspath(path)
    if not os.path.isdir(d):
        raise FileNotFoundError(f"camera folder not found: {d}")
    cams = {}
    for fn in sorted(os.listdir(d)):
        m = _CAM_NAME.match(fn)
        if m:
            cams[int(m.group(1))] = read_cam_txt(os.path.join(d, fn))
    if not cams:
        raise CameraFormatError(f"{d} holds no MVSNet camera files (NNNNNNNN_cam.txt)")
    return cams
