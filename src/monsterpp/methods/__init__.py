"""Evaluation methods: what ``--method`` names, for the stereo benchmarks and for multi-view depth.

Imports: inference, models, volume, core.

A method is a *predictor*: a callable, with capabilities declared as attributes (see :class:`Method`).

* stereo (``monsterpp evaluate`` on a stereo benchmark): ``predictor(left, right) -> disparity``,
  uint8 ``(H, W, 3)`` RGB views in, float32 ``(H, W)`` left disparity out, ``inf`` where it makes no
  estimate; with ``uses_ndisp`` it is called with ``ndisp=`` (the sample's calibrated search range).
* multi-view (``monsterpp mvs``, ``monsterpp evaluate --dataset ddad|kitti_eigen``):
  ``predictor(images, intrinsics, poses, depth_range) -> (depth, confidence)``: ``images
  (1, N, 3, H, W)`` float32 RGB in [0, 255] (view 0 the reference), ``intrinsics (1, N, 3, 3)``,
  world-to-camera ``poses (1, N, 4, 4)``, ``depth_range (1, 2)``; ``depth`` and ``confidence`` are
  ``(1, 1, H, W)`` tensors, confidence in [0, 1]. The harness resizes the views to multiples of
  ``multiple``.

Methods are found by :func:`load_method` in :data:`STEREO_METHODS` / :data:`MVS_METHODS` (factories
``factory(options) -> predictor``; add one with ``register``), or given as ``package.module:NAME``,
the plug-in form: ``NAME`` is a predictor (used as it is) or a class, which is constructed with the
options dict when its constructor takes an argument and with none otherwise. ``options`` holds
``weights``, ``device``, ``iters``, ``max_disp``, ``num_depths`` (``None`` where not given) and
``loader``, the function that loads a checkpoint (default :func:`monsterpp.load_model`).
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any, Callable, Dict

from monsterpp.core.errors import InputError
from monsterpp.core.registry import Registry

from .base import Method, construct_plugin
from .mvs import MVSModelPredictor, PlaneSweepPredictor
from .stereo import ModelPredictor, SGBMPredictor

__all__ = ["Method", "ModelPredictor", "SGBMPredictor", "MVSModelPredictor", "PlaneSweepPredictor",
           "STEREO_METHODS", "MVS_METHODS", "METHODS", "load_method"]

Factory = Callable[[Dict[str, Any]], Callable[..., Any]]

STEREO_METHODS: Registry[Factory] = Registry("stereo method", error=InputError)
STEREO_METHODS.register("model", ModelPredictor.from_options)
STEREO_METHODS.register("sgbm", SGBMPredictor.from_options)

MVS_METHODS: Registry[Factory] = Registry("multi-view method", error=InputError)
MVS_METHODS.register("model", MVSModelPredictor.from_options)
MVS_METHODS.register("planesweep", PlaneSweepPredictor.from_options)

#: The method registry of each task.
METHODS: Dict[str, Registry[Factory]] = {"stereo": STEREO_METHODS, "mvs": MVS_METHODS}


def load_method(spec: str, options: Dict[str, Any], *, task: str = "stereo") -> Callable[..., Any]:
    """The predictor ``spec`` names for ``task`` (``"stereo"`` or ``"mvs"``): a registered name or the
    plug-in form ``package.module:NAME`` (module docstring). Errors name the ``method`` argument."""
    if task not in METHODS:
        raise InputError(f"unknown task {task!r}; known: {', '.join(METHODS)}")
    registry = METHODS[task]
    options = dict(options)
    if spec in registry:
        return registry.get(spec)(options)
    if ":" not in spec:
        raise InputError(f"unknown `method` {spec!r}; use one of {', '.join(registry.names())} or "
                         "package.module:callable")
    mod, attr = spec.split(":", 1)
    try:
        obj = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as e:
        raise InputError(f"`method` {spec}: cannot load {attr!r} from {mod!r} ({e})") from None
    return construct_plugin(obj, options)


def __getattr__(name: str) -> Any:
    if name == "Predictor":  # deprecated: the name now means monsterpp.Predictor, a model bound to a runtime
        warnings.warn("monsterpp.methods.Predictor is monsterpp.methods.Method; the old name will be removed",
                      DeprecationWarning, stacklevel=2)
        return Method
    raise AttributeError(f"module 'monsterpp.methods' has no attribute {name!r}")
