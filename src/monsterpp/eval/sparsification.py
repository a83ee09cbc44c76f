"""Sparsification curves: how well a per-pixel confidence ranks the errors.

Keep the fraction ``f`` of pixels the confidence trusts most and measure the error over them; a
useful confidence makes that error fall as ``f`` shrinks. The curve is sampled at
``f = k / K`` for ``k = 1..K`` and its area is the plain mean over those samples (a right
Riemann sum of error against fraction kept, lower is better)::

    AUC = (1 / K) * sum_k  mean(error of the ceil(k N / K) most confident pixels)

Two references bound it: a *random* ranking keeps the mean error at every ``f`` (its expected
AUC is the mean error, computed exactly here rather than by sampling), and the *oracle* ranks
by the error itself (the lowest AUC any ranking can reach).
"""

from __future__ import annotations

from typing import Dict, Optional, Tuple

import numpy as np

__all__ = ["sparsification_curve", "sparsification_auc", "sparsification_report"]


def _flat(error: np.ndarray, score: np.ndarray, valid: Optional[np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
    e = np.asarray(error, dtype=np.float64)
    s = np.asarray(score, dtype=np.float64)
    if e.shape != s.shape:
        raise ValueError(f"error and score differ in shape: {e.shape} vs {s.shape}")
    keep = np.isfinite(e) & np.isfinite(s)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != e.shape:
            raise ValueError(f"valid mask shape {valid.shape} differs from error shape {e.shape}")
        keep &= valid
    if not keep.any():
        raise ValueError("no valid pixels to build a sparsification curve from")
    return e[keep], s[keep]


def sparsification_curve(error: np.ndarray, score: np.ndarray, valid: Optional[np.ndarray] = None,
                         steps: int = 20) -> Tuple[np.ndarray, np.ndarray]:
    """``(fractions kept (K,), mean error of the most trusted pixels at each (K,))``.

    ``error``: per-pixel error (e.g. absolute disparity error, or 0/1 for "bad"); ``score``:
    higher = trusted more; same shape; ``valid`` optionally restricts both. Pixels are ranked by
    descending score; ties keep row-major order (a stable sort), so a constant score behaves like
    one fixed arbitrary ranking.
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    e, s = _flat(error, score, valid)
    order = np.argsort(-s, kind="stable")
    csum = np.cumsum(e[order])
    fractions = np.arange(1, steps + 1) / steps
    counts = np.maximum(np.ceil(fractions * len(e) - 1e-9).astype(np.int64), 1)
    return fractions, csum[counts - 1] / counts


def sparsification_auc(error: np.ndarray, score: np.ndarray, valid: Optional[np.ndarray] = None,
                       steps: int = 20) -> float:
    """Area under :func:`sparsification_curve` (mean of its ``steps`` samples)."""
    return float(np.mean(sparsification_curve(error, score, valid, steps)[1]))


def sparsification_report(error: np.ndarray, score: np.ndarray, valid: Optional[np.ndarray] = None,
                          steps: int = 20) -> Dict[str, float]:
    """``{"auc", "random", "oracle", "mean"}``: the score's AUC, a random ranking's expected AUC
    (= the mean error), the oracle's AUC (ranking by the error itself) and the mean error."""
    e, _ = _flat(error, score, valid)
    return {"auc": sparsification_auc(error, score, valid, steps), "random": float(e.mean()),
            "oracle": sparsification_auc(error, -np.asarray(error, dtype=np.float64), valid, steps),
            "mean": float(e.mean())}
