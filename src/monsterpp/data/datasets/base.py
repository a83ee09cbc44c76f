"""Common machinery of the stereo datasets: records, samples, layout errors, mixtures.

A dataset scans its root once (``_scan``) into :class:`PairRecord` s (paths only)
and decodes a record on ``__getitem__`` into a sample dict::

    left, right : uint8 (H, W, 3)
    disp        : float32 (H, W), positive left-view disparity (absent for test splits)
    valid       : bool (H, W), pixels whose ``disp`` is ground truth
    nocc, occ   : bool (H, W), non-occluded / occluded GT pixels, where the benchmark has them
    obj_map     : uint8 (H, W), KITTI 2015 object map (0 = background)
    meta        : {"dataset", "name", "index", "left", "right", "disp", "files": {role: path}},
                  plus decoded extras such as ``calib`` (:class:`~monsterpp.io.calib.MiddleburyCalib`) and ``scale``

Valid rules follow the MonSter++ loaders (benchmarks.md A): a dense dataset
whose reader has no mask uses ``valid = finite & |d| < 512``; sparse datasets
use their own mask (KITTI d > 0, Middlebury/ETH3D finite, Sintel occlusions == 0).
"""

from __future__ import annotations

import bisect
import os
from dataclasses import dataclass, field
from glob import glob
from typing import Any, ClassVar, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from monsterpp.core.types import PathLike
from monsterpp.io.formats import FormatError, read_image

Sample = Dict[str, Any]

__all__ = ["DatasetLayoutError", "PairRecord", "RecordDataset", "StereoDataset", "MixtureDataset", "dense_valid", "same_shape", "Sample"]


class DatasetLayoutError(FileNotFoundError):
    """A dataset root that is missing or does not have the expected on-disk layout."""


@dataclass
class PairRecord:
    """Paths of one stereo pair. ``extra`` holds further GT files (masks, calib, camera json)."""

    name: str
    left: str
    right: str
    disp: Optional[str] = None
    extra: Dict[str, str] = field(default_factory=dict)


def dense_valid(disp: np.ndarray, max_disp: float = 512.0) -> np.ndarray:
    """MS++ rule for dense GT without a mask: ``finite & |d| < 512``."""
    return np.isfinite(disp) & (np.abs(disp) < max_disp)


def same_shape(what: str, ref: np.ndarray, other: np.ndarray, path: str) -> np.ndarray:
    """``other`` if it is a 2-D array of ``ref``'s shape, else a :class:`FormatError` naming ``path``
    (a GT mask or second map decoded to another size than the disparity it qualifies)."""
    if np.ndim(other) != 2 or np.shape(other) != np.shape(ref):
        raise FormatError(f"{what} {path} has shape {np.shape(other)}, but the disparity it goes with is {np.shape(ref)}")
    return other


def sorted_glob(pattern: str) -> List[str]:
    return sorted(glob(pattern))


class RecordDataset:
    """What every on-disk dataset shares (stereo here, multi-view in :mod:`.mvs_base`): a root folder
    scanned once into ``records``, layout errors that show the expected layout, indexing checks and
    composition into mixtures (``sceneflow + kitti * 5`` is a :class:`MixtureDataset` in which every
    KITTI pair appears 5 times). Subclasses set ``name``/``layout`` and implement ``_scan`` and
    ``__getitem__`` (calling :meth:`_record`)."""

    name: ClassVar[str] = "dataset"
    layout: ClassVar[str] = ""
    #: what an empty scan found none of, for its error message
    _unit: ClassVar[str] = "samples"

    def __init__(self, root: PathLike) -> None:
        self.root = os.path.abspath(os.fspath(root))
        if not os.path.isdir(self.root):
            raise DatasetLayoutError(f"{self.name}: dataset root {self.root} does not exist. Expected layout:\n{self.layout}")
        self.records: List[Any] = self._scan()
        if not self.records:
            raise DatasetLayoutError(
                f"{self.name}: no {self._unit} found under {self.root}. Expected layout:\n{self.layout}")

    def _scan(self) -> List[Any]:
        raise NotImplementedError

    def _require(self, path: str, what: str) -> str:
        if not os.path.isfile(path):
            raise DatasetLayoutError(
                f"{self.name}: {what} {path} is missing. Expected layout:\n{self.layout}")
        return path

    def __len__(self) -> int:
        return len(self.records)

    def _record(self, index: int) -> Any:
        if not -len(self) <= index < len(self):
            raise IndexError(f"{self.name}: index {index} out of range for {len(self)} samples")
        return self.records[index]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={self.root!r}, n={len(self)})"

    def __mul__(self, times: int) -> "MixtureDataset":
        return MixtureDataset([(self, times)])

    __rmul__ = __mul__

    def __add__(self, other: Union["RecordDataset", "MixtureDataset"]) -> "MixtureDataset":
        return MixtureDataset([(self, 1)]) + other


class StereoDataset(RecordDataset):
    """Base class of the stereo datasets: subclasses set ``name``/``layout``/``sparse`` and implement
    ``_scan`` (-> :class:`PairRecord` list) and ``_load_gt``."""

    name: ClassVar[str] = "stereo"
    sparse: ClassVar[bool] = False
    _unit: ClassVar[str] = "stereo pairs"
    #: GT arrays have the image size (False only for MiddEval3 H/Q images scored against F GT)
    gt_same_size: bool = True
    records: List[PairRecord]

    # --- to implement ---------------------------------------------------------------------------
    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        """Return at least ``disp`` and ``valid`` for a record with GT."""
        raise NotImplementedError

    # --- sample assembly ----------------------------------------------------------------------
    def __getitem__(self, index: int) -> Sample:
        rec = self._record(index)
        left = read_image(self._require(rec.left, "left image"))
        right = read_image(self._require(rec.right, "right image"))
        if left.shape != right.shape:
            raise FormatError(f"{self.name}: left {rec.left} is {left.shape} but right {rec.right} is {right.shape}")
        sample: Sample = {"left": left, "right": right}
        meta: Dict[str, Any] = {"dataset": self.name, "name": rec.name, "index": index % len(self),
                                "left": rec.left, "right": rec.right}
        if rec.disp is not None:
            self._require(rec.disp, "ground-truth file")
            gt = self._load_gt(rec)
            for k, v in gt.items():
                if k == "meta":
                    meta.update(v)
                    continue
                if k in ("disp", "valid", "nocc", "occ", "obj_map") and np.ndim(v) != 2:
                    raise FormatError(f"{self.name}: {k} of {rec.disp} must be (H, W), got shape {np.shape(v)} "
                                      "(a multi-channel file?)")
                if self.gt_same_size and np.shape(v)[:2] != left.shape[:2]:
                    raise FormatError(f"{self.name}: {k} of {rec.disp} has shape {np.shape(v)}, "
                                     f"but the image {rec.left} is {left.shape[:2]}")
                sample[k] = v
            meta["disp"] = rec.disp
        meta["files"] = dict(rec.extra)  # further GT files (masks, calib, camera json) by role
        sample["meta"] = meta
        return sample


class MixtureDataset:
    """Concatenation of datasets, each repeated an integer number of times.

    ``MixtureDataset([(sceneflow, 1), (kitti15, 20)])`` is what RAFT-Stereo /
    IGEV / MonSter++ build with ``sceneflow + kitti * 20`` on their list-based
    datasets: index ``i`` walks the parts in order, and a part repeated ``k``
    times covers ``k * len(part)`` consecutive indices. Samples gain
    ``meta["mixture_part"]``.
    """

    def __init__(self, parts: Sequence[Union[Tuple[Any, int], Any]]) -> None:
        self.parts: List[Tuple[Any, int]] = []
        for p in parts:
            ds, k = p if isinstance(p, tuple) else (p, 1)
            if int(k) != k or k < 0:
                raise ValueError(f"repeat factor must be a non-negative integer, got {k!r}")
            if isinstance(ds, MixtureDataset) and k == 1:
                self.parts.extend(ds.parts)  # flatten: a + b + c stays one level deep
            else:
                self.parts.append((ds, int(k)))
        self._ends: List[int] = []
        total = 0
        for ds, k in self.parts:
            total += len(ds) * k
            self._ends.append(total)

    def __len__(self) -> int:
        return self._ends[-1] if self._ends else 0

    def __getitem__(self, index: int) -> Sample:
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"mixture index {index} out of range for {len(self)} samples")
        part = bisect.bisect_right(self._ends, index)
        start = self._ends[part - 1] if part else 0
        ds, _ = self.parts[part]
        sample = ds[(index - start) % len(ds)]
        sample.setdefault("meta", {})["mixture_part"] = part
        return sample

    def __add__(self, other: Any) -> "MixtureDataset":
        return MixtureDataset(self.parts + (other.parts if isinstance(other, MixtureDataset) else [(other, 1)]))

    def __mul__(self, times: int) -> "MixtureDataset":
        return MixtureDataset([(ds, k * times) for ds, k in self.parts])

    __rmul__ = __mul__

    def __repr__(self) -> str:
        inner = ", ".join(f"{type(ds).__name__}x{k}" for ds, k in self.parts)
        return f"MixtureDataset([{inner}], n={len(self)})"
