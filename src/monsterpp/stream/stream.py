""":class:`Stream`: source -> predictor -> sinks, the one pipeline every command and the Python API run."""

from __future__ import annotations

from typing import Any, Callable, Iterable, Iterator, Optional, Sequence, Union

from monsterpp.stream.frames import FrameResult, StereoFrame
from monsterpp.stream.options import ExtraOptions, Geometry, resolve_geometry
from monsterpp.stream.process import FrameProcessor, bind_predictor
from monsterpp.stream.run import StreamReport, iter_results, run_stream

__all__ = ["Stream"]


class Stream:
    """Frames of a ``source`` through a predictor into ``sinks``::

        import monsterpp
        from monsterpp.stream import ExtraOptions, FileSink, PairFiles
        from monsterpp.io.inputs import pair_inputs

        stream = monsterpp.Stream(PairFiles(pair_inputs("left/", "right/")), "default", [FileSink("out")],
                                  options=ExtraOptions(focal=720.0, baseline=0.12), runtime="openvino")
        report = stream.run()                 # every pair's NAME.pfm, .png, _color.png, _depth.*, .ply
        for result in stream:                 # or consume the FrameResults yourself (sinks unused)
            print(result.frame.name, result.disparity.mean())

    ``source``: a :class:`~monsterpp.stream.sources.Source` (image files, videos, bags, arrays, a live camera) or
    any iterable of :class:`~monsterpp.stream.frames.StereoFrame`; ``predictor``: a model, a weights file or
    release name, or a bound :class:`monsterpp.Predictor` (``predictor_kw``: ``runtime``, ``device``,
    ``precision``, ``max_disp``, ``strip_rows``, ``threads`` build one); ``sinks``: where results go
    (:mod:`monsterpp.stream.sinks`).

    ``options``: what is computed beside the disparity (:class:`~monsterpp.stream.options.ExtraOptions`);
    ``geometry``: the run's, by default from the options or the source's own (a bag's ``camera_info``,
    :func:`~monsterpp.stream.options.resolve_geometry`); ``confidence``: compute the confidence although no
    option writes it. ``iters``, ``max_memory``, ``until``, ``time_budget``: per frame
    (:class:`monsterpp.Predictor`). ``warm_start``: a frame directly following the previous one starts from
    its disparity; ``keep_going``: a frame that fails is reported in the :class:`StreamReport` (or handed to
    ``on_failure(frame, message)``) and the run goes on (else it raises, naming the frame); ``any_error``: with
    ``keep_going``, any exception of a frame's processing is that frame's failure, not only an input error (a
    long-running node reports a pair that hits a bug and goes on); ``scale``: shrink
    the views by this factor before the network (:class:`~monsterpp.stream.process.FrameProcessor`); ``overlap``: decode and encode in threads while the network
    runs (queues of ``queue`` frames); ``"auto"`` overlaps when the network runs off the CPU (a GPU), since
    on the CPU the threads compete with the network for the same cores (docs: performance, "Reading and
    writing beside the network"). ``adapt``: an adapter that trains the predictor's model as frames pass
    (:class:`monsterpp.train.online.OnlineAdapter`; eager runtime only), observing each result once the sinks
    have it and saving its weights when the run ends. The delivery rules are :mod:`monsterpp.stream.run`'s."""

    def __init__(self, source: Iterable[StereoFrame], predictor: Any, sinks: Sequence[Any] = (), *,
                 options: ExtraOptions = ExtraOptions(), geometry: Optional[Geometry] = None,
                 confidence: bool = False, iters: Optional[int] = None,
                 max_memory: Optional[Union[int, str]] = None, until: Optional[float] = None,
                 time_budget: Optional[float] = None, warm_start: bool = False, keep_going: bool = False,
                 on_failure: Optional[Callable[[StereoFrame, str], None]] = None, any_error: bool = False,
                 scale: float = 1.0, overlap: Union[bool, str] = "auto", queue: int = 2, adapt: Any = None,
                 **predictor_kw: Any) -> None:
        from monsterpp.inference.predictor import Predictor, split_iters

        self.source, self.sinks, self.options = source, list(sinks), options
        self.geometry = geometry if geometry is not None else resolve_geometry(options, getattr(source, "geometry",
                                                                                                None))
        # A bound predictor takes the count per call (and refuses it where its schedule is fixed).
        bound, per_call = (None, iters) if isinstance(predictor, Predictor) else split_iters(predictor, iters)
        if bound is not None:
            predictor_kw["iters"] = bound
        self.predictor = bind_predictor(predictor, **predictor_kw)
        self.processor = FrameProcessor(self.predictor, self.geometry, options, confidence=confidence,
                                        iters=per_call, max_memory=max_memory, until=until, time_budget=time_budget,
                                        scale=scale)
        if overlap == "auto":
            overlap = _network_off_the_cpu(self.predictor)
        self.warm_start, self.keep_going, self.overlap, self.queue = warm_start, keep_going, bool(overlap), queue
        self.on_failure, self.any_error = on_failure, bool(any_error)
        self.adapt = None if adapt is None else adapt.attach(self.predictor)
        self.report = StreamReport()

    def run(self, progress: Optional[Callable[[int], None]] = None) -> StreamReport:
        """Every frame into the sinks (closed at the end, aborted when the run stops); ``progress(n)`` hears
        after each frame written."""
        try:
            self.report = run_stream(self.source, self.processor, self.sinks, warm_start=self.warm_start,
                                     keep_going=self.keep_going, progress=progress, overlap=self.overlap,
                                     queue=self.queue, on_failure=self.on_failure, any_error=self.any_error,
                                     after=None if self.adapt is None else self.adapt.observe)
        finally:
            if self.adapt is not None:
                self.adapt.close()  # the adapted weights saved, also when the run stops on Ctrl-C or an error
        return self.report

    def __iter__(self) -> Iterator[FrameResult]:
        """The :class:`~monsterpp.stream.frames.FrameResult` of every frame, in order (the sinks are not used);
        counts and times go to :attr:`report`."""
        self.report = StreamReport()
        results = iter_results(self.source, self.processor, warm_start=self.warm_start, keep_going=self.keep_going,
                               report=self.report, overlap=self.overlap, queue=self.queue,
                               on_failure=self.on_failure, any_error=self.any_error)
        return results if self.adapt is None else self._adapting(results)

    def _adapting(self, results: Iterator[FrameResult]) -> Iterator[FrameResult]:
        """``results``, the adapter observing each once the caller has taken it (it asks for the next)."""
        try:
            for result in results:
                yield result
                self.adapt.observe(result)
        finally:
            self.adapt.close()


def _network_off_the_cpu(predictor: Any) -> bool:
    """Whether the predictor's network runs on another device than the CPU (its model's parameters' device,
    for eager PyTorch; the graph runtimes here run on the CPU)."""
    if getattr(predictor.runtime, "exported", False):
        return False
    try:
        return next(predictor.model.parameters()).device.type != "cpu"
    except (StopIteration, AttributeError):
        return False
