"""Running a stereo model on pairs: the bound predictor, the steps around the network, strips, results.

Imports: runtimes, models, weights, mono, io, core.

* :mod:`~monsterpp.inference.predictor`: :class:`Predictor`, a model bound to a runtime and called per pair;
* :mod:`~monsterpp.inference.build`: :func:`~monsterpp.inference.build.open_predictor`, a predictor from names
  (the command line's and the ROS 2 node's one path);
* :mod:`~monsterpp.inference.steps`: prepare (read, check, pad), run (one pass or strips), finish (crop);
* :mod:`~monsterpp.inference.tiling`: row strips under a memory budget;
* :mod:`~monsterpp.inference.results`: :class:`StereoResult` and the monocular maps;
* :mod:`~monsterpp.inference.hostmem`: the host allocator's retention under a memory budget;
* :mod:`~monsterpp.inference.oneshot`: the one-shot :func:`predict`.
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
