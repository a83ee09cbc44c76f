"""MonSter++: stereo matching with monocular depth priors.

Public API::

    model = monsterpp.load_model("default")                    # the embedded model; no network
    model = monsterpp.load_model("Mix_all_large")              # a release by name: downloaded once, cached
    model = monsterpp.load_model("path/to/file.pth")           # official .pth or our .safetensors
    disp = monsterpp.predict(model, left_rgb, right_rgb)        # (H, W) float32 disparity in px
    predictor = monsterpp.Predictor(model, runtime="openvino")  # bound once, called per pair
    result = predictor(left_rgb, right_rgb, iters=8)            # StereoResult: disparity, iterations, ...
    monsterpp.Stream(source, predictor, sinks).run()            # frames -> predictor -> files, video, bag

Every public name is loaded on first use (PEP 562), so that ``import monsterpp`` imports neither torch
nor PIL: a deployment image with only numpy and a runtime (:mod:`monsterpp.runtimes.deployed`) can
use the package without them. The execution runtimes (:mod:`monsterpp.runtimes`, also torch-free at
import) are registered here, so that ``predict(..., runtime="openvino")`` knows every name.
"""

from importlib import import_module
from typing import Any

from .version import __version__
from . import runtimes as _runtimes  # noqa: F401  (torch-free: registers predict's runtimes by name)

#: Public name -> the module that defines it (imported on first access).
_LAZY = {
    "save_model": ".checkpoints",
    "MonsterConfig": ".config", "monster_config": ".config", "rt_config": ".config",
    "CheckpointError": ".errors", "InputError": ".errors", "MonsterError": ".errors",
    "convert_checkpoint": ".models.factory", "create_model": ".models.factory", "load_model": ".models.factory",
    "RELEASES": ".weights.catalogue", "model_config": ".weights.catalogue",
    "resolve_weights": ".weights",
    "predict": ".inference", "disparity_to_depth": ".inference", "disparity_to_pointcloud": ".inference",
    "Predictor": ".predictor", "Stream": ".stream",
}

#: The submodules that ``import monsterpp`` used to import eagerly (still reachable as attributes).
_SUBMODULES = ("checkpoints", "config", "errors", "models", "registry", "weights", "inference")


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        if name in _SUBMODULES:  # ``monsterpp.weights`` etc. after a bare ``import monsterpp``, as before
            return import_module(f".{name}", __name__)
        raise AttributeError(f"module 'monsterpp' has no attribute {name!r}")
    value = getattr(import_module(module, __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "__version__", "CheckpointError", "InputError", "MonsterError", "MonsterConfig", "RELEASES", "convert_checkpoint",
    "create_model", "load_model", "model_config", "monster_config", "predict", "Predictor", "resolve_weights",
    "rt_config", "save_model", "Stream",
]
