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

from dataclasses import dataclass, field
from typing import Any, ClassVar, Dict, List, Tuple

import numpy as np

from .base import RecordDataset, Sample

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


class MVSDataset(RecordDataset):
    """Base class of the multi-view datasets: subclasses set ``name``/``layout``/``depth_range`` and
    implement ``_scan`` (-> :class:`MVSRecord` list) and ``_load``."""

    name: ClassVar[str] = "mvs"
    depth_range: Tuple[float, float] = (1.0, 80.0)
    records: List[MVSRecord]

    def _load(self, rec: MVSRecord) -> Sample:
        raise NotImplementedError

    def __getitem__(self, index: int) -> Sample:
        rec = self._record(index)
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
