"""Per-pixel confidence from quantities the stereo models already compute (our addition).

Neither the paper nor the official code defines a confidence; ours combines two signals the
forward pass has at hand, both in ``[0, 1]`` with higher meaning more reliable:

* **Volume peak mass** :func:`volume_mass`: the probability that the initial cost volume's
  distribution (the softmax over disparity hypotheses that the initial disparity is regressed
  from) puts within ``+-radius`` hypotheses of the *final* estimate. A sharp, single peak at
  the answer gives ~1; a flat (textureless) or multi-modal (repetitive texture, occlusion)
  distribution, or a final answer that moved away from the volume's mode, gives little.
* **Branch agreement** :func:`agreement`: ``exp(-|d_stereo - d_mono| / tau)`` between the
  final stereo disparity and the monocular branch's disparity after its scale/shift alignment
  and mutual refinement (the SGA output), both at full resolution. The monocular branch fails
  in different places than matching does (it needs no texture and sees occluded pixels), so
  where the two disagree at least one of them is wrong.

The model's confidence is their product :func:`stereo_confidence`. An optional third factor,
:func:`left_right_consistency`, needs a second forward pass on the mirrored pair and is
applied by :func:`monsterpp.inference.oneshot.predict` (``lr_check=True``), not inside ``forward``.

Everything here is tensor arithmetic on the model's device (no host synchronisation); the left-right factor
also takes the numpy arrays of the graph runtimes.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["volume_mass", "agreement", "stereo_confidence", "left_right_consistency",
           "VOLUME_RADIUS", "AGREEMENT_TAU", "LR_TAU"]

# Window half-width, in hypotheses of the volume (1/4 resolution for MonSter++: +-4 px at full
# resolution; 1/16 for RT-MonSter++). One hypothesis either side tolerates the sub-hypothesis
# refinement the GRUs add while still separating a peaked from a spread distribution.
VOLUME_RADIUS = 1.0
# Pixels of stereo/mono disagreement at which the agreement factor falls to 1/e.
AGREEMENT_TAU = 2.0
# Pixels of left-right disagreement at which the left-right factor falls to 1/e.
LR_TAU = 1.0


def _cdf_at(cdf: torch.Tensor, pos: torch.Tensor, spatial: torch.Tensor) -> torch.Tensor:
    """Linearly interpolated ``cdf (B, D+1, h*w)`` at continuous index ``pos (B, N)`` for the
    low-resolution cells ``spatial (N,)`` (flat index into ``h*w``) -> ``(B, N)``."""
    n_edges, hw = cdf.shape[1], cdf.shape[2]
    pos = pos.clamp(0.0, n_edges - 1.0)
    j0 = pos.floor().clamp(max=n_edges - 2.0)
    frac = pos - j0
    flat = cdf.reshape(cdf.shape[0], -1)
    idx0 = j0.long() * hw + spatial.unsqueeze(0)
    lo = torch.gather(flat, 1, idx0)
    hi = torch.gather(flat, 1, idx0 + hw)
    return lo + (hi - lo) * frac


def volume_mass(prob: torch.Tensor, disp: torch.Tensor, scale: int, radius: float = VOLUME_RADIUS) -> torch.Tensor:
    """Probability mass of a disparity distribution within ``+-radius`` hypotheses of ``disp``.

    Args:
        prob: ``(B, D, h, w)`` probabilities over hypotheses ``0..D-1`` (hypothesis ``k`` means
            ``k * scale`` pixels at full resolution), summing to 1 over ``D``.
        disp: ``(B, 1, H, W)`` full-resolution disparity in pixels, ``H = h * scale``, ``W = w * scale``.
        scale: full-resolution pixels per volume cell.

    Returns:
        ``(B, 1, H, W)`` in ``[0, 1]``. Each hypothesis is taken as a uniform bin
        ``[k - 1/2, k + 1/2]``, so the mass of a window is exact for fractional ends; each
        full-resolution pixel reads the volume cell it lies in. Only ``(B, H*W)``-sized
        gathers are made: the volume is never upsampled to full resolution.
    """
    b, n_hyp, h, w = prob.shape
    hh, ww = disp.shape[-2:]
    cdf = torch.cat((prob.new_zeros(b, 1, h, w), prob.float().cumsum(1)), 1).reshape(b, n_hyp + 1, h * w)
    ys = torch.div(torch.arange(hh, device=disp.device), scale, rounding_mode="floor").clamp(max=h - 1)
    xs = torch.div(torch.arange(ww, device=disp.device), scale, rounding_mode="floor").clamp(max=w - 1)
    spatial = (ys.view(-1, 1) * w + xs.view(1, -1)).reshape(-1)
    centre = disp.float().reshape(b, -1) / scale + 0.5  # bin k spans [k, k + 1] in cdf coordinates
    mass = _cdf_at(cdf, centre + radius, spatial) - _cdf_at(cdf, centre - radius, spatial)
    return mass.clamp(0.0, 1.0).view(b, 1, hh, ww)


def agreement(disp: torch.Tensor, other: torch.Tensor, tau: float = AGREEMENT_TAU) -> torch.Tensor:
    """``exp(-|disp - other| / tau)``: 1 where two disparity maps ``(B, 1, H, W)`` agree."""
    return torch.exp(-(disp.float() - other.float()).abs() / tau)


def stereo_confidence(prob: torch.Tensor, disp: torch.Tensor, disp_mono: Optional[torch.Tensor],
                      scale: int) -> torch.Tensor:
    """The models' confidence ``(B, 1, H, W)``: volume peak mass times branch agreement (module doc);
    the volume term alone for a model without a monocular branch (``disp_mono`` ``None``)."""
    mass = volume_mass(prob, disp, scale)
    return mass if disp_mono is None else mass * agreement(disp, disp_mono)


def left_right_consistency(disp_left: Any, disp_right: Any, tau: float = LR_TAU) -> Any:
    """Left-right check as a soft factor ``(B, 1, H, W)`` in ``[0, 1]``.

    ``disp_left``: left-view disparity; ``disp_right``: right-view disparity (positive, a right
    pixel ``x`` matches left ``x + d``), both ``(B, 1, H, W)`` torch tensors or numpy arrays (the graph
    runtimes'). Each left pixel reads the right map at ``x - d_left`` (linear interpolation, the coordinate
    clamped to the image) and scores ``exp(-|d_left - d_right| / tau)``; pixels whose match falls outside
    the right image (seen by the left camera only) get 0.
    """
    if isinstance(disp_left, np.ndarray):
        return _lr_numpy(disp_left, np.asarray(disp_right), tau)
    b, _, h, w = disp_left.shape
    dl = disp_left.float()
    xs = torch.arange(w, device=dl.device, dtype=torch.float32).view(1, 1, w).expand(b, h, w)
    ys = torch.arange(h, device=dl.device, dtype=torch.float32).view(1, h, 1).expand(b, h, w)
    xr = xs - dl[:, 0]
    # align_corners=True: -1 and +1 are the centres of the first and last pixels.
    grid = torch.stack((2.0 * xr / max(w - 1, 1) - 1.0, 2.0 * ys / max(h - 1, 1) - 1.0), dim=-1)
    dr = F.grid_sample(disp_right.float(), grid, mode="bilinear", padding_mode="border", align_corners=True)
    inside = ((xr >= -0.5) & (xr <= w - 0.5)).unsqueeze(1)
    return torch.where(inside, agreement(dl, dr, tau), torch.zeros_like(dl))


def _lr_numpy(disp_left: np.ndarray, disp_right: np.ndarray, tau: float) -> np.ndarray:
    """:func:`left_right_consistency` on numpy arrays: the same linear read of the right map along each row."""
    w = disp_left.shape[-1]
    dl = disp_left.astype(np.float32)
    xr = np.arange(w, dtype=np.float32) - dl[:, 0]  # (B, H, W)
    x = np.clip(xr, 0.0, w - 1.0)  # grid_sample's "border" padding
    x0 = np.floor(x)
    frac = x - x0
    i0 = x0.astype(np.int64)
    i1 = np.minimum(i0 + 1, w - 1)
    row = disp_right[:, 0].astype(np.float32)
    dr = (np.take_along_axis(row, i0, 2) * (1.0 - frac) + np.take_along_axis(row, i1, 2) * frac)[:, None]
    inside = ((xr >= -0.5) & (xr <= w - 0.5))[:, None]
    return np.where(inside, np.exp(-np.abs(dl - dr) / tau), 0.0).astype(np.float32)
