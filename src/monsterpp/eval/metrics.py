"""Stereo and depth metrics, computed exactly as each benchmark defines them.

The thing that differs between benchmarks is rarely the per-pixel test; it is
*which pixels count* and *how images are combined*:

* **pooled**: counts are summed over all pixels of all images, then divided
  (KITTI 2015 devkit; the D1 of the MonSter++/IGEV SceneFlow and KITTI
  validators).
* **per image**: each image gets its own rate, and the rates are averaged
  (KITTI 2012 devkit per ``benchmarks.md``; Middlebury; ETH3D; the EPE of the
  MonSter++ validators; all depth metrics of AFNet / MaGNet).

Every accumulator below therefore stores per-image *counts* and decides the
combination rule in :meth:`result`. Sources are cited per class; they follow
``docs/reference/benchmarks.md`` section B.

Conventions used everywhere in this module:

* arrays are ``(H, W)``; ``pred`` float, ``gt`` float, masks bool;
* error ``e = |pred - gt|``; every threshold test is strict ``e > x``;
* rates are returned in **percent** (0..100), errors in pixels;
* a non-finite prediction (``inf``) means "no estimate" (sparse methods such as
  SGBM); ``nan`` means a numerically broken prediction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

__all__ = [
    "end_point_error",
    "bad_pixel_rate",
    "d1_outlier_mask",
    "kitti_interpolate_background",
    "depth_metrics",
    "StereoAccumulator",
    "Kitti2015Accumulator",
    "Kitti2012Accumulator",
    "MiddleburyAccumulator",
    "ETH3DAccumulator",
    "DepthAccumulator",
]


def _check(pred: np.ndarray, gt: np.ndarray, *masks: Optional[np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.ndim != 2 or pred.shape != gt.shape:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} must be equal (H, W) arrays")
    for m in masks:
        if m is not None and np.shape(m) != gt.shape:
            raise ValueError(f"mask shape {np.shape(m)} does not match ground truth {gt.shape}")
    return pred, gt


def end_point_error(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> float:
    """Mean ``|pred - gt|`` over ``valid`` (H, W) pixels; ``nan`` if none."""
    pred, gt = _check(pred, gt, valid)
    m = np.asarray(valid, dtype=bool)
    return float(np.abs(pred - gt)[m].mean()) if m.any() else float("nan")


def bad_pixel_rate(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, threshold: float) -> float:
    """Percentage of ``valid`` pixels with ``|pred - gt| > threshold`` (strict)."""
    pred, gt = _check(pred, gt, valid)
    m = np.asarray(valid, dtype=bool)
    return float(100.0 * (np.abs(pred - gt)[m] > threshold).mean()) if m.any() else float("nan")


def d1_outlier_mask(pred: np.ndarray, gt: np.ndarray, abs_thresh: float = 3.0, rel_thresh: float = 0.05) -> np.ndarray:
    """KITTI 2015 outlier test: ``e > 3 px`` **and** ``e / |d| > 5 %`` (bool (H, W)).

    Source: KITTI devkit_scene_flow ``disp_error.m`` / ``evaluate_scene_flow.cpp``.
    """
    pred, gt = _check(pred, gt)
    e = np.abs(pred - gt)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (e > abs_thresh) & (e > rel_thresh * np.abs(gt))


def kitti_interpolate_background(disp: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill holes of a sparse (H, W) disparity map the way the KITTI devkit does.

    Port of ``DisparityImage::interpolateBackground`` (devkit ``io_disp.h``): in
    each row, a run of invalid pixels strictly inside the row takes the *smaller*
    (background) of its two valid neighbours; runs touching the left/right border
    are extrapolated from the nearest valid pixel; then empty rows above the first
    / below the last filled row are copied from it (the devkit's column
    extrapolation). Empty rows *between* filled rows stay as given (the devkit
    leaves them invalid, so they score as errors). Returns float32 (H, W); an
    all-invalid map is returned unchanged.
    """
    out = np.array(disp, dtype=np.float32, copy=True)
    ok = np.array(valid, dtype=bool, copy=True)
    h, w = out.shape
    for v in range(h):
        idx = np.flatnonzero(ok[v])
        if idx.size == 0:
            continue
        row = out[v]
        # interior gaps: between consecutive valid columns a and b with b > a + 1
        gaps = np.flatnonzero(np.diff(idx) > 1)
        for g in gaps:
            a, b = idx[g], idx[g + 1]
            row[a + 1:b] = min(row[a], row[b])
        row[: idx[0]] = row[idx[0]]
        row[idx[-1] + 1:] = row[idx[-1]]
        ok[v] = True
    rows = np.flatnonzero(ok[:, 0])
    if rows.size == 0:
        return out
    # rows still empty: copy the nearest filled row above/below (column extrapolation,
    # devkit fills top from the first valid row and bottom from the last one)
    out[: rows[0]] = out[rows[0]]
    out[rows[-1] + 1:] = out[rows[-1]]
    return out


# ----------------------------------------------------------------------------- generic
@dataclass
class _Counts:
    """Counts of one image over one region; enough to pool or to average."""

    n: int = 0
    sum_err: float = 0.0
    sum_sq: float = 0.0
    bad: Dict[float, int] = field(default_factory=dict)

    def rate(self, x: float) -> float:
        return 100.0 * self.bad[x] / self.n if self.n else float("nan")


def _counts(err: np.ndarray, mask: np.ndarray, thresholds: Iterable[float]) -> _Counts:
    e = err[mask]
    return _Counts(int(e.size), float(e.sum()), float((e * e).sum()), {x: int((e > x).sum()) for x in thresholds})


def _tag(x: float) -> str:
    return f"bad{x:g}"


class StereoAccumulator:
    """The MonSter++ / IGEV ``evaluate_stereo.py`` validators, configurable.

    Per image: pixels with ``valid`` and ``|gt| < max_disp`` (if given) are scored;
    ``e = |pred - gt|``. If the image's mean error is ``nan`` (a broken prediction,
    or no valid pixel), the image is skipped, as ``validate_sceneflow`` does.

    ``bad_pooling`` / ``epe_pooling`` choose ``"pooled"`` (sum over all pixels of
    all images; MS++ SceneFlow and KITTI D1) or ``"per_image"`` (mean of per-image
    values; MS++ EPE everywhere, ETH3D and Middlebury bad-x).
    Presets: :meth:`sceneflow`, :meth:`kitti`, :meth:`eth3d`, :meth:`middlebury`.
    """

    def __init__(
        self,
        thresholds: Sequence[float] = (1.0, 3.0),
        bad_pooling: str = "pooled",
        epe_pooling: str = "per_image",
        max_disp: Optional[float] = None,
    ) -> None:
        for p in (bad_pooling, epe_pooling):
            if p not in ("pooled", "per_image"):
                raise ValueError(f"pooling must be 'pooled' or 'per_image', got {p!r}")
        self.thresholds = tuple(float(t) for t in thresholds)
        self.bad_pooling, self.epe_pooling, self.max_disp = bad_pooling, epe_pooling, max_disp
        self.images: List[Tuple[str, _Counts]] = []
        self.skipped: List[str] = []

    # presets, each one being a row of the benchmarks.md "Repo evaluators" table
    @classmethod
    def sceneflow(cls) -> "StereoAccumulator":
        """Things TEST: valid d<512 (loader) and |d|<192; D1 = bad3 pooled, EPE per image."""
        return cls((1.0, 3.0), "pooled", "per_image", max_disp=192.0)

    @classmethod
    def kitti(cls, max_disp: Optional[float] = 192.0) -> "StereoAccumulator":
        """MS++ ``validate_kitti``: >3 px without the 5 % rule, pooled; EPE per image."""
        return cls((3.0,), "pooled", "per_image", max_disp=max_disp)

    @classmethod
    def eth3d(cls) -> "StereoAccumulator":
        """MS++ ``validate_eth3d``: nocc & finite GT, >1 px, per-image mean."""
        return cls((1.0,), "per_image", "per_image", max_disp=None)

    @classmethod
    def middlebury(cls, max_disp: Optional[float] = 192.0) -> "StereoAccumulator":
        """MS++ ``validate_middlebury``: nocc & d<192, >2 px, per-image mean."""
        return cls((2.0,), "per_image", "per_image", max_disp=max_disp)

    def update(self, pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, name: str = "") -> None:
        """Add one image: ``pred``, ``gt`` float (H, W), ``valid`` bool (H, W)."""
        pred, gt = _check(pred, gt, valid)
        m = np.asarray(valid, dtype=bool)
        if self.max_disp is not None:
            m = m & (np.abs(gt) < self.max_disp)
        c = _counts(np.abs(pred - gt), m, self.thresholds)
        if c.n == 0 or not np.isfinite(c.sum_err):
            self.skipped.append(name)
            return
        self.images.append((name, c))

    def result(self) -> Dict[str, float]:
        """``{"epe", "bad<x>" (percent), "n_images", "n_skipped"}``."""
        cs = [c for _, c in self.images]
        out: Dict[str, float] = {"n_images": len(cs), "n_skipped": len(self.skipped)}
        if not cs:
            out["epe"] = float("nan")
            out.update({_tag(x): float("nan") for x in self.thresholds})
            return out
        n = sum(c.n for c in cs)
        if self.epe_pooling == "pooled":
            out["epe"] = sum(c.sum_err for c in cs) / n
        else:
            out["epe"] = float(np.mean([c.sum_err / c.n for c in cs]))
        for x in self.thresholds:
            if self.bad_pooling == "pooled":
                out[_tag(x)] = 100.0 * sum(c.bad[x] for c in cs) / n
            else:
                out[_tag(x)] = float(np.mean([c.rate(x) for c in cs]))
        return out

    def per_image(self) -> List[Dict[str, float]]:
        """Per-image EPE and bad-x, for reports."""
        return [{"name": nm, "epe": c.sum_err / c.n, **{_tag(x): c.rate(x) for x in self.thresholds}}
                for nm, c in self.images]


# ----------------------------------------------------------------------------- KITTI
def _kitti_prepare(pred: np.ndarray, interpolate: bool) -> Tuple[np.ndarray, np.ndarray]:
    """Devkit semantics of a submitted map: negative / non-finite = not estimated."""
    est = np.isfinite(pred) & (pred >= 0)
    if interpolate and not est.all():
        pred = kitti_interpolate_background(np.where(est, pred, 0.0), est).astype(np.float64)
    return pred, est


class Kitti2015Accumulator:
    """KITTI 2015 stereo benchmark (devkit_scene_flow ``evaluate_scene_flow.cpp``).

    Outlier = ``e > 3 px and e/d > 5 %``. D1-bg / D1-fg / D1-all = outlier share
    over ``obj_map == 0`` / ``> 0`` / all GT pixels, for Noc (``disp_noc_0``) and
    All (``disp_occ_0``). Counts are **pooled over all images**. Missing
    predictions are filled by :func:`kitti_interpolate_background` first (as the
    devkit does) and ``density`` (percent of image pixels with an estimate,
    pooled) is reported. EPE is added for convenience (pooled; not a devkit number).
    """

    REGIONS = ("bg", "fg", "all")

    def __init__(self, interpolate: bool = True) -> None:
        self.interpolate = interpolate
        self.counts: Dict[str, List[Tuple[int, int, float]]] = {}
        self.names: List[str] = []
        self.n_pixels = 0
        self.n_est = 0

    def update(
        self,
        pred: np.ndarray,
        gt: np.ndarray,
        valid_all: np.ndarray,
        valid_noc: Optional[np.ndarray] = None,
        obj_map: Optional[np.ndarray] = None,
        name: str = "",
    ) -> None:
        """``gt`` = ``disp_occ_0`` (H, W); ``valid_noc`` = ``disp_noc_0 > 0``; ``obj_map`` (H, W) int."""
        pred, gt = _check(pred, gt, valid_all, valid_noc, obj_map)
        pred, est = _kitti_prepare(pred, self.interpolate)
        self.n_pixels += est.size
        self.n_est += int(est.sum())
        out = d1_outlier_mask(pred, gt)
        err = np.abs(pred - gt)
        fg = np.asarray(obj_map) > 0 if obj_map is not None else np.zeros(gt.shape, bool)
        sets = {"all": np.asarray(valid_all, bool)}
        if valid_noc is not None:
            sets["noc"] = np.asarray(valid_noc, bool)
        for sname, m in sets.items():
            for region, r in (("bg", ~fg), ("fg", fg), ("all", np.ones_like(fg))):
                mm = m & r
                self.counts.setdefault(f"{sname}/{region}", []).append(
                    (int(mm.sum()), int(out[mm].sum()), float(err[mm].sum())))
        self.names.append(name)

    def result(self) -> Dict[str, float]:
        """``{"D1-bg", "D1-fg", "D1-all"}`` for Noc and All (percent), ``epe``, ``density``."""
        res: Dict[str, float] = {"n_images": len(self.names)}
        for key, rows in self.counts.items():
            sname, region = key.split("/")
            n = sum(r[0] for r in rows)
            tag = "Noc" if sname == "noc" else "All"
            res[f"D1-{region}-{tag}"] = 100.0 * sum(r[1] for r in rows) / n if n else float("nan")
            if region == "all":
                res[f"EPE-{tag}"] = sum(r[2] for r in rows) / n if n else float("nan")
        res["density"] = 100.0 * self.n_est / self.n_pixels if self.n_pixels else float("nan")
        return res


class Kitti2012Accumulator:
    """KITTI 2012 stereo benchmark (devkit ``evaluate_stereo.cpp``).

    Out-x = share of GT pixels with ``e > x`` px (x = 1..5; the site shows 2..5),
    Avg = mean ``e``; Noc uses ``disp_noc``, All uses ``disp_occ``. Missing
    predictions are background-interpolated first. Per ``benchmarks.md`` the
    numbers are computed **per image, then averaged over images**
    (``averaging="per_image"``); ``averaging="pooled"`` is available to compare.
    """

    THRESHOLDS = (1.0, 2.0, 3.0, 4.0, 5.0)

    def __init__(self, interpolate: bool = True, averaging: str = "per_image") -> None:
        if averaging not in ("pooled", "per_image"):
            raise ValueError(f"averaging must be 'pooled' or 'per_image', got {averaging!r}")
        self.interpolate, self.averaging = interpolate, averaging
        self.rows: Dict[str, List[_Counts]] = {"Noc": [], "All": []}
        self.n_pixels = 0
        self.n_est = 0

    def update(self, pred: np.ndarray, gt: np.ndarray, valid_all: np.ndarray,
               valid_noc: Optional[np.ndarray] = None, name: str = "") -> None:
        """``gt`` = ``disp_occ`` (H, W), ``valid_noc`` = ``disp_noc > 0``."""
        pred, gt = _check(pred, gt, valid_all, valid_noc)
        pred, est = _kitti_prepare(pred, self.interpolate)
        self.n_pixels += est.size
        self.n_est += int(est.sum())
        err = np.abs(pred - gt)
        self.rows["All"].append(_counts(err, np.asarray(valid_all, bool), self.THRESHOLDS))
        if valid_noc is not None:
            self.rows["Noc"].append(_counts(err, np.asarray(valid_noc, bool), self.THRESHOLDS))

    def result(self) -> Dict[str, float]:
        """``{"Out-<x>-Noc", "Out-<x>-All", "Avg-Noc", "Avg-All", "density"}``."""
        res: Dict[str, float] = {"n_images": len(self.rows["All"])}
        for tag, cs in self.rows.items():
            cs = [c for c in cs if c.n]
            if not cs:
                continue
            for x in self.THRESHOLDS:
                if self.averaging == "pooled":
                    v = 100.0 * sum(c.bad[x] for c in cs) / sum(c.n for c in cs)
                else:
                    v = float(np.mean([c.rate(x) for c in cs]))
                res[f"Out-{x:g}-{tag}"] = v
            if self.averaging == "pooled":
                res[f"Avg-{tag}"] = sum(c.sum_err for c in cs) / sum(c.n for c in cs)
            else:
                res[f"Avg-{tag}"] = float(np.mean([c.sum_err / c.n for c in cs]))
        res["density"] = 100.0 * self.n_est / self.n_pixels if self.n_pixels else float("nan")
        return res


# ----------------------------------------------------------------------------- Middlebury
def _replicate(pred: np.ndarray, shape: Tuple[int, int], scale: int) -> np.ndarray:
    """Pixel-replicate an (h, w) map to ``shape`` like ``evaldisp.cpp`` (``x / scale``)."""
    ys = np.minimum(np.arange(shape[0]) // scale, pred.shape[0] - 1)
    xs = np.minimum(np.arange(shape[1]) // scale, pred.shape[1] - 1)
    return pred[np.ix_(ys, xs)]


class MiddleburyAccumulator:
    """Middlebury v3 (MiddEval3) scoring, SDK ``evaldisp.cpp`` plus the site's rms.

    Per image, at **full resolution**: a half/quarter-size prediction is
    pixel-replicated ×``scale`` and multiplied by ``scale``; valid (finite)
    predictions are clipped to ``[0, scale * maxdisp]`` and rounded if the scene
    ``isint``. GT ``inf`` pixels are skipped. For the mask ``nonocc``
    (``mask0nocc == 255``) and ``all``:

    * ``bad<x>`` = (bad + invalid) / n, the site's "total bad" (invalid = ``inf``
      prediction = hole), x ∈ {0.5, 1, 2, 4};
    * ``invalid`` = invalid / n;
    * ``avgerr`` and ``rms`` over the *valid* predictions only
      (``serr / (n - invalid)``, the 2014 SDK change).

    Images are combined by a weighted mean of per-image values (``weight`` per
    update, default 1). The site's per-image weights were not verified
    (benchmarks.md, "uncertain"), so pass them explicitly if you have them.
    """

    THRESHOLDS = (0.5, 1.0, 2.0, 4.0)

    def __init__(self, thresholds: Sequence[float] = THRESHOLDS) -> None:
        self.thresholds = tuple(float(t) for t in thresholds)
        self.images: List[Tuple[str, float, Dict[str, float]]] = []

    def image_metrics(self, pred: np.ndarray, gt: np.ndarray, nocc: Optional[np.ndarray] = None,
                      maxdisp: Optional[float] = None, rounddisp: bool = False) -> Dict[str, float]:
        """Scores of one image. ``pred`` (h, w) at F/H/Q, ``gt`` (H, W) full resolution."""
        pred = np.asarray(pred, dtype=np.float64)
        gt = np.asarray(gt, dtype=np.float64)
        if pred.ndim != 2 or gt.ndim != 2:
            raise ValueError("Middlebury prediction and GT must be (H, W) arrays")
        scale = int(round(gt.shape[1] / pred.shape[1]))
        if scale not in (1, 2, 4) or abs(pred.shape[1] * scale - gt.shape[1]) >= scale:
            raise ValueError(f"prediction width {pred.shape[1]} is not 1/1, 1/2 or 1/4 of GT width {gt.shape[1]}")
        if scale > 1 or pred.shape != gt.shape:
            pred = _replicate(pred, gt.shape, scale)
        d = scale * pred
        valid = np.isfinite(d)
        if maxdisp is not None:
            d = np.where(valid, np.clip(d, 0.0, scale * maxdisp), d)
        if rounddisp:
            d = np.where(valid, np.round(d), d)
        known = np.isfinite(gt)
        err = np.abs(np.where(valid, d, 0.0) - np.where(known, gt, 0.0))
        out: Dict[str, float] = {}
        masks = {"all": known}
        if nocc is not None:
            if np.shape(nocc) != gt.shape:
                raise ValueError(f"mask {np.shape(nocc)} does not match GT {gt.shape}")
            masks["nonocc"] = known & np.asarray(nocc, bool)
        for tag, m in masks.items():
            n = int(m.sum())
            inv = int((m & ~valid).sum())
            e = err[m & valid]
            for x in self.thresholds:
                out[f"{_tag(x)}-{tag}"] = 100.0 * (int((e > x).sum()) + inv) / n if n else float("nan")
            out[f"invalid-{tag}"] = 100.0 * inv / n if n else float("nan")
            out[f"avgerr-{tag}"] = float(e.mean()) if e.size else float("nan")
            out[f"rms-{tag}"] = float(np.sqrt((e * e).mean())) if e.size else float("nan")
        return out

    def update(self, pred: np.ndarray, gt: np.ndarray, nocc: Optional[np.ndarray] = None,
               maxdisp: Optional[float] = None, rounddisp: bool = False,
               weight: float = 1.0, name: str = "") -> Dict[str, float]:
        """Score one image (see :meth:`image_metrics`) and remember it; returns its scores."""
        m = self.image_metrics(pred, gt, nocc, maxdisp, rounddisp)
        self.images.append((name, float(weight), m))
        return m

    def result(self) -> Dict[str, float]:
        """Weighted mean over images of every per-image number."""
        res: Dict[str, float] = {"n_images": len(self.images)}
        if not self.images:
            return res
        w = np.array([wt for _, wt, _ in self.images])
        for k in dict.fromkeys(k for _, _, m in self.images for k in m):
            v = np.array([m.get(k, np.nan) for _, _, m in self.images])
            ok = np.isfinite(v)
            res[k] = float((v[ok] * w[ok]).sum() / w[ok].sum()) if ok.any() else float("nan")
        return res


# ----------------------------------------------------------------------------- ETH3D
class ETH3DAccumulator:
    """ETH3D two-view (``ETH3D/two-view-evaluation`` ``src/main.cc``).

    GT pixel evaluated iff finite; ``nocc`` iff ``mask0nocc == 255``. A
    prediction that is non-finite or larger than the image width is "not
    estimated": it is excluded from every error statistic and lowers
    ``coverage`` (= estimated / evaluated, percent). ``bad<x>`` (x ∈ 0.5, 1, 2, 4),
    ``avgerr``, ``rms`` and ``A50/A90/A95/A99`` (error quantiles: the value at
    index ``floor(q * n)`` of the sorted errors) use the estimated pixels as
    denominator. Computed per image; :meth:`result` averages over images (the
    site's cross-image rule is unconfirmed, benchmarks.md).
    """

    THRESHOLDS = (0.5, 1.0, 2.0, 4.0)
    QUANTILES = (0.5, 0.9, 0.95, 0.99)

    def __init__(self) -> None:
        self.images: List[Tuple[str, Dict[str, float]]] = []

    def image_metrics(self, pred: np.ndarray, gt: np.ndarray, nocc: Optional[np.ndarray] = None) -> Dict[str, float]:
        """Scores of one (H, W) image."""
        pred, gt = _check(pred, gt, nocc)
        est = np.isfinite(pred) & (pred <= gt.shape[1])
        known = np.isfinite(gt)
        err = np.abs(np.where(est, pred, 0.0) - np.where(known, gt, 0.0))
        masks = {"all": known}
        if nocc is not None:
            masks["nocc"] = known & np.asarray(nocc, bool)
        out: Dict[str, float] = {}
        for tag, m in masks.items():
            e = np.sort(err[m & est])
            n_eval = int(m.sum())
            out[f"coverage-{tag}"] = 100.0 * e.size / n_eval if n_eval else float("nan")
            nan = float("nan")
            for x in self.THRESHOLDS:
                out[f"{_tag(x)}-{tag}"] = 100.0 * float((e > x).mean()) if e.size else nan
            out[f"avgerr-{tag}"] = float(e.mean()) if e.size else nan
            out[f"rms-{tag}"] = float(np.sqrt((e * e).mean())) if e.size else nan
            for q in self.QUANTILES:
                out[f"A{int(round(q * 100))}-{tag}"] = float(e[min(int(q * e.size), e.size - 1)]) if e.size else nan
        return out

    def update(self, pred: np.ndarray, gt: np.ndarray, nocc: Optional[np.ndarray] = None, name: str = "") -> Dict[str, float]:
        """Score one image and remember it; returns its scores."""
        m = self.image_metrics(pred, gt, nocc)
        self.images.append((name, m))
        return m

    def result(self) -> Dict[str, float]:
        """Mean over images of each per-image number (images lacking it are skipped)."""
        res: Dict[str, float] = {"n_images": len(self.images)}
        if self.images:
            for k in dict.fromkeys(k for _, m in self.images for k in m):
                v = np.array([m.get(k, np.nan) for _, m in self.images])
                res[k] = float(v[np.isfinite(v)].mean()) if np.isfinite(v).any() else float("nan")
        return res


# ----------------------------------------------------------------------------- depth (MVS)
def depth_metrics(pred: np.ndarray, gt: np.ndarray, valid: Optional[np.ndarray] = None) -> Dict[str, float]:
    """Standard depth metrics of one image over ``valid`` (default ``gt > 0``).

    AbsRel = mean|g−p|/g; SqRel = mean (g−p)²/g; RMSE = √mean(g−p)²;
    RMSElog = √mean(ln g − ln p)²; δk = share with max(g/p, p/g) < 1.25^k
    (strict, as a fraction 0..1 like AFNet/MaGNet); log10 = mean|log10 g − log10 p|;
    SILog = 100·√(mean e² − (mean e)²), e = ln p − ln g; abs_diff = mean|g−p|.
    Source: AFNet ``compute_errors_perimage``, MaGNet ``utils/utils.py``.
    """
    p, g = _check(pred, gt, valid)
    m = (g > 0) if valid is None else np.asarray(valid, bool)
    m = m & (g > 0) & (p > 0) & np.isfinite(p)
    p, g = p[m], g[m]
    if p.size == 0:
        raise ValueError("depth_metrics: no valid pixel (need gt > 0 and a positive finite prediction)")
    ratio = np.maximum(g / p, p / g)
    e = np.log(p) - np.log(g)
    return {
        "abs_rel": float(np.mean(np.abs(g - p) / g)),
        "sq_rel": float(np.mean((g - p) ** 2 / g)),
        "rmse": float(np.sqrt(np.mean((g - p) ** 2))),
        "rmse_log": float(np.sqrt(np.mean(e ** 2))),
        "log10": float(np.mean(np.abs(np.log10(g) - np.log10(p)))),
        "silog": float(100.0 * np.sqrt(max(np.mean(e ** 2) - np.mean(e) ** 2, 0.0))),
        "abs_diff": float(np.mean(np.abs(g - p))),
        "a1": float(np.mean(ratio < 1.25)),
        "a2": float(np.mean(ratio < 1.25 ** 2)),
        "a3": float(np.mean(ratio < 1.25 ** 3)),
    }


class DepthAccumulator:
    """Depth metrics per image, then averaged (AFNet, MaGNet, DDAD all do this).

    ``min_depth``/``max_depth`` restrict GT (AFNet KITTI 1–60 m, DDAD 1–80 m,
    MaGNet 1e-3–80 m); ``clamp`` clips predictions into the range (MaGNet, DDAD);
    ``min_valid`` skips images with that many or fewer valid pixels (AFNet: 5).
    """

    def __init__(self, min_depth: float = 1e-3, max_depth: float = 80.0,
                 clamp: bool = False, min_valid: int = 5) -> None:
        self.min_depth, self.max_depth, self.clamp, self.min_valid = min_depth, max_depth, clamp, min_valid
        self.images: List[Dict[str, float]] = []
        self.skipped = 0

    def update(self, pred: np.ndarray, gt: np.ndarray, valid: Optional[np.ndarray] = None) -> None:
        """Add one (H, W) depth prediction against (H, W) GT in metres."""
        pred, gt = _check(pred, gt, valid)
        m = (gt > self.min_depth) & (gt < self.max_depth)
        if valid is not None:
            m &= np.asarray(valid, bool)
        if int(m.sum()) <= self.min_valid:
            self.skipped += 1
            return
        if self.clamp:
            pred = np.clip(pred, self.min_depth, self.max_depth)
        self.images.append(depth_metrics(pred, gt, m))

    def result(self) -> Dict[str, float]:
        """Mean over images of each metric, plus ``n_images`` and ``n_skipped``."""
        res: Dict[str, float] = {"n_images": len(self.images), "n_skipped": self.skipped}
        if self.images:
            for k in self.images[0]:
                res[k] = float(np.mean([m[k] for m in self.images]))
        return res
