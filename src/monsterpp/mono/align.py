"""Global scale/shift alignment of monocular inverse depth to stereo disparity."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


def align_scale_shift(
    mono: Any,
    stereo: Any,
    *,
    percentile: float = 0.2,
    min_mono: float = 1e-2,
    eps: float = 1e-6,
    solver: str = "stable",
) -> Any:
    """Least-squares ``s * mono + t ~ stereo`` per sample; returns ``s * mono + t``.

    ``mono``, ``stereo``: ``(B, 1, H, W)`` torch tensors, or numpy arrays (the graph runtimes' monocular
    maps; the ``"stable"`` solver, in float32 as on tensors). Pixels used in the fit, per sample (the official
    rule, which differs from the paper's "20 %-90 % of the stereo disparity"): stereo > 0,
    mono > ``min_mono`` and mono strictly above its own ``percentile`` order statistic (the
    value at sorted index ``int(percentile * H * W)``). The normal equations carry an ``eps``
    ridge; an empty mask therefore gives ``s = t = 0``.

    ``solver``:

    * ``"stable"`` (default) solves from centred moments, accurate to float32 precision in every
      regime and independent of the thread count.
    * ``"official"`` forms the raw float32 normal equations ``X^T X`` over the selected pixels (in
      their original order, by matrix products) and solves them by 2x2 LU with partial pivoting,
      as the official code's ``torch.linalg.solve`` does.

    The two agree to ~1e-6 relative whenever the monocular map has a spread of more than a few
    hundredths of its mean. When it is nearly constant (the real-time model re-aligns an already
    aligned map every iteration, and random weights make the first fit nearly flat) the official
    float32 system is ill-conditioned: its result then varies with the BLAS thread count by more
    than 0.1 px, so no implementation can track it more closely than that (see docs/fidelity.md).

    Both are tensor arithmetic on the device (no ``.item()``, no data-dependent shapes), so the
    function can be exported and captured in graphs.
    """
    if isinstance(mono, np.ndarray):
        return _align_numpy(mono, np.asarray(stereo), percentile, min_mono, eps, solver)
    b = mono.shape[0]
    x = mono.reshape(b, -1).float()
    y = stereo.reshape(b, -1).float()
    n_pix = x.shape[1]
    # int(0.2 * n) == n * 200 // 1000 exactly; integer arithmetic keeps the index symbolic when
    # the graph is exported with dynamic shapes instead of freezing it to the example size.
    per_mille = int(round(percentile * 1000))
    k = n_pix * per_mille // 1000
    threshold = torch.sort(x, dim=1).values[:, k : k + 1]
    m = (y > 0) & (x > min_mono) & (x > threshold)
    if solver == "official":
        scale, shift = _solve_official(x, y, m, eps)
    elif solver == "stable":
        scale, shift = _solve_stable(x, y, m.float(), eps)
    else:
        raise ValueError(f"solver must be 'official' or 'stable', got {solver!r}")
    out = scale.view(b, 1, 1, 1) * mono.float() + shift.view(b, 1, 1, 1)
    return out.to(mono.dtype)


def _solve_official(x: torch.Tensor, y: torch.Tensor, m: torch.Tensor, eps: float):
    # Selected pixels first, in their original order (a stable sort of the mask), the rest zeroed:
    # the same operands as the official boolean-mask compaction, without a data-dependent shape.
    order = torch.sort((~m).to(torch.uint8), dim=1, stable=True).indices
    mf = torch.gather(m, 1, order).float()
    xs = torch.gather(x, 1, order) * mf
    ys = torch.gather(y, 1, order) * mf
    design = torch.stack([xs, mf], dim=2)  # (B, N, 2): [mono, 1] rows, zero rows past the selection
    ata = torch.matmul(design.transpose(1, 2), design)  # (B, 2, 2)
    atb = torch.matmul(design.transpose(1, 2), ys.unsqueeze(2))  # (B, 2, 1)
    a11 = ata[:, 0, 0] + eps
    a12 = ata[:, 0, 1]
    a21 = ata[:, 1, 0]
    a22 = ata[:, 1, 1] + eps
    b1 = atb[:, 0, 0]
    b2 = atb[:, 1, 0]
    # LU with partial pivoting (LAPACK getrf/getrs on a 2x2 system).
    swap = a21.abs() > a11.abs()
    p11, p12, p21, p22 = (torch.where(swap, a21, a11), torch.where(swap, a22, a12),
                          torch.where(swap, a11, a21), torch.where(swap, a12, a22))
    q1, q2 = torch.where(swap, b2, b1), torch.where(swap, b1, b2)
    lower = p21 * (1.0 / p11)
    u22 = p22 - lower * p12
    shift = (q2 - lower * q1) / u22
    scale = (q1 - p12 * shift) / p11
    return scale, shift


def _solve_stable(x: Any, y: Any, m: Any, eps: float):
    """The closed form below on ``(B, N)`` tensors or numpy arrays (``m``: the float mask)."""
    if isinstance(x, np.ndarray):
        total, n_safe = (lambda a: a.sum(1, keepdims=True)), (lambda n: np.maximum(n, 1.0))
    else:
        total, n_safe = (lambda a: a.sum(1, keepdim=True)), (lambda n: n.clamp(min=1.0))
    n = total(m)
    mx = total(m * x) / n_safe(n)
    my = total(m * y) / n_safe(n)
    dx = (x - mx) * m
    sxx = total(dx * dx)
    sxy = total(dx * (y - my))
    # Ridge-regularised normal equations [[Sxx, Sx], [Sx, n]] + eps*I with Sxx = sxx + n*mx^2 and
    # Sx = n*mx, solved in closed form. Expanding the determinant and numerators by hand cancels
    # the large n^2*mx^2 terms exactly instead of in floating point.
    det = sxx * n + eps * (sxx + n * mx * mx + n) + eps * eps
    scale = (n * sxy + eps * (sxy + n * mx * my)) / det
    shift = (n * (my * sxx - mx * sxy) + eps * n * my) / det
    return scale, shift


def _align_numpy(mono: np.ndarray, stereo: np.ndarray, percentile: float, min_mono: float, eps: float,
                 solver: str) -> np.ndarray:
    """:func:`align_scale_shift` on numpy arrays: the same mask and the ``"stable"`` solver's closed form."""
    if solver != "stable":
        raise ValueError(f"numpy arrays are aligned with the 'stable' solver, got {solver!r}")
    b = mono.shape[0]
    x = mono.reshape(b, -1).astype(np.float32)
    y = stereo.reshape(b, -1).astype(np.float32)
    k = x.shape[1] * int(round(percentile * 1000)) // 1000
    threshold = np.partition(x, k, axis=1)[:, k:k + 1]  # the value at sorted index k, as torch.sort gives it
    m = ((y > 0) & (x > min_mono) & (x > threshold)).astype(np.float32)
    scale, shift = _solve_stable(x, y, m, eps)
    out = scale.reshape(b, 1, 1, 1) * mono.astype(np.float32) + shift.reshape(b, 1, 1, 1)
    return out.astype(np.float32)
