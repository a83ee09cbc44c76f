"""The models' memory at a given input size: a per-pixel model of the peak working memory, measured.

:func:`estimate_bytes` is what the row strips (:mod:`monsterpp.inference.tiling`) and the graph runtimes'
memory notice read; ``benchmarks/bench_memory.py --calibrate`` measures the figures behind it.
"""

from __future__ import annotations

from typing import Tuple

import torch

__all__ = ["estimate_bytes", "footprint", "BYTES_PER_PIXEL", "CORR_BYTES_PER_PIXEL_PER_COLUMN", "FIXED_BYTES"]

# Working memory of one forward pass per input pixel (bytes), measured with
# ``python benchmarks/bench_memory.py --calibrate`` (slope of the forward's peak RSS between 192x640 and
# 384x640 on CPU, float32, lean path, 1 thread) and rounded up by about 30 %: measured 1246 (vitt),
# 1039 (vits), 1511 (vitb), 1435 (vitl) for MonSter++ and 1758 for RT-MonSter++ ViT-S. The peak is the
# full-resolution refinement, whose width does not depend on the encoder, hence the similar figures.
# RT-MonSter++ ViT-B/L were not measured (their ViT-S figure plus 25 %).
# The all-pairs correlation of the accuracy model adds a term that grows with the width
# (CORR_BYTES_PER_PIXEL_PER_COLUMN * W per pixel) and is modelled separately.
BYTES_PER_PIXEL = {
    ("monster", "vitt"): 1650,
    ("monster", "vits"): 1650,
    ("monster", "vitb"): 2000,
    ("monster", "vitl"): 2000,
    ("rt", "vits"): 2300,
    ("rt", "vitb"): 2900,
    ("rt", "vitl"): 2900,
}
# (1/4 resolution: h/4 x w/4 x w/4 float32 values at level 0, half that at level 1) / (h x w) = 6/64 * w.
CORR_BYTES_PER_PIXEL_PER_COLUMN = 6.0 / 64.0
#: The Python + PyTorch runtime (about 225 MiB resident on CPU after ``import monsterpp``) and the
#: forward's size-independent working memory, rounded up.
FIXED_BYTES = 512 * 2 ** 20
# bf16 autocast keeps many maps in bfloat16, but its float32 islands and the conversions make the
# peak hard to model; the float32 figure is used (an over-estimate).


def _model_key(model: torch.nn.Module) -> Tuple[str, str]:
    cfg = getattr(model, "config", None)
    return str(getattr(cfg, "variant", "monster")), str(getattr(cfg, "encoder", "vitl"))


def footprint(model: torch.nn.Module, width: int, batch: int) -> Tuple[int, float]:
    """``(fixed bytes, bytes per input row)`` of the memory model behind :func:`estimate_bytes`."""
    variant, encoder = _model_key(model)
    table = {k[1]: v for k, v in BYTES_PER_PIXEL.items() if k[0] == variant} or {"": max(BYTES_PER_PIXEL.values())}
    per_px = table.get(encoder, max(table.values()))
    if variant == "monster":
        per_px += CORR_BYTES_PER_PIXEL_PER_COLUMN * width
    weights = sum(t.numel() * t.element_size() for t in list(model.parameters()) + list(model.buffers()))
    return FIXED_BYTES + weights, batch * width * per_px


def estimate_bytes(model: torch.nn.Module, height: int, width: int, batch: int = 1) -> int:
    """Estimated peak memory (bytes) of a process running ``model`` on a ``batch x height x width``
    input (padded size): the runtime and fixed working memory (:data:`FIXED_BYTES`), the model's
    parameters and buffers, and the measured per-pixel working memory (:data:`BYTES_PER_PIXEL`; models
    not in the table count as the largest encoder of their variant). Measured on CPU; on a GPU it is a
    conservative figure for the device memory."""
    fixed, per_row = footprint(model, width, batch)
    return int(fixed + height * per_row)

