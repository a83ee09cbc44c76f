"""Deployment runtimes: eager PyTorch, onnxruntime and OpenVINO behind ``predict(..., runtime=...)``.

* :mod:`~monsterpp.runtimes.base`: the runtime objects and what each declares it supports
  (:class:`TorchRuntime`, :class:`OnnxRuntime`, :class:`OpenVINORuntime`), registered by name in
  :data:`monsterpp.precision.RUNTIMES` when this package is imported (``import monsterpp`` does);
* :mod:`~monsterpp.runtimes.cache`: the export cache under ``$MONSTERPP_CACHE/runtimes`` (keys,
  entries, manifests, ``list``/``clear``);
* :mod:`~monsterpp.runtimes.build`: exporting into the cache (ONNX, OpenVINO IR, int8 with NNCF);
* :mod:`~monsterpp.runtimes.runner`: the network step of ``predict`` on a cached graph;
* :mod:`~monsterpp.runtimes.deployed`: a cached graph run with numpy and the runtime only (no torch).

Importing this package imports neither torch nor numpy.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from monsterpp.precision import RUNTIMES

from .base import DEFAULT_CALIBRATION_PAIRS, GraphRuntime, OnnxRuntime, OpenVINORuntime, Runtime, TorchRuntime

__all__ = ["RUNTIMES", "Runtime", "TorchRuntime", "GraphRuntime", "OnnxRuntime", "OpenVINORuntime",
           "DEFAULT_CALIBRATION_PAIRS", "make_runtime", "runtime_names", "CacheKey", "CacheEntry",
           "CacheCorruptError", "cache_root", "list_entries", "clear_entries", "DeployedModel"]

for _cls in (TorchRuntime, OnnxRuntime, OpenVINORuntime):
    if _cls.name not in RUNTIMES:
        RUNTIMES.register(_cls.name, _cls)


def runtime_names() -> list:
    """The registered runtime names (sorted)."""
    return RUNTIMES.names()


def make_runtime(name: str, **options: Any) -> Runtime:
    """The runtime ``name`` (:data:`RUNTIMES`) with ``options`` (``threads``; for the graph runtimes also
    ``weights_file``, ``cache_dir``, ``dynamic_shape``, ``calibration_pairs``). Options a runtime does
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
