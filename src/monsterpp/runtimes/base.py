"""The runtime objects: what each execution back-end declares it supports, and the runner it makes.

A runtime is an object with a ``name``, the ``precisions`` it runs, its declared capabilities and
``runner(model, iters=, max_disp=, confidence=, lr_check=, precision=)``, which returns the network
step of :func:`monsterpp.inference.predict` (``runner(left, right, init) -> (disp, conf or None)`` on
padded ``(B, 3, H, W)`` tensors). :func:`monsterpp.inference.predict` takes one as ``runtime=`` (or its
name, :data:`monsterpp.precision.RUNTIMES`, built with the defaults).

This module is torch-free at import: the runners import torch when they are made.
"""

from __future__ import annotations

import os
from typing import Any, ClassVar, Optional, Tuple, Union

from monsterpp.errors import InputError

__all__ = ["Runtime", "TorchRuntime", "GraphRuntime", "OnnxRuntime", "OpenVINORuntime", "DEFAULT_CALIBRATION_PAIRS"]

#: Generated pairs NNCF calibrates int8 on (:mod:`monsterpp.runtimes.quantize`).
DEFAULT_CALIBRATION_PAIRS = 12


class Runtime:
    """Base of the runtimes. Capabilities are class attributes (declared, never probed):

    * ``precisions``: what ``precision=`` may be;
    * ``exported``: it runs an exported graph (the export cache) rather than the model's forward;
    * ``supports_confidence``, ``supports_warm_start``, ``supports_strips``, ``supports_lr_check``:
      whether ``predict``'s ``confidence``, ``init_disp``, ``max_memory``/``strip_rows`` and ``lr_check``
      work with it (an exported graph gets a confidence output or a warm-start input when asked for);
    * ``supports_mono_output``: the monocular branch's maps (``predict(..., mono=True)``): eager PyTorch
      only; no graph exports them, and a graph runtime refuses them in one line;
    * ``devices``: the device types it runs on (``None``: any the model runs on).

    ``threads``: CPU threads (``None``: the runtime's default)."""

    name: ClassVar[str] = ""
    precisions: ClassVar[Tuple[str, ...]] = ("fp32",)
    exported: ClassVar[bool] = False
    supports_confidence: ClassVar[bool] = True
    supports_warm_start: ClassVar[bool] = True
    supports_strips: ClassVar[bool] = True
    supports_lr_check: ClassVar[bool] = True
    supports_mono_output: ClassVar[bool] = False
    devices: ClassVar[Optional[Tuple[str, ...]]] = None

    def __init__(self, *, threads: Optional[int] = None) -> None:
        if threads is not None and (isinstance(threads, bool) or int(threads) < 1):
            raise InputError(f"`threads` must be at least 1, got {threads!r}")
        self.threads = None if threads is None else int(threads)

    def check_device(self, device: Any) -> None:
        """Refuse a device this runtime does not run on (one line naming both)."""
        if device is None or self.devices is None:
            return
        kind = str(device).split(":")[0]
        if kind not in self.devices:
            raise InputError(f"`runtime` {self.name} runs on the CPU, not on `device` {device}; "
                             "use `runtime` torch for a GPU")

    def runner(self, model: Any, **call: Any) -> Any:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(threads={self.threads})"


class TorchRuntime(Runtime):
    """Eager PyTorch (:class:`monsterpp.inference.TorchRunner`): every option of ``predict``, on any
    device. ``threads`` sets ``torch.set_num_threads`` when a runner is made. ``compile=True`` was
    measured (``torch.compile``, inductor) and is not offered: see the deployment page."""

    name = "torch"
    precisions = ("fp32", "bf16")

    def runner(self, model: Any, **call: Any) -> Any:
        from monsterpp.inference import TorchRunner

        if self.threads:
            import torch

            torch.set_num_threads(self.threads)
        call.pop("precision", None)
        return TorchRunner(model, **call)


class GraphRuntime(Runtime):
    """A runtime over the exported ONNX graph (:mod:`monsterpp.runtimes.runner`): the graph is exported
    once per key into the cache (:mod:`monsterpp.runtimes.cache`) and reused.

    ``weights_file``: the checkpoint the model was loaded from (its sha256 keys the cache; without it a
    hash of the model's state dict does). ``cache_dir``: the cache (default ``$MONSTERPP_CACHE/runtimes``).
    ``dynamic_shape``: one graph with symbolic height and width for every input size, instead of one
    per padded size. ``calibration_pairs``: generated pairs for int8 calibration."""

    exported = True
    devices = ("cpu",)
    package: ClassVar[str] = ""
    extra: ClassVar[str] = "deploy"

    def __init__(self, *, threads: Optional[int] = None, weights_file: Optional[Union[str, "os.PathLike[str]"]] = None,
                 cache_dir: Optional[Union[str, "os.PathLike[str]"]] = None, dynamic_shape: bool = False,
                 calibration_pairs: int = DEFAULT_CALIBRATION_PAIRS) -> None:
        super().__init__(threads=threads)
        self.weights_file = None if weights_file is None else os.fspath(weights_file)
        self.cache_dir = None if cache_dir is None else os.fspath(cache_dir)
        self.dynamic_shape = bool(dynamic_shape)
        if int(calibration_pairs) < 1:
            raise InputError(f"`calibration_pairs` must be at least 1, got {calibration_pairs}")
        self.calibration_pairs = int(calibration_pairs)

    def check_available(self) -> None:
        """Raise one line naming the package to install when the runtime's package is missing."""
        from .sessions import require

        require(self.package, self.name, self.extra)

    def runner(self, model: Any, **call: Any) -> Any:
        from .runner import GraphRunner

        self.check_available()
        return GraphRunner(self, model, **call)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(threads={self.threads}, weights_file={self.weights_file!r}, "
                f"dynamic_shape={self.dynamic_shape})")


class OnnxRuntime(GraphRuntime):
    """onnxruntime's CPU execution provider on the exported graph, float32 only."""

    name = "onnxruntime"
    package = "onnxruntime"
    extra = "export"
    precisions = ("fp32",)


class OpenVINORuntime(GraphRuntime):
    """OpenVINO's CPU plugin on the graph converted to OpenVINO IR: float32, bf16 (native on AVX-512 BF16 /
    AMX CPUs) and int8 (NNCF post-training quantisation calibrated on generated pairs)."""

    name = "openvino"
    package = "openvino"
    precisions = ("fp32", "bf16", "int8")
