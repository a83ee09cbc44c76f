"""The runtime options every inference command shares: ``--runtime``, ``--threads``, ``--dynamic-shape``
(:func:`add_runtime_arguments`), and the runtime object they make (:func:`runtime_from_args`)."""

from __future__ import annotations

import argparse
from typing import Any, Optional

from .argtypes import positive_int

__all__ = ["add_runtime_arguments", "runtime_from_args", "runtime_device", "runtime_choices", "anytime_options"]

def runtime_choices() -> list:
    """The registered runtime names (:data:`monsterpp.runtimes.RUNTIMES`)."""
    from monsterpp.runtimes import runtime_names

    return runtime_names()


def add_runtime_arguments(p: argparse.ArgumentParser) -> None:
    """``--runtime``, ``--threads`` and ``--dynamic-shape`` (predict, demo, evaluate, app)."""
    g = p.add_argument_group("runtime", "what runs the network (docs: deployment)")
    g.add_argument("--runtime", choices=runtime_choices(), default="torch",
                   help="torch (default: eager PyTorch), onnxruntime or openvino: the exported graph on the CPU, "
                        "exported once into $MONSTERPP_CACHE (monsterpp cache list) and reused")
    g.add_argument("--threads", type=positive_int, metavar="N", help="CPU threads of the runtime (default: all cores)")
    g.add_argument("--dynamic-shape", action="store_true",
                   help="onnxruntime/openvino: one graph for every input size instead of one per padded size "
                        "(slower to export and to run)")


def runtime_device(args: argparse.Namespace) -> Optional[str]:
    """The ``--device`` a command runs on: the CPU for a graph runtime when ``--device`` is ``auto``."""
    device = getattr(args, "device", None)
    runtime = getattr(args, "runtime", "torch")
    if runtime != "torch":
        if device not in (None, "auto", "cpu"):
            from monsterpp.core.errors import InputError

            raise InputError(f"`runtime` {runtime} runs on the CPU, not on `device` {device}; use `runtime` torch "
                             "for a GPU")
        return "cpu"
    return device


def runtime_from_args(args: argparse.Namespace, weights_file: Optional[str] = None) -> Any:
    """The runtime object of the parsed options. ``weights_file`` (default: the file ``--weights`` names)
    keys a graph runtime's cache by its sha256."""
    from monsterpp.runtimes import make_runtime

    from monsterpp.runtimes import check_precision

    name = getattr(args, "runtime", "torch")
    if getattr(args, "precision", None) is not None:  # said before any weights are resolved or loaded
        check_precision(args.precision, name)
    options: dict = {"threads": getattr(args, "threads", None)}
    if name != "torch":
        if weights_file is None:
            from monsterpp.weights import resolve_weights

            from .common import weights_label

            weights_file = str(resolve_weights(weights_label(getattr(args, "weights", None))))
        options.update(weights_file=weights_file, dynamic_shape=bool(getattr(args, "dynamic_shape", False)))
    elif getattr(args, "dynamic_shape", False):
        raise ValueError("--dynamic-shape applies to --runtime onnxruntime or openvino")
    runtime = make_runtime(name, **options)
    if name != "torch":
        runtime.check_available()  # a missing package is said before any model is loaded
    return runtime


def anytime_options(args: argparse.Namespace, model: Any = None) -> dict:
    """``until`` / ``time_budget`` of ``--until`` / ``--time-budget``, where given; refused in one line for a
    model that runs a fixed schedule (before any pair is read)."""
    from monsterpp.inference.predictor import check_anytime

    given = {k: v for k, v in (("until", getattr(args, "until", None)),
                               ("time_budget", getattr(args, "time_budget", None))) if v is not None}
    if model is not None:
        check_anytime(model, **given)
    return given
