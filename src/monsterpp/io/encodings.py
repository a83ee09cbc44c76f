"""Dataset-specific disparity encodings and camera files.

PFM, the KITTI 16-bit PNG and RGB images live in :mod:`monsterpp.io.formats`;
this module adds what individual datasets invented on top. Each reader checks
bit depth, channel count and decodability and raises
:class:`~monsterpp.io.formats.FormatError` (a ``ValueError``) naming the file.
Sources are ``docs/reference/benchmarks.md`` (sections A and D) and the
upstream documents named in each docstring. Middlebury / ETH3D ``calib.txt``
files are calibration files: :mod:`monsterpp.io.calib` reads them.

Depth → disparity uses ``d = f·B / Z − doffs`` (inverse of ``Z = f·B/(d + doffs)``,
Middlebury ``calib.txt`` docs and the RAFT-Stereo README); ``doffs`` is 0 for
every synthetic dataset below.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any, Tuple

import numpy as np
from PIL import Image

from monsterpp.core.types import PathLike
from monsterpp.io.exr import read_exr
from monsterpp.io.formats import FormatError, _open_image, atomic_write, check_pixels


__all__ = [
    "read_png_uint16", "read_png_gray8", "read_png_rgb8",
    "read_crestereo_disparity", "write_crestereo_disparity",
    "decode_sintel_disparity", "encode_sintel_disparity", "read_sintel_disparity", "write_sintel_disparity",
    "decode_fsd_disparity", "encode_fsd_disparity", "read_fsd_disparity", "write_fsd_disparity",
    "depth_to_disparity", "disparity_to_depth",
    "TARTANAIR_FOCAL", "TARTANAIR_BASELINE", "read_tartanair_disparity",
    "FALLINGTHINGS_BASELINE", "read_fallingthings_fx", "read_fallingthings_disparity",
    "VKITTI2_FOCAL", "VKITTI2_BASELINE", "read_vkitti2_disparity",
    "KENBURNS_BASELINE", "kenburns_focal", "read_kenburns_fov", "read_exr", "read_kenburns_disparity",
    "read_instereo2k_disparity", "read_drivingstereo_disparity", "read_middlebury_legacy_disparity",
    "read_npy_disparity", "decode_dynamic_replica_depth", "write_png_uint16",
    "VA_FOCAL", "VA_BASELINE", "SIMSIN_FOCAL", "SIMSIN_BASELINE",
]

_U16_MODES = ("I;16", "I;16B", "I;16L", "I;16N")


# ----------------------------------------------------------------------------- generic PNG readers
def _open(path: PathLike, what: str) -> Image.Image:
    """:func:`monsterpp.io.formats._open_image`: size-checked, every decoder failure a FormatError."""
    return _open_image(path, what)


def read_png_uint16(path: PathLike, what: str = "16-bit PNG") -> np.ndarray:
    """Read a single-channel 16-bit PNG as uint16 (H, W); 8-bit or colour files are rejected."""
    img = _open(path, what)
    if img.mode == "I":  # some writers produce 32-bit "I" for 16-bit data; accept in-range values
        raw = np.asarray(img)
        if raw.size and (raw.min() < 0 or raw.max() > 65535):
            raise FormatError(f"{what} {os.fspath(path)}: values outside the 16-bit range")
        return raw.astype(np.uint16)
    if img.mode not in _U16_MODES:
        raise FormatError(f"{what} {os.fspath(path)} must be 16-bit single-channel, got Pillow mode {img.mode!r}")
    return np.asarray(img, dtype=np.uint16).copy()


def read_png_gray8(path: PathLike, what: str = "8-bit mask PNG") -> np.ndarray:
    """Read a single-channel 8-bit image as uint8 (H, W) (masks, KITTI ``obj_map``)."""
    img = _open(path, what)
    if img.mode == "P":  # palette files: the indices are the labels
        return np.asarray(img, dtype=np.uint8).copy()
    if img.mode != "L":
        raise FormatError(f"{what} {os.fspath(path)} must be 8-bit single-channel, got Pillow mode {img.mode!r}")
    return np.asarray(img, dtype=np.uint8).copy()


def read_png_rgb8(path: PathLike, what: str = "RGB-encoded PNG") -> np.ndarray:
    """Read an 8-bit 3-channel PNG as uint8 (H, W, 3) without any conversion."""
    img = _open(path, what)
    if img.mode != "RGB":
        raise FormatError(f"{what} {os.fspath(path)} must be 8-bit RGB (3 channels), got Pillow mode {img.mode!r}")
    return np.asarray(img, dtype=np.uint8).copy()


def write_png_uint16(path: PathLike, raw: np.ndarray) -> None:
    """Write a uint16 (H, W) array as a 16-bit PNG (atomically)."""
    raw = np.asarray(raw)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise FormatError(f"16-bit PNG {os.fspath(path)} takes uint16 (H, W), got {raw.dtype} {raw.shape}")
    with atomic_write(path) as f:
        Image.fromarray(raw).save(f, format="PNG")


def _write_rgb8(path: PathLike, rgb: np.ndarray) -> None:
    with atomic_write(path) as f:
        Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(f, format="PNG")


def _json(path: PathLike, what: str) -> dict:
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"{what} not found: {p}")
    try:
        with open(p, "r", encoding="utf-8") as f:
            return json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FormatError(f"cannot parse {what} {p}: {e}") from None


# ----------------------------------------------------------------------------- integer PNG disparities
def read_crestereo_disparity(path: PathLike) -> np.ndarray:
    """CREStereo ``*_left.disp.png``: uint16 / 32 → float32 (H, W) pixels.

    The official loader (megvii-research/CREStereo ``dataset.py``) masks d > 0;
    MS++ keeps zeros valid; the dataset class chooses.
    """
    return read_png_uint16(path, "CREStereo disparity PNG").astype(np.float32) / 32.0


def write_crestereo_disparity(path: PathLike, disp: np.ndarray) -> None:
    """Inverse of :func:`read_crestereo_disparity` (round(d·32), clipped to uint16)."""
    write_png_uint16(path, np.clip(np.rint(np.asarray(disp, np.float64) * 32.0), 0, 65535).astype(np.uint16))


def read_instereo2k_disparity(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """InStereo2K ``left_disp.png``: uint16 / 100; valid d > 0 (benchmarks.md A)."""
    d = read_png_uint16(path, "InStereo2K disparity PNG").astype(np.float32) / 100.0
    return d, d > 0


def read_drivingstereo_disparity(path: PathLike, full_size: bool = False) -> Tuple[np.ndarray, np.ndarray]:
    """DrivingStereo disparity PNG: uint16 / 256 (half-size release) or / 128 (full size); 0 invalid."""
    d = read_png_uint16(path, "DrivingStereo disparity PNG").astype(np.float32) / (128.0 if full_size else 256.0)
    return d, d > 0


def read_middlebury_legacy_disparity(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """Middlebury 2005/2006 ``disp1.png``: the raw 8-bit value is the disparity, 0 = unknown."""
    d = read_png_gray8(path, "Middlebury 2005/2006 disparity PNG").astype(np.float32)
    return d, d > 0


# ----------------------------------------------------------------------------- RGB-encoded disparities
def decode_sintel_disparity(rgb: np.ndarray) -> np.ndarray:
    """MPI Sintel stereo: ``d = 4R + G/2⁶ + B/2¹⁴`` computed in float64 (Sintel SDK).

    MS++ does ``4·R`` in uint8, which wraps for d ≥ 256 (benchmarks.md A); we do not.
    ``rgb`` uint8 (H, W, 3) → float32 (H, W).
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise FormatError(f"Sintel disparity must be (H, W, 3), got {rgb.shape}")
    r, g, b = (rgb[..., i].astype(np.float64) for i in range(3))
    return (r * 4.0 + g / 2.0 ** 6 + b / 2.0 ** 14).astype(np.float32)


def encode_sintel_disparity(disp: np.ndarray) -> np.ndarray:
    """The Sintel SDK's ``disparity_write`` encoding: float (H, W) → uint8 (H, W, 3)."""
    d = np.asarray(disp, np.float64)
    if d.min() < 0 or d.max() >= 1024:
        raise FormatError("Sintel encoding holds disparities in [0, 1024)")
    return np.stack([np.floor(d / 4.0), np.floor(d * 2.0 ** 6) % 256, np.floor(d * 2.0 ** 14) % 256], -1).astype(np.uint8)


def read_sintel_disparity(path: PathLike) -> np.ndarray:
    """Read a Sintel ``disparities/*/frame_*.png`` → float32 (H, W)."""
    return decode_sintel_disparity(read_png_rgb8(path, "Sintel disparity PNG"))


def write_sintel_disparity(path: PathLike, disp: np.ndarray) -> None:
    _write_rgb8(path, encode_sintel_disparity(disp))


def decode_fsd_disparity(rgb: np.ndarray) -> np.ndarray:
    """FoundationStereo dataset: ``d = (R·255² + G·255 + B) / 1000`` (base **255**).

    Source: NVlabs/FoundationStereo ``Utils.py depth_uint8_decoding``. uint8 (H, W, 3) → float32 (H, W).
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise FormatError(f"FSD disparity must be (H, W, 3), got {rgb.shape}")
    r, g, b = (rgb[..., i].astype(np.float64) for i in range(3))
    return ((r * 255.0 * 255.0 + g * 255.0 + b) / 1000.0).astype(np.float32)


def encode_fsd_disparity(disp: np.ndarray) -> np.ndarray:
    """Inverse of :func:`decode_fsd_disparity` at 1/1000 px resolution (digits in base 255)."""
    v = np.rint(np.asarray(disp, np.float64) * 1000.0).astype(np.int64)
    if v.min() < 0 or v.max() >= 255 ** 3:
        raise FormatError("FSD encoding holds disparities in [0, 16581.375)")
    return np.stack([v // (255 * 255), (v // 255) % 255, v % 255], -1).astype(np.uint8)


def read_fsd_disparity(path: PathLike) -> np.ndarray:
    """Read an FSD ``left/disparity/*.png`` → float32 (H, W)."""
    return decode_fsd_disparity(read_png_rgb8(path, "FSD disparity PNG"))


def write_fsd_disparity(path: PathLike, disp: np.ndarray) -> None:
    _write_rgb8(path, encode_fsd_disparity(disp))


# ----------------------------------------------------------------------------- depth → disparity
def depth_to_disparity(depth: np.ndarray, focal: float, baseline: float, doffs: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """``d = f·B / Z − doffs`` for (H, W) depth; returns (float32 disparity, valid = finite Z > 0)."""
    with np.errstate(invalid="ignore"):
        z = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(z) & (z > 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d = np.where(valid, focal * baseline / np.where(valid, z, 1.0) - doffs, 0.0).astype(np.float32)
    valid &= np.isfinite(d)  # tiny depths overflow float32 (and a non-finite focal poisons every pixel)
    return np.where(valid, d, 0.0).astype(np.float32), valid


def disparity_to_depth(disp: np.ndarray, focal: float, baseline: float, doffs: float = 0.0) -> np.ndarray:
    """``Z = f·B / (d + doffs)`` (unit of ``baseline``); ``inf`` where ``d + doffs <= 0``."""
    d = np.asarray(disp, np.float64) + doffs
    with np.errstate(divide="ignore"):
        return np.where(d > 0, focal * baseline / np.where(d > 0, d, 1.0), np.inf).astype(np.float32)


def _npy_header(f: Any, p: str, what: str) -> Tuple[Tuple[int, ...], np.dtype, bool]:
    """Shape, dtype and Fortran order of an open ``.npy`` file, checked against its size.

    ``np.load`` allocates the declared shape before reading, so a corrupt header claiming
    (100000, 100000) float64 would ask for 80 GB; we read the header first and refuse a declared data
    size that differs from what the file holds, or an image beyond :data:`~monsterpp.io.formats.MAX_PIXELS`.
    """
    from numpy.lib import format as npf
    try:
        major, _ = npf.read_magic(f)
        reader = {1: npf.read_array_header_1_0, 2: npf.read_array_header_2_0}.get(major)
        if reader is None:
            raise ValueError(f"unsupported .npy version {major}")
        shape, fortran, dtype = reader(f)
    except MemoryError:
        raise
    except Exception as e:  # noqa: BLE001 - numpy's header parser raises ValueError, SyntaxError, TokenError...
        raise FormatError(f"cannot read {what} {p}: corrupt or truncated .npy header ({type(e).__name__}: {e})") from None
    if dtype.hasobject:
        raise FormatError(f"cannot read {what} {p}: object arrays are not loaded (pickles could run code)")
    if not all(isinstance(n, int) and n >= 0 for n in shape):
        raise FormatError(f"cannot read {what} {p}: invalid shape {shape}")
    n = int(np.prod(shape, dtype=object)) if shape else 1
    if len(shape) >= 2:
        check_pixels(int(shape[0]), int(shape[1]), f"{what} {p}")
    expected = n * dtype.itemsize
    found = os.path.getsize(p) - f.tell()
    if found != expected:
        kind = "truncated" if found < expected else "too long"
        raise FormatError(f"{what} {p} is {kind}: its header declares {dtype} {shape} ({expected} bytes), "
                          f"{found} bytes follow")
    return shape, dtype, fortran


def _load_npy(path: PathLike, what: str) -> np.ndarray:
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"{what} not found: {p}")
    try:
        with open(p, "rb") as f:
            shape, dtype, fortran = _npy_header(f, p, what)
            data = f.read()
        arr = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
    except FormatError:
        raise
    except (ValueError, OSError, EOFError, TypeError) as e:
        raise FormatError(f"cannot read {what} {p}: corrupt or truncated .npy ({e})") from None
    if arr.ndim == 3 and arr.shape[2] == 1:  # (H, W, 1) files exist; drop only that axis
        arr = arr[..., 0]
    if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise FormatError(f"{what} {p} must hold a real numeric (H, W) array, got {arr.dtype} {arr.shape}")
    return np.array(arr)  # writable, native byte order kept as stored


# TartanAir: fx = 320 px at 640×480, baseline 0.25 m, depth in metres (castacks/tartanair_tools data_type.md)
TARTANAIR_FOCAL = 320.0
TARTANAIR_BASELINE = 0.25


def read_tartanair_disparity(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """TartanAir ``depth_left/*_left_depth.npy`` → ``d = 80 / depth``; sky (≈1e4 m) gives d ≈ 0.008."""
    return depth_to_disparity(_load_npy(path, "TartanAir depth .npy"), TARTANAIR_FOCAL, TARTANAIR_BASELINE)


# FallingThings: depth PNG in 0.1 mm, baseline 6 cm = 600 depth units (MS++ loader, FAT readme_0.txt;
# the unit is inferred from the code: benchmarks.md "uncertain").
FALLINGTHINGS_BASELINE = 600.0


def read_fallingthings_fx(path: PathLike) -> float:
    """``camera_settings[0].intrinsic_settings.fx`` of a FallingThings ``_camera_settings.json``."""
    data = _json(path, "FallingThings camera settings")
    try:
        fx = float(data["camera_settings"][0]["intrinsic_settings"]["fx"])
    except (KeyError, IndexError, TypeError, ValueError, OverflowError):
        raise FormatError(f"{os.fspath(path)}: no camera_settings[0].intrinsic_settings.fx") from None
    if not (math.isfinite(fx) and fx > 0):
        raise FormatError(f"{os.fspath(path)}: fx = {fx} is not a positive finite focal length")
    return fx


def read_fallingthings_disparity(depth_png: PathLike, camera_json: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """FallingThings ``*.left.depth.png`` (uint16) → ``d = fx·600 / depth``; depth 0 invalid."""
    z = read_png_uint16(depth_png, "FallingThings depth PNG")
    return depth_to_disparity(z, read_fallingthings_fx(camera_json), FALLINGTHINGS_BASELINE)


# Virtual KITTI 2: depth PNG in cm (65535 = sky), f = 725.0087 px, B = 0.532725 m (benchmarks.md A)
VKITTI2_FOCAL = 725.0087
VKITTI2_BASELINE = 0.532725


def read_vkitti2_disparity(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """VirtualKITTI2 ``depth/Camera_0/depth_*.png``: Z = v/100 m, valid 0 < Z < 655 m."""
    z = read_png_uint16(path, "VirtualKITTI2 depth PNG").astype(np.float64) / 100.0
    d, valid = depth_to_disparity(z, VKITTI2_FOCAL, VKITTI2_BASELINE)
    valid &= z < 655.0
    return np.where(valid, d, 0.0).astype(np.float32), valid


# 3D Ken Burns: f = 256 / tan(fov/2) (images 512 wide, README), baseline 40 is the MS++ loader constant.
KENBURNS_BASELINE = 40.0


def kenburns_focal(fov_degrees: float) -> float:
    """``f = 0.5·512 / tan(radians(fov)/2)`` from ``fltFov`` (sniklaus/3d-ken-burns README)."""
    return 256.0 / math.tan(math.radians(fov_degrees) / 2.0)


def read_kenburns_fov(meta_json: PathLike) -> float:
    """``fltFov`` (degrees) of a 3D Ken Burns ``*-meta.json``."""
    data = _json(meta_json, "3D Ken Burns meta json")
    try:
        fov = float(data["fltFov"])
    except (KeyError, TypeError, ValueError, OverflowError):
        raise FormatError(f"{os.fspath(meta_json)}: no numeric 'fltFov'") from None
    if not 0 < fov < 180:
        raise FormatError(f"{os.fspath(meta_json)}: fltFov = {fov} is not a field of view in (0, 180) degrees")
    return fov


def read_kenburns_disparity(depth_exr: PathLike, meta_json: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """3D Ken Burns ``*-depth.exr`` → ``d = f·40 / depth`` with f from ``fltFov``."""
    return depth_to_disparity(read_exr(depth_exr), kenburns_focal(read_kenburns_fov(meta_json)), KENBURNS_BASELINE)


def read_npy_disparity(path: PathLike, what: str = "disparity .npy") -> np.ndarray:
    """A float (H, W) disparity stored as ``.npy`` (Booster ``disp_00.npy``, UnrealStereo4K)."""
    return _load_npy(path, what).astype(np.float32)


def decode_dynamic_replica_depth(raw: np.ndarray) -> np.ndarray:
    """Dynamic Replica depth PNG: the uint16 pixels are float16 *bits* (benchmarks.md A)."""
    raw = np.ascontiguousarray(raw)
    if raw.dtype != np.uint16:
        raise FormatError(f"Dynamic Replica depth must be uint16 bit patterns, got {raw.dtype}")
    return raw.view(np.float16).astype(np.float32)


# VA and SimSIN: depth → disparity constants from the MS++ mix_all loaders (benchmarks.md A).
VA_FOCAL, VA_BASELINE = 320.0, 0.131202
SIMSIN_FOCAL, SIMSIN_BASELINE = 256.0, 0.131202
