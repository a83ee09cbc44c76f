"""OpenEXR reading (3D Ken Burns depth, IRS and StereoBlur disparity), with the header checked first.

Uses the ``OpenEXR`` bindings (``pip install openexr``, in the ``eval`` extra) and falls back to OpenCV
built with OpenEXR. Before decoding, the header's ``dataWindow`` is parsed here and a size beyond
:data:`~monsterpp.io.formats.MAX_PIXELS` (or, for scanline files, an offset table longer than the
file) is refused, so a corrupt header cannot make the decoder allocate its claimed size; damaged pixel
data, which the bindings only report on stdout, becomes a :class:`~monsterpp.io.formats.FormatError`.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Callable, Iterator

import numpy as np

from monsterpp.core.types import PathLike
from monsterpp.io.formats import FormatError, check_pixels


__all__ = ["read_exr"]


@contextlib.contextmanager
def _captured_native_output() -> Iterator[Callable[[], str]]:
    """Capture what native code writes to file descriptors 1 and 2 (the OpenEXR bindings report
    damaged files there instead of raising); yields a function returning the captured text."""
    import tempfile
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    text = {"s": ""}
    with tempfile.TemporaryFile() as tmp:
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            yield lambda: text["s"]
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            text["s"] = tmp.read(1 << 16).decode("utf-8", "replace")


_EXR_MAGIC = b"\x76\x2f\x31\x01"
# scanlines per chunk by compression id (OpenEXR file layout: NONE, RLE, ZIPS, ZIP, PIZ, PXR24, B44, B44A,
# DWAA, DWAB)
_EXR_LINES_PER_CHUNK = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}


def _check_exr_header(p: str) -> None:
    """Parse the (first) header of an OpenEXR file and refuse what would make the decoder allocate
    a bogus size: a missing or inverted ``dataWindow``, more than MAX_PIXELS pixels, or (scanline
    files) a chunk-offset table larger than the file."""
    size = os.path.getsize(p)
    with open(p, "rb") as f:
        head = f.read(1 << 16)
    if head[:4] != _EXR_MAGIC:
        raise FormatError(f"{p} is not an OpenEXR file: it starts with {head[:4]!r}")
    if len(head) < 8:
        raise FormatError(f"OpenEXR file {p} is truncated in its header")
    flags = int.from_bytes(head[4:8], "little")
    pos, attrs = 8, {}
    while True:
        end = head.find(b"\0", pos)
        if end < 0:
            raise FormatError(f"OpenEXR file {p}: header is truncated or longer than 64 KiB")
        name = head[pos:end]
        pos = end + 1
        if not name:
            break
        end = head.find(b"\0", pos)
        if end < 0 or end + 5 > len(head):
            raise FormatError(f"OpenEXR file {p}: attribute {name[:32]!r} is truncated")
        kind, n = head[pos:end], int.from_bytes(head[end + 1:end + 5], "little", signed=True)
        pos = end + 5
        if n < 0 or pos + n > len(head):
            raise FormatError(f"OpenEXR file {p}: attribute {name[:32]!r} declares {n} bytes")
        attrs[name] = (kind, head[pos:pos + n])
        pos += n
    kind, val = attrs.get(b"dataWindow", (b"", b""))
    if kind != b"box2i" or len(val) != 16:
        raise FormatError(f"OpenEXR file {p}: no box2i dataWindow in the header")
    x0, y0, x1, y1 = np.frombuffer(val, "<i4").astype(np.int64)
    h, w = int(y1 - y0 + 1), int(x1 - x0 + 1)
    check_pixels(h, w, f"OpenEXR file {p}")
    comp = attrs.get(b"compression", (b"", b"\0"))[1][:1]
    tiled, multipart = bool(flags & 0x200), bool(flags & 0x1000)
    if not tiled and not multipart and comp:
        chunks = -(-h // _EXR_LINES_PER_CHUNK.get(comp[0], 1))
        if pos + 8 * chunks > size:
            raise FormatError(f"OpenEXR file {p} is truncated: {w}x{h} pixels need {chunks} chunk offsets")


def read_exr(path: PathLike) -> np.ndarray:
    """One channel of an OpenEXR file as float32 (H, W).

    Uses the ``OpenEXR`` bindings (``pip install openexr``, in the ``eval`` extra)
    and falls back to OpenCV when it was built with OpenEXR. The channel taken
    is ``Z``, else ``Y``, else ``R``, else the first one: 3D Ken Burns depth and
    IRS disparity are single-channel files.
    """
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"EXR file not found: {p}")
    _check_exr_header(p)
    try:
        import OpenEXR  # type: ignore[import-not-found]
    except ImportError:
        OpenEXR = None
    if OpenEXR is not None:
        try:
            with _captured_native_output() as said:
                with OpenEXR.File(p) as f:
                    ch = f.channels()
                    key = next((k for k in ("Z", "Y", "R") if k in ch), None) or sorted(ch)[0]
                    arr = np.asarray(ch[key].pixels)
        except MemoryError:
            raise
        except Exception as e:  # noqa: BLE001 - the bindings raise RuntimeError/OSError/KeyError on bad files
            raise FormatError(f"cannot read EXR file {p}: {e}") from None
        # On damaged pixel data the bindings print a warning and hand back zero-filled channels;
        # a corrupt depth map must not pass for a flat one.
        if "Exception raised" in said() or "EXR_ERR" in said():
            raise FormatError(f"cannot read EXR file {p}: corrupt pixel data ({said().strip().splitlines()[0][:160]})")
        if arr.ndim not in (2, 3) or arr.size == 0:
            raise FormatError(f"cannot read EXR file {p}: channel {key!r} has shape {arr.shape}")
        return (arr[..., 0] if arr.ndim == 3 else arr).astype(np.float32)
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # OpenCV disables EXR unless asked
    try:
        import cv2
    except ImportError:
        raise ImportError(f"reading {p} needs OpenEXR: pip install 'monsterpp[eval]' (openexr)") from None
    arr = cv2.imread(p, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise FormatError(f"cannot read EXR file {p} (corrupt, or OpenCV built without OpenEXR; pip install openexr)")
    return (arr[..., 0] if arr.ndim == 3 else arr).astype(np.float32)
