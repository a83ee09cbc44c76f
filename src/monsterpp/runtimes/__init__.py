"""Execution runtimes: eager PyTorch, onnxruntime and OpenVINO behind ``Predictor(..., runtime=...)``.

Imports: export, models, data, core.

* :mod:`~monsterpp.runtimes.base`: the runtime objects and what each declares
  (:class:`TorchRuntime`, :class:`OnnxRuntime`, :class:`OpenVINORuntime`), by name in :data:`RUNTIMES`;
* :mod:`~monsterpp.runtimes.cache`: the export cache under ``$MONSTERPP_CACHE/runtimes`` (keys,
  entries, manifests, ``list``/``clear``);
* :mod:`~monsterpp.runtimes.build`: exporting into the cache (ONNX, OpenVINO IR, int8 with NNCF);
* :mod:`~monsterpp.runtimes.runner`: a predictor's stage runner on cached graphs;
* :mod:`~monsterpp.runtimes.staged`: the refinement loop over stage graphs (numpy only);
* :mod:`~monsterpp.runtimes.deployed`: a cached graph run with numpy and the runtime only (no torch).

Importing this package imports neither torch nor numpy.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from .base import (DEFAULT_CALIBRATION_PAIRS, RUNTIMES, GraphRuntime, OnnxRuntime, OpenVINORuntime, Runtime,
                   TorchRuntime)

__all__ = ["RUNTIMES", "Runtime", "TorchRuntime", "GraphRuntime", "OnnxRuntime", "OpenVINORuntime",
           "DEFAULT_CALIBRATION_PAIRS", "make_runtime", "resolve_runtime", "check_precision", "runtime_names",
           "CacheKey", "CacheEntry", "CacheCorruptError", "cache_root", "list_entries", "clear_entries",
           "DeployedModel"]


def runtime_names() -> list:
    """The registered runtime names (sorted)."""
    return RUNTIMES.names()


def resolve_runtime(runtime: Any) -> Runtime:
    """The runtime object of ``runtime``: a name of :data:`RUNTIMES` (``"torch"``, ``"openvino"``, ...;
    built with its defaults), or a runtime object passed as it is (``None``: ``"torch"``)."""
    if runtime is None or isinstance(runtime, str):
        return RUNTIMES.get("torch" if runtime is None else runtime)()
    return runtime


def check_precision(precision: str, runtime: Any = "torch") -> str:
    """``precision`` if ``runtime`` (a name or an object) runs it, else one line naming the runtimes that do
    (:meth:`Runtime.check_precision`)."""
    cls = RUNTIMES.get(runtime) if isinstance(runtime, str) else type(runtime)
    return cls.check_precision(precision)


def make_runtime(name: str, **options: Any) -> Runtime:
    """The runtime ``name`` (:data:`RUNTIMES`) with ``options`` (``threads``; for the graph runtimes also
    ``weights_file``, ``cache_dir``, ``dynamic_shape``, ``calibration_pairs``, ``staged``). Options a runtime does
    not take raise an error naming them."""
    cls = RUNTIMES.get(name)
    if not issubclass(cls, GraphRuntime):
        extra = sorted(set(options) - {"threads"})
        if extra:
            raise ValueError(f"`runtime` {cls.name} takes no {', '.join('`' + e + '`' for e in extra)}")
    return cls(**options)


_LAZY = {"CacheKey": ".cache", "CacheEntry": ".cache", "CacheCorruptError": ".cache", "cache_root": ".cache",
         "list_entries": ".cache", "clear_entries": ".cache", "DeployedModel": ".deployed"}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'monsterpp.runtimes' has no attribute {name!r}")
    return getattr(import_module(module, __name__), name)
