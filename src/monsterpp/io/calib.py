"""Stereo calibration files: Middlebury, KITTI and OpenCV layouts into one :class:`StereoCalibration`.

Accepted files (:func:`read_stereo_calibration` recognises them by content):

* Middlebury / ETH3D ``calib.txt`` (``cam0=[...]``, ``baseline=`` in **mm**, ``doffs=``; parsed by
  :func:`read_middlebury_calib` into a :class:`MiddleburyCalib`, every key of the file kept).
* KITTI raw ``calib_cam_to_cam.txt``: ``P_rect_02`` / ``P_rect_03`` (the colour cameras; ``P_rect_00`` /
  ``P_rect_01`` when those are missing), ``S_rect_02`` for the size. Metres.
* KITTI odometry / object ``calib.txt`` and ``calib/*.txt``: ``P2:`` / ``P3:`` lines. Metres.
* OpenCV stereo calibration as written by ``cv2.FileStorage`` (YAML or XML; JSON too, and plain JSON
  with nested lists): ``K1 D1 K2 D2 R T`` (the raw cameras; ``M1``/``M2`` accepted for ``K1``/``K2``)
  and/or the rectified ``P1 P2`` (and ``R1 R2 Q``), ``image_width``/``image_height`` (or ``size`` /
  ``image_size`` = ``[w, h]``). OpenCV conventions: ``R``, ``T`` map points from the first (left)
  camera's frame into the second's, ``X2 = R X1 + T``. The unit of ``T`` is whatever the
  calibration target was measured in: metres unless ``unit=`` says otherwise.

Rectified geometry from a projection pair (``P = K [I | t]``): focal ``fx = P1[0,0]``, baseline
``B = tx1 - tx2`` with ``tx = (P[0,3] - cx P[2,3]) / fx`` (KITTI's ``P`` carry a small ``tz``), and
``doffs = cx2 - cx1``, so that depth is ``Z = fx B / (d + doffs)`` (Middlebury's convention).
From ``Q`` alone (``cv2.stereoRectify``): ``fx = Q[2,3]``, ``B = 1 / Q[3,2]``, ``doffs = Q[3,3] B``.

Every problem raises :class:`~monsterpp.io.formats.FormatError` naming the file and the entry.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np

from monsterpp.core.types import PathLike
from monsterpp.io.formats import FormatError
from monsterpp.io.stereo_calibration import (UNITS, StereoCalibration, _from_projections, _metres,
                                             calibration_from_focal_baseline)


__all__ = ["StereoCalibration", "read_stereo_calibration", "calibration_from_focal_baseline", "UNITS",
           "MiddleburyCalib", "read_middlebury_calib"]

# ----------------------------------------------------------------------------- dispatch
def read_stereo_calibration(path: PathLike, unit: Optional[str] = None) -> StereoCalibration:
    """Read any accepted calibration file (module docstring) into a :class:`StereoCalibration`.

    ``unit``: the length unit of the file's baseline/translation (``m``, ``cm``, ``mm``); default by
    format: mm for Middlebury, m for KITTI and OpenCV files.
    """
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"calibration file not found: {p}")
    if unit is not None and unit not in UNITS:
        raise FormatError(f"unknown length unit {unit!r}; use one of {', '.join(UNITS)}")
    with open(p, "rb") as f:
        head = f.read(4096)
    try:
        text_head = head.decode("utf-8")
    except UnicodeDecodeError:
        raise FormatError(f"cannot read calibration {p}: not a text file") from None
    stripped = text_head.lstrip()
    ext = os.path.splitext(p)[1].lower()
    if stripped.startswith(("{", "[")) or ext == ".json":
        from monsterpp.io.calib_opencv import read_opencv_json

        return read_opencv_json(p, unit)
    if stripped.startswith("%YAML") or stripped.startswith("<?xml") or ext in (".yml", ".yaml", ".xml"):
        from monsterpp.io.calib_opencv import read_opencv_filestorage

        return read_opencv_filestorage(p, unit)
    if re.search(r"^\s*cam0\s*=", text_head, re.M):
        return _read_middlebury(p, unit)
    if re.search(r"^\s*P_rect_0[0-3]\s*:", text_head, re.M) or re.search(r"^\s*calib_time\s*:", text_head, re.M):
        return _read_kitti(p, unit, raw=True)
    if re.search(r"^\s*P[0-3]\s*:", text_head, re.M):
        return _read_kitti(p, unit, raw=False)
    raise FormatError(
        f"{p}: not a calibration file this package knows; accepted: a Middlebury calib.txt (cam0=..., "
        "baseline=...), a KITTI calib_cam_to_cam.txt (P_rect_02/P_rect_03) or calib.txt (P2:/P3:), or an "
        "OpenCV stereo YAML/XML/JSON (K1 D1 K2 D2 R T and/or P1 P2 Q)")


# ----------------------------------------------------------------------------- Middlebury
@dataclass(frozen=True)
class MiddleburyCalib:
    """A Middlebury / ETH3D ``calib.txt`` (vision.middlebury.edu/stereo/data/scenes2014).

    ``cam0``/``cam1`` are the rectified 3×3 intrinsics ``[f 0 cx; 0 f cy; 0 0 1]``;
    ``doffs = cx1 − cx0``; ``baseline`` in mm; ``ndisp`` a conservative bound
    (search 0..ndisp−1); ``isint``: GT is integer so results are rounded;
    ``vmin``/``vmax`` for display only (methods must not use them);
    ``dyavg``/``dymax`` residual y-disparity. Unknown keys land in ``extra``.
    """

    cam0: np.ndarray
    cam1: np.ndarray
    doffs: float
    baseline: float
    width: int
    height: int
    ndisp: Optional[int] = None
    isint: bool = False
    vmin: Optional[float] = None
    vmax: Optional[float] = None
    dyavg: Optional[float] = None
    dymax: Optional[float] = None
    extra: Dict[str, str] = field(default_factory=dict)

    @property
    def focal(self) -> float:
        return float(self.cam0[0, 0])

    def depth_from_disparity(self, disp: np.ndarray) -> np.ndarray:
        """Depth in mm, ``Z = f·B / (d + doffs)``; (H, W) float32."""
        from monsterpp.io.encodings import disparity_to_depth

        return disparity_to_depth(disp, self.focal, self.baseline, self.doffs)


_MATRIX = re.compile(r"^\[(.*)\]$")


def _parse_matrix(text: str, key: str, p: str) -> np.ndarray:
    m = _MATRIX.match(text.strip())
    if not m:
        raise FormatError(f"{p}: {key} must look like [f 0 cx; 0 f cy; 0 0 1], got {text!r}")
    try:
        rows = [[float(v) for v in r.split()] for r in m.group(1).split(";")]
        mat = np.array(rows, dtype=np.float64)
    except ValueError:
        raise FormatError(f"{p}: {key} holds non-numeric entries: {text!r}") from None
    if mat.shape != (3, 3):
        raise FormatError(f"{p}: {key} must be a 3x3 matrix, got shape {mat.shape}")
    if not np.isfinite(mat).all():
        raise FormatError(f"{p}: {key} holds non-finite entries: {text!r}")
    return mat


def read_middlebury_calib(path: PathLike) -> MiddleburyCalib:
    """Parse ``calib.txt`` (``key=value`` lines). Requires cam0, cam1, baseline, width, height."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"Middlebury calib.txt not found: {p}")
    kv: Dict[str, str] = {}
    with open(p, "r", encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            if "=" not in line:
                raise FormatError(f"{p}:{n}: expected key=value, got {line!r}")
            k, v = line.split("=", 1)
            kv[k.strip()] = v.strip()
    missing = [k for k in ("cam0", "cam1", "baseline", "width", "height") if k not in kv]
    if missing:
        raise FormatError(f"{p}: calib.txt lacks {', '.join(missing)}")

    def num(k: str, cast=float):
        if k not in kv:
            return None
        text = kv.pop(k)
        try:
            v = float(text)
            if not math.isfinite(v):
                raise ValueError
            return cast(v)
        except (ValueError, OverflowError):
            raise FormatError(f"{p}: {k}={text!r} is not a finite number") from None

    cam0 = _parse_matrix(kv.pop("cam0"), "cam0", p)
    cam1 = _parse_matrix(kv.pop("cam1"), "cam1", p)
    doffs = num("doffs")
    isint = num("isint", int)
    width, height = num("width", int), num("height", int)
    if width <= 0 or height <= 0:
        raise FormatError(f"{p}: width={width} and height={height} must be positive")
    return MiddleburyCalib(
        cam0=cam0, cam1=cam1,
        doffs=float(cam1[0, 2] - cam0[0, 2]) if doffs is None else doffs,
        baseline=num("baseline"), width=width, height=height,
        ndisp=num("ndisp", int), isint=bool(isint) if isint is not None else False,
        vmin=num("vmin"), vmax=num("vmax"), dyavg=num("dyavg"), dymax=num("dymax"), extra=kv,
    )


def _read_middlebury(p: str, unit: Optional[str]) -> StereoCalibration:
    c = read_middlebury_calib(p)
    if c.baseline is None or not c.baseline > 0:
        raise FormatError(f"{p}: baseline must be positive, got {c.baseline}")
    if not c.cam0[0, 0] > 0:
        raise FormatError(f"{p}: cam0 focal length must be positive, got {c.cam0[0, 0]}")
    return StereoCalibration(K=c.cam0.copy(), baseline=c.baseline * _metres(unit, "mm"), doffs=float(c.doffs),
                             width=c.width, height=c.height, ndisp=c.ndisp, kind="middlebury", source=p)


# ----------------------------------------------------------------------------- KITTI
def _kitti_entries(p: str) -> Dict[str, str]:
    out: Dict[str, str] = {}
    with open(p, "r", encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            if ":" not in line:
                raise FormatError(f"{p}:{n}: expected 'key: values', got {line!r}")
            k, v = line.split(":", 1)
            out[k.strip()] = v.strip()
    return out


def _kitti_numbers(p: str, entries: Dict[str, str], key: str, count: int) -> np.ndarray:
    try:
        vals = np.array([float(x) for x in entries[key].split()], dtype=np.float64)
    except ValueError:
        raise FormatError(f"{p}: {key} holds non-numeric entries") from None
    if vals.size != count:
        raise FormatError(f"{p}: {key} must hold {count} numbers, got {vals.size}")
    return vals


def _read_kitti(p: str, unit: Optional[str], raw: bool) -> StereoCalibration:
    e = _kitti_entries(p)
    if raw:
        pairs = [("P_rect_02", "P_rect_03", "S_rect_02"), ("P_rect_00", "P_rect_01", "S_rect_00")]
    else:
        pairs = [("P2", "P3", None), ("P0", "P1", None)]
    for kl, kr, ks in pairs:
        if kl in e and kr in e:
            break
    else:
        want = "P_rect_02 and P_rect_03" if raw else "P2 and P3"
        raise FormatError(f"{p}: KITTI calibration lacks {want} (the rectified projections of the stereo pair)")
    p_l = _kitti_numbers(p, e, kl, 12).reshape(3, 4)
    p_r = _kitti_numbers(p, e, kr, 12).reshape(3, 4)
    width = height = None
    if ks is not None and ks in e:
        w, h = _kitti_numbers(p, e, ks, 2)
        width, height = int(round(w)), int(round(h))
    k, baseline, doffs = _from_projections(p_l, p_r, f"{p} ({kl}, {kr})")
    return StereoCalibration(K=k, baseline=baseline * _metres(unit, "m"), doffs=doffs, width=width, height=height,
                             kind="kitti", source=p)
