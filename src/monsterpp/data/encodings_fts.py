"""GT readers of the Full Training Set extras: VA, SimSIN, UnrealStereo4K, Spring, StereoBlur, Dynamic Replica.

Each returns ``(disparity, valid)``: float32 ``(H, W)`` positive left-view disparity in pixels (0 where
invalid) and bool ``(H, W)``. The decodings are the ones the official MonSter++ mixture loaders apply
(``core/utils/frame_utils.py``; facts, not code), with the dataset's own documents where they exist:

========================  =============================================  ==========================================
dataset                   file                                           disparity / valid
========================  =============================================  ==========================================
VA (Virtual Apartment,    ``gt_depth_camera_0/*.pfm`` depth in metres    ``d = 320 * 0.131202 / Z``, valid Z > 1e-6
DistDepth, CVPR 2022)
SimSIN (DistDepth)        ``*_0_depth.npy`` depth in metres              ``d = 256 * 0.131202 / Z``, valid Z > 1e-6
UnrealStereo4K            ``Disp0/*.npy`` disparity                      valid 0 < d < inf
Spring                    ``disp1_left/*.dsp5`` (HDF5, key               every second row and column (the GT is
                          ``disparity``)                                 twice the image size), NaN -> 0, valid d > 0
StereoBlur                ``disparity_left/*.exr``                       valid 0 < d < inf, invalid set to 0
Dynamic Replica           depth PNG whose uint16 pixels are float16      ``d = fx_px * (T_right_x - T_left_x) / Z``
                          bits, cameras in ``frame_annotations_*.jgz``   (pytorch3d NDC -> OpenCV), valid Z > 1e-5
========================  =============================================  ==========================================

Where the official loader computes ``1 / Z`` on invalid depth it masks first; we do the same and also
refuse non-finite depth (inf would give a "valid" zero disparity).
"""

from __future__ import annotations

import gzip
import json
import os
import zlib
from typing import Any, Dict, List, Mapping, Sequence, Tuple

import numpy as np

from monsterpp.core.types import PathLike
from monsterpp.io.encodings import (SIMSIN_BASELINE, SIMSIN_FOCAL, VA_BASELINE, VA_FOCAL, decode_dynamic_replica_depth,
                                    read_exr, read_npy_disparity, read_png_uint16)
from monsterpp.io.formats import FormatError, check_pixels, read_pfm

DispValid = Tuple[np.ndarray, np.ndarray]

__all__ = ["depth_to_disparity_masked", "read_va_disparity", "read_simsin_disparity", "read_unrealstereo4k_disparity",
           "read_spring_disparity", "read_stereoblur_disparity", "DynamicReplicaCamera", "read_dynamic_replica_annotations",
           "dynamic_replica_depth_to_disparity_scale", "read_dynamic_replica_disparity", "MAX_ANNOTATION_BYTES"]


def depth_to_disparity_masked(depth: np.ndarray, focal: float, baseline: float, min_depth: float) -> DispValid:
    """``d = f * B / Z`` where ``Z > min_depth`` and finite, else 0 (``valid = d > 0``)."""
    with np.errstate(invalid="ignore"):
        z = np.asarray(depth, dtype=np.float64)
    ok = np.isfinite(z) & (z > min_depth)
    d = np.zeros(z.shape, np.float64)
    d[ok] = focal * baseline / z[ok]
    with np.errstate(over="ignore", invalid="ignore"):
        d = d.astype(np.float32)
        valid = np.isfinite(d) & (d > 0)  # a tiny depth overflows float32; a bad focal gives nan
    return np.where(valid, d, 0.0).astype(np.float32), valid


def read_va_disparity(path: PathLike) -> DispValid:
    """VA depth PFM (metres, 640 px wide, f = 320 px, B = 0.131202 m) -> disparity."""
    z = read_pfm(path)
    if z.ndim != 2:
        raise FormatError(f"VA depth PFM {os.fspath(path)} must be single-channel (Pf), got shape {z.shape}")
    return depth_to_disparity_masked(z, VA_FOCAL, VA_BASELINE, 1e-6)


def read_simsin_disparity(path: PathLike) -> DispValid:
    """SimSIN depth ``.npy`` (metres, f = 256 px, B = 0.131202 m) -> disparity."""
    from monsterpp.io.encodings import _load_npy
    return depth_to_disparity_masked(_load_npy(path, "SimSIN depth .npy").astype(np.float32), SIMSIN_FOCAL,
                                     SIMSIN_BASELINE, 1e-6)


def _positive_finite(d: np.ndarray) -> DispValid:
    d = np.asarray(d, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d > 0)
    return np.where(valid, d, 0.0).astype(np.float32), valid


def read_unrealstereo4k_disparity(path: PathLike) -> DispValid:
    """UnrealStereo4K ``Disp0/NNNNN.npy``: float disparity, valid 0 < d < inf."""
    return _positive_finite(read_npy_disparity(path, "UnrealStereo4K disparity .npy"))


def read_stereoblur_disparity(path: PathLike) -> DispValid:
    """StereoBlur ``disparity_left/NNNN.exr``: float disparity, valid 0 < d < inf (needs ``openexr``)."""
    return _positive_finite(read_exr(path))


def read_spring_disparity(path: PathLike) -> DispValid:
    """Spring ``disp1_left/disp1_left_NNNN.dsp5``: HDF5 dataset ``disparity`` at twice the image size.

    Every second row and column is kept (the official loader's ``[::2, ::2]``), NaN (no GT) becomes 0,
    valid d > 0. Needs ``h5py`` (in the ``eval`` extra). The declared size is checked before reading.
    """
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"Spring disparity file not found: {p}")
    try:
        import h5py  # type: ignore[import-not-found]
    except ImportError:
        raise ImportError(f"reading {p} needs h5py: pip install 'monsterpp[eval]'") from None
    try:
        with h5py.File(p, "r") as f:
            if "disparity" not in f or not isinstance(f["disparity"], h5py.Dataset):
                raise FormatError(f"Spring disparity file {p} has no 'disparity' dataset (keys: {sorted(f.keys())[:8]})")
            ds = f["disparity"]
            if len(ds.shape) != 2 or ds.dtype.kind not in "fiu":
                raise FormatError(f"Spring disparity {p} must be a numeric 2-D dataset, got {ds.dtype} {ds.shape}")
            check_pixels(-(-ds.shape[0] // 2), -(-ds.shape[1] // 2), f"Spring disparity {p}")
            d = np.asarray(ds[::2, ::2], dtype=np.float32)
    except (FormatError, MemoryError):
        raise
    except Exception as e:  # noqa: BLE001 - h5py raises OSError, KeyError, ValueError, RuntimeError on bad files
        raise FormatError(f"cannot read Spring disparity {p}: not a readable HDF5 file ({type(e).__name__}: {e})") from None
    d = np.where(np.isnan(d), 0.0, d).astype(np.float32)
    return _positive_finite(d)


# ----------------------------------------------------------------------------- Dynamic Replica
#: The annotation file is gzip-compressed JSON; more than this many decompressed bytes is refused
#: (the released ``frame_annotations_train.jgz`` decompresses to a few hundred MB).
MAX_ANNOTATION_BYTES = 2 << 30


class DynamicReplicaCamera:
    """One view of a Dynamic Replica frame: image size ``(H, W)`` and the pytorch3d viewpoint.

    ``focal_length`` / ``principal_point`` are in pytorch3d NDC with ``intrinsics_format``
    ``ndc_norm_image_bounds`` (x scaled by W/2, y by H/2) or ``ndc_isotropic`` (both by min(H, W)/2).
    """

    def __init__(self, size_hw: Sequence[int], focal_length: Sequence[float], principal_point: Sequence[float],
                 T: Sequence[float], intrinsics_format: str = "ndc_norm_image_bounds") -> None:
        self.size_hw = (int(size_hw[0]), int(size_hw[1]))
        self.focal_length = (float(focal_length[0]), float(focal_length[1]))
        self.principal_point = (float(principal_point[0]), float(principal_point[1]))
        self.T = (float(T[0]), float(T[1]), float(T[2]))
        self.intrinsics_format = str(intrinsics_format)

    def focal_px(self) -> float:
        """Horizontal focal length in pixels (the OpenCV ``K[0, 0]`` pytorch3d's conversion gives)."""
        h, w = self.size_hw
        fmt = self.intrinsics_format.lower()
        if fmt == "ndc_norm_image_bounds":
            return self.focal_length[0] * w / 2.0
        if fmt == "ndc_isotropic":
            return self.focal_length[0] * min(h, w) / 2.0
        raise FormatError(f"unknown Dynamic Replica intrinsics format {self.intrinsics_format!r}")


def dynamic_replica_depth_to_disparity_scale(left: DynamicReplicaCamera, right: DynamicReplicaCamera) -> float:
    """``fx_px * baseline`` with baseline ``T_right_x - T_left_x``: pytorch3d flips the x and y of ``T``
    going to OpenCV, and the official loader takes ``tvec_left_x - tvec_right_x`` there."""
    return left.focal_px() * (right.T[0] - left.T[0])


def _frame_camera(fr: Mapping[str, Any], where: str) -> DynamicReplicaCamera:
    try:
        vp = fr["viewpoint"]
        return DynamicReplicaCamera(fr["image"]["size"], vp["focal_length"], vp["principal_point"], vp["T"],
                                    vp.get("intrinsics_format", "ndc_norm_image_bounds"))
    except (KeyError, TypeError, IndexError, ValueError, OverflowError) as e:
        raise FormatError(f"{where}: frame annotation lacks image.size / viewpoint fields ({e})") from None


def read_dynamic_replica_annotations(path: PathLike) -> List[Dict[str, Any]]:
    """Pairs of a ``frame_annotations_<split>.jgz``: one dict per (sequence, frame number) with
    ``left`` / ``right`` image paths, ``depth`` (the left depth PNG), both :class:`DynamicReplicaCamera`,
    paths relative to the annotation file's folder. Frames are paired by sequence and frame number."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"Dynamic Replica annotation file not found: {p}")
    try:
        with gzip.open(p, "rb") as f:
            chunks, total = [], 0
            while total <= MAX_ANNOTATION_BYTES:  # chunked: read(n) would allocate n bytes up front
                chunk = f.read(1 << 24)
                if not chunk:
                    break
                chunks.append(chunk)
                total += len(chunk)
            raw = b"".join(chunks)
    except (OSError, EOFError, ValueError, zlib.error) as e:  # gzip.BadGzipFile is an OSError
        raise FormatError(f"cannot read Dynamic Replica annotations {p}: not a complete gzip file ({e})") from None
    if len(raw) > MAX_ANNOTATION_BYTES:
        raise FormatError(f"Dynamic Replica annotations {p} decompress to more than {MAX_ANNOTATION_BYTES} bytes")
    try:
        frames = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise FormatError(f"cannot parse Dynamic Replica annotations {p}: {e}") from None
    if not isinstance(frames, list):
        raise FormatError(f"Dynamic Replica annotations {p} must be a JSON list of frame annotations")
    by_key: Dict[Tuple[str, int], Dict[str, Any]] = {}
    for n, fr in enumerate(frames):
        where = f"{p} frame {n}"
        try:
            seq, num, cam = str(fr["sequence_name"]), int(fr["frame_number"]), fr.get("camera_name")
            image = str(fr["image"]["path"])
        except (KeyError, TypeError, ValueError, OverflowError) as e:
            raise FormatError(f"{where}: lacks sequence_name / frame_number / image.path ({e})") from None
        if cam not in ("left", "right"):
            continue
        entry = by_key.setdefault((seq, num), {"sequence": seq, "frame": num})
        entry[cam] = image
        entry[f"{cam}_camera"] = _frame_camera(fr, where)
        if cam == "left":
            try:
                entry["depth"] = str(fr["depth"]["path"])
            except (KeyError, TypeError) as e:
                raise FormatError(f"{where}: left frame lacks depth.path ({e})") from None
    return [by_key[k] for k in sorted(by_key) if "left" in by_key[k] and "right" in by_key[k]]


def read_dynamic_replica_disparity(depth_png: PathLike, left: DynamicReplicaCamera,
                                   right: DynamicReplicaCamera) -> DispValid:
    """Left depth PNG (float16 bits in uint16) -> ``d = scale / Z`` where ``Z > 1e-5``."""
    z = decode_dynamic_replica_depth(read_png_uint16(depth_png, "Dynamic Replica depth PNG"))
    return depth_to_disparity_masked(z, dynamic_replica_depth_to_disparity_scale(left, right), 1.0, 1e-5)
