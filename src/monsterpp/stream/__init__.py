"""One pipeline for every input: **source -> predictor -> sinks**.

Imports: inference, runtimes, rig, io, core.

A source yields :class:`StereoFrame` s (image pairs, folders and globs: :class:`PairFiles`; videos and image
sequences: :class:`VideoFrames`; ROS bags: :class:`BagFrames`; arrays and the app's uploads:
:class:`ArrayFrames`; a live camera: :class:`~monsterpp.stream.live.CameraFrames`). A
:class:`FrameProcessor` does what every frame needs (sizes, rectification, pair checks, the network with a
warm start, confidence, the monocular maps, depth), and sinks write the results (:class:`FileSink`,
:class:`VideoSink`, :class:`BagSink`). :class:`Stream` puts them together; :func:`run_stream` keeps the
delivery rules::

    import monsterpp
    from monsterpp.stream import FileSink, PairFiles
    from monsterpp.io.inputs import pair_inputs

    report = monsterpp.Stream(PairFiles(pair_inputs("left/", "right/")), "default", [FileSink("out")]).run()

:mod:`monsterpp.jobs` runs the same with sharding under torchrun, resume and the summary.
"""

from monsterpp.stream.frames import FrameResult, StereoFrame
from monsterpp.stream.options import ExtraOptions, Geometry, SourceGeometry, resolve_geometry
from monsterpp.stream.process import FrameProcessor, bind_predictor
from monsterpp.stream.run import StreamReport, iter_results, run_stream
from monsterpp.stream.sinks import BagSink, ColorScale, FileSink, Sink, VideoSink, fixed_disparity_range
from monsterpp.stream.sources import ArrayFrames, BagFrames, PairFiles, Source, VideoFrames
from monsterpp.stream.stream import Stream

__all__ = ["Stream", "StereoFrame", "FrameResult", "ExtraOptions", "Geometry", "SourceGeometry", "resolve_geometry",
           "FrameProcessor", "bind_predictor", "StreamReport", "run_stream", "iter_results", "Sink", "FileSink", "VideoSink", "BagSink", "ColorScale",
           "fixed_disparity_range", "Source", "PairFiles", "VideoFrames", "BagFrames", "ArrayFrames"]
