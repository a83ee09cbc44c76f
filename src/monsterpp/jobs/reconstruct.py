"""MonSter++ MVS over a scene's reference views as a job: sharded by view under ``torchrun``, resumable, fused
once every rank is done (:func:`reconstruct_job`)."""

from __future__ import annotations

import os
from typing import Any, Callable, Optional, Sequence, Tuple

from monsterpp.core.types import PathLike
from monsterpp.jobs.base import Job
from monsterpp.jobs.shards import RunSummary

__all__ = ["reconstruct_job"]


def reconstruct_job(scene: Any, refs: Sequence[int], method: Any, out: PathLike, *, job: Optional[Job] = None,
                    options: Any = None, fusion: Any = None, on_view: Optional[Callable[[Any], None]] = None,
                    progress: Any = None) -> Tuple[RunSummary, Optional[Any]]:
    """MonSter++ MVS over the reference views ``refs`` of ``scene``, sharded by view and resumable: each rank
    writes its views (:func:`monsterpp.mvs.reconstruct.reconstruct`), then rank 0 fuses every view's written
    depth map (``fusion``: :class:`~monsterpp.mvs.fusion.FusionOptions`, or ``None``). Returns ``(every rank's
    counts, the fused cloud on rank 0 or None)``."""
    from monsterpp.mvs.reconstruct import MVSOptions, fuse_written_views, output_stems, reconstruct, view_complete

    job = job or Job()
    options = options or MVSOptions()
    out = os.fspath(out)
    try:
        stems = output_stems(scene)
        todo = job.select(refs, lambda i: view_complete(out, stems[i], options))
        result = reconstruct(scene, method, out, refs=todo, options=options, fusion=None, on_view=on_view,
                             progress=progress)
        job.summary.done += len(result.views)
        total = job.gather()  # every rank's views are written
        fused = None
        if fusion is not None and job.env.is_main:
            fused = fuse_written_views(scene, refs, out, fusion, options=options,
                                       multiple=int(getattr(method, "multiple", 32)))
        return total, fused
    finally:
        job.close()

