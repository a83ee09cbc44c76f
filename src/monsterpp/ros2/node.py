"""The ROS 2 node of ``monsterpp ros2``: :func:`run_node`.

A node named ``monsterpp`` (renamed and namespaced by ROS's remapping: ``--ros-args -r __ns:=/stereo -r
__node:=depth``) subscribes to ``left/image_rect`` and ``right/image_rect`` (``image_raw`` with ``rectify``,
``.../compressed`` with ``compressed``) and ``left/camera_info``, ``right/camera_info``, and publishes
``disparity``, ``depth`` with ``depth/camera_info``, and as asked ``confidence`` and ``points2``, all relative
to its namespace, every output with the left image's stamp and frame id; and its status on ``/diagnostics``.

Threads: an executor thread runs the subscriptions and timers (they only store messages and read counters);
the calling thread runs the stream (:class:`monsterpp.Stream` of a :class:`~monsterpp.ros2.topics.TopicFrames`
into a :class:`~monsterpp.ros2.publish.TopicSink`), so the network never holds up a callback. SIGINT and
SIGTERM end the node after the pair in progress (a second one at once), without a traceback.
"""

from __future__ import annotations

import threading
from typing import Any, Callable, Dict, List, Optional, Sequence

from monsterpp.core.errors import InputError
from monsterpp.ros2.context import ros_node, stop_on_signals
from monsterpp.ros2.delivery import Publisher
from monsterpp.ros2.params import PARAMS, QOS_CHOICES, NodeParams
from monsterpp.ros2.status import NodeStatus, RateLimited
from monsterpp.ros2.topics import TopicFrames, TopicNames
from monsterpp.stream.run import FRAME_ERRORS, out_of_memory

__all__ = ["run_node", "NODE_NAME"]

NODE_NAME = "monsterpp"
#: Parameters rclpy declares itself, beside the node's.
_RCLPY_PARAMS = ("use_sim_time", "start_type_description_service")


def _read_params(node: Any) -> NodeParams:
    """The table's parameters, declared where no override declared them, read and checked; a parameter the
    node does not have (a typo in a params file) is an error naming it."""
    from rcl_interfaces.msg import ParameterDescriptor

    known = {p.name for p in PARAMS}
    given = {name for name in node.list_parameters([], 0).names
             if name not in _RCLPY_PARAMS and not name.startswith("qos_overrides.")}
    unknown = sorted(given - known)
    if unknown:
        raise InputError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; the node's: "
                         f"{', '.join(p.name for p in PARAMS)} (monsterpp ros2 --help)")
    values = {}
    for p in PARAMS:
        if not node.has_parameter(p.name):
            node.declare_parameter(p.name, p.default, ParameterDescriptor(description=p.help, dynamic_typing=True))
        values[p.name] = node.get_parameter(p.name).value
    return NodeParams.from_values(values)


def _qos(params: NodeParams) -> Any:
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                           qos_profile_system_default)

    assert params.qos in QOS_CHOICES
    if params.qos == "system_default":
        return qos_profile_system_default
    reliability = ReliabilityPolicy.BEST_EFFORT if params.qos == "sensor_data" else ReliabilityPolicy.RELIABLE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=params.qos_depth, reliability=reliability,
                      durability=DurabilityPolicy.VOLATILE)


def _predictor(params: NodeParams, load_model: Optional[Callable[..., Any]]) -> Any:
    """The bound predictor the stream runs, and its per-pair anytime options (errors before any
    subscription; :func:`monsterpp.inference.build.open_predictor`, as the command line builds it)."""
    from monsterpp.inference.build import RuntimeOptions, open_predictor
    from monsterpp.inference.predictor import check_anytime

    options = RuntimeOptions(runtime=params.runtime, device=params.device, precision=params.precision,
                             threads=params.threads or None)
    predictor = open_predictor(params.weights, options, iters=params.iters or None,
                               max_disp=params.max_disp or None, load_model=load_model)
    anytime = dict(until=params.until or None, time_budget=params.time_budget or None)
    check_anytime(predictor.model, **anytime)
    return predictor, anytime


def _diagnostics(node: Any, status: NodeStatus, params: NodeParams, hardware: str) -> None:
    """``/diagnostics`` every ``diagnostics_period`` s and a status line every ``log_period`` s."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    if params.diagnostics_period > 0:
        pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        name = f"{node.get_fully_qualified_name().lstrip('/')}: stereo depth"

        def publish() -> None:
            snap = status.snapshot()
            msg = DiagnosticArray()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.status = [DiagnosticStatus(level=bytes([snap.level]), name=name, message=snap.message,
                                           hardware_id=hardware,
                                           values=[KeyValue(key=k, value=v) for k, v in snap.values()])]
            pub.publish(msg)

        node.create_timer(params.diagnostics_period, publish)
    if params.log_period > 0:
        node.create_timer(params.log_period, lambda: node.get_logger().info(status.snapshot().line()))


def _subscribe(node: Any, source: TopicFrames, params: NodeParams) -> None:
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image

    qos = _qos(params)
    image_type = CompressedImage if params.compressed else Image
    for side in (0, 1):
        node.create_subscription(image_type, source.names.image(side), lambda m, s=side: source.image(s, m), qos)
        node.create_subscription(CameraInfo, source.names.info(side), lambda m, s=side: source.camera_info(s, m), qos)


def _adapter(params: NodeParams, logger: Any) -> Any:
    """The online adapter of ``adapt`` (steps after each published pair, on the stream's thread: the executor
    and the publishing never wait for one), or ``None``."""
    if not params.adapt:
        return None
    import os

    from monsterpp.train.online import OnlineAdapter, OnlineOptions

    OnlineAdapter.check_runtime(params.runtime)
    path = os.path.abspath(params.adapt_out)
    logger.info(f"adapting while streaming; the weights go to {path} when the node stops")
    return OnlineAdapter(OnlineOptions(save_to=path, every=params.adapt_every, share=params.adapt_share),
                         say=logger.info)


def _graph_publishers(node: Any) -> Callable[[str], Optional[List[Publisher]]]:
    """A topic's publishers as the ROS graph lists them (the topic relative to the node's namespace)."""
    from rclpy.qos import ReliabilityPolicy

    def publishers(topic: str) -> Optional[List[Publisher]]:
        try:
            infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
        except Exception:  # a graph query that fails tells nothing; the warnings then say less
            return None
        return [Publisher(f"{i.node_namespace.rstrip('/')}/{i.node_name}",
                          i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT) for i in infos]

    return publishers


def _publishers(node: Any, params: NodeParams) -> Dict[str, Any]:
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2
    from stereo_msgs.msg import DisparityImage

    wanted = [("disparity", DisparityImage, True), ("depth", Image, params.publish_depth),
              ("depth/camera_info", CameraInfo, params.publish_depth),
              ("confidence", Image, params.publish_confidence), ("points2", PointCloud2, params.publish_points)]
    return {topic: node.create_publisher(kind, topic, QoSProfile(depth=5)) for topic, kind, on in wanted if on}


def run_node(flags: Optional[Dict[str, Any]] = None, ros_args: Sequence[str] = (), *,
             load_model: Optional[Callable[..., Any]] = None) -> int:
    """Run the node until SIGINT or SIGTERM (module docstring); returns the exit status (0).

    ``flags``: parameter values given by the command's flags (they win over ``--ros-args``); ``ros_args``:
    what follows ``--ros-args`` (remapping, ``-p``, ``--params-file``, ``--log-level``); ``load_model(path,
    device=, max_disp=)``: the checkpoint loader (default :func:`monsterpp.load_model`). Bad parameters,
    weights or runtimes raise before anything is subscribed. A signal while the model loads ends the node
    once it has loaded (a second one at once)."""
    from rclpy.parameter import Parameter

    overrides = [Parameter(k, value=v) for k, v in (flags or {}).items()]
    stop = threading.Event()
    with ros_node(NODE_NAME, ros_args, automatically_declare_parameters_from_overrides=True,
                  parameter_overrides=overrides) as (node, context):
        with stop_on_signals(stop.set, node.get_logger().info):
            return _NodeRun(node, _read_params(node), load_model, stop).run(context)


class _NodeRun:
    """The node's parts, built from its parameters: the stream (source of paired topics -> predictor ->
    publishing sink), its status and warnings, the diagnostics and the subscriptions."""

    def __init__(self, node: Any, params: NodeParams, load_model: Optional[Callable[..., Any]],
                 stop: threading.Event) -> None:
        from dataclasses import replace

        from monsterpp.ros2.publish import TopicSink
        from monsterpp.stream import Geometry, Stream

        self.node, self.params, self.stop = node, params, stop
        self.logger = node.get_logger()
        self.status = NodeStatus()
        self.warn = RateLimited(self.logger.warning, params.warn_period)
        self.adapter = _adapter(params, self.logger)  # before the model loads: a graph runtime is refused first
        predictor, anytime = _predictor(params, load_model)
        self.hardware = f"{params.runtime} {params.precision} on {predictor.device}"
        options = replace(params.extra_options(), no_preflight=True)  # a live rig is checked once, not every pair
        self.source = TopicFrames(TopicNames.of(rectify=params.rectify, compressed=params.compressed),
                                  options=options, raw=params.rectify, tolerance=params.sync_tolerance,
                                  warn=self.warn, say=self.logger.info, on_size=self.prepare, status=self.status,
                                  quiet=params.match_timeout, publishers=_graph_publishers(node))
        self.sink = TopicSink(_publishers(node, params), depth=params.publish_depth,
                              confidence=params.publish_confidence, points=params.publish_points,
                              max_disp=predictor.max_disparity, on_publish=self.published)
        # A live node reports a pair that raises anything (a network error at an odd size, say) and goes on.
        self.stream = Stream(self.source, predictor, [self.sink], options=options, geometry=Geometry(),
                             warm_start=params.warm_start, keep_going=True, on_failure=self.failed, any_error=True,
                             scale=params.scale, overlap=False, max_memory=params.budget, adapt=self.adapter,
                             **anytime)
        self.confidence = self.stream.processor.confidence

    def prepare(self, height: int, width: int) -> None:
        """Export, compile and warm up the network for ``width`` x ``height`` images (after ``scale``): the
        first pair (no warm start) and, with ``warm_start``, the later ones."""
        scale = self.params.scale
        h, w = max(1, round(height * scale)), max(1, round(width * scale))
        what = f"preparing the network for {width}x{height} images" + (f" ({w}x{h} after scale)" if scale != 1 else "")
        self.logger.info(what)
        self.status.set_waiting(what)
        try:
            for warm in sorted({False, self.params.warm_start}):
                self.stream.predictor.prepare(h, w, confidence=self.confidence, warm_start=warm,
                                              max_memory=self.params.budget)
        except Exception as e:  # a size no message may turn into the node's end: said, and the node goes on
            memory = out_of_memory(e)
            reason = " ".join(str(memory if memory is not None else e).split()) or type(e).__name__
            if not isinstance(e, FRAME_ERRORS) and memory is None:
                reason = f"{type(e).__name__}: {reason}"
            self.warn(f"prepare:{width}x{height}", f"cannot prepare the network for {width}x{height} images: {reason}")
        finally:
            self.status.set_waiting(None, only=what)

    def failed(self, frame: Any, message: str) -> None:
        self.status.count("failed")
        # Rate limited by the cause, not by the frame the message names: each pair has another stamp.
        cause = message[len(frame.where) + 2:] if frame.where and message.startswith(frame.where + ": ") else message
        self.warn(f"frame:{cause[:120]}", message)

    def published(self, result: Any, times: Dict[str, Optional[float]]) -> None:
        said = self.status.output(times["latency"], times["processing"], times["network"],
                                  result.prediction.iterations)
        if said is not None:
            self.logger.warning(said)

    def run(self, context: Any) -> int:
        """Subscribe and run the stream until a signal; returns the exit status."""
        from rcl_interfaces.msg import SetParametersResult
        from rclpy.executors import SingleThreadedExecutor

        node, params, source = self.node, self.params, self.source
        if self.stop.is_set():  # a signal came while the model loaded
            return 0
        if params.width:
            source.set_size(params.width, params.height, "the width and height parameters")
        node.add_on_set_parameters_callback(lambda changes: SetParametersResult(
            successful=False, reason="monsterpp reads its parameters at start; restart the node to change them"))
        _diagnostics(node, self.status, params, self.hardware)
        _subscribe(node, source, params)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spinner = threading.Thread(target=_spin, args=(executor,), name="monsterpp-ros2-executor", daemon=True)
        spinner.start()
        self.logger.info(f"ready: {source.names.left_image} + {source.names.right_image} -> "
                         f"{', '.join(self.sink.publishers)} ({self.hardware})")
        watcher = threading.Thread(target=lambda: (self.stop.wait(), source.stop()), daemon=True)
        watcher.start()
        try:
            self.stream.run()
        finally:
            self.stop.set()
            source.stop()
            executor.shutdown(timeout_sec=5.0)
            spinner.join(timeout=5.0)
        if self.adapter is not None:
            self.logger.info(self.adapter.describe())
        self.logger.info(f"stopped: {self.status.snapshot().line()}")
        return 0


def _spin(executor: Any) -> None:
    import os

    from rclpy.executors import ExternalShutdownException

    try:  # the callbacks only store messages: below the network's threads, they still keep up
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
    except (AttributeError, OSError):
        pass
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
