"""Benchmark submission writers (benchmarks.md B "Writers"; upload-format pages).

* KITTI 2012/2015: ``<out>/disp_0/NNNNNN_10.png``, 16-bit PNG at input size, ``round(d·256)``
  (valid pixels at least 1, :func:`monsterpp.io.formats.write_kitti_disparity`).
* Middlebury v3: ``<out>/<split><RES>/<scene>/disp0<METHOD>.pfm`` (``disp0<METHOD>_s.pfm`` for sparse maps,
  holes = ``inf``) and ``time<METHOD>.txt`` holding the runtime in seconds (MiddEval3 folder structure).
* ETH3D low-res two-view: ``<out>/low_res_two_view/<scene>.pfm`` and ``<scene>.txt`` = ``runtime <seconds>``.
"""

from __future__ import annotations

import os
from typing import Callable, Optional

import numpy as np

from monsterpp.io.formats import atomic_write, write_kitti_disparity, write_pfm

__all__ = ["write_kitti_submission", "write_middlebury_submission", "write_eth3d_submission", "submission_writer"]


def _disp2d(disp: np.ndarray) -> np.ndarray:
    d = np.asarray(disp, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"a submitted disparity map must be (H, W), got {d.shape}")
    return d


def _write_text(path: str, text: str) -> None:
    with atomic_write(path) as f:
        f.write(text.encode("utf-8"))


def write_kitti_submission(out_dir: str, name: str, disp: np.ndarray) -> str:
    """Write ``<out_dir>/disp_0/<name>.png``; non-finite or negative pixels become 0 (= no estimate)."""
    d = _disp2d(disp)
    path = os.path.join(out_dir, "disp_0", f"{name}.png")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_kitti_disparity(path, d, valid=np.isfinite(d) & (d >= 0))
    return path


def write_middlebury_submission(out_dir: str, scene: str, disp: np.ndarray, runtime_s: float,
                                method: str = "MonSterpp", split: str = "test", resolution: str = "H") -> str:
    """Write ``disp0<method>[_s].pfm`` + ``time<method>.txt`` under ``<out_dir>/<split><resolution>/<scene>/``."""
    if not method.isalnum():
        raise ValueError(f"Middlebury method names are alphanumeric, got {method!r}")
    d = _disp2d(disp)
    sparse = not np.isfinite(d).all()
    folder = os.path.join(out_dir, f"{split}{resolution}", scene)
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"disp0{method}{'_s' if sparse else ''}.pfm")
    write_pfm(path, np.where(np.isfinite(d), d, np.inf).astype(np.float32))
    _write_text(os.path.join(folder, f"time{method}.txt"), f"{runtime_s:.6f}\n")
    return path


def write_eth3d_submission(out_dir: str, scene: str, disp: np.ndarray, runtime_s: float) -> str:
    """Write ``<out_dir>/low_res_two_view/<scene>.pfm`` and ``<scene>.txt`` (``runtime <s>``)."""
    d = _disp2d(disp)
    folder = os.path.join(out_dir, "low_res_two_view")
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"{scene}.pfm")
    write_pfm(path, np.where(np.isfinite(d), d, np.inf).astype(np.float32))
    _write_text(os.path.join(folder, f"{scene}.txt"), f"runtime {runtime_s:.6f}\n")
    return path


def submission_writer(benchmark: str, out_dir: str, method: str = "MonSterpp",
                      split: str = "test", resolution: str = "H") -> Optional[Callable[[str, np.ndarray, float], str]]:
    """``writer(name, disp, runtime_s) -> path`` for a benchmark name used by the harness, else ``None``."""
    b = benchmark.lower()
    if b.startswith("kitti"):
        return lambda name, d, t: write_kitti_submission(out_dir, name, d)
    if b in ("middlebury", "middeval3"):
        return lambda name, d, t: write_middlebury_submission(out_dir, name, d, t, method, split, resolution)
    if b == "eth3d":
        return lambda name, d, t: write_eth3d_submission(out_dir, name, d, t)
    return None
