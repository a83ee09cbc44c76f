"""Preflight: what makes a stereo pair unusable, found before the (expensive) forward pass.

:func:`check_pair` matches SIFT features between the views (:func:`match_features`: ratio test and
the inliers of a RANSAC fundamental matrix; images above 1280 pixels are downscaled for the search
and the positions scaled back) and measures, over the matches:

* **swapped views**: a rectified pair's matches lie to the *left* in the right view (disparity
  ``x_left - x_right > 0``). If most matches have negative disparity, the views are swapped.
* **vertical misalignment**: the median ``|y_left - y_right|``; a rectified pair has ~0.
* **disparity range**: the 95th percentile of the positive disparities against the model's
  ``max_disp`` (larger disparities cannot be represented by the model's cost volume).
* **exposure**: the ratio of the views' mean brightness (no features needed).

Each finding is a :class:`PreflightIssue` with a severity (``error``: the result would be
meaningless, ``warning``: likely degraded), a message with the measured value and a suggestion.
Thresholds are keyword arguments of :func:`check_pair`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from monsterpp.core.errors import InputError

__all__ = ["PreflightIssue", "PreflightReport", "PreflightError", "check_pair", "match_features"]


class PreflightError(InputError):
    """A pair the preflight check found unusable (the message lists every problem and what to do)."""


@dataclass(frozen=True)
class PreflightIssue:
    code: str          # swapped | vertical | range | exposure | matches
    severity: str      # error | warning
    message: str
    suggestion: str

    def __str__(self) -> str:
        return f"{self.severity}: {self.message}; {self.suggestion}"


@dataclass
class PreflightReport:
    """Findings and measurements of :func:`check_pair`.

    ``stats``: ``n_matches``, ``median_abs_dy``, ``frac_negative``, ``median_disp``, ``disp_p95``,
    ``brightness_ratio`` (NaN where not measurable).
    """

    issues: List[PreflightIssue] = field(default_factory=list)
    stats: Dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """No errors (warnings allowed)."""
        return not any(i.severity == "error" for i in self.issues)

    @property
    def errors(self) -> List[PreflightIssue]:
        return [i for i in self.issues if i.severity == "error"]

    @property
    def warnings(self) -> List[PreflightIssue]:
        return [i for i in self.issues if i.severity == "warning"]

    def summary(self) -> str:
        s = self.stats
        return (f"{int(s.get('n_matches', 0))} matches, median |dy| {s.get('median_abs_dy', float('nan')):.2f} px, "
                f"{100 * s.get('frac_negative', float('nan')):.0f}% negative disparities, disparity p95 "
                f"{s.get('disp_p95', float('nan')):.1f} px, brightness ratio {s.get('brightness_ratio', float('nan')):.2f}")

    def raise_if_unusable(self, name: str = "the pair") -> None:
        """Raise :class:`PreflightError` listing every error (and warning) when there is an error."""
        if not self.ok:
            raise PreflightError(f"preflight: {name} looks unusable: " + " | ".join(str(i) for i in self.issues)
                                 + " (--no-preflight skips this check)")


def _gray(img: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(img)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise InputError(f"preflight takes uint8 RGB (H, W, 3) images; {what} is {a.dtype} {a.shape}")
    return (a[..., 0] * 0.299 + a[..., 1] * 0.587 + a[..., 2] * 0.114).astype(np.float32)


def match_features(left: np.ndarray, right: np.ndarray, *, n_features: int = 4000, max_side: int = 1280,
                   ratio: float = 0.8) -> np.ndarray:
    """Feature matches between two uint8 RGB views: ``(N, 4)`` float ``[x_left, y_left, x_right, y_right]``
    in full-resolution pixels.

    SIFT (ORB where OpenCV lacks it), Lowe's ratio test, then only the inliers of a RANSAC fundamental
    matrix: that keeps every consistent two-view geometry (a swapped or vertically shifted pair
    included) while dropping the chance matches that would blur the medians.
    """
    try:
        import cv2
    except ImportError:
        raise ImportError("the preflight check needs OpenCV: pip install 'monsterpp[eval]' "
                          "(opencv-python-headless), or pass --no-preflight") from None
    gl, gr = _gray(left, "left"), _gray(right, "right")
    scale = min(1.0, max_side / max(gl.shape))
    if scale < 1.0:
        size = (max(int(round(gl.shape[1] * scale)), 1), max(int(round(gl.shape[0] * scale)), 1))
        gl, gr = (cv2.resize(g, size, interpolation=cv2.INTER_AREA) for g in (gl, gr))
    # Each view normalised to the same mean and contrast: detectors threshold on contrast, so a dark
    # view would otherwise yield few features, and the exposure check reports brightness itself.
    gl8, gr8 = (np.clip(np.rint((g - g.mean()) * (48.0 / max(float(g.std()), 1e-3)) + 128.0), 0, 255).astype(np.uint8)
                for g in (gl, gr))
    if hasattr(cv2, "SIFT_create"):
        detector, norm = cv2.SIFT_create(nfeatures=n_features), cv2.NORM_L2
    else:
        detector, norm = cv2.ORB_create(nfeatures=n_features, fastThreshold=5), cv2.NORM_HAMMING
    kl, dl = detector.detectAndCompute(gl8, None)
    kr, dr = detector.detectAndCompute(gr8, None)
    if dl is None or dr is None or len(kl) < 2 or len(kr) < 2:
        return np.zeros((0, 4))
    pairs = cv2.BFMatcher(norm).knnMatch(dl, dr, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance]
    m = np.array([[*kl[g.queryIdx].pt, *kr[g.trainIdx].pt] for g in good], dtype=np.float64).reshape(-1, 4)
    if len(m) >= 15:
        _, inl = cv2.findFundamentalMat(m[:, :2], m[:, 2:], cv2.FM_RANSAC, 1.0, 0.999)
        if inl is not None and inl.sum() >= 8:
            m = m[inl.ravel().astype(bool)]
    return m / scale


def check_pair(left: np.ndarray, right: np.ndarray, *, max_disp: Optional[int] = None, min_matches: int = 12,
               vertical_warn: float = 1.0, vertical_error: float = 2.5, swapped_fraction: float = 0.6,
               row_tolerance: float = 3.0, brightness_warn: float = 1.6, brightness_error: float = 3.0) -> PreflightReport:
    """Check a stereo pair (uint8 RGB ``(H, W, 3)`` each) before running a model on it (module docstring).

    ``max_disp``: the model's maximum disparity (None skips the range check). A match counts for the
    swap and range checks when its rows agree within ``row_tolerance`` px (after the vertical check,
    so misalignment does not also read as a swap).
    """
    report = PreflightReport()
    gl, gr = _gray(left, "left"), _gray(right, "right")
    if gl.shape != gr.shape:
        raise InputError(f"left and right differ in size: {gl.shape[::-1]} vs {gr.shape[::-1]}")
    nan = float("nan")
    ml, mr = float(gl.mean()), float(gr.mean())
    ratio = max(ml, mr, 1.0) / max(min(ml, mr), 1.0)
    report.stats["brightness_ratio"] = ratio
    if ratio > brightness_warn:
        brighter = "left" if ml > mr else "right"
        report.issues.append(PreflightIssue(
            "exposure", "error" if ratio > brightness_error else "warning",
            f"the {brighter} view is {ratio:.1f}x brighter than the other (mean grey {ml:.0f} vs {mr:.0f})",
            "use the same, fixed exposure and gain on both cameras (turn auto-exposure off), or equalise "
            "the two images' histograms before matching"))

    m = match_features(left, right)
    report.stats["n_matches"] = float(len(m))
    for k in ("median_abs_dy", "frac_negative", "median_disp", "disp_p95"):
        report.stats[k] = nan
    if len(m) < min_matches:
        report.issues.append(PreflightIssue(
            "matches", "warning", f"only {len(m)} feature matches between the views, too few to check "
                                  "alignment, order and range",
            "check that both images show the same scene at the same moment; textureless scenes cannot be checked"))
        return report
    dx, dy = m[:, 0] - m[:, 2], m[:, 1] - m[:, 3]
    med_dy = float(np.median(np.abs(dy)))
    report.stats["median_abs_dy"] = med_dy
    if med_dy > vertical_warn:
        signed = float(np.median(dy))
        report.issues.append(PreflightIssue(
            "vertical", "error" if med_dy > vertical_error else "warning",
            f"the views are vertically misaligned: matched features differ by a median of {med_dy:.1f} px in y "
            f"(signed median {signed:+.1f} px; a rectified pair has ~0)",
            "the pair is not rectified: rectify it from its calibration (--rectify CALIB with K1 D1 K2 D2 R T), "
            "or check that the views come from a calibrated rig and the same instant"))
    rows = np.abs(dy - np.median(dy)) <= row_tolerance
    if rows.sum() < min_matches // 2:
        rows = np.ones_like(rows)
    dxs = dx[rows]
    # Matches at ~zero disparity (distant background) say nothing about the order of the views.
    moving = np.abs(dxs) > 0.5
    frac_neg = float(np.mean(dxs[moving] < 0)) if moving.any() else 0.0
    report.stats["frac_negative"] = frac_neg
    report.stats["median_disp"] = float(np.median(dxs))
    if frac_neg > swapped_fraction:
        report.issues.append(PreflightIssue(
            "swapped", "error",
            f"{100 * frac_neg:.0f}% of the matches lie to the right in the right view (negative disparity, "
            f"median {float(np.median(dxs)):+.1f} px): the views look swapped",
            "exchange --left and --right (the left image is the one taken by the left camera)"))
        return report  # disparities of a swapped pair say nothing about the range
    pos = dxs[dxs > 0]
    if len(pos):
        p95 = float(np.percentile(pos, 95))
        report.stats["disp_p95"] = p95
        if max_disp is not None and p95 > max_disp:
            need = int(np.ceil(p95 * 1.1 / 32.0) * 32)
            factor = max_disp / p95
            report.issues.append(PreflightIssue(
                "range", "error",
                f"matches reach disparities of {p95:.0f} px (95th percentile), beyond the model's maximum "
                f"disparity of {max_disp} px",
                f"pass --max-disp {need} (a multiple of 32; costs memory and time) or downscale both images by "
                f"{factor:.2f} or less"))
    return report
