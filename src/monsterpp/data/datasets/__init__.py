"""Stereo and multi-view depth datasets over their real on-disk layouts (see each module for the
layout and decoding). Stereo samples are described in :mod:`.base`, multi-view ones (``ddad``,
``kitti_eigen``) in :mod:`.mvs_base`.

``build_dataset(name, root, **kwargs)`` creates one by its registry name.
"""

from __future__ import annotations

from typing import Any, Dict, Type

from monsterpp.core.registry import Registry

from .base import DatasetLayoutError, MixtureDataset, PairRecord, StereoDataset, dense_valid
from .ddad import DDAD, ddad_train_crop
from .drivingstereo import DRIVINGSTEREO_WEATHERS, DrivingStereo
from .eth3d import ETH3D
from .extra import IRS, Booster, CARLAHighRes, KenBurns3D, VirtualKITTI2
from .fts import VA, DynamicReplica, SimSIN, Spring, StereoBlur, UnrealStereo4K
from .kitti import KITTI2012, KITTI2015
from .kitti_eigen import KITTIEigen
from .middlebury import MiddEval3, Middlebury2014, Middlebury2021, MiddleburyLegacy
from .mvs_base import MVSDataset, MVSRecord
from .sceneflow import Driving, FlyingThings3D, Monkaa, SceneFlow, raft_things_subset
from .synthetic import FSD, CREStereo, FallingThings, InStereo2K, SintelStereo, TartanAir

#: Every dataset class by its ``name`` (case-insensitive): stereo, multi-view and procedural.
DATASETS: Registry[type] = Registry("dataset", normalize=str.lower)
for _cls in (SceneFlow, FlyingThings3D, Monkaa, Driving, KITTI2012, KITTI2015, MiddEval3, Middlebury2014,
             Middlebury2021, MiddleburyLegacy, ETH3D, FSD, CREStereo, TartanAir, SintelStereo, FallingThings,
             InStereo2K, KenBurns3D, IRS, Booster, CARLAHighRes, VirtualKITTI2, VA, SimSIN, UnrealStereo4K, Spring,
             StereoBlur, DynamicReplica, DrivingStereo):
    DATASETS.register(_cls.name, _cls)

#: multi-view (posed, unrectified) depth datasets; samples as monsterpp.data.datasets.mvs_base says
MVS_DATASETS: Dict[str, Type[MVSDataset]] = {cls.name: cls for cls in (DDAD, KITTIEigen)}
for _name, _cls in MVS_DATASETS.items():
    DATASETS.register(_name, _cls)

# procedural pairs (monsterpp.data.scenes): build_dataset("synthetic", root_ignored, length=..., ...)
from ..scenes import RichSyntheticStereoDataset, SyntheticStereo, SyntheticStereoDataset  # noqa: E402

DATASETS.register(SyntheticStereoDataset.name, SyntheticStereoDataset)
DATASETS.register(RichSyntheticStereoDataset.name, RichSyntheticStereoDataset)
# procedural multi-view samples (monsterpp.data.multiview): build_dataset("synthetic_mvs", root_ignored, ...)
from ..multiview import SyntheticMVSDataset  # noqa: E402

DATASETS.register(SyntheticMVSDataset.name, SyntheticMVSDataset)


def __getattr__(name: str) -> Any:
    # The PyTorch adapter on first use: the registry and the datasets themselves need no torch (the command
    # line lists the benchmarks without importing it).
    if name == "TorchStereoDataset":
        from .torch_adapter import TorchStereoDataset

        return TorchStereoDataset
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def build_dataset(name: str, root: str, **kwargs: Any) -> Any:
    """Instantiate the dataset registered as ``name`` (see ``DATASETS``) over ``root``."""
    return DATASETS.get(name)(root, **kwargs)


__all__ = [
    "DATASETS", "build_dataset", "DatasetLayoutError", "MixtureDataset", "PairRecord", "StereoDataset",
    "dense_valid", "TorchStereoDataset", "raft_things_subset",
    "SceneFlow", "FlyingThings3D", "Monkaa", "Driving", "KITTI2012", "KITTI2015", "MiddEval3",
    "Middlebury2014", "Middlebury2021", "MiddleburyLegacy", "ETH3D", "FSD", "CREStereo", "TartanAir",
    "SintelStereo", "FallingThings", "InStereo2K", "KenBurns3D", "IRS", "Booster", "CARLAHighRes", "VirtualKITTI2",
    "VA", "SimSIN", "UnrealStereo4K", "Spring", "StereoBlur", "DynamicReplica", "DrivingStereo",
    "DRIVINGSTEREO_WEATHERS", "SyntheticStereo", "MVS_DATASETS", "MVSDataset", "MVSRecord", "DDAD", "KITTIEigen",
    "ddad_train_crop",
]
