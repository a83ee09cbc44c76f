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

from . import runtimes as _runtimes  # noqa: F401  (torch-free: registers predict's runtimes by name)
from .core import compat as _compat
from .version import __version__

_compat.install()  # the modules' old import paths, for one release

#: Public name -> the module that defines it (imported on first access).
_LAZY = {
    "save_model": ".models.checkpoints",
    "MonsterConfig": ".core.config", "monster_config": ".core.config", "rt_config": ".core.config",
    "CheckpointError": ".core.errors", "InputError": ".core.errors", "MonsterError": ".core.errors",
    "convert_checkpoint": ".models.factory", "create_model": ".models.factory", "load_model": ".models.factory",
    "RELEASES": ".weights.catalogue", "model_config": ".weights.catalogue",
    "resolve_weights": ".weights",
    "predict": ".inference.oneshot", "disparity_to_depth": ".io.depth", "disparity_to_pointcloud": ".io.depth",
    "Predictor": ".inference.predictor", "Stream": ".stream",
}

#: Subpackages reachable as attributes after a bare ``import monsterpp`` (``monsterpp.weights.resolve_weights``).
_SUBMODULES = ("core", "models", "weights", "inference", "io", "stream", "jobs", "runtimes")


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        if name in _SUBMODULES:
            return import_module(f".{name}", __name__)
        old = f"{__name__}.{name}"
        if old in _compat.MOVED:  # an old top-level module, by attribute (``monsterpp.config.tiny_config``)
            return import_module(old)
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
