"""Global scale/shift alignment of monocular inverse depth to stereo disparity."""

from __future__ import annotations

import torch


def align_scale_shift(
    mono: torch.Tensor,
    stereo: torch.Tensor,
    *,
    percentile: float = 0.2,
    min_mono: float = 1e-2,
    eps: float = 1e-6,
) -> torch.Tensor:
    """Least-squares ``s * mono + t ~ stereo`` per sample; returns ``s * mono + t``.

    ``mono``, ``stereo``: ``(B, 1, H, W)``. Pixels used in the fit, per sample (the official
    rule, which differs from the paper's "20 %-90 % of the stereo disparity"): stereo > 0,
    mono > ``min_mono`` and mono strictly above its own ``percentile`` order statistic (the
    value at sorted index ``int(percentile * H * W)``). The normal equations carry a ``eps``
    ridge as in the official solver; an empty mask therefore gives ``s = t = 0``.

    Everything is tensor arithmetic on the device (no ``.item()``), so the function can be
    exported and captured in graphs. Computed in float32, with centred moments for accuracy.
    """
    b = mono.shape[0]
    x = mono.reshape(b, -1).float()
    y = stereo.reshape(b, -1).float()
    n_pix = x.shape[1]
    k = int(percentile * n_pix)
    threshold = torch.sort(x, dim=1).values[:, k : k + 1]
    m = ((y > 0) & (x > min_mono) & (x > threshold)).float()

    n = m.sum(1, keepdim=True)
    n_safe = n.clamp(min=1.0)
    mx = (m * x).sum(1, keepdim=True) / n_safe
    my = (m * y).sum(1, keepdim=True) / n_safe
    dx = (x - mx) * m
    sxx = (dx * dx).sum(1, keepdim=True)
    sxy = (dx * (y - my)).sum(1, keepdim=True)
    # Ridge-regularised normal equations [[Sxx, Sx], [Sx, n]] + eps*I with Sxx = sxx + n*mx^2 and
    # Sx = n*mx, solved in closed form. Expanding the determinant and numerators by hand cancels
    # the large n^2*mx^2 terms exactly instead of in floating point.
    det = sxx * n + eps * (sxx + n * mx * mx + n) + eps * eps
    scale = (n * sxy + eps * (sxy + n * mx * my)) / det
    shift = (n * (my * sxx - mx * sxy) + eps * n * my) / det
    out = scale.view(b, 1, 1, 1) * mono.float() + shift.view(b, 1, 1, 1)
    return out.to(mono.dtype)
