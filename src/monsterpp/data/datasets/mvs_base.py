"""Common machinery of the multi-view (posed, unrectified) depth datasets.

A dataset scans its root once (``_scan``) into :class:`MVSRecord` s and decodes one on
``__getitem__`` into the sample dict shared by the MVS model, its trainer and the evaluation::

    images      uint8 (N, H, W, 3) RGB, view 0 the reference
    intrinsics  float32 (N, 3, 3), pinhole K of each view at H x W (integer pixel centres)
    poses       float32 (N, 4, 4) world-to-camera
    depth       float32 (H, W) reference ground truth, 0 = invalid
    valid       bool (H, W), depth > 0
    depth_range float32 (2,) (d_min, d_max) of the protocol
    meta        {"dataset", "name", "index", "files": {role: path}, ...}

Datasets compose like the stereo ones (``ddad + kitti_eigen * 2`` is a
:class:`~monsterpp.data.datasets.base.MixtureDataset`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, ClassVar, Dict, List, Tuple, Union

import numpy as np

from .base import DatasetLayoutError, MixtureDataset, PathLike, Sample

__all__ = ["MVSRecord", "MVSDataset", "crop_views"]


@dataclass
class MVSRecord:
    """One reference frame: its name and the files its sample needs (``files`` by role)."""

    name: str
    files: Dict[str, Any] = field(default_factory=dict)


def crop_views(images: np.ndarray, intrinsics: np.ndarray, top: int, left: int, height: int, width: int
               ) -> Tuple[np.ndarray, np.ndarray]:
    """Crop ``(N, H, W, 3)`` images to ``height x width`` at ``(top, left)``; shift the principal points."""
    K = np.array(intrinsics, dtype=np.float64, copy=True)
    K[:, 0, 2] -= left
    K[:, 1, 2] -= top
    return images[:, top:top + height, left:left + width], K


class MVSDataset:
    """Base class: subclasses set ``name``/``layout``/``depth_range`` and implement ``_scan``/``_load``."""

    name: ClassVar[str] = "mvs"
    layout: ClassVar[str] = ""
    depth_range: Tuple[float, float] = (1.0, 80.0)

    def __init__(self, root: PathLike) -> None:
        self.root = os.path.abspath(os.fspath(root))
        if not os.path.isdir(self.root):
            raise DatasetLayoutError(f"{self.name}: dataset root {self.root} does not exist. Expected layout:\n"
                                     f"{self.layout}")
        self.records: List[MVSRecord] = self._scan()
        if not self.records:
            raise DatasetLayoutError(f"{self.name}: no samples found under {self.root}. Expected layout:\n{self.layout}")

    def _scan(self) -> List[MVSRecord]:
        raise NotImplementedError

    def _load(self, rec: MVSRecord) -> Sample:
        raise NotImplementedError

    def _require(self, path: str, what: str) -> str:
        if not os.path.isfile(path):
            raise DatasetLayoutError(f"{self.name}: {what} {path} is missing. Expected layout:\n{self.layout}")
        return path

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index: int) -> Sample:
        if not -len(self) <= index < len(self):
            raise IndexError(f"{self.name}: index {index} out of range for {len(self)} samples")
        rec = self.records[index]
        s = self._load(rec)
        n, h, w = s["images"].shape[:3]
        if s["depth"].shape != (h, w):
            raise ValueError(f"{self.name}: {rec.name}: depth {s['depth'].shape} and images {(h, w)} differ in size")
        s["images"] = np.ascontiguousarray(s["images"], dtype=np.uint8)
        s["intrinsics"] = np.asarray(s["intrinsics"], np.float32).reshape(n, 3, 3)
        s["poses"] = np.asarray(s["poses"], np.float32).reshape(n, 4, 4)
        s["depth"] = np.ascontiguousarray(s["depth"], dtype=np.float32)
        s["valid"] = s["depth"] > 0
        s.setdefault("depth_range", np.asarray(self.depth_range, np.float32))
        meta = {"dataset": self.name, "name": rec.name, "index": index % len(self),
                "files": {k: v for k, v in rec.files.items() if isinstance(v, (str, list))}}
        meta.update(s.get("meta", {}))
        s["meta"] = meta
        return s

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={self.root!r}, n={len(self)})"

    def __mul__(self, times: int) -> MixtureDataset:
        return MixtureDataset([(self, times)])

    __rmul__ = __mul__

    def __add__(self, other: Union["MVSDataset", MixtureDataset]) -> MixtureDataset:
        return MixtureDataset([(self, 1)]) + other
