"""A stereo benchmark as a job: over several ranks (torchrun) or resumably, predictions per image first, then one
scoring (:func:`evaluate_job`).

Each rank predicts its block of the split (:func:`monsterpp.jobs.shards.shard_range`) and keeps every image's
disparity and runtime in a :class:`~monsterpp.jobs.shards.ResultStore` folder (``--skip-existing`` keeps what
is there). When all ranks are done, rank 0 runs :func:`monsterpp.eval.evaluate.evaluate` over the whole
split in dataset order with the stored predictions in place of the predictor, so every metric
(pooled, per image, quantiles, regions) is computed by the same code on the same numbers as in one
process, and the submission files are written once.
"""

from __future__ import annotations

import os
from typing import Any, Dict, Optional, Sequence, Tuple

from monsterpp.core.distributed import ProcessGroup
from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike
from monsterpp.eval.evaluate import BENCHMARKS, StereoFn, evaluate, resolve_benchmark, run_predictor
from monsterpp.jobs.base import Job
from monsterpp.jobs.shards import ResultStore, RunSummary, shard_range

__all__ = ["evaluate_job", "evaluate_sharded"]


def evaluate_sharded(predictor: StereoFn, benchmark: str, root: str, *, store: ResultStore, group: ProcessGroup,
                     split: Optional[str] = None, protocol: str = "official", max_samples: Optional[int] = None,
                     skip_existing: bool = False, progress: bool = True, submission_dir: Optional[str] = None,
                     regions: Sequence[str] = (), distance_split: float = 20.0
                     ) -> Tuple[Optional[Dict[str, Any]], RunSummary]:
    """This rank's predictions into ``store``, then (rank 0) the result of :func:`evaluate` over all of
    them; returns ``(result or None on the other ranks, this rank's summary)``."""
    from tqdm import tqdm

    key = resolve_benchmark(benchmark)
    bm = BENCHMARKS[key]
    if protocol not in bm.scorers:
        raise ValueError(f"{key} has protocols {', '.join(bm.scorers)}, not {protocol!r}")
    ds = bm.dataset(root, split, protocol)
    n = len(ds) if max_samples is None else min(len(ds), max_samples)
    env = group.env
    summary = RunSummary()
    mine = shard_range(n, env.rank, env.world_size)
    for i in tqdm(mine, desc=f"{key}/{protocol} rank {env.rank}", unit="pair", disable=not progress):
        if skip_existing and store.has(i):
            summary.skipped += 1
            continue
        s = ds[i]
        pred, dt = run_predictor(predictor, s)
        store.save(i, s["meta"]["name"], pred, dt)
        summary.done += 1
    group.barrier()
    if not env.is_main:
        return None, summary
    result = evaluate(predictor, key, root, split=split, protocol=protocol, max_samples=max_samples, progress=False,
                      submission_dir=submission_dir, regions=regions, distance_split=distance_split,
                      predictions=lambda i, s: store.load(i, s["meta"]["name"]))
    return result, summary


def evaluate_job(method: Any, dataset: str, root: PathLike, *, job: Optional[Job] = None,
                 work_dir: Optional[PathLike] = None, out: Optional[PathLike] = None, **evaluate_kw: Any
                 ) -> Tuple[Optional[dict], RunSummary, Optional[str]]:
    """One stereo benchmark, sharded and resumable: each rank predicts its block of the images into a work
    folder (``work_dir``; default ``OUT.parts`` beside ``out``, else a temporary folder removed at the end),
    and rank 0 scores all of them (:func:`monsterpp.jobs.evaluate.evaluate_sharded`). Without sharding,
    ``skip_existing`` or ``work_dir`` it is :func:`monsterpp.eval.evaluate.evaluate` in one process.

    ``method``: a stereo method (``(left, right) -> disparity``); ``evaluate_kw``: ``split``, ``protocol``,
    ``max_samples``, ``progress``, ``submission_dir``, ``regions``, ``distance_split``. Returns ``(result or
    None on ranks other than 0, every rank's counts, the folder that keeps the predictions or None)``."""
    import shutil
    import tempfile

    from monsterpp.eval.evaluate import evaluate

    job = job or Job()
    skip = job.options.skip_existing
    if not (job.reports or work_dir):
        job.close()
        return evaluate(method, dataset, os.fspath(root), **evaluate_kw), RunSummary(), None
    folder, temporary = (None if work_dir is None else os.fspath(work_dir)), False
    if folder is None and out:
        folder = os.path.abspath(os.fspath(out)) + ".parts"
    if folder is None:
        if skip:
            raise InputError("`skip_existing` keeps per-image predictions: give `work_dir` DIR (or `out` JSON)")
        made = tempfile.mkdtemp(prefix="monsterpp-eval-") if job.env.is_main else None  # one machine: all ranks see it
        folder, temporary = job.group.broadcast(made), True
    try:
        result, mine = evaluate_sharded(method, dataset, os.fspath(root), store=ResultStore(folder), group=job.group,
                                        skip_existing=skip, **evaluate_kw)
        job.summary = mine
        total = job.gather()
    finally:
        job.close()
    if result is None:
        return None, total, None
    if (temporary or not (skip or work_dir)) and os.path.isdir(folder):
        shutil.rmtree(folder, ignore_errors=True)
    return result, total, (None if temporary or not os.path.isdir(folder) else folder)

