"""The runtime options every inference command shares: ``--runtime``, ``--threads``, ``--dynamic-shape``
(:func:`add_runtime_arguments`), and their mapping onto the library's
:class:`~monsterpp.inference.build.RuntimeOptions` and :func:`~monsterpp.inference.build.open_predictor`,
where every check of them lives."""

from __future__ import annotations

import argparse
from typing import Any, Optional

from .argtypes import positive_int
from .common import Context, weights_label

__all__ = ["add_runtime_arguments", "runtime_options", "predictor_from_args", "runtime_from_args",
           "runtime_choices", "anytime_options"]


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


def runtime_options(args: argparse.Namespace) -> Any:
    """The :class:`~monsterpp.inference.build.RuntimeOptions` of the parsed flags."""
    from monsterpp.inference.build import RuntimeOptions

    return RuntimeOptions(runtime=getattr(args, "runtime", "torch"), device=getattr(args, "device", "auto"),
                          precision=getattr(args, "precision", None) or "fp32", threads=getattr(args, "threads", None),
                          dynamic_shape=bool(getattr(args, "dynamic_shape", False)))


def predictor_from_args(args: argparse.Namespace, ctx: Context, env: Any = None) -> Any:
    """The bound :class:`monsterpp.Predictor` of a command's ``--weights`` and runtime flags (``env``: this
    rank of a sharded run), loaded with the context's checkpoint loader."""
    from monsterpp.inference.build import open_predictor

    return open_predictor(weights_label(getattr(args, "weights", None)), runtime_options(args),
                          iters=getattr(args, "iters", None), max_disp=getattr(args, "max_disp", None),
                          strip_rows=getattr(args, "strip_rows", None), load_model=ctx.load_model, env=env)


def runtime_from_args(args: argparse.Namespace, weights_file: Optional[str] = None) -> Any:
    """The runtime object of the parsed flags (``weights_file`` keys a graph runtime's cache)."""
    from monsterpp.inference.build import open_runtime

    return open_runtime(runtime_options(args), weights_file)[0]


def anytime_options(args: argparse.Namespace, model: Any = None) -> dict:
    """``until`` / ``time_budget`` of ``--until`` / ``--time-budget``, where given; refused in one line for a
    model that runs a fixed schedule (before any pair is read)."""
    from monsterpp.inference.predictor import check_anytime

    given = {k: v for k, v in (("until", getattr(args, "until", None)),
                               ("time_budget", getattr(args, "time_budget", None))) if v is not None}
    if model is not None:
        check_anytime(model, **given)
    return given
