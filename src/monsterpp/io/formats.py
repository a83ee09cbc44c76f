"""File formats stereo work reads and writes: PFM, KITTI 16-bit disparity PNG, 8-bit RGB images.

Every writer here goes through :func:`atomic_write`: the bytes land in a temporary file in the target's
folder and are moved over the target with ``os.replace``, so an interrupted run never leaves a
half-written disparity map that a later evaluation would silently read.

Readers raise :class:`FormatError` (a ``ValueError``) naming the file and what is wrong with it, and
``FileNotFoundError`` for files that do not exist.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import uuid
import warnings
from typing import IO, Any, Callable, Iterator, Optional, Tuple

import numpy as np
from PIL import Image, UnidentifiedImageError

from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike


__all__ = [
    "FormatError",
    "MAX_PIXELS",
    "check_pixels",
    "atomic_write",
    "read_pfm",
    "write_pfm",
    "read_kitti_disparity",
    "write_kitti_disparity",
    "read_image",
    "decode_image_bytes",
    "write_image",
]


class FormatError(InputError):
    """A file whose content does not match the format its reader expects (corrupt, truncated, wrong kind)."""


@contextlib.contextmanager
def atomic_write(path: PathLike) -> Iterator[IO[bytes]]:
    """Open ``path`` for binary writing so that it appears complete or not at all.

    Yields a binary file object on a temporary file beside ``path``; on a clean exit it is flushed,
    synced and renamed over ``path``; on an exception it is removed and ``path`` is left untouched.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.{uuid.uuid4().hex[:12]}.tmp")
    # os.open with 0o666 lets the umask set the final permissions just as a plain open() would;
    # tempfile.mkstemp would leave every output readable by its owner only.
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _existing_file(path: PathLike, what: str) -> str:
    """``path`` as a string, after checking that it names a file (``what`` says which, in the error)."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise FileNotFoundError(f"{what} not found: {p}")
    if os.path.isdir(p):
        raise FormatError(f"{what} {p} is a directory, not a file")
    return p


# ----------------------------------------------------------------------------------------------- PFM
# Magic, width, height and scale separated by whitespace, then exactly one whitespace byte before the
# raw float32 rows (bottom row first). The sign of the scale gives the byte order: negative = little.
_PFM_HEADER = re.compile(rb"(PF|Pf)\s+(\d+)\s+(\d+)\s+(\S+)\s")


def read_pfm(path: PathLike) -> np.ndarray:
    """Read a PFM file.

    Returns:
        float32 array, ``(H, W)`` for a ``Pf`` (1-channel) file, ``(H, W, 3)`` for ``PF``, top row first.
        Infinite values (Middlebury marks unknown disparity with ``inf``) are returned as they are.
        The magnitude of the scale line is ignored, as every stereo benchmark's own reader does.
    """
    p = _existing_file(path, "PFM file")
    with open(p, "rb") as f:
        data = f.read()
    if data[:2] not in (b"PF", b"Pf"):
        raise FormatError(f"{p} is not a PFM file: it starts with {data[:2]!r}, expected b'PF' or b'Pf'")
    m = _PFM_HEADER.match(data[:512])
    if m is None:
        raise FormatError(
            f"malformed PFM header in {p}: expected 'PF|Pf', width, height and scale, got {data[:40]!r}"
        )
    channels = 3 if m.group(1) == b"PF" else 1
    width, height = int(m.group(2)), int(m.group(3))
    try:
        scale = float(m.group(4))
    except ValueError:
        raise FormatError(f"malformed PFM header in {p}: scale {m.group(4)!r} is not a number") from None
    if width <= 0 or height <= 0:
        raise FormatError(f"malformed PFM header in {p}: size {width}x{height} is empty")
    if scale == 0.0 or not np.isfinite(scale):
        raise FormatError(f"malformed PFM header in {p}: scale {scale} must be a non-zero finite number")
    expected = width * height * channels * 4
    found = len(data) - m.end()
    if found != expected:
        kind = "truncated" if found < expected else "too long"
        raise FormatError(
            f"PFM file {p} is {kind}: its header promises {width}x{height}x{channels} float32 values "
            f"({expected} bytes) but {found} bytes of pixel data follow"
        )
    dtype = np.dtype("<f4" if scale < 0 else ">f4")
    shape = (height, width, 3) if channels == 3 else (height, width)
    pixels = np.frombuffer(data, dtype=dtype, count=width * height * channels, offset=m.end())
    return np.ascontiguousarray(pixels.reshape(shape)[::-1], dtype=np.float32)


def write_pfm(path: PathLike, array: np.ndarray, *, little_endian: bool = True, scale: float = 1.0) -> None:
    """Write ``array`` as PFM: ``(H, W)`` or ``(H, W, 1)`` as ``Pf``, ``(H, W, 3)`` as ``PF``.

    The header is ``MAGIC\\nW H\\nSCALE\\n`` with the scale printed as ``%f`` and negated for little endian,
    matching the writers of the SceneFlow and Middlebury tools byte for byte.
    """
    arr = np.asarray(array)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise InputError(f"PFM holds (H, W) or (H, W, 3) arrays, got shape {tuple(arr.shape)} for {os.fspath(path)}")
    if arr.size == 0:
        raise InputError(f"cannot write an empty array of shape {tuple(arr.shape)} to PFM {os.fspath(path)}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"PFM holds real numbers, got dtype {arr.dtype} for {os.fspath(path)}")
    if scale == 0.0 or not np.isfinite(scale):
        raise InputError(f"PFM scale must be a non-zero finite number, got {scale}")
    magic = b"PF" if arr.ndim == 3 else b"Pf"
    signed_scale = -abs(scale) if little_endian else abs(scale)
    header = b"%s\n%d %d\n%f\n" % (magic, arr.shape[1], arr.shape[0], signed_scale)
    body = np.ascontiguousarray(arr[::-1], dtype="<f4" if little_endian else ">f4").tobytes()
    with atomic_write(path) as f:
        f.write(header)
        f.write(body)


# ------------------------------------------------------------------------------- KITTI disparity PNG
_KITTI_SCALE = 256.0
_SIXTEEN_BIT_MODES = ("I;16", "I;16B", "I;16L", "I;16N")


#: Largest image (pixels) any reader here decodes: 4x a 4K frame and 10x a Middlebury F image, far
#: beyond every stereo dataset, small enough that a corrupt header cannot make us allocate gigabytes.
MAX_PIXELS = 1 << 26
# zlib's deflate cannot compress better than ~1032:1, so a PNG whose declared raw size exceeds its file
# size by more than this is truncated or lies about its size; refused before Pillow allocates it.
_PNG_MAX_RATIO = 1100


def check_pixels(height: int, width: int, what: str, hint: str = "corrupt header?") -> None:
    """Refuse a declared size that is empty or larger than :data:`MAX_PIXELS` (before allocating it): the one
    pixel limit of every input (files, messages, a camera, a size to prepare for). ``hint``: the likely cause,
    in brackets after the message (``""``: none)."""
    if height <= 0 or width <= 0:
        raise FormatError(f"{what}: declared size {width}x{height} is empty")
    if height * width > MAX_PIXELS:
        raise FormatError(f"{what}: declared size {width}x{height} exceeds the {MAX_PIXELS}-pixel limit"
                          + (f" ({hint})" if hint else ""))


def _check_png_chunks(p: str, what: str) -> None:
    """Walk a PNG's chunk list and refuse a chunk whose declared length runs past the end of the file
    (Pillow would try to read, and allocate, the declared length: up to 2 GiB per chunk)."""
    size = os.path.getsize(p)
    with open(p, "rb") as f:
        pos = 8
        while pos + 8 <= size:
            f.seek(pos)
            head = f.read(8)
            n = int.from_bytes(head[:4], "big")
            if n > (1 << 31) - 1 or pos + 12 + n > size:
                raise FormatError(f"cannot read {what} {p}: the file is corrupt or truncated (PNG chunk "
                                  f"{head[4:8]!r} at byte {pos} declares {n} bytes, past the end of the {size}-byte file)")
            if head[4:8] == b"IEND":
                return
            pos += 12 + n


_BANDS_BYTES = {"1": 0.125, "L": 1, "P": 1, "I;16": 2, "I;16B": 2, "I;16L": 2, "I;16N": 2, "I": 4, "F": 4,
                "LA": 2, "RGB": 3, "RGBA": 4, "CMYK": 4, "YCbCr": 3}


def _open_image(path: PathLike, what: str) -> Image.Image:
    """Open and fully decode an image file, turning every decoder failure into one clear error
    (:func:`_decode`; a PNG's chunk list is checked against the file's size first)."""
    p = _existing_file(path, what)
    return _decode(p, f"{what} {p}", os.path.getsize(p), lambda reason: f"cannot read {what} {p}: {reason}",
                   lambda: _check_png_chunks(p, what))


def decode_image_bytes(data: bytes, where: str, failed: Optional[Callable[[str], str]] = None) -> Image.Image:
    """An encoded image in memory (a ROS ``CompressedImage``'s data), opened and decoded by the rules of the
    files (:func:`_decode`); errors name ``where``, a failure to decode is ``failed(reason)`` (default
    ``"cannot read WHERE: REASON"``)."""
    return _decode(io.BytesIO(bytes(data)), where, len(data), failed or (lambda reason: f"cannot read {where}: {reason}"))


def _decode(source: Any, label: str, nbytes: int, failed: Callable[[str], str],
            png_check: Callable[[], None] = lambda: None) -> Image.Image:
    """Open and fully decode an image, turning every decoder failure into one clear error.

    The declared size is checked before decoding (:func:`check_pixels`, and for PNG against the data's
    size), so a corrupt or hostile header fails fast instead of allocating its claimed size. Pillow's
    decoders raise many exception types on damaged data (OSError, SyntaxError, ValueError, EOFError,
    struct.error, zlib.error, IndexError, ...): all become :class:`FormatError`; a size so large that Pillow
    refuses it itself (``DecompressionBombError``) is the pixel limit's refusal.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # our own limit applies
            with Image.open(source) as img:
                w, h = img.size
                check_pixels(h, w, label)
                if img.format == "PNG":
                    png_check()
                    raw = h * (1 + w * _BANDS_BYTES.get(img.mode, 4))
                    if raw > _PNG_MAX_RATIO * max(nbytes, 1):
                        raise FormatError(failed(f"the file is corrupt or truncated (it declares {w}x{h} pixels "
                                                 f"in only {nbytes} bytes)"))
                img.load()  # decode now: a truncated file fails here, not later in a conversion
                out = img.copy()
                out.format = img.format  # a copy keeps the pixels, not what they were decoded from
                return out
    except FormatError:
        raise
    except Image.DecompressionBombError as e:
        raise FormatError(f"{label}: declared size exceeds the {MAX_PIXELS}-pixel limit ({e})") from None
    except UnidentifiedImageError:
        raise FormatError(failed("not an image in a format Pillow knows (corrupt file?)")) from None
    except MemoryError:
        raise  # a real shortage, not a property of the file (the size checks above bound what a file may claim)
    except Exception as e:  # noqa: BLE001 - see the docstring; anything a decoder raises means a bad file
        raise FormatError(failed(f"the file is corrupt or truncated ({type(e).__name__}: {e})")) from None


def read_kitti_disparity(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """Read a KITTI disparity PNG: 16-bit grayscale holding ``disparity * 256``, with 0 meaning invalid.

    Returns:
        ``(disparity, valid)``: float32 ``(H, W)`` in pixels (0 where invalid) and bool ``(H, W)``.
    """
    p = os.fspath(path)
    img = _open_image(p, "KITTI disparity PNG")
    if img.mode not in _SIXTEEN_BIT_MODES:
        depth = "8-bit" if img.mode in ("L", "P", "1", "RGB", "RGBA", "LA") else "not 16-bit"
        raise FormatError(
            f"KITTI disparity PNG {p} must be 16-bit grayscale (disparity * 256), "
            f"but it is {depth} (Pillow mode {img.mode!r})"
        )
    raw = np.asarray(img, dtype=np.uint16)
    valid = raw > 0
    return (raw.astype(np.float32) / _KITTI_SCALE), valid


def write_kitti_disparity(path: PathLike, disparity: np.ndarray, valid: Optional[np.ndarray] = None) -> None:
    """Write ``disparity`` (float ``(H, W)``, pixels) as a KITTI 16-bit PNG.

    Values are ``round(disparity * 256)`` clipped to ``[1, 65535]`` so that a valid pixel never reads back
    as invalid (the KITTI devkit stores at least 1 for the same reason); pixels that are non-finite or
    False in ``valid`` are stored as 0. Disparities above 255.996 px saturate.
    """
    disp = np.asarray(disparity, dtype=np.float64)
    if disp.ndim != 2:
        raise InputError(f"KITTI disparity must be (H, W), got shape {tuple(disp.shape)} for {os.fspath(path)}")
    ok = np.isfinite(disp)
    if valid is not None:
        valid = np.asarray(valid)
        if valid.shape != disp.shape:
            raise InputError(f"valid mask shape {tuple(valid.shape)} differs from disparity shape {tuple(disp.shape)}")
        ok &= valid.astype(bool)
    raw = np.zeros(disp.shape, dtype=np.uint16)
    raw[ok] = np.clip(np.rint(disp[ok] * _KITTI_SCALE), 1, 65535).astype(np.uint16)
    with atomic_write(path) as f:
        Image.fromarray(raw).save(f, format="PNG")


# ------------------------------------------------------------------------------------- RGB images
def read_image(path: PathLike) -> np.ndarray:
    """Read any image Pillow decodes as uint8 RGB ``(H, W, 3)``.

    Grayscale is repeated into three channels, alpha is dropped (not composited: stereo wants the
    raw colours), palettes are expanded, and 16-bit data keeps its top byte (``v >> 8``), which is what
    Pillow itself does for 16-bit colour PNGs, so gray and colour 16-bit files agree. EXIF orientation
    is deliberately ignored: rotating one view would break the rectification of the pair.
    """
    p = os.fspath(path)
    img = _open_image(p, "image")
    if img.mode in _SIXTEEN_BIT_MODES or img.mode == "I":
        raw = np.asarray(img)
        if raw.size and (raw.min() < 0 or raw.max() > 65535):
            raise FormatError(f"cannot read image {p}: 32-bit integer values outside the 16-bit range 0..65535")
        gray = (raw.astype(np.uint32) >> 8).astype(np.uint8)
        return np.repeat(gray[:, :, None], 3, axis=2)
    if img.mode == "F":
        raise FormatError(f"cannot read image {p}: floating-point images are not supported, save it as 8- or 16-bit")
    if img.mode != "RGB":
        try:
            img = img.convert("RGB")
        except ValueError as e:
            raise FormatError(f"cannot read image {p}: cannot convert Pillow mode {img.mode!r} to RGB ({e})") from None
    return np.asarray(img, dtype=np.uint8).copy()


def write_image(path: PathLike, image: np.ndarray) -> None:
    """Write a uint8 ``(H, W, 3)`` RGB or ``(H, W)`` gray image; the format follows the file extension."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8 or not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise InputError(f"write_image takes uint8 (H, W) or (H, W, 3), got {arr.dtype} {tuple(arr.shape)}")
    ext = os.path.splitext(os.fspath(path))[1].lower()
    fmt = Image.registered_extensions().get(ext, "PNG")
    with atomic_write(path) as f:
        Image.fromarray(arr).save(f, format=fmt)
