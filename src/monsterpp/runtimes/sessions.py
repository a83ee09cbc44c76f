"""Opening a cache entry's graph in a runtime: an onnxruntime ``InferenceSession`` or an OpenVINO
compiled model, behind one small interface (:class:`Session`).

Numpy and the runtime's own package only (no torch): the torch-side runner
(:mod:`monsterpp.runtimes.runner`) and the deployed runner (:mod:`monsterpp.runtimes.deployed`) both
use it.

OpenVINO is configured for one latency-bound request on ``threads`` CPU threads with an explicit
inference precision: its CPU plugin otherwise picks bf16 by itself on CPUs with AMX, which would make
``fp32`` silently another numeric. bf16 is asked for only with ``precision="bf16"``, and where the
CPU has no native bf16 the same :class:`~monsterpp.core.precision.SlowPrecisionWarning` as eager PyTorch
gives is raised. Compiled models are kept in the entry's ``openvino-blobs`` folder (OpenVINO's model
cache), one per precision and thread count, so a second process starts without compiling again; the
refinement steps' graphs, compiled with an open batch (:func:`open_graph`'s ``repeated``), take a tenth of a
second to compile and are not kept.
"""

from __future__ import annotations

import importlib
import shutil
import warnings
from pathlib import Path
from typing import Any, Callable, Dict, Optional, Sequence

import numpy as np

from monsterpp.core.errors import MonsterError

from .cache import CacheEntry

__all__ = ["Session", "open_session", "open_graph", "require", "openvino_bf16_is_native", "PACKAGES", "OPENVINO_CONFIG"]

#: Runtime name -> the Python package it needs.
PACKAGES = {"onnxruntime": "onnxruntime", "openvino": "openvino"}

#: OpenVINO CPU settings besides threads and precision: one stream, latency.
OPENVINO_CONFIG: Dict[str, Any] = {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1}


def require(package: str, runtime: str, extra: str = "deploy") -> Any:
    """Import ``package`` or raise one line saying what to install."""
    try:
        return importlib.import_module(package)
    except ImportError:
        raise MonsterError(f"`runtime` {runtime} needs the Python package '{package}', which is not installed: "
                           f"pip install 'monsterpp[{extra}]'") from None


class Session:
    """A loaded graph: ``inputs``/``outputs`` (names), ``run({name: float32 array}) -> {name: array}``;
    ``release()`` hands its working memory back until its next run (a no-op where the runtime shares one
    arena between graphs)."""

    def __init__(self, runtime: str, run, inputs: Sequence[str], outputs: Sequence[str], path: Path,
                 release=None) -> None:
        self.runtime, self._run, self.path = runtime, run, path
        self.inputs, self.outputs = list(inputs), list(outputs)
        self._release = release

    def release(self) -> None:
        if self._release is not None:
            self._release()

    def run(self, feeds: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
        missing = [n for n in self.inputs if n not in feeds]
        if missing:
            raise MonsterError(f"the graph {self.path} takes {', '.join(self.inputs)}; missing {', '.join(missing)}")
        return self._run({n: np.ascontiguousarray(feeds[n], dtype=np.float32) for n in self.inputs})


def openvino_bf16_is_native(core: Any = None) -> bool:
    """Whether OpenVINO's CPU plugin reports native bf16 (AVX-512 BF16 or AMX) on this machine."""
    if core is None:
        core = require("openvino", "openvino").Core()
    try:
        return "BF16" in core.get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    except Exception:  # a plugin that cannot tell: no warning rather than a false one
        return True


def _warn_bf16(core: Any) -> None:
    from monsterpp.core.precision import SlowPrecisionWarning

    if not openvino_bf16_is_native(core):
        warnings.warn("bf16 on cpu: this CPU has no native bfloat16 kernels (no AVX-512 BF16 / AMX), so bf16 runs "
                      "far slower than fp32 here; use precision fp32 (CLI: --precision fp32)",
                      SlowPrecisionWarning, stacklevel=4)


def artefact_for(runtime: str, precision: str) -> str:
    """The entry's artefact a runtime runs at a precision (``onnx``, ``openvino``, ``openvino-int8``)."""
    if runtime == "onnxruntime":
        return "onnx"
    return "openvino-int8" if precision == "int8" else "openvino"


def open_session(entry: CacheEntry, runtime: str, precision: str = "fp32", threads: Optional[int] = None,
                 graph: str = "model", verified: Optional[Dict[str, Any]] = None, repeated: bool = False) -> Session:
    """Open ``entry``'s graph ``graph`` (``model``, the whole network; or a stage's, ``begin``,
    ``step-stereo``, ...: :mod:`monsterpp.runtimes.staged`) for ``runtime`` at ``precision``, after checking
    the artefact against its manifest (:class:`~monsterpp.runtimes.cache.CacheCorruptError` when it does not
    match; ``verified``: that manifest, already checked). ``threads``: CPU threads (``None``: the runtime's
    default, every core). ``repeated``: as :func:`open_graph`'s."""
    name = artefact_for(runtime, precision)
    manifest = entry.verify(name) if verified is None else verified
    folder = entry.artefact(name)
    if runtime == "onnxruntime":
        return open_graph(folder / f"{graph}.onnx", runtime, precision, threads)
    # One compiled-model cache per precision and thread count: OpenVINO 2026.5 keys its cache on the model
    # alone, and an fp32 blob loaded under the bf16 hint returns NaN everywhere.
    blobs = entry.path / "openvino-blobs" / f"{precision}-t{threads or 0}"
    return open_graph(folder / f"{graph}.xml", runtime, precision, threads, blobs, manifest.get("openvino_config"),
                      repeated)


_ARENA_SHARED = []  # the process-wide onnxruntime environment allocator, registered once


def _share_onnxruntime_arena(ort: Any) -> None:
    if _ARENA_SHARED:
        return
    info = ort.OrtMemoryInfo("Cpu", ort.OrtAllocatorType.ORT_ARENA_ALLOCATOR, 0, ort.OrtMemType.DEFAULT)
    try:
        ort.create_and_register_allocator(info, ort.OrtArenaCfg(0, -1, -1, -1))
    except Exception as e:  # onnxruntime's own error types: "already registered" by another user of the process
        if "already" not in str(e).lower():
            raise
    _ARENA_SHARED.append(True)


def open_graph(path: Path, runtime: str, precision: str = "fp32", threads: Optional[int] = None,
               blobs: Optional[Path] = None, openvino_config: Optional[Dict[str, Any]] = None,
               repeated: bool = False) -> Session:
    """Open one graph file (``.onnx``; for OpenVINO also ``.xml``) in ``runtime``; ``blobs``: OpenVINO's
    compiled-model cache folder (``None``: none). ``repeated``: a graph a pass runs many times (a refinement
    step), which OpenVINO compiles with its batch dimension left open (:func:`_open_batch`)."""
    if runtime == "onnxruntime":
        ort = require("onnxruntime", runtime, extra="export")
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = int(threads)
            opts.inter_op_num_threads = 1
        # One arena for every session of the process: the stage graphs run one after another, so their
        # working memory is the largest graph's rather than the sum of one arena per graph (measured on
        # MonSter++ ViT-S at 384x1248: 1.76 GiB peak instead of 3.40; docs: deployment, memory).
        _share_onnxruntime_arena(ort)
        opts.add_session_config_entry("session.use_env_allocators", "1")
        # No memory pattern: with it each session keeps one block sized for all of its planned tensors
        # beside the shared arena; without it the tensors come from the arena and reuse its freed chunks
        # (ViT-S at 384x1248, 32 iterations, whole process: 2133 MiB instead of 2650, benchmarks/bench_runtimes.py).
        opts.enable_mem_pattern = False
        try:
            sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise MonsterError(f"onnxruntime cannot load {path}: {str(e).splitlines()[0]}") from None
        outputs = [o.name for o in sess.get_outputs()]
        return Session(runtime, lambda feeds: dict(zip(outputs, sess.run(outputs, feeds))),
                       [i.name for i in sess.get_inputs()], outputs, path)
    if runtime != "openvino":
        raise MonsterError(f"no graph session for `runtime` {runtime}")
    ov = require("openvino", runtime)
    core = ov.Core()
    if blobs is not None and not repeated:  # a graph with an open batch compiles in a tenth of a second
        core.set_property({"CACHE_DIR": str(blobs)})
    if precision == "bf16":
        _warn_bf16(core)
    config: Dict[str, Any] = dict(OPENVINO_CONFIG, INFERENCE_PRECISION_HINT="bf16" if precision == "bf16" else "f32")
    config.update(openvino_config or {})
    if threads:
        config["INFERENCE_NUM_THREADS"] = int(threads)
    try:
        if repeated:
            compiled = core.compile_model(_open_batch(ov, core, path), "CPU", config)
        else:
            compiled = core.compile_model(str(path), "CPU", config)
    except Exception as e:  # OpenVINO raises RuntimeError subclasses of its own
        if blobs is None or repeated:
            raise MonsterError(f"OpenVINO cannot compile {path}: {_openvino_reason(e)}") from None
        # A damaged compiled blob (the IR itself was checked against its manifest): compile afresh.
        shutil.rmtree(blobs, ignore_errors=True)
        try:
            compiled = core.compile_model(str(path), "CPU", config)
        except Exception as e:
            raise MonsterError(f"OpenVINO cannot compile {path}: {_openvino_reason(e)}") from None
    outputs = [o.get_any_name() for o in compiled.outputs]
    # Each compiled model plans and keeps its own intermediate buffers; released, they are allocated again
    # on its next run, which lets graphs that run one after another share the memory (StageGraphs).
    return Session(runtime, _openvino_run(ov, compiled), [i.get_any_name() for i in compiled.inputs], outputs,
                   path, release=compiled.release_memory)


def _openvino_run(ov: Any, compiled: Any) -> Callable[[Dict[str, np.ndarray]], Dict[str, np.ndarray]]:
    """``run(feeds) -> {output name: array}`` of a compiled model on one infer request.

    Inputs are read in place (a stage graph takes the volumes on every step). Where every output's shape is
    fixed, each run writes into new arrays of its own, handed to the request as its output tensors: the
    request's own output buffers would hold a second copy of all that a graph returns as long as it is open
    (``begin`` of MonSter++ ViT-S at 384x1248 returns 271 MiB; a process running it held 290 MiB less this
    way). Outputs of an open shape are copied out of the request, whose next run overwrites them."""
    request = compiled.create_infer_request()
    ports = list(compiled.outputs)
    names = [o.get_any_name() for o in ports]
    if all(o.get_partial_shape().is_static for o in ports):
        layout = [(tuple(o.get_shape()), o.get_element_type().to_dtype()) for o in ports]

        def run(feeds: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
            arrays = [np.empty(shape, dtype) for shape, dtype in layout]
            for i, a in enumerate(arrays):
                request.set_output_tensor(i, ov.Tensor(a, shared_memory=True))
            request.infer(feeds, share_inputs=True)
            return dict(zip(names, arrays))

        return run

    def run_open(feeds: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
        res = request.infer(feeds, share_inputs=True)
        return {n: np.array(res[compiled.output(n)], copy=True) for n in names}

    return run_open


def _open_batch(ov: Any, core: Any, path: Path) -> Any:
    """The OpenVINO model of ``path`` with every input's first (batch) dimension dynamic; as it is where its
    shapes do not allow that.

    The CPU plugin plans and allocates a static graph's buffers when it compiles it, and keeps them, on top
    of what its infer request allocates for the inputs. With a dynamic dimension it allocates at the first
    run instead (for the shapes it is fed, reused while they do not change) and ``release_memory`` hands
    that back. Measured on MonSter++ ViT-S at 384x1248, 2 threads (``benchmarks/bench_graph_memory.py``):
    ``step-mutual`` compiles in 0.2 s instead of 6.8 s, holds 62 MiB between passes instead of 849 (load and
    request), and runs no slower (0.95x). ``begin`` and ``finish``, which run once a pass, gain no time from
    it; ``begin`` loads faster from its cached blob, and ``finish`` had a larger transient."""
    model = core.read_model(str(path))
    shapes = {p.output(0): p.get_partial_shape() for p in model.get_parameters()}
    if not shapes or any(s.rank.is_dynamic or s.rank.get_length() == 0 for s in shapes.values()):
        return model
    try:
        model.reshape({port: ov.PartialShape([-1] + list(s)[1:]) for port, s in shapes.items()})
    except Exception:  # shapes that tie the batch to a fixed size: the graph as it is
        return core.read_model(str(path))
    return model


def _openvino_reason(error: BaseException) -> str:
    """The cause in an OpenVINO exception's message: its last line that is not a source location
    (``Exception from src/...:132:``), on one line."""
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    causes = [ln for ln in lines if not ln.startswith(("Exception from ", "Check '"))]
    return (causes or lines or [type(error).__name__])[-1]
