"""Classical plane-sweep multi-view stereo: the MVS counterpart of SGBM for comparisons.

The same fronto-parallel planes as the model (uniform in log depth between ``d_min`` and
``d_max``), swept on the *images*: each source view is warped into the reference by the plane's
homography (:func:`~monsterpp.volume.homography.homography_warp`), and a window-based photometric
score compares it with the reference -- ZNCC (zero-mean normalised cross-correlation, invariant
to gain and offset) or census (Hamming distance of local brightness-order bit strings, robust to
any monotonic change). Scores are averaged over the source views that see the point, the best
plane wins (winner-take-all) with a parabolic sub-plane refinement, and a median filter of the
plane index removes isolated outliers. Everything is batched torch (loops only over source views,
plane chunks and window offsets), on any device.
"""

from __future__ import annotations

from typing import Tuple

import torch
import torch.nn.functional as F

from monsterpp.core.errors import InputError
from .cost import hypothesis_mass
from .homography import check_mvs_inputs, homography_warp, index_to_depth, log_depth_hypotheses, relative_pose

__all__ = ["plane_sweep_depth", "COSTS"]

COSTS = ("zncc", "census")
_LUMA = (0.299, 0.587, 0.114)


def _box(x: torch.Tensor, k: int) -> torch.Tensor:
    """Window sum over ``k x k`` (zero padded): ``(M, 1, H, W) -> (M, 1, H, W)``."""
    return F.avg_pool2d(x, k, stride=1, padding=k // 2, count_include_pad=True) * float(k * k)


def _zncc(ref: torch.Tensor, src: torch.Tensor, valid: torch.Tensor, k: int, eps: float) -> Tuple[torch.Tensor, torch.Tensor]:
    """ZNCC over the window pixels where the warped source is valid; ``(M, 1, H, W)`` each.
    Returns the score in [-1, 1] and whether it is usable (centre valid, >= half the window valid)."""
    m = valid.to(ref.dtype)
    n = _box(m, k)
    n_safe = n.clamp(min=1.0)
    mr, ms = _box(ref * m, k) / n_safe, _box(src * m, k) / n_safe
    cov = _box(ref * src * m, k) / n_safe - mr * ms
    vr = (_box(ref * ref * m, k) / n_safe - mr * mr).clamp(min=0.0)
    vs = (_box(src * src * m, k) / n_safe - ms * ms).clamp(min=0.0)
    score = (cov / torch.sqrt(vr * vs + eps)).clamp(-1.0, 1.0)
    return score, valid & (n >= 0.5 * k * k)


def _offsets(k: int):
    r = k // 2
    return [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1) if (dy, dx) != (0, 0)]


def _shift(x: torch.Tensor, dy: int, dx: int) -> torch.Tensor:
    """``out[y, x] = x[y + dy, x + dx]`` with zero fill."""
    h, w = x.shape[-2:]
    r = max(abs(dy), abs(dx))
    p = F.pad(x, (r, r, r, r))
    return p[..., r + dy:r + dy + h, r + dx:r + dx + w]


def _census(ref: torch.Tensor, src: torch.Tensor, valid: torch.Tensor, k: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """``1 - 2 * (Hamming distance / bits)`` of the census bit strings, over window offsets where
    both the source sample and its neighbour are valid; ``(M, 1, H, W)`` each."""
    m = valid.to(ref.dtype)
    diff = torch.zeros_like(ref)
    bits = torch.zeros_like(ref)
    for dy, dx in _offsets(k):
        br = _shift(ref, dy, dx) > ref
        bs = _shift(src, dy, dx) > src
        both = m * _shift(m, dy, dx)
        diff = diff + (br != bs).to(ref.dtype) * both
        bits = bits + both
    score = 1.0 - 2.0 * diff / bits.clamp(min=1.0)
    return score, valid & (bits >= 0.5 * (k * k - 1))


def _median(x: torch.Tensor, k: int) -> torch.Tensor:
    """``k x k`` median filter (replicated borders): ``(B, 1, H, W) -> (B, 1, H, W)``."""
    if k <= 1:
        return x
    h, w = x.shape[-2:]
    p = F.pad(x, (k // 2,) * 4, mode="replicate")
    patches = F.unfold(p, k)                                           # (B, k*k, H*W)
    return patches.median(dim=1).values.view(x.shape[0], 1, h, w)


def _sweep_scores(gray: torch.Tensor, K: torch.Tensor, poses: torch.Tensor, planes: torch.Tensor, cost: str,
                  window: int, eps: float, chunk: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """Photometric score of every plane, ``(B, D, H, W)``, and whether any source sees it there.

    ``gray (B, N, 1, H, W)``; ``planes (B, D)``; ``chunk`` planes are warped at a time (bounds the memory)."""
    b, n, _, h, w = gray.shape
    num_depths = planes.shape[1]
    ref = gray[:, 0]
    rel = [relative_pose(poses[:, 0], poses[:, j]).float() for j in range(1, n)]
    eye = torch.eye(4, device=gray.device).expand(b, 4, 4)
    scores, seen = [], []
    step = chunk if chunk > 0 else num_depths
    for start in range(0, num_depths, step):
        dch = planes[:, start:start + step]
        m = dch.shape[1]
        ref_m = ref.unsqueeze(1).expand(b, m, 1, h, w).reshape(b * m, 1, h, w)
        total = torch.zeros(b * m, 1, h, w, device=gray.device)
        count = torch.zeros_like(total)
        for j in range(1, n):
            warped, valid = homography_warp(gray[:, j], K[:, 0], K[:, j], eye, rel[j - 1], dch)
            warped = warped.permute(0, 2, 1, 3, 4).reshape(b * m, 1, h, w)
            valid = valid.reshape(b * m, 1, h, w)
            if cost == "zncc":
                s, ok = _zncc(ref_m, warped, valid, window, eps)
            else:
                s, ok = _census(ref_m, warped, valid, window)
            okf = ok.to(s.dtype)
            total = total + s * okf
            count = count + okf
        # A plane no source sees has no evidence: score 0 (uncorrelated) for the confidence, and -1
        # for the winner-take-all so that it only wins where no plane is seen at all.
        scores.append((total / count.clamp(min=1.0)).view(b, m, h, w))
        seen.append((count > 0).view(b, m, h, w))
    return torch.cat(scores, 1), torch.cat(seen, 1)


def plane_sweep_depth(images: torch.Tensor, intrinsics: torch.Tensor, poses: torch.Tensor, depth_range: torch.Tensor,
                      num_depths: int = 128, cost: str = "zncc", window: int = 5, median: int = 3,
                      temperature: float = 0.05, min_confidence: float = 0.0, chunk: int = 16,
                      eps: float = 1e-2) -> Tuple[torch.Tensor, torch.Tensor]:
    """Plane-sweep depth of the reference view (view 0).

    Inputs as the MVS model's forward (any H, W): ``images (B, N, 3, H, W)`` RGB in [0, 255],
    ``intrinsics (B, N, 3, 3)`` for that size, ``poses (B, N, 4, 4)`` world-to-camera,
    ``depth_range (B, 2)`` positive ``(d_min, d_max)``. Returns ``(depth (B, 1, H, W),
    confidence (B, 1, H, W))``.

    * ``cost``: ``"zncc"`` or ``"census"`` over ``window x window`` pixels (odd) of the luma.
    * ``num_depths`` planes, log-uniform in the range; the score of a plane is the mean over the
      source views that see the point there (a plane no source sees scores -1 for the
      winner-take-all and 0, no evidence, for the confidence).
    * Winner-take-all, then a parabola through the best plane and its neighbours (sub-plane
      index), then a ``median x median`` median filter of the index (``1`` disables it).
    * ``confidence`` in [0, 1]: the mass of ``softmax(score / temperature)`` within +-2 planes of
      the final index (the model's confidence, on the photometric scores): near 1 for a single
      sharp peak, low for flat (textureless) or multi-modal (repetitive) score curves, 0 where no
      source sees the pixel at any depth. ``min_confidence`` > 0 sets the depth of less confident
      pixels to 0 (invalid); by default the depth map is dense.
    * ``eps``: variance floor of ZNCC (grey levels squared), keeps flat windows near score 0.
    """
    check_mvs_inputs(images, intrinsics, poses, depth_range, multiple=1, min_size=max(window, 2))
    if cost not in COSTS:
        raise InputError(f"cost must be one of {COSTS}, got {cost!r}")
    if window < 3 or window % 2 == 0:
        raise InputError(f"window must be an odd size >= 3, got {window}")
    if num_depths < 2:
        raise InputError(f"num_depths must be >= 2, got {num_depths}")
    b, n, _, h, w = images.shape
    luma = torch.tensor(_LUMA, device=images.device, dtype=torch.float32).view(1, 1, 3, 1, 1)
    gray = (images.float() * luma).sum(2, keepdim=True)                          # (B, N, 1, H, W)
    rng = depth_range.float()
    planes = log_depth_hypotheses(rng, num_depths)                               # (B, D)
    score, seen_plane = _sweep_scores(gray, intrinsics.float(), poses, planes, cost, window, eps, chunk)
    seen_any = seen_plane.any(1, keepdim=True)

    wta = torch.where(seen_plane, score, torch.full_like(score, -1.0))
    best = wta.argmax(1, keepdim=True)                                           # (B, 1, H, W)
    lo = (best - 1).clamp(min=0)
    hi = (best + 1).clamp(max=num_depths - 1)
    s0, sl, sh = wta.gather(1, best), wta.gather(1, lo), wta.gather(1, hi)
    curv = sl - 2.0 * s0 + sh
    inner = (best > 0) & (best < num_depths - 1) & (curv < 0)
    offset = torch.where(inner, 0.5 * (sl - sh) / torch.where(inner, curv, torch.ones_like(curv)),
                         torch.zeros_like(curv)).clamp(-0.5, 0.5)
    index = _median(best.to(score.dtype) + offset, median)
    prob = F.softmax(score / temperature, dim=1)
    conf = torch.where(seen_any, hypothesis_mass(prob, index, 2.0), torch.zeros_like(index))
    depth = index_to_depth(index, rng, num_depths)
    if min_confidence > 0:
        depth = torch.where(conf >= min_confidence, depth, torch.zeros_like(depth))
    return depth, conf
