"""Point-cloud files: binary / ASCII PLY and binary glTF (GLB), both written atomically.

Points are ``(N, 3)`` float32, colours optional ``(N, 3)`` uint8. Disparity -> points is
:func:`monsterpp.io.depth.disparity_to_pointcloud`.
"""

from __future__ import annotations

import json
import struct
from typing import Optional

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike
from monsterpp.io.formats import atomic_write

__all__ = ["write_ply", "write_glb"]


def write_ply(
    path: PathLike, points: np.ndarray, colors: Optional[np.ndarray] = None, *, binary: bool = True
) -> None:
    """Write points ``(N, 3)`` (and uint8 colours ``(N, 3)``) as a PLY vertex list, binary little-endian or ascii."""
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got shape {tuple(pts.shape)}")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != pts.shape or colors.dtype != np.uint8:
            raise InputError(f"colors must be uint8 of shape {pts.shape}, got {colors.dtype} {tuple(colors.shape)}")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", f"element vertex {len(pts)}"]
    header += [f"property {'float' if t == '<f4' else 'uchar'} {n}" for n, t in fields]
    header += ["end_header", ""]
    with atomic_write(path) as f:
        f.write("\n".join(header).encode("ascii"))
        if binary:
            rows = np.empty(len(pts), dtype=fields)
            for i, axis in enumerate("xyz"):
                rows[axis] = pts[:, i]
            if colors is not None:
                for i, channel in enumerate(("red", "green", "blue")):
                    rows[channel] = colors[:, i]
            f.write(rows.tobytes())
        elif len(pts):
            table = pts.astype(np.float64) if colors is None else np.column_stack([pts, colors])
            np.savetxt(f, table, fmt=["%.9g"] * 3 + ["%d"] * (table.shape[1] - 3))


def write_glb(path: PathLike, points: np.ndarray, colors: Optional[np.ndarray] = None) -> None:
    """Write points ``(N, 3)`` (and uint8 colours ``(N, 3)``) as a binary glTF 2.0 point cloud (one mesh,
    primitive mode POINTS), the 3-D format web viewers load (Gradio's ``Model3D``, three.js, Babylon.js).

    Coordinates are written as given; glTF's frame is y up and z towards the viewer, so pass OpenCV
    camera points (y down, z forward) as ``points * (1, -1, -1)`` to see them upright.
    """
    pts = np.ascontiguousarray(points, dtype="<f4")
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError(f"points must be (N, 3) with N >= 1, got shape {tuple(pts.shape)}")
    if not np.isfinite(pts).all():
        raise InputError("points must be finite to be written as glTF (drop far or invalid pixels first)")
    n = len(pts)
    blobs = [pts.tobytes()]
    attributes = {"POSITION": 0}
    accessors = [{"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3",
                  "min": pts.min(0).tolist(), "max": pts.max(0).tolist()}]
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": len(blobs[0]), "target": 34962}]
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != pts.shape or colors.dtype != np.uint8:
            raise InputError(f"colors must be uint8 of shape {pts.shape}, got {colors.dtype} {tuple(colors.shape)}")
        # Vertex attributes must be 4-byte aligned, so RGB travels as normalised RGBA bytes.
        rgba = np.concatenate([colors, np.full((n, 1), 255, np.uint8)], axis=1)
        blobs.append(rgba.tobytes())
        attributes["COLOR_0"] = 1
        accessors.append({"bufferView": 1, "componentType": 5121, "normalized": True, "count": n, "type": "VEC4"})
        views.append({"buffer": 0, "byteOffset": len(blobs[0]), "byteLength": len(blobs[1]), "target": 34962})
    binary = b"".join(blobs)
    binary += b"\0" * (-len(binary) % 4)
    doc = {"asset": {"version": "2.0", "generator": "monsterpp"}, "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": attributes, "mode": 0}]}],
           "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(binary)}]}
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    with atomic_write(path) as f:
        f.write(struct.pack("<III", 0x46546C67, 2, total))  # "glTF", version 2
        f.write(struct.pack("<II", len(text), 0x4E4F534A) + text)  # JSON chunk
        f.write(struct.pack("<II", len(binary), 0x004E4942) + binary)  # BIN chunk
