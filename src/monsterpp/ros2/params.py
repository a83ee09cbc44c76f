"""Every option of the ROS 2 node as a ROS parameter: one table (:data:`PARAMS`) gives the parameters the node
declares, the flags of ``monsterpp ros2`` (``--name-with-dashes``, which set the parameter of that name;
:mod:`monsterpp.cli.ros2` makes them), the params YAML (:func:`params_yaml`) and the checks
(:meth:`NodeParams.from_values`).

A parameter's type is its default's (string, integer, double, bool); an integer is accepted for a double.
Zero means "not set" for the numeric options that have no natural default (``iters``: the model's,
``until``, ``time_budget``, ``max_depth``: off).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

from monsterpp.core.errors import InputError

__all__ = ["Param", "PARAMS", "NodeParams", "params_yaml", "yaml_value", "QOS_CHOICES"]

#: The input QoS profiles: ``sensor_data`` (best effort, keep the last ``qos_depth``; what camera drivers
#: publish), ``reliable`` (reliable, keep last), ``system_default`` (the middleware's).
QOS_CHOICES = ("sensor_data", "reliable", "system_default")


@dataclass(frozen=True)
class Param:
    """One parameter: ``name``, ``default`` (its type is the parameter's), ``help``, the ``group`` it is listed
    under, allowed ``choices`` and the smallest value ``minimum`` (``above``: strictly above it)."""

    name: str
    default: Any
    help: str
    group: str
    choices: Tuple[Any, ...] = ()
    minimum: Optional[float] = None
    above: bool = False
    maximum: Optional[float] = None


def _precisions() -> Tuple[str, ...]:
    from monsterpp.core.precision import ALL_PRECISIONS

    return tuple(ALL_PRECISIONS)


def _runtimes() -> Tuple[str, ...]:
    from monsterpp.runtimes import runtime_names

    return tuple(runtime_names())


_M, _G, _I, _O, _A, _S = ("model", "geometry (instead of camera_info)", "inputs", "outputs",
                          "adaptation while streaming", "status")
#: Every parameter of the node, in the order ``--help`` and the params YAML list them.
PARAMS: Tuple[Param, ...] = (
    Param("weights", "default", "a release name (monsterpp weights list), a weights file, or default (the embedded "
                                "model)", _M),
    Param("runtime", "torch", "torch (eager PyTorch, CPU or GPU), onnxruntime or openvino (the exported graph on the "
                              "CPU, exported once and cached)", _M, choices=("<runtimes>",)),
    Param("precision", "fp32", "fp32, bf16 (fast on CPUs with AMX), int8 (openvino)", _M, choices=("<precisions>",)),
    Param("device", "auto", "auto (cuda if available), cpu, cuda, cuda:N (runtime torch)", _M),
    Param("threads", 0, "CPU threads of the runtime (0: all cores)", _M, minimum=0),
    Param("iters", 0, "refinement iterations (0: the model's)", _M, minimum=0),
    Param("until", 0.0, "MonSter++: stop the stereo-only iterations once the mean update is below this many pixels "
                        "(0: off)", _M, minimum=0.0),
    Param("time_budget", 0.0, "MonSter++: as many stereo-only iterations as fit in this many milliseconds per pair "
                              "(0: off)", _M, minimum=0.0),
    Param("max_disp", 0, "maximum disparity in pixels (0: the model's)", _M, minimum=0),
    Param("max_memory", "auto", "peak memory budget of a pair (4G, 512M; auto: this machine's memory; none): a "
                                "larger pair runs in row strips that fit, or is refused in one line", _M),
    Param("scale", 1.0, "shrink the views by this factor before the network, for speed; the outputs are at the "
                        "shrunk size, with a depth/camera_info to match", _M, minimum=0.0, above=True, maximum=1.0),
    Param("warm_start", True, "start each pair from the previous output's disparity", _M),
    Param("calib", "", "calibration file of the rectified pair (as predict --calib); replaces camera_info", _G),
    Param("focal", 0.0, "focal length in pixels, with baseline; replaces camera_info", _G, minimum=0.0),
    Param("baseline", 0.0, "baseline in metres, with focal", _G, minimum=0.0),
    Param("doffs", 0.0, "cx_right - cx_left in pixels, with focal", _G),
    Param("rectify", False, "the inputs are left/image_raw and right/image_raw: rectify them with their "
                            "camera_info (distortion, R, P) first", _I),
    Param("compressed", False, "subscribe to the images' .../compressed topics (sensor_msgs/CompressedImage, "
                               "jpeg or png)", _I),
    Param("sync_tolerance", 0.0, "pair a left and a right image whose stamps are at most this many seconds apart "
                                 "(0: equal stamps)", _I, minimum=0.0),
    Param("qos", "sensor_data", "QoS of the image and camera_info subscriptions", _I, choices=QOS_CHOICES),
    Param("qos_depth", 5, "queue depth of the subscriptions", _I, minimum=1),
    Param("width", 0, "prepare the network for images this wide at start (0: when the first camera_info comes)",
          _I, minimum=0),
    Param("height", 0, "with width: the images' height", _I, minimum=0),
    Param("publish_depth", True, "publish depth (32FC1, m, NaN where none) and depth/camera_info", _O),
    Param("publish_points", False, "publish points2 (sensor_msgs/PointCloud2, xyz + rgb)", _O),
    Param("publish_confidence", False, "publish confidence (32FC1, 0..1)", _O),
    Param("lr_check", False, "multiply the confidence by a left-right check (a second pass)", _O),
    Param("max_depth", 0.0, "no depth or points beyond this many metres (0: no limit)", _O, minimum=0.0),
    Param("min_confidence", 0.0, "no depth or points where the confidence is below this (0: keep all)", _O,
          minimum=0.0, maximum=1.0),
    Param("adapt", False, "adapt the model to the camera without labels as pairs stream, after each pair is "
                          "published (runtime torch; docs: adapting to your cameras)", _A),
    Param("adapt_out", "adapted.safetensors", "where the adapted weights are saved (atomically) when the node "
                                              "stops and every 100 steps; load them next time with weights", _A),
    Param("adapt_share", 0.4, "adapt while the time spent adapting is below this share of the node's time (the "
                              "output rate stays near 1 - share of the rate without adapt)", _A, minimum=0.0,
          above=True, maximum=0.95),
    Param("adapt_every", 0, "instead: one adaptation step every this many pairs (0: by adapt_share)", _A, minimum=0),
    Param("diagnostics_period", 1.0, "seconds between /diagnostics messages (0: none)", _S, minimum=0.0),
    Param("log_period", 10.0, "seconds between status lines in the log (0: none)", _S, minimum=0.0),
    Param("warn_period", 5.0, "a repeated warning is logged at most once in this many seconds", _S, minimum=0.0),
    Param("match_timeout", 2.0, "seconds without a pair, while images arrive, before a warning says why (a right "
                                "image that never matches, a camera that is silent)", _S, minimum=0.0, above=True),
)
_BY_NAME = {p.name: p for p in PARAMS}


def _choices(p: Param) -> Tuple[Any, ...]:
    if p.choices == ("<runtimes>",):
        return _runtimes()
    if p.choices == ("<precisions>",):
        return _precisions()
    return p.choices


def _coerce(p: Param, value: Any) -> Any:
    """``value`` as ``p``'s type, within its bounds, or an :class:`InputError` naming the parameter."""
    kind = type(p.default)
    bad = InputError(f"parameter {p.name} takes {'a number' if kind in (int, float) else kind.__name__}"
                     f"{' (an integer)' if kind is int else ''}, got {value!r}")
    if kind is bool:
        if not isinstance(value, bool):
            raise bad
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise bad
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        value = float(value)
    elif not isinstance(value, str):
        raise bad
    choices = _choices(p)
    if choices and value not in choices:
        raise InputError(f"parameter {p.name} is one of {', '.join(map(str, choices))}, got {value!r}")
    if p.minimum is not None and (value <= p.minimum if p.above else value < p.minimum):
        raise InputError(f"parameter {p.name} must be {'above' if p.above else 'at least'} {p.minimum:g}, got {value}")
    if p.maximum is not None and value > p.maximum:
        raise InputError(f"parameter {p.name} must be at most {p.maximum:g}, got {value}")
    return value


def _from_values(cls: type, values: Dict[str, Any]) -> Any:
    """The node's parameters from ``values`` (name -> value; the others keep their defaults), each checked
    (module docstring); errors name the parameter."""
    unknown = sorted(set(values) - set(_BY_NAME))
    if unknown:
        raise InputError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; the node's: "
                         f"{', '.join(_BY_NAME)}")
    out = cls(**{n: _coerce(_BY_NAME[n], v) for n, v in values.items()})
    if (out.focal > 0) != (out.baseline > 0):
        raise InputError("parameters focal and baseline go together: give both, or neither (camera_info)")
    if out.calib and out.focal > 0:
        raise InputError("parameters calib and focal/baseline both give the geometry; give one")
    if out.rectify and (out.calib or out.focal > 0):
        raise InputError("parameter rectify takes the raw cameras from camera_info; calib and focal/baseline "
                         "describe rectified images")
    if (out.width > 0) != (out.height > 0):
        raise InputError("parameters width and height go together (the size to prepare the network for)")
    if out.max_memory not in ("auto", "none"):
        from monsterpp.inference.tiling import parse_memory

        try:
            parse_memory(out.max_memory)
        except InputError:
            raise InputError(f"parameter max_memory is a size such as 4G or 512M, auto or none, got "
                             f"{out.max_memory!r}") from None
    if out.lr_check and not out.publish_confidence:
        raise InputError("parameter lr_check multiplies the published confidence: set publish_confidence too")
    return out


def _extra_options(self: Any) -> Any:
    """The :class:`~monsterpp.stream.options.ExtraOptions` of these parameters."""
    from monsterpp.stream.options import ExtraOptions

    manual = self.focal > 0
    return ExtraOptions(confidence=self.publish_confidence, lr_check=self.lr_check, calib=self.calib or None,
                        focal=self.focal if manual else None, baseline=self.baseline if manual else None,
                        doffs=self.doffs if manual else None, max_depth=self.max_depth or None,
                        min_confidence=self.min_confidence or None)


def _budget(self: Any) -> Any:
    """The ``max_memory`` of a pair: a size, ``"auto"`` (this machine's memory), or ``None`` (``none``)."""
    return None if self.max_memory == "none" else self.max_memory


def _changed(self: Any) -> Dict[str, Any]:
    """The parameters whose values differ from the defaults."""
    return {p.name: getattr(self, p.name) for p in PARAMS if getattr(self, p.name) != p.default}


NodeParams = dataclasses.make_dataclass(
    "NodeParams", [(p.name, type(p.default), dataclasses.field(default=p.default)) for p in PARAMS], frozen=True,
    namespace={"from_values": classmethod(_from_values), "extra_options": _extra_options, "changed": _changed,
               "budget": property(_budget),
               "__module__": __name__,
               "__doc__": "The node's parameters, one field per entry of :data:`PARAMS` (same name, type and "
                          "default). Build with :meth:`from_values`, which checks them."})


def yaml_value(value: Any) -> str:
    """``value`` as the params YAML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '""' if value == "" else f'"{value}"'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def params_yaml(node_name: str = "/**", values: Optional[Dict[str, Any]] = None) -> str:
    """A params YAML (``--ros-args --params-file FILE``) of every parameter, with its help as a comment:
    the defaults, or ``values`` where given. ``node_name``: the node it applies to, by its full name
    (``/stereo/monsterpp``); the default ``/**`` applies to whichever node is given the file."""
    values = values or {}
    lines = ["# Parameters of `monsterpp ros2` (docs: ROS 2 node). Use: monsterpp ros2 --ros-args --params-file "
             "FILE", f"{node_name}:", "  ros__parameters:"]
    group = None
    for p in PARAMS:
        if p.group != group:
            group = p.group
            lines.append(f"    # {group}")
        lines.append(f"    {p.name}: {yaml_value(values.get(p.name, p.default))}  # {p.help}")
    return "\n".join(lines) + "\n"
