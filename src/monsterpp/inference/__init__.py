"""Running a stereo model on pairs: :class:`Predictor` (a model bound to a runtime, called per pair), the steps
around the network (:mod:`~monsterpp.inference.steps`: prepare, run, finish), row strips under a memory budget
(:mod:`~monsterpp.inference.tiling`), the named result (:mod:`~monsterpp.inference.results`), host memory
(:mod:`~monsterpp.inference.hostmem`) and the one-shot :func:`predict` (:mod:`~monsterpp.inference.oneshot`)
(imports: runtimes, export, models, weights, parts, io, core).
"""

from monsterpp.inference.oneshot import clear_predictors, predict, shared_predictor
from monsterpp.inference.predictor import PassStats, Predictor, check_anytime, split_iters
from monsterpp.inference.results import StereoResult
from monsterpp.inference.steps import InputPadder, PreparedPair, finish_outputs, prepare_pair, run_network

__all__ = ["Predictor", "PassStats", "predict", "StereoResult", "InputPadder", "PreparedPair", "prepare_pair",
           "run_network", "finish_outputs", "clear_predictors", "shared_predictor", "check_anytime", "split_iters"]

#: Names of the one-shot module this package replaces that now live elsewhere -> their module.
_MOVED_NAMES = {"disparity_to_depth": "monsterpp.io.depth", "disparity_to_pointcloud": "monsterpp.io.depth"}


def __getattr__(name: str):
    target = _MOVED_NAMES.get(name)
    if target is None:
        raise AttributeError(f"module 'monsterpp.inference' has no attribute {name!r}")
    from importlib import import_module

    from monsterpp.core.compat import moved_warning

    moved_warning(f"monsterpp.inference.{name}", f"{target}.{name}")
    return getattr(import_module(target), name)
