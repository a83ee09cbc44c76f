"""The runtime objects, what each execution back-end declares, and :data:`RUNTIMES`, the table of them by name.

A runtime is an object with a ``name``, the ``precisions`` it runs, the ``devices`` it runs on, whether
it runs an ``exported`` graph, and ``stages(model, precision=, max_disp=)``, which returns the stage
runner a :class:`monsterpp.Predictor` drives (``begin`` -> ``step`` -> ``finish``:
:class:`monsterpp.runtimes.eager.TorchStages`, :class:`monsterpp.runtimes.runner.GraphStages`). A predictor
and :func:`monsterpp.predict` take one as ``runtime=``, or its name, built with the defaults.

This module is torch-free at import: the stage runners import torch when they are made.
"""

from __future__ import annotations

import os
from typing import Any, ClassVar, Optional, Tuple, Union

from monsterpp.core.errors import InputError
from monsterpp.core.registry import Registry

__all__ = ["RUNTIMES", "Runtime", "TorchRuntime", "GraphRuntime", "OnnxRuntime", "OpenVINORuntime",
           "DEFAULT_CALIBRATION_PAIRS"]

#: Execution back-ends by name: each entry is a runtime class (:class:`Runtime`), built with its defaults
#: for a name (filled in below).
RUNTIMES: Registry = Registry("runtime", normalize=lambda name: str(name).strip().lower())

#: Generated pairs NNCF calibrates int8 on (:mod:`monsterpp.runtimes.quantize`).
DEFAULT_CALIBRATION_PAIRS = 12


class Runtime:
    """Base of the runtimes. What a runtime declares is class attributes, read by :class:`monsterpp.Predictor`:

    * ``precisions``: what ``precision=`` may be;
    * ``exported``: it runs exported graphs (the export cache) rather than the model's own code;
    * ``devices``: the device types it runs on (``None``: any the model runs on).

    Every runtime runs every per-call option of a predictor (confidence, warm start, row strips, the
    left-right check, the monocular maps, the iteration count and the anytime modes): the predictor
    writes them around the stages. ``threads``: CPU threads (``None``: the runtime's default)."""

    name: ClassVar[str] = ""
    precisions: ClassVar[Tuple[str, ...]] = ("fp32",)
    exported: ClassVar[bool] = False
    devices: ClassVar[Optional[Tuple[str, ...]]] = None

    def __init__(self, *, threads: Optional[int] = None) -> None:
        if threads is not None and (isinstance(threads, bool) or int(threads) < 1):
            raise InputError(f"`threads` must be at least 1, got {threads!r}")
        self.threads = None if threads is None else int(threads)

    @classmethod
    def check_precision(cls, precision: str) -> str:
        """``precision`` if this runtime runs it, else one line naming the registered runtimes that do."""
        from monsterpp.core.precision import ALL_PRECISIONS, check_precision

        elsewhere = [n for n in RUNTIMES.names() if precision in RUNTIMES.get(n).precisions] \
            if precision in ALL_PRECISIONS else ()
        return check_precision(precision, cls.precisions, cls.name, elsewhere)

    @classmethod
    def check_device(cls, device: Any) -> None:
        """Refuse a device this runtime does not run on (one line naming both)."""
        if device is None or cls.devices is None:
            return
        kind = str(device).split(":")[0]
        if kind not in cls.devices:
            raise InputError(f"`runtime` {cls.name} runs on the CPU, not on `device` {device}; "
                             "use `runtime` torch for a GPU")

    @classmethod
    def device_for(cls, device: Any) -> Any:
        """The device a run on this runtime takes for ``device`` as asked (``None`` or ``"auto"``: the
        runtime's own where it runs on one kind only, the CPU for the graph runtimes); refuses one it does
        not run on."""
        if device in (None, "auto"):
            return cls.devices[0] if cls.devices is not None and len(cls.devices) == 1 else device
        cls.check_device(device)
        return device

    def stages(self, model: Any, *, precision: str = "fp32", max_disp: Optional[int] = None) -> Any:
        """The stage runner of ``model`` on this runtime (module docstring)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(threads={self.threads})"


class TorchRuntime(Runtime):
    """Eager PyTorch (:class:`monsterpp.runtimes.eager.TorchStages`), on any device. ``threads`` sets
    ``torch.set_num_threads`` when the stages are made. ``torch.compile`` was measured (inductor) and
    is not offered: see the deployment page."""

    name = "torch"
    precisions = ("fp32", "bf16")

    def stages(self, model: Any, *, precision: str = "fp32", max_disp: Optional[int] = None) -> Any:
        from .eager import TorchStages

        if self.threads:
            import torch

            torch.set_num_threads(self.threads)
        return TorchStages(model, max_disp)


class GraphRuntime(Runtime):
    """A runtime over exported ONNX graphs (:mod:`monsterpp.runtimes.runner`): the graphs are exported
    once per key into the cache (:mod:`monsterpp.runtimes.cache`) and reused. The accuracy models run
    as stage graphs (``begin``, one per step kind, ``finish``: any iteration count from one entry);
    RT-MonSter++ (a fixed schedule) and a dynamic shape run the one unrolled graph.

    ``weights_file``: the checkpoint the model was loaded from (its sha256 keys the cache; without it, the
    file :func:`monsterpp.load_model` read, or a hash of the model's state dict). ``cache_dir``: the
    cache (default ``$MONSTERPP_CACHE/runtimes``). ``dynamic_shape``: one graph with symbolic height and
    width for every input size, instead of one per padded size. ``calibration_pairs``: generated pairs
    for int8 calibration. ``staged=False``: the one unrolled graph for the accuracy models too (their
    iteration count is then part of the key; the benchmarks' comparison)."""

    exported = True
    devices = ("cpu",)
    package: ClassVar[str] = ""
    extra: ClassVar[str] = "deploy"
    #: Open every stage graph before the first pass rather than each on first use.
    opens_stage_graphs_together: ClassVar[bool] = False

    def __init__(self, *, threads: Optional[int] = None, weights_file: Optional[Union[str, "os.PathLike[str]"]] = None,
                 cache_dir: Optional[Union[str, "os.PathLike[str]"]] = None, dynamic_shape: bool = False,
                 calibration_pairs: int = DEFAULT_CALIBRATION_PAIRS, staged: bool = True) -> None:
        super().__init__(threads=threads)
        self.staged = bool(staged)
        self.weights_file = None if weights_file is None else os.fspath(weights_file)
        self.cache_dir = None if cache_dir is None else os.fspath(cache_dir)
        self.dynamic_shape = bool(dynamic_shape)
        if int(calibration_pairs) < 1:
            raise InputError(f"`calibration_pairs` must be at least 1, got {calibration_pairs}")
        self.calibration_pairs = int(calibration_pairs)

    @classmethod
    def check_available(cls) -> None:
        """Raise one line naming the package to install when the runtime's package is missing."""
        from .sessions import require

        require(cls.package, cls.name, cls.extra)

    def stages(self, model: Any, *, precision: str = "fp32", max_disp: Optional[int] = None) -> Any:
        from .runner import GraphStages

        self.check_available()
        return GraphStages(self, model, precision=precision, max_disp=max_disp)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(threads={self.threads}, weights_file={self.weights_file!r}, "
                f"dynamic_shape={self.dynamic_shape}, staged={self.staged})")


class OnnxRuntime(GraphRuntime):
    """onnxruntime's CPU execution provider on the exported graph, float32 only."""

    name = "onnxruntime"
    package = "onnxruntime"
    extra = "export"
    precisions = ("fp32",)
    # Every graph's weights come from the process's one arena (monsterpp.runtimes.sessions): opened before
    # the first pass grows it, they sit below the pass's working memory instead of in fresh chunks above it
    # (MonSter++ ViT-S at 384x1248, 32 iterations, a new process's first pass: 1781 MiB whole process
    # instead of 2072; later passes still reach about 2.1 GiB).
    opens_stage_graphs_together = True


class OpenVINORuntime(GraphRuntime):
    """OpenVINO's CPU plugin on the graph converted to OpenVINO IR: float32, bf16 (native on AVX-512 BF16 /
    AMX CPUs) and int8 (NNCF post-training quantisation calibrated on generated pairs)."""

    name = "openvino"
    package = "openvino"
    precisions = ("fp32", "bf16", "int8")


for _cls in (TorchRuntime, OnnxRuntime, OpenVINORuntime):
    RUNTIMES.register(_cls.name, _cls)
