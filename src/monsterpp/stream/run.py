"""Running a stream: source -> :class:`~monsterpp.stream.process.FrameProcessor` -> sinks.

:func:`run_stream` keeps the rules every source shares:

* **order and no loss** (recorded sources): frames are processed and written in the source's order; a frame
  that fails is reported (``keep_going``) or stops the run, naming it; on an error or Ctrl-C the results
  already computed are written, the frame in flight is not, and the sinks' markers say which frames are
  complete, so a resumed run redoes exactly the rest;
* **warm start**: a frame that directly follows the previous one (``index + 1``) starts from its disparity;
* **overlap** (``overlap=True``): a reader thread decodes the next frames and a writer thread encodes and
  writes the finished ones while the network runs, through queues of ``queue`` frames, in order (a live
  source is read when the network is ready, so only the writing overlaps).
"""

from __future__ import annotations

import queue as queue_mod
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.core.errors import InputError, MonsterError
from monsterpp.stream.frames import FrameResult, StereoFrame, frame_error_message

__all__ = ["StreamReport", "run_stream", "iter_results", "FRAME_ERRORS", "out_of_memory"]

#: What one frame may raise without being a bug: a bad input, an unreadable file, a value out of range, a
#: memory allocation that failed (an allocator's ``RuntimeError`` is turned into one: :func:`out_of_memory`).
FRAME_ERRORS = (MonsterError, OSError, ValueError, MemoryError)

#: What an allocator's error says (PyTorch's CPU and CUDA allocators, numpy, OpenVINO, onnxruntime).
_ALLOCATION_FAILURES = ("can't allocate memory", "cannot allocate memory", "out of memory", "failed to allocate",
                        "bad_alloc", "unable to allocate")


def out_of_memory(error: BaseException) -> Optional[MemoryError]:
    """``error`` as a :class:`MemoryError` naming what failed, when it is an allocation failure that its library
    raised as another type (a ``RuntimeError``); else ``None``."""
    if isinstance(error, MemoryError):
        return error
    text = " ".join(str(error).split())
    if isinstance(error, RuntimeError) and any(s in text.lower() for s in _ALLOCATION_FAILURES):
        return MemoryError(f"out of memory: {text[:300]}")
    return None
_END = object()


@dataclass
class StreamReport:
    """What :func:`run_stream` did: ``done`` frames, ``failed`` ``[(name, message)]``, ``dropped`` frames (live
    sources: overtaken by a newer one), and seconds spent ``reading`` (decoding), in the ``network`` (with the
    rectification, the checks and depth) and ``writing`` (encoding), and ``seconds`` in all."""

    done: int = 0
    failed: List[Tuple[str, str]] = field(default_factory=list)
    dropped: int = 0
    reading: float = 0.0
    network: float = 0.0
    writing: float = 0.0
    seconds: float = 0.0

    def fail(self, frame: StereoFrame, message: str) -> None:
        if all(name != frame.name for name, _ in self.failed):
            self.failed.append((frame.name, message))


class _Failures:
    """Records a frame's failure (or hands it to ``on_failure``), or raises it naming the frame (without
    ``keep_going``)."""

    def __init__(self, report: StreamReport, keep_going: bool,
                 on_failure: Optional[Callable[[StereoFrame, str], None]] = None) -> None:
        self.report, self.keep_going, self.on_failure = report, keep_going, on_failure

    def __call__(self, frame: StereoFrame, error: BaseException) -> None:
        message = frame_error_message(frame, error)
        if not self.keep_going:
            if isinstance(error, MemoryError):  # a frame's failure, said in one line like any other
                raise MonsterError(message) from None
            raise (error if message == str(error) else InputError(message)) from None
        if self.on_failure is not None:
            self.on_failure(frame, message)
        else:
            self.report.fail(frame, message)


def _load(frame: StereoFrame) -> StereoFrame:
    """Read ``frame``'s views; a frame that cannot be read keeps the reason as its ``error``."""
    if frame.error is None:
        try:
            frame.load()
        except FRAME_ERRORS as e:
            frame.error = e
    return frame


def _read_ahead(source: Iterable[StereoFrame], size: int, stop: threading.Event) -> Iterator[StereoFrame]:
    """``source``'s frames, decoded by a thread up to ``size`` frames ahead, in order; the thread's exception
    is raised where its frame would have been."""
    q: "queue_mod.Queue[Any]" = queue_mod.Queue(maxsize=size)

    def put(item: Any) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue_mod.Full:
                continue
        return False

    def work() -> None:
        try:
            for frame in source:
                if not put(_load(frame)):
                    return
            put(_END)
        except BaseException as e:  # handed to the consumer, which raises it in order
            put(e)

    thread = threading.Thread(target=work, name="monsterpp-read", daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join()


class _Writer:
    """Writes results to the sinks, in a thread (``overlap``) or at once; a write that fails goes to
    ``failed`` like any frame's failure (in the thread: raised by the next :meth:`put` or :meth:`finish`)."""

    def __init__(self, sinks: Sequence[Any], report: StreamReport, failed: _Failures, progress: Any,
                 overlap: bool, size: int) -> None:
        self.sinks, self.report, self.failed, self.progress = sinks, report, failed, progress
        self.error: Optional[BaseException] = None
        self.q: Optional["queue_mod.Queue[Any]"] = queue_mod.Queue(maxsize=size) if overlap else None
        self.thread = None
        if self.q is not None:
            self.thread = threading.Thread(target=self._work, name="monsterpp-write", daemon=True)
            self.thread.start()

    def _write(self, result: FrameResult) -> None:
        t0 = time.perf_counter()
        try:
            for sink in self.sinks:
                sink.write(result)
        except FRAME_ERRORS as e:
            self.failed(result.frame, e)
            return
        finally:
            self.report.writing += time.perf_counter() - t0
        self.report.done += 1
        if self.progress is not None:
            self.progress(self.report.done)

    def _work(self) -> None:
        assert self.q is not None
        while True:
            result = self.q.get()
            if result is _END:
                return
            if self.error is not None:
                continue  # the run stops: nothing after a failed write is written
            try:
                self._write(result)
            except BaseException as e:
                self.error = e

    def _check(self) -> None:
        if self.error is not None:
            error, self.error = self.error, None
            raise error

    def put(self, result: FrameResult) -> None:
        if self.q is None:
            self._write(result)
            return
        self._check()
        self.q.put(result)

    def finish(self) -> None:
        """Write what is queued (also when the run stops on an error or Ctrl-C), then raise a write's error."""
        if self.q is not None and self.thread is not None:
            self.q.put(_END)
            self.thread.join()
            self._check()


def _process(process: Callable[..., FrameResult], frame: StereoFrame, init: Optional[np.ndarray],
             any_error: bool) -> FrameResult:
    """``process(frame, init)``; with ``any_error`` an exception that is not an input error
    (:data:`FRAME_ERRORS`) becomes one, so that it is the frame's failure too."""
    try:
        return process(frame, init)
    except FRAME_ERRORS:
        raise
    except Exception as e:
        memory = out_of_memory(e)
        if memory is not None:
            raise memory from e
        if not any_error:
            raise
        raise MonsterError(f"{type(e).__name__}: {' '.join(str(e).split())}") from e


def iter_results(source: Iterable[StereoFrame], process: Callable[[StereoFrame, Optional[np.ndarray]], FrameResult],
                 *, warm_start: bool = False, keep_going: bool = False, report: Optional[StreamReport] = None,
                 overlap: bool = False, queue: int = 2,
                 on_failure: Optional[Callable[[StereoFrame, str], None]] = None,
                 any_error: bool = False) -> Iterator[FrameResult]:
    """The results of ``source``'s frames, in order (module docstring): the loop :func:`run_stream` writes
    from, for a caller that consumes the results itself. ``report`` (optional) collects the counts and
    times; ``keep_going``: record a failed frame there and go on (or, with ``on_failure``, hand it
    ``(frame, message)`` instead, as a long-running source does), else raise its error naming it;
    ``any_error``: every exception of a frame's processing is its failure, not only the input errors
    (:data:`FRAME_ERRORS`): a live node reports a pair that hits a bug and goes on."""
    report = StreamReport() if report is None else report
    failed = _Failures(report, keep_going, on_failure)
    stop = threading.Event()
    read_ahead = overlap and not getattr(source, "live", False)  # a live source's frames would go stale queued
    frames = _read_ahead(source, queue, stop) if read_ahead else iter(source)
    prev: Optional[np.ndarray] = None
    last = -2
    try:
        while True:
            t0 = time.perf_counter()
            frame = next(frames, None)
            if frame is None:
                return
            _load(frame)  # at once (read ahead: already done in the reader thread)
            t1 = time.perf_counter()
            report.reading += t1 - t0
            if frame.error is not None:
                failed(frame, frame.error)
                continue
            init = prev if warm_start and frame.index == last + 1 else None
            try:
                result = _process(process, frame, init, any_error)
            except FRAME_ERRORS as e:
                failed(frame, e)
                prev, last = None, -2
                continue
            finally:
                report.network += time.perf_counter() - t1
            prev, last = result.disparity, frame.index
            yield result
    finally:
        stop.set()
        if read_ahead:
            frames.close()  # type: ignore[attr-defined]  # joins the reader thread


def run_stream(source: Iterable[StereoFrame], process: Callable[[StereoFrame, Optional[np.ndarray]], FrameResult],
               sinks: Sequence[Any], *, warm_start: bool = False, keep_going: bool = False,
               progress: Optional[Callable[[int], None]] = None, overlap: bool = False, queue: int = 2,
               on_failure: Optional[Callable[[StereoFrame, str], None]] = None,
               any_error: bool = False, after: Optional[Callable[[FrameResult], None]] = None) -> StreamReport:
    """Run every frame of ``source`` through ``process`` (a :class:`~monsterpp.stream.process.FrameProcessor`)
    into ``sinks`` (module docstring). ``keep_going``: record a frame that fails (or hand it to
    ``on_failure``) and go on, else raise its error naming it (``any_error``: as for :func:`iter_results`);
    ``progress(n)`` hears after each frame written; ``after(result)``: called once a result is handed to the
    sinks, before the next frame (online adaptation). Sinks are closed after the last frame, or aborted when
    the run stops."""
    report = StreamReport()
    writer = _Writer(sinks, report, _Failures(report, keep_going, on_failure), progress, overlap, queue)
    t_start = time.perf_counter()
    ok = False
    try:
        for result in iter_results(source, process, warm_start=warm_start, keep_going=keep_going, report=report,
                                   overlap=overlap, queue=queue, on_failure=on_failure, any_error=any_error):
            writer.put(result)
            if after is not None:
                after(result)
        ok = True
    finally:
        try:
            writer.finish()
        except BaseException:
            ok = False
            raise
        finally:
            for sink in sinks:
                sink.close() if ok else sink.abort()
            report.seconds = time.perf_counter() - t_start
    return report
