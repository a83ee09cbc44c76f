"""The one place that turns ``--method`` into a multi-view depth predictor (``monsterpp mvs`` and
``monsterpp evaluate --dataset ddad|kitti_eigen`` both go through :func:`load_method`).

A predictor is a callable::

    predictor(images, intrinsics, poses, depth_range) -> (depth, confidence)
      images      (1, N, 3, H, W) float32 RGB in [0, 255], view 0 the reference
      intrinsics  (1, N, 3, 3), poses (1, N, 4, 4) world-to-camera, depth_range (1, 2)
      depth, confidence  (1, 1, H, W) tensors; confidence in [0, 1], higher = more reliable

with an attribute ``multiple`` (the harness resizes inputs so that H and W are multiples of it).
Methods: ``model`` (an MVS checkpoint through ``monsterpp.load_model`` and the model's forward
``(images, intrinsics, poses, depth_range, iters, test_mode=True, return_confidence=True)``),
``planesweep`` (the classical baseline ``monsterpp.volume.planesweep.plane_sweep_depth``),
names added with :func:`register_method`, or ``package.module:callable`` (a predictor, or a
class / factory called with the options dict).
"""

from __future__ import annotations

import importlib
import inspect
import os
from typing import Any, Callable, Dict, Optional, Tuple

import torch

from monsterpp.errors import CheckpointError, InputError, MonsterError

__all__ = ["ModelPredictor", "PlaneSweepPredictor", "METHODS", "register_method", "load_method", "Prediction"]

Prediction = Tuple[torch.Tensor, torch.Tensor]
Factory = Callable[[Dict[str, Any]], Callable[..., Prediction]]


def _device(name: Optional[str]) -> torch.device:
    if name in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError):
        raise InputError(f"unknown --device {name!r}; use auto, cpu, cuda or cuda:N") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"--device {name} was requested, but this PyTorch build sees no CUDA GPU")
    return dev


def _as_pair(out: Any) -> Prediction:
    depth, conf = out if isinstance(out, (tuple, list)) else (out, None)
    if conf is None:  # a method without a confidence: every pixel equally trusted
        conf = torch.ones_like(depth)
    return depth, conf


class ModelPredictor:
    """An MVS checkpoint (``monsterpp.load_model``), called through the forward contract."""

    multiple = 32

    def __init__(self, weights: str, device: Optional[str] = "cpu", iters: Optional[int] = None) -> None:
        from monsterpp.models.factory import load_model  # heavy import only when a model is wanted

        if not weights:
            raise InputError("--method model needs --weights PATH (an MVS checkpoint), or use --method planesweep")
        if not os.path.isfile(weights):
            raise FileNotFoundError(f"checkpoint not found: {weights}")
        self.device, self.iters = _device(device), iters
        self.model = load_model(weights, device=self.device)
        params = inspect.signature(self.model.forward).parameters
        if "poses" not in params or "intrinsics" not in params:
            raise CheckpointError(f"{weights} holds a stereo model ({type(self.model).__name__}), not the MVS model; "
                                  "use 'monsterpp predict' for rectified pairs")

    def __call__(self, images: torch.Tensor, intrinsics: torch.Tensor, poses: torch.Tensor,
                 depth_range: torch.Tensor) -> Prediction:
        d = self.device
        with torch.inference_mode():
            out = self.model(images.to(d), intrinsics.to(d), poses.to(d), depth_range.to(d), iters=self.iters,
                             test_mode=True, return_confidence=True)
        return _as_pair(out)


class PlaneSweepPredictor:
    """The classical plane-sweep baseline over the same log-depth hypotheses (``plane_sweep_depth``)."""

    multiple = 1

    def __init__(self, device: Optional[str] = "cpu", num_depths: Optional[int] = None, **kwargs: Any) -> None:
        try:
            from monsterpp.volume.planesweep import plane_sweep_depth
        except ImportError:
            raise MonsterError("--method planesweep needs monsterpp.volume.planesweep (the classical "
                               "plane-sweep baseline), which this installation does not have") from None
        self.fn, self.device = plane_sweep_depth, _device(device)
        self.kwargs = dict(kwargs)
        if num_depths:
            self.kwargs["num_depths"] = int(num_depths)

    def __call__(self, images: torch.Tensor, intrinsics: torch.Tensor, poses: torch.Tensor,
                 depth_range: torch.Tensor) -> Prediction:
        d = self.device
        with torch.inference_mode():
            out = self.fn(images.to(d), intrinsics.to(d), poses.to(d), depth_range.to(d), **self.kwargs)
        return _as_pair(out)


METHODS: Dict[str, Factory] = {
    "model": lambda o: ModelPredictor(o.get("weights") or "", o.get("device", "cpu"), o.get("iters")),
    "planesweep": lambda o: PlaneSweepPredictor(o.get("device", "cpu"), o.get("num_depths")),
}


def register_method(name: str, factory: Factory) -> None:
    """Make ``--method name`` available; ``factory(options)`` returns a predictor."""
    METHODS[name] = factory


def load_method(spec: str, options: Dict[str, Any]) -> Callable[..., Prediction]:
    """A predictor from a registered name or ``package.module:attr`` (options: weights, device, iters, num_depths)."""
    if spec in METHODS:
        return METHODS[spec](options)
    if ":" not in spec:
        raise InputError(f"unknown --method {spec!r}; use one of {', '.join(sorted(METHODS))} or package.module:callable")
    mod, attr = spec.split(":", 1)
    try:
        obj = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as e:
        raise InputError(f"--method {spec}: cannot load {attr!r} from {mod!r} ({e})") from None
    return obj(options) if isinstance(obj, type) else obj
