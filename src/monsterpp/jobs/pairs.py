"""Image pairs on disk in, disparity files out: what ``monsterpp predict --left ... --right ...`` runs, as a
:mod:`monsterpp.stream` of :class:`~monsterpp.stream.PairFiles` into a :class:`~monsterpp.stream.FileSink`.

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
from monsterpp.stream.run import StreamReport
from monsterpp.stream.writers import DISPARITY_SUFFIXES, write_disparity

__all__ = ["PairsJob", "DISPARITY_SUFFIXES", "check_no_overwrite", "predict_pair_files", "pair_sink", "write_disparity",
           "pair_complete"]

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


def pair_sink(out: PathLike, options: ExtraOptions = ExtraOptions(), *, color: bool = True,
              save_npy: bool = False) -> Tuple[Any, Any]:
    """``(geometry, FileSink)`` of a pairs run into ``out``: the geometry the options give (image files carry
    none) and the files of ``monsterpp predict``, each image coloured on its own scale."""
    from monsterpp.stream.options import resolve_geometry
    from monsterpp.stream.sinks import FileSink

    geometry = resolve_geometry(options)
    return geometry, FileSink(out, options, geometry, color=color, save_npy=save_npy, color_scale="frame")


def predict_pair_files(model: Any, pairs: Sequence[Pair], out: PathLike, *, options: ExtraOptions = ExtraOptions(),
                       color: bool = True, save_npy: bool = False,
                       progress: Optional[Callable[[int], None]] = None,
                       keep_going: bool = False, overlap: Union[bool, str] = "auto", **predict_kw: Any) -> StreamReport:
    """Run ``model`` (a model or a bound :class:`monsterpp.Predictor`) on every pair and write its files
    (module docstring); returns the :class:`~monsterpp.stream.StreamReport` (``done``, ``failed``).

    ``predict_kw``: ``runtime``, ``device``, ``precision``, ``iters``, ``max_disp``, ``strip_rows``,
    ``max_memory``, ``until``, ``time_budget`` (:class:`~monsterpp.stream.Stream`). ``progress(n)``
    hears after each pair written. An error about one pair is raised naming both of its
    files; with ``keep_going`` it is recorded in the report and the run goes on. ``overlap``: read and write
    in threads while the network runs (``"auto"``: when it runs on a GPU; :class:`monsterpp.stream.Stream`)."""
    from monsterpp.stream.sources import PairFiles
    from monsterpp.stream.stream import Stream

    geometry, sink = pair_sink(out, options, color=color, save_npy=save_npy)
    check_no_overwrite(pairs, out, sink.suffixes)
    return Stream(PairFiles(pairs), model, [sink], options=options, geometry=geometry, keep_going=keep_going,
                  overlap=overlap, **predict_kw).run(progress)


class PairsJob:
    """Image pairs (``left``/``right``: files, folders or globs, :func:`monsterpp.io.inputs.pair_inputs`) into
    the files of ``monsterpp predict`` under ``out`` (:func:`monsterpp.jobs.pairs.predict_pair_files`), sharded and
    resumable. The pairs are found and the outputs checked against the inputs when it is built."""

    def __init__(self, left: PathLike, right: PathLike, out: PathLike, *, options: ExtraOptions = ExtraOptions(),
                 color: bool = True, save_npy: bool = False, job: JobOptions = JobOptions(),
                 env: Optional[ShardEnv] = None) -> None:
        from monsterpp.io.inputs import pair_inputs

        self.out, self.options, self.color, self.save_npy = os.fspath(out), options, color, save_npy
        _, sink = pair_sink(out, options, color=color, save_npy=save_npy)  # checks the options
        self.pairs = pair_inputs(os.fspath(left), os.fspath(right))
        check_no_overwrite(self.pairs, out, sink.suffixes)
        self.job = Job(job, env)
        self.todo = self.job.select(self.pairs, lambda pair: pair_complete(self.out, pair[0]))

    def run(self, model: Any, *, progress: Optional[Callable[[int], None]] = None, overlap: Union[bool, str] = "auto",
            **predict_kw: Any) -> JobResult:
        """Run this rank's pairs with ``model`` (a model, a weights file or name, or a bound Predictor;
        ``predict_kw`` as for :func:`monsterpp.jobs.pairs.predict_pair_files`), gather every rank's counts."""
        try:
            report = predict_pair_files(model, self.todo, self.out, options=self.options, color=self.color,
                                        save_npy=self.save_npy, progress=progress,
                                        keep_going=self.job.options.continues, overlap=overlap, **predict_kw)
            return JobResult(gather_report(self.job, report), report, self.job.env.is_main)
        finally:
            self.job.close()

