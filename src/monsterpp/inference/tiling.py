"""Row-strip tiling: stereo inference under a memory budget at any image size.

A rectified pair can be cut into horizontal strips of full width without cutting any epipolar line:
every match a pixel can have lies in its own row, so each strip keeps the whole disparity search.
:func:`predict_in_strips` runs the model on overlapping strips and blends the overlaps with linear
ramps, so peak memory is that of one strip (linear in its pixels) whatever the image height.

What a strip does lose is context above and below it: the monocular branch sees a shorter image and
the global scale/shift alignment is fitted per strip; the result is therefore close to, not equal to,
the whole-image result (``benchmarks/bench_memory.py`` measures the difference; with one strip the
result is the untiled one exactly).

:func:`strip_rows_for_budget` picks the strip height from a per-pixel memory model of the network
(:func:`monsterpp.models.memory.estimate_bytes`), measured by ``benchmarks/bench_memory.py --calibrate``.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Callable, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from monsterpp.core.errors import InputError
from monsterpp.core.types import is_tensor
from monsterpp.models.memory import footprint

__all__ = ["plan_strips", "blend_weights", "predict_in_strips", "strip_rows_for_budget",
           "resolve_strips", "parse_memory", "MIN_STRIP_ROWS"]

log = logging.getLogger(__name__)

#: Rows of the smallest strip: the accuracy model's 1/32 features need two rows.
MIN_STRIP_ROWS = 64
#: Default rows shared by neighbouring strips (each side of a seam sees 32 rows of the other).
DEFAULT_OVERLAP = 64


def parse_memory(text: str) -> int:
    """``"8G"``, ``"8GB"``, ``"512M"``, ``"1.5g"`` or a plain number of GiB -> bytes (binary units);
    ``"auto"``: this machine's physical memory (:func:`monsterpp.inference.hostmem.physical_memory`)."""
    if str(text).strip().lower() == "auto":
        from monsterpp.inference.hostmem import physical_memory

        return physical_memory()
    t = str(text).strip().lower().removesuffix("b").removesuffix("i")
    units = {"k": 2 ** 10, "m": 2 ** 20, "g": 2 ** 30, "t": 2 ** 40}
    scale = 2 ** 30
    if t and t[-1] in units:
        scale, t = units[t[-1]], t[:-1]
    try:
        value = float(t)
    except ValueError:
        raise InputError(f"cannot read a memory size from {text!r}; use e.g. 8G, 512M, 6.5 (GiB) or auto") from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"a memory budget must be positive, got {text!r}")
    return int(value * scale)


def strip_rows_for_budget(model: torch.nn.Module, height: int, width: int, budget: int, batch: int = 1,
                          overlap: int = DEFAULT_OVERLAP) -> Optional[int]:
    """Rows per strip (a multiple of 32, at least :data:`MIN_STRIP_ROWS`) whose estimated peak fits
    ``budget`` bytes, or ``None`` when the whole ``height`` fits (no tiling needed). Raises
    :class:`InputError` when not even the smallest strip fits, naming what would."""
    fixed, per_row = footprint(model, width, batch)  # once: it sums the model's parameters

    def estimate(rows: int) -> int:
        return int(fixed + rows * per_row)

    if estimate(height) <= budget:
        return None
    smallest = max(MIN_STRIP_ROWS, _round_up(overlap + 32, 32))
    need = estimate(smallest)
    if need > budget:
        raise InputError(
            f"a {height}x{width} pair (padded) does not fit `max_memory` {budget / 2 ** 30:.2f} GiB: one pass needs "
            f"about {estimate(height) / 2 ** 30:.2f} GiB, and even a {smallest}-row strip of this width about "
            f"{need / 2 ** 30:.2f} GiB (weights included); raise `max_memory` or give smaller images")
    rows = smallest
    while rows + 32 < height and estimate(rows + 32) <= budget:
        rows += 32
    return rows


def resolve_strips(model: torch.nn.Module, shape: Sequence[int], max_memory: Optional[Union[int, float, str]],
                   strip_rows: Optional[int], overlap: Optional[int]) -> Tuple[Optional[int], int]:
    """``(rows per strip, or None for one whole-image pass; overlap)`` for a padded ``(B, 3, H, W)`` input
    and :func:`monsterpp.inference.oneshot.predict`'s ``max_memory`` / ``strip_rows`` / ``strip_overlap``
    arguments (validated here, with errors naming them)."""
    if overlap is not None and (isinstance(overlap, bool) or not isinstance(overlap, (int, np.integer))
                                or overlap < 0):
        raise InputError(f"strip_overlap must be a non-negative number of rows, got {overlap!r}")
    b, _, h, w = shape
    if strip_rows is not None:
        if isinstance(strip_rows, bool) or not isinstance(strip_rows, (int, np.integer)) \
                or strip_rows < MIN_STRIP_ROWS or strip_rows % 32:
            raise InputError(f"strip_rows must be a multiple of 32 and at least {MIN_STRIP_ROWS}, "
                             f"got {strip_rows!r}")
        if overlap is None:
            overlap = min(DEFAULT_OVERLAP, int(strip_rows) // 2)
        if overlap >= strip_rows:
            raise InputError(f"strip_overlap ({overlap}) must be smaller than strip_rows ({strip_rows})")
        return (None if strip_rows >= h else int(strip_rows)), int(overlap)
    overlap = DEFAULT_OVERLAP if overlap is None else int(overlap)
    if max_memory is None:
        return None, overlap
    budget = parse_memory(max_memory) if isinstance(max_memory, str) else max_memory
    if isinstance(budget, bool) or not isinstance(budget, (int, float, np.integer, np.floating)) \
            or not np.isfinite(budget) or budget <= 0:
        raise InputError(f"max_memory must be a positive number of bytes or a size such as '8G', got {max_memory!r}")
    return strip_rows_for_budget(model, h, w, int(budget), batch=b, overlap=overlap), overlap


def _round_up(v: int, m: int) -> int:
    return -(-v // m) * m


def plan_strips(height: int, rows: int, overlap: int = DEFAULT_OVERLAP) -> List[Tuple[int, int]]:
    """Row ranges ``[(start, stop), ...]`` of strips ``rows`` high covering ``0..height``, neighbours
    sharing at least ``overlap`` rows, spread evenly (first at 0, last ending at ``height``). One
    strip when ``rows >= height``."""
    if rows <= 0 or overlap < 0:
        raise InputError(f"strip rows must be positive and overlap non-negative, got {rows} and {overlap}")
    if rows >= height:
        return [(0, height)]
    if overlap >= rows:
        raise InputError(f"the strip overlap ({overlap} rows) must be smaller than the strip ({rows} rows)")
    n = math.ceil((height - overlap) / (rows - overlap))
    n = max(n, 2)
    starts = [round(i * (height - rows) / (n - 1)) for i in range(n)]
    return [(s, s + rows) for s in starts]


def blend_weights(strips: Sequence[Tuple[int, int]], height: int) -> List[np.ndarray]:
    """Per-strip row weights ``(rows,)`` float32 that sum to one over every image row: inside the rows a strip
    shares with a neighbour the weight ramps linearly from one strip to the other; elsewhere 1."""
    ws = []
    for i, (s, e) in enumerate(strips):
        w = np.ones(e - s, dtype=np.float64)
        if i > 0:  # ramp up across the rows shared with the previous strip
            n = strips[i - 1][1] - s
            if n > 0:
                w[:n] = np.arange(1, n + 1, dtype=np.float64) / (n + 1)
        if i + 1 < len(strips):  # and down across those shared with the next
            n = e - strips[i + 1][0]
            if n > 0:
                w[e - s - n:] = np.minimum(w[e - s - n:], np.arange(n, 0, -1, dtype=np.float64) / (n + 1))
        ws.append(w)
    # Normalise exactly (ramps of unequal overlaps would not sum to one by construction).
    total = np.zeros(height, dtype=np.float64)
    for (s, e), w in zip(strips, ws):
        total[s:e] += w
    return [(w / total[s:e]).astype(np.float32) for (s, e), w in zip(strips, ws)]


def predict_in_strips(run: Callable[..., Tuple[Any, Optional[Any]]], left: Any, right: Any, rows: int,
                      overlap: int = DEFAULT_OVERLAP, init_disp: Optional[Any] = None) -> Tuple[Any, Optional[Any]]:
    """Run ``run(left_strip, right_strip, init_strip) -> (disp, conf or None)`` on row strips of the
    padded ``(B, 3, H, W)`` views (torch tensors or numpy arrays) and blend the ``(B, C, rows, W)`` results
    (the confidence ``(B, 1, rows, W)``) into float32 ``(B, C, H, W)`` of the same kind.

    ``rows`` must be a multiple of 32 (the models' input granularity); so must ``H``.
    """
    h = left.shape[-2]
    if rows % 32:
        raise InputError(f"strip rows must be a multiple of 32, got {rows}")
    strips = plan_strips(h, rows, overlap)
    if len(strips) == 1:
        return run(left, right, init_disp)
    weights = blend_weights(strips, h)
    log.info("running %dx%d as %d row strips of %d rows (neighbours share at least %d)", h, left.shape[-1],
             len(strips), rows, overlap)
    disp = conf = None
    for (s, e), w in zip(strips, weights):
        d, c = run(left[..., s:e, :], right[..., s:e, :], None if init_disp is None else init_disp[..., s:e, :])
        tensors = is_tensor(d)
        w = (torch.from_numpy(w).to(d.device) if tensors else w).reshape(1, 1, -1, 1)
        if disp is None:
            # The maps may carry more channels than the confidence (the monocular maps ride along).
            zeros = (lambda shape: d.new_zeros(shape, dtype=torch.float32)) if tensors else \
                (lambda shape: np.zeros(shape, np.float32))
            disp = zeros(d.shape[:2] + (h, d.shape[-1]))
            conf = None if c is None else zeros(c.shape[:2] + (h, c.shape[-1]))
        disp[..., s:e, :] += (d.float() if tensors else d.astype(np.float32)) * w
        if c is not None:
            conf[..., s:e, :] += (c.float() if tensors else c.astype(np.float32)) * w
    return disp, conf
