"""Multi-view methods: a MonSter++ MVS checkpoint, and the classical plane-sweep baseline."""

from __future__ import annotations

import os
from typing import Any, Callable, Dict, Optional, Tuple

import torch

from monsterpp.core.device import resolve_device
from monsterpp.core.errors import CheckpointError, InputError, MonsterError

from .base import Method

__all__ = ["MVSModelPredictor", "PlaneSweepPredictor", "Prediction"]

Prediction = Tuple[torch.Tensor, torch.Tensor]


def _as_pair(out: Any) -> Prediction:
    depth, conf = out if isinstance(out, (tuple, list)) else (out, None)
    if conf is None:  # a method without a confidence: every pixel equally trusted
        conf = torch.ones_like(depth)
    return depth, conf


class MVSModelPredictor(Method):
    """An MVS checkpoint (:func:`monsterpp.load_model`), called through the model's forward contract
    ``(images, intrinsics, poses, depth_range, iters, test_mode=True, return_confidence=True)``.

    The loaded model must declare ``task = "mvs"`` (as :class:`~monsterpp.models.MonSterMVS` does);
    a stereo checkpoint is refused with a message saying where it belongs."""

    task = "mvs"
    supports_confidence = True
    multiple = 32

    def __init__(self, weights: str, device: Optional[str] = "cpu", iters: Optional[int] = None, *,
                 loader: Optional[Callable[..., Any]] = None) -> None:
        if not weights:
            raise InputError("`method` model needs `weights` PATH (an MVS checkpoint), or use `method` planesweep")
        if not os.path.isfile(weights):
            raise FileNotFoundError(f"checkpoint not found: {weights}")
        if loader is None:
            from monsterpp.models.factory import load_model as loader
        self.device, self.iters = resolve_device(device), iters
        self.model = loader(weights, device=self.device)
        if getattr(self.model, "task", "stereo") != "mvs":
            raise CheckpointError(f"{weights} holds a stereo model ({type(self.model).__name__}), not the MVS model; "
                                  "use 'monsterpp predict' for rectified pairs")

    @classmethod
    def from_options(cls, options: Dict[str, Any]) -> "MVSModelPredictor":
        return cls(options.get("weights") or "", options.get("device") or "cpu", options.get("iters"),
                   loader=options.get("loader"))

    def __call__(self, images: torch.Tensor, intrinsics: torch.Tensor, poses: torch.Tensor,
                 depth_range: torch.Tensor) -> Prediction:
        d = self.device
        with torch.inference_mode():
            out = self.model(images.to(d), intrinsics.to(d), poses.to(d), depth_range.to(d), iters=self.iters,
                             test_mode=True, return_confidence=True)
        return _as_pair(out)


class PlaneSweepPredictor(Method):
    """The classical plane-sweep baseline over the same log-depth hypotheses
    (:func:`monsterpp.volume.planesweep.plane_sweep_depth`)."""

    task = "mvs"
    supports_confidence = True
    multiple = 1

    def __init__(self, device: Optional[str] = "cpu", num_depths: Optional[int] = None, **kwargs: Any) -> None:
        try:
            from monsterpp.volume.planesweep import plane_sweep_depth
        except ImportError:
            raise MonsterError("`method` planesweep needs monsterpp.volume.planesweep (the classical "
                               "plane-sweep baseline), which this installation does not have") from None
        self.fn, self.device = plane_sweep_depth, resolve_device(device)
        self.kwargs = dict(kwargs)
        if num_depths:
            self.kwargs["num_depths"] = int(num_depths)

    @classmethod
    def from_options(cls, options: Dict[str, Any]) -> "PlaneSweepPredictor":
        return cls(options.get("device") or "cpu", options.get("num_depths"))

    def __call__(self, images: torch.Tensor, intrinsics: torch.Tensor, poses: torch.Tensor,
                 depth_range: torch.Tensor) -> Prediction:
        d = self.device
        with torch.inference_mode():
            out = self.fn(images.to(d), intrinsics.to(d), poses.to(d), depth_range.to(d), **self.kwargs)
        return _as_pair(out)
