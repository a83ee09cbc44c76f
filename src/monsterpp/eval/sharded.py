"""``evaluate`` over several ranks (torchrun) or resumably: predictions per image first, then one scoring.

Each rank predicts its block of the split (:func:`monsterpp.shards.shard_range`) and keeps every image's
disparity and runtime in a :class:`~monsterpp.shards.ResultStore` folder (``--skip-existing`` keeps what
is there). When all ranks are done, rank 0 runs :func:`monsterpp.eval.evaluate.evaluate` over the whole
split in dataset order with the stored predictions in place of the predictor, so every metric
(pooled, per image, quantiles, regions) is computed by the same code on the same numbers as in one
process, and the submission files are written once.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Sequence, Tuple

from monsterpp.shards import ProcessGroup, ResultStore, RunSummary, shard_range

from .evaluate import BENCHMARKS, StereoFn, evaluate, resolve_benchmark, run_predictor

__all__ = ["evaluate_sharded"]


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
