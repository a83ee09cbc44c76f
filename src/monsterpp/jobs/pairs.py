"""Image pairs on disk in, disparity files out: :class:`PairsJob`, what ``monsterpp predict --left ... --right
...`` runs, a :class:`~monsterpp.stream.Stream` of :class:`~monsterpp.stream.PairFiles` into a
:class:`~monsterpp.stream.FileSink`, sharded under torchrun and resumable.

For each pair ``(name, left, right)`` (from :func:`monsterpp.io.inputs.pair_inputs`) it writes, under
``out``: ``NAME.pfm`` (float32 disparity), ``NAME.png`` (16-bit, disparity x 256, the KITTI convention),
``NAME_color.png`` (unless ``color=False``), ``NAME.npy`` (with ``save_npy``), and whatever the
:class:`~monsterpp.stream.ExtraOptions` of the run ask for (confidence, depth, point clouds, rectified
views, the monocular maps). Every file is written atomically, and ``NAME.pfm`` last, so it marks a complete
pair (:func:`pair_complete`, for ``skip_existing``).
"""

from __future__ import annotations

import os
from typing import Any, Callable, Optional, Sequence, Tuple, Union

from monsterpp.core.distributed import ShardEnv
from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike
from monsterpp.jobs.base import Job, JobOptions, JobResult, gather_report
from monsterpp.stream.options import ExtraOptions

__all__ = ["PairsJob", "check_no_overwrite", "pair_complete"]

Pair = Tuple[str, str, str]


def check_no_overwrite(pairs: Sequence[Pair], out: PathLike, suffixes: Sequence[str]) -> None:
    """Refuse a run whose outputs would replace one of its input images (before anything is computed)."""
    inputs = {os.path.abspath(p) for _, lp, rp in pairs for p in (lp, rp)}
    for name, _, _ in pairs:
        for suffix in suffixes:
            target = os.path.abspath(os.path.join(os.fspath(out), name + suffix))
            if target in inputs:
                raise InputError(f"writing {target} would overwrite an input image; choose another `out`")


def pair_complete(out: PathLike, name: str) -> bool:
    """Whether the pair ``name`` under ``out`` is complete: its ``NAME.pfm``, written last, exists."""
    return os.path.isfile(os.path.join(os.fspath(out), name + ".pfm"))


class PairsJob:
    """Image pairs (``left``/``right``: files, folders or globs, :func:`monsterpp.io.inputs.pair_inputs`) into
    the files of ``monsterpp predict`` under ``out`` (module docstring), sharded and resumable.

    ``options``: what is computed beside the disparity; ``color``/``save_npy``: the colour PNG / ``.npy``;
    ``job``: resuming and failures (:class:`~monsterpp.jobs.base.JobOptions`); ``env``: this rank (default:
    torchrun's environment). The options are checked, the pairs found and the outputs checked against the
    inputs when it is built (:meth:`for_pairs`: given pairs instead of paths)."""

    def __init__(self, left: PathLike, right: PathLike, out: PathLike, *, options: ExtraOptions = ExtraOptions(),
                 color: bool = True, save_npy: bool = False, job: JobOptions = JobOptions(),
                 env: Optional[ShardEnv] = None) -> None:
        from monsterpp.io.inputs import pair_inputs

        self._outputs(out, options, color, save_npy)  # the options are checked before any folder is listed
        self._take(pair_inputs(os.fspath(left), os.fspath(right)), job, env)

    @classmethod
    def for_pairs(cls, pairs: Sequence[Pair], out: PathLike, *, options: ExtraOptions = ExtraOptions(),
                  color: bool = True, save_npy: bool = False, job: JobOptions = JobOptions(),
                  env: Optional[ShardEnv] = None) -> "PairsJob":
        """The job of ``pairs`` ``[(name, left path, right path)]`` as they are."""
        self = cls.__new__(cls)
        self._outputs(out, options, color, save_npy)
        self._take(pairs, job, env)
        return self

    def _outputs(self, out: PathLike, options: ExtraOptions, color: bool, save_npy: bool) -> None:
        from monsterpp.stream.options import resolve_geometry
        from monsterpp.stream.sinks import FileSink

        self.out, self.options, self.color, self.save_npy = os.fspath(out), options, color, save_npy
        self.geometry = resolve_geometry(options)  # image files carry none
        self.sink = FileSink(out, options, self.geometry, color=color, save_npy=save_npy, color_scale="frame")

    def _take(self, pairs: Sequence[Pair], job: JobOptions, env: Optional[ShardEnv]) -> None:
        self.pairs = list(pairs)
        check_no_overwrite(self.pairs, self.out, self.sink.suffixes)
        self.job = Job(job, env)
        self.todo = self.job.select(self.pairs, lambda pair: pair_complete(self.out, pair[0]))

    def run(self, model: Any, *, progress: Optional[Callable[[int], None]] = None, overlap: Union[bool, str] = "auto",
            **stream_kw: Any) -> JobResult:
        """Run this rank's pairs with ``model`` (a model, a weights file or name, or a bound
        :class:`monsterpp.Predictor`) and gather every rank's counts. ``stream_kw``: the per-frame options
        (``max_memory``, ``until``, ``time_budget``, ``iters``) and, for a model, what binds it (``runtime``,
        ``device``, ``precision``, ``max_disp``, ``strip_rows``: :class:`~monsterpp.stream.Stream`).
        ``progress(n)`` hears after each pair written. An error about one pair names both of its files;
        with ``keep_going`` (or ``skip_existing``) it is recorded and the run goes on. ``overlap``: read and
        write in threads while the network runs (``"auto"``: when it runs on a GPU)."""
        from monsterpp.stream.sources import PairFiles
        from monsterpp.stream.stream import Stream

        try:
            stream = Stream(PairFiles(self.todo), model, [self.sink], options=self.options, geometry=self.geometry,
                            keep_going=self.job.options.continues, overlap=overlap, **stream_kw)
            report = stream.run(progress)
            return JobResult(gather_report(self.job, report), report, self.job.env.is_main)
        finally:
            self.job.close()
