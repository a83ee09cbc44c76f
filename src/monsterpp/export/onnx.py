"""ONNX export through ``torch.export`` (the dynamo exporter) and an onnxruntime check.

The exported graph takes ``left``, ``right`` float32 ``(B, 3, H, W)`` RGB in [0, 255] (H, W
multiples of 32; pad as :class:`monsterpp.inference.steps.InputPadder` does) and returns
``disparity`` ``(B, 1, H, W)``. Iterations and the disparity range are fixed at export time.
Two options widen the interface: ``warm_start`` adds an ``init_disp`` ``(B, 1, H, W)`` input (the
starting disparity, e.g. the previous video frame's), ``confidence`` a ``confidence`` ``(B, 1, H, W)``
output (:mod:`monsterpp.models.confidence`; for models that declare ``supports_confidence``).

Export works because the forward pass has no host synchronisation: the monocular alignment is
tensor arithmetic, loops run over Python integers derived from shapes, and every op has an ONNX
counterpart (grid_sample -> GridSample, convex upsampling without im2col).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Dict, Optional, Union

import torch
import torch.nn as nn

from monsterpp.core.errors import InputError, MonsterError


class _Exportable(nn.Module):
    """Freezes ``iters`` / ``max_disp`` and the test-mode return type for tracing."""

    def __init__(self, model: nn.Module, iters: int, max_disp: int, confidence: bool = False) -> None:
        super().__init__()
        self.model = model
        self.iters = iters
        self.max_disp = max_disp
        self.confidence = confidence

    def forward(self, left: torch.Tensor, right: torch.Tensor, init_disp: Optional[torch.Tensor] = None):
        kw = {} if init_disp is None else {"init_disp": init_disp}
        if self.confidence:
            kw["return_confidence"] = True
        return self.model(left, right, iters=self.iters, test_mode=True, max_disp=self.max_disp, **kw)


def graph_names(confidence: bool = False, warm_start: bool = False):
    """``(input names, output names)`` of a graph exported with these options."""
    return (["left", "right"] + (["init_disp"] if warm_start else []),
            ["disparity"] + (["confidence"] if confidence else []))


def _optimize(model) -> None:
    """onnxscript's optimisation of the exported graph (what ``torch.onnx.export(optimize=True)`` runs:
    inlining, constant folding, its pattern rewrites, unused-node removal), less its no-op rules.

    Those rules match constants within 1e-8 of 0 or 1 (``x + 1e-12`` becomes ``x``): that removed the
    ``eps * eps`` ridge of the monocular alignment's normal equations
    (:func:`monsterpp.mono.align_scale_shift`), so that an empty fit, which is 0 / 1e-12 = 0 in PyTorch,
    became 0 / 0 = NaN in the graph (seen on RT-MonSter++ at 384x1248 with the parity weights). Without
    the private rule tables of another onnxscript version, the full optimisation runs.

    ``SlicesSplit`` (two slices of one tensor into one split) is left out as well: its two-output pattern
    is matched against every pair of slices, which took 15 of the 18 s of this optimisation on a
    3,700-node graph (the MiDaS stand-in model) and changed no node there."""
    from onnxscript import optimizer, rewriter

    try:
        no_op = set(rewriter._no_op.rules)
        rules = [r for r in rewriter._DEFAULT_REWRITE_RULES
                 if r not in no_op and getattr(r, "name", None) != "SlicesSplit"]
    except (AttributeError, TypeError):  # another onnxscript: its own full optimisation
        optimizer.optimize_ir(model)
        return
    optimizer.inline(model)
    for _ in range(2):
        optimizer.fold_constants(model)
        rewriter.rewrite(model, pattern_rewrite_rules=rules)
        optimizer.remove_unused_nodes(model)


def _require(module: str):
    try:
        return __import__(module)
    except ImportError:
        raise MonsterError(f"ONNX export needs the '{module}' package: pip install 'monsterpp[export]'") from None


def export_onnx(
    model: nn.Module,
    path: Union[str, os.PathLike],
    height: int,
    width: int,
    *,
    iters: Optional[int] = None,
    max_disp: Optional[int] = None,
    dynamic_shape: bool = False,
    batch_size: int = 1,
    opset: int = 18,
    confidence: bool = False,
    warm_start: bool = False,
) -> Path:
    """Export ``model`` to ONNX at ``height`` x ``width`` and write it atomically to ``path``.

    ``dynamic_shape=True`` makes height and width symbolic (multiples of 32; the example size must
    then be at least 64 x 64). ``confidence``, ``warm_start``: the graph's extra output and input
    (module docstring). Returns the path.
    """
    _require("onnx")
    _require("onnxscript")
    if height % 32 or width % 32 or height <= 0 or width <= 0:
        raise InputError(f"export size must be positive multiples of 32, got {height}x{width}")
    cfg = model.config
    iters = cfg.iters if iters is None else int(iters)
    max_disp = cfg.max_disp if max_disp is None else int(max_disp)
    if confidence and not getattr(model, "supports_confidence", False):
        raise InputError(f"{type(model).__name__} does not compute a confidence; export it without `confidence`")
    wrapper = _Exportable(model.eval(), iters, max_disp, confidence).eval()
    device = next(model.parameters()).device
    g = torch.Generator().manual_seed(0)
    left = (torch.rand(batch_size, 3, height, width, generator=g) * 255).to(device)
    right = torch.roll(left, shifts=-4, dims=-1)
    example = (left, right) + ((torch.full((batch_size, 1, height, width), 4.0, device=device),) if warm_start else ())
    input_names, output_names = graph_names(confidence, warm_start)

    kwargs: Dict = {}
    if dynamic_shape:
        from torch.export import Dim

        if height < 64 or width < 64:
            raise InputError("dynamic-shape export needs an example size of at least 64x64")
        # Multiples of 32 keep every pyramid level integral; the bounds are generous, not a promise
        # that such sizes fit in memory.
        hs = Dim("h32", min=2, max=256)
        ws = Dim("w32", min=2, max=256)
        spec = {2: 32 * hs, 3: 32 * ws}
        kwargs["dynamic_shapes"] = (spec,) * len(example)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=str(path.parent), prefix=f".{path.name}.", suffix=".tmp.onnx")
    os.close(fd)
    try:
        with torch.inference_mode(False), torch.no_grad():
            program = torch.onnx.export(
                wrapper, example, dynamo=True, opset_version=opset, input_names=input_names,
                output_names=output_names, verbose=False, optimize=False, **kwargs,
            )
        _optimize(program.model)
        # Weights inline when they fit a protobuf (< 2 GiB): a single self-contained file.
        program.save(tmp, external_data=False)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def verify_onnx(
    path: Union[str, os.PathLike],
    model: nn.Module,
    height: int,
    width: int,
    *,
    iters: Optional[int] = None,
    max_disp: Optional[int] = None,
    batch_size: int = 1,
    seed: int = 123,
) -> Dict[str, float]:
    """Run the exported graph with onnxruntime (CPU) and the PyTorch model on fresh random inputs.

    Returns ``{"mean_abs_diff", "max_abs_diff", "onnx_seconds", "torch_seconds"}`` in pixels/seconds.
    """
    ort = _require("onnxruntime")
    import numpy as np

    cfg = model.config
    iters = cfg.iters if iters is None else int(iters)
    max_disp = cfg.max_disp if max_disp is None else int(max_disp)
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(batch_size, 3, height, width, generator=g) * 255
    right = torch.roll(left, shifts=-6, dims=-1)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    t = time.perf_counter()
    out = sess.run(["disparity"], {"left": left.numpy(), "right": right.numpy()})[0]
    t_onnx = time.perf_counter() - t
    device = next(model.parameters()).device
    t = time.perf_counter()
    with torch.inference_mode():
        ref = model(left.to(device), right.to(device), iters=iters, test_mode=True, max_disp=max_disp).cpu().numpy()
    t_torch = time.perf_counter() - t
    diff = np.abs(out - ref)
    return {"mean_abs_diff": float(diff.mean()), "max_abs_diff": float(diff.max()),
            "onnx_seconds": t_onnx, "torch_seconds": t_torch}
