"""Jobs: streams over many items, sharded by rank under ``torchrun``, resumable, with a summary.

Imports: stream, eval, mvs, io, core.

* :mod:`~monsterpp.jobs.base`: :class:`JobOptions`, :class:`Job`, :class:`JobResult`;
* :mod:`~monsterpp.jobs.pairs`: :class:`PairsJob`, image pairs into files;
* :mod:`~monsterpp.jobs.bags`: :class:`BagJob`, a ROS bag's pairs into files or a new bag;
* :mod:`~monsterpp.jobs.video`: :func:`predict_video`, a stereo recording into a colour video;
* :mod:`~monsterpp.jobs.evaluate`: :func:`evaluate_job`, a benchmark predicted by every rank, scored once;
* :mod:`~monsterpp.jobs.reconstruct`: :func:`reconstruct_job`, MonSter++ MVS over a scene's views;
* :mod:`~monsterpp.jobs.shards`: each rank's block of the items, the counts, the per-item result store.

::

    from monsterpp.jobs import BagJob, JobOptions, PairsJob
    from monsterpp.stream import ExtraOptions

    job = PairsJob("left/", "right/", "out", options=ExtraOptions(confidence=True),
                   job=JobOptions(skip_existing=True))          # complete pairs of an earlier run are kept
    result = job.run("default", runtime="openvino")              # a model, a weights name or a Predictor
    print(result.summary.line("pair"))                           # done 3, skipped 2 (complete already), ...
"""

from importlib import import_module
from typing import Any

#: Public name -> the module of this package that defines it (imported on first use).
_LAZY = {
    "JobOptions": "base", "Job": "base", "JobResult": "base",
    "PairsJob": "pairs", "BagJob": "bags", "BagOutputOptions": "bags",
    "predict_video": "video", "iter_disparities": "video", "VideoResult": "video",
    "evaluate_job": "evaluate", "reconstruct_job": "reconstruct",
    "RunSummary": "shards", "ResultStore": "shards",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'monsterpp.jobs' has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{module}"), name)


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
