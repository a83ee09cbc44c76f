"""OpenCV stereo calibration files (``cv2.FileStorage`` YAML / XML, and JSON) into a
:class:`~monsterpp.io.stereo_calibration.StereoCalibration`: the layouts and conventions are in
:mod:`monsterpp.io.calib`,
whose :func:`~monsterpp.io.calib.read_stereo_calibration` dispatches here."""

from __future__ import annotations

import json
import warnings
from typing import Any, Dict, Optional, Tuple

import numpy as np

from monsterpp.io.formats import FormatError
from monsterpp.io.stereo_calibration import StereoCalibration, _from_projections, _metres

__all__ = ["read_opencv_filestorage", "read_opencv_json"]


_KEYS = ("K1", "D1", "K2", "D2", "R", "T", "P1", "P2", "Q", "R1", "R2")
_ALIASES = {"M1": "K1", "M2": "K2", "cameraMatrix1": "K1", "cameraMatrix2": "K2",
            "distCoeffs1": "D1", "distCoeffs2": "D2"}


def read_opencv_filestorage(p: str, unit: Optional[str]) -> StereoCalibration:
    try:
        import cv2
    except ImportError:
        raise ImportError(f"reading the OpenCV calibration {p} needs OpenCV: pip install 'monsterpp[eval]' "
                          "(opencv-python-headless); or write it as JSON") from None
    try:
        fs = cv2.FileStorage(p, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # the bindings raise SystemError for some syntax errors
        detail = str(getattr(e, "__cause__", None) or e).strip().splitlines()
        raise FormatError(f"cannot parse OpenCV calibration {p}: {detail[-1] if detail else 'syntax error'}") from None
    if not fs.isOpened():
        raise FormatError(f"cannot parse OpenCV calibration {p}")
    values: Dict[str, Any] = {}
    try:
        for key in _KEYS + tuple(_ALIASES) + ("image_width", "image_height", "size", "image_size", "imageSize"):
            node = fs.getNode(key)
            if node.empty():
                continue
            if node.isInt() or node.isReal():
                values[key] = node.real()
            elif node.isSeq():
                values[key] = [node.at(i).real() for i in range(node.size())]
            else:
                mat = node.mat()
                if mat is None:
                    raise FormatError(f"{p}: {key} is not a matrix (expected !!opencv-matrix with rows, cols, data)")
                values[key] = np.asarray(mat, dtype=np.float64)
    finally:
        fs.release()
    return _opencv_calibration(p, values, unit)


def _json_matrix(p: str, key: str, v: Any) -> Any:
    if isinstance(v, dict):  # cv2.FileStorage JSON: {"type_id": "opencv-matrix", "rows", "cols", "data"}
        try:
            data = np.asarray(v["data"], dtype=np.float64)
            return data.reshape(int(v["rows"]), int(v["cols"]))
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"{p}: {key} must be an opencv-matrix object with rows, cols and data "
                              "(rows x cols numbers), or a list of rows") from None
    if isinstance(v, (int, float)):
        return float(v)
    try:
        return np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise FormatError(f"{p}: {key} must be a number, a list of numbers or a list of rows") from None


def read_opencv_json(p: str, unit: Optional[str]) -> StereoCalibration:
    try:
        with open(p, "r", encoding="utf-8") as f:
            data = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FormatError(f"cannot parse JSON calibration {p}: {e}") from None
    if not isinstance(data, dict):
        raise FormatError(f"{p}: a JSON calibration must be an object with keys such as K1, D1, K2, D2, R, T, P1, P2")
    return _opencv_calibration(p, {k: _json_matrix(p, k, v) for k, v in data.items()}, unit)


def _shaped(p: str, values: Dict[str, Any], key: str, shapes: Tuple[Tuple[int, ...], ...]) -> Optional[np.ndarray]:
    if key not in values:
        return None
    a = np.asarray(values[key], dtype=np.float64)
    for shape in shapes:
        if a.size == int(np.prod(shape)):
            a = a.reshape(shape)
            if not np.isfinite(a).all():
                raise FormatError(f"{p}: {key} holds non-finite values")
            return a
    want = " or ".join("x".join(map(str, s)) for s in shapes)
    raise FormatError(f"{p}: {key} must be {want}, got {a.size} values")


def _opencv_calibration(p: str, values: Dict[str, Any], unit: Optional[str]) -> StereoCalibration:
    for alias, key in _ALIASES.items():
        if alias in values and key not in values:
            values[key] = values.pop(alias)
    scale = _metres(unit, "m")
    k1 = _shaped(p, values, "K1", ((3, 3),))
    k2 = _shaped(p, values, "K2", ((3, 3),))
    d1, d2 = (values.get(k) for k in ("D1", "D2"))
    d1 = None if d1 is None else np.asarray(d1, dtype=np.float64).reshape(-1)
    d2 = None if d2 is None else np.asarray(d2, dtype=np.float64).reshape(-1)
    for key, d in (("D1", d1), ("D2", d2)):
        if d is not None and d.size not in (0, 4, 5, 8, 12, 14):
            raise FormatError(f"{p}: {key} must hold 4, 5, 8, 12 or 14 distortion coefficients, got {d.size}")
    r = _shaped(p, values, "R", ((3, 3), (3,)))
    if r is not None and r.shape == (3,):  # a rotation vector (Rodrigues)
        r = _rodrigues(r)
    t = _shaped(p, values, "T", ((3,),))
    p1 = _shaped(p, values, "P1", ((3, 4),))
    p2 = _shaped(p, values, "P2", ((3, 4),))
    q = _shaped(p, values, "Q", ((4, 4),))

    width = height = None
    if "image_width" in values and "image_height" in values:
        width, height = int(values["image_width"]), int(values["image_height"])
    else:
        for key in ("size", "image_size", "imageSize"):
            if key in values:
                wh = np.asarray(values[key], dtype=np.float64).reshape(-1)
                if wh.size != 2:
                    raise FormatError(f"{p}: {key} must be [width, height]")
                width, height = int(wh[0]), int(wh[1])
                break

    k = baseline = None
    doffs = 0.0
    if p1 is not None and p2 is not None:
        k, baseline, doffs = _from_projections(p1, p2, f"{p} (P1, P2)")
    elif q is not None:
        if not (q[3, 2] > 0 and q[2, 3] > 0):
            raise FormatError(f"{p}: Q does not describe a horizontal rig with the second camera on the right "
                              "(expected Q[2,3] = f > 0 and Q[3,2] = 1/baseline > 0)")
        baseline = 1.0 / q[3, 2]
        k = np.array([[q[2, 3], 0, -q[0, 3]], [0, q[2, 3], -q[1, 3]], [0, 0, 1.0]])
        doffs = float(q[3, 3] * baseline)
    elif p1 is not None or p2 is not None:
        raise FormatError(f"{p}: has only one of P1 and P2; both rectified projections are needed")
    raw_given = [x is not None for x in (k1, k2, r, t)]
    if any(raw_given) and not all(raw_given):
        missing = [n for n, g in zip(("K1", "K2", "R", "T"), raw_given) if not g]
        raise FormatError(f"{p}: raw stereo calibration lacks {', '.join(missing)} (needs K1, D1, K2, D2, R, T)")
    if k is None and not all(raw_given):
        raise FormatError(f"{p}: no stereo calibration found: needs K1, D1, K2, D2, R, T (raw cameras) "
                          "and/or P1, P2 or Q (rectified)")
    if t is not None:
        if not np.linalg.norm(t) > 0:
            raise FormatError(f"{p}: T is zero: the two cameras are at the same place")
        _check_units(p, float(np.linalg.norm(t)) * scale, unit)
    if baseline is not None:
        _check_units(p, baseline * scale, unit)
    return StereoCalibration(
        K=k, baseline=None if baseline is None else baseline * scale, doffs=doffs, width=width, height=height,
        K1=k1, D1=d1 if d1 is not None else (np.zeros(5) if k1 is not None else None),
        K2=k2, D2=d2 if d2 is not None else (np.zeros(5) if k2 is not None else None),
        R=r, T=None if t is None else t * scale, kind="opencv", source=p)


def _check_units(p: str, baseline_m: float, unit: Optional[str]) -> None:
    # Calibration targets are often measured in millimetres; a "5 m" stereo rig almost never is one.
    if unit is None and baseline_m > 5.0:
        warnings.warn(f"{p}: a baseline of {baseline_m:g} m; if the file's lengths are in millimetres, "
                      "pass --calib-unit mm (Python: unit='mm')", stacklevel=4)


def _rodrigues(v: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx
