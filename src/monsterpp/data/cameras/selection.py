"""Source-view selection and depth ranges for a reference view.

**Source views** (first rule that applies):

1. ``pair.txt`` given: its list for the reference, best first (MVSNet's own selection).
2. COLMAP 3-D points shared by the two images (both track them): the score of ``colmap2mvsnet.py``
   (MVSNet), ``sum_p exp(-(theta_p - theta0)^2 / (2 sigma^2))`` over the shared points, where
   ``theta_p`` is the angle between the rays from ``p`` to the two camera centres,
   ``theta0 = 5 deg``, ``sigma = 1 deg`` below ``theta0`` and ``10 deg`` above: views that see the same
   points at a few degrees of parallax win; near-identical viewpoints (no depth signal) and very wide
   baselines (little overlap, strong appearance change) lose.
3. Poses only: the same score over *virtual* points, a grid of reference pixels back-projected at
   four depths spread in log depth over ``depth_range``, counting only the points a source sees (in
   front of it and inside its image). Overlap and baseline are thus judged on the frustum the
   depth sweep will actually test.

Views with score 0 (nothing in common) are never chosen.

**Depth range** from COLMAP points: the 1st and 99th percentiles of the reference-camera depths of
the points the image tracks (or, when the model has no tracks, of all points that project inside
the image in front of it), widened by ``margin`` (default 10 %) multiplicatively:
``(p1 / (1 + margin), p99 * (1 + margin))``. ``colmap2mvsnet.py`` uses the same percentiles without a
margin; the margin keeps surfaces near the percentiles inside the sweep.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .colmap import ColmapModel
from .common import View, project

__all__ = ["angle_weight", "score_shared_points", "score_virtual_points", "select_source_views",
           "depth_range_from_points", "THETA0", "SIGMA1", "SIGMA2"]

THETA0, SIGMA1, SIGMA2 = 5.0, 1.0, 10.0


def angle_weight(theta_deg: np.ndarray, theta0: float = THETA0, sigma1: float = SIGMA1,
                 sigma2: float = SIGMA2) -> np.ndarray:
    """The piecewise Gaussian of the triangulation angle (degrees) used by the scores."""
    t = np.asarray(theta_deg, np.float64)
    sigma = np.where(t <= theta0, sigma1, sigma2)
    return np.exp(-(t - theta0) ** 2 / (2 * sigma ** 2))


def _angles(points: np.ndarray, c1: np.ndarray, c2: np.ndarray) -> np.ndarray:
    a, b = c1[None] - points, c2[None] - points
    cos = (a * b).sum(1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def score_shared_points(model: ColmapModel, ref: View, others: Sequence[View]) -> np.ndarray:
    """colmap2mvsnet's score of each of ``others`` against ``ref`` (views from :func:`colmap_views`)."""
    if not model.points3D:
        return np.zeros(len(others))
    def tracked(v: View) -> np.ndarray:
        ids = model.images[v.id].point3D_ids
        return np.unique(ids[ids >= 0])
    ids_ref = tracked(ref)
    out = np.zeros(len(others))
    for i, o in enumerate(others):
        shared = np.intersect1d(ids_ref, tracked(o), assume_unique=True)
        shared = [int(s) for s in shared if int(s) in model.points3D]
        if shared:
            xyz = np.stack([model.points3D[s].xyz for s in shared])
            out[i] = float(angle_weight(_angles(xyz, ref.center, o.center)).sum())
    return out


def _virtual_points(ref: View, depth_range: Tuple[float, float], grid: Tuple[int, int] = (12, 16)) -> np.ndarray:
    lo, hi = math.log(depth_range[0]), math.log(depth_range[1])
    depths = [math.exp(lo + (hi - lo) * f) for f in (0.2, 0.4, 0.6, 0.8)]
    gy = np.linspace(0, ref.height - 1, grid[0])
    gx = np.linspace(0, ref.width - 1, grid[1])
    xs, ys = np.meshgrid(gx, gy)
    pts = []
    for d in depths:
        pix = np.stack([xs.ravel() * d, ys.ravel() * d, np.full(xs.size, d)], 0)
        cam = np.linalg.solve(ref.K, pix)
        pts.append((ref.pose[:3, :3].T @ (cam - ref.pose[:3, 3:4])).T)
    return np.concatenate(pts)


def score_virtual_points(ref: View, others: Sequence[View], depth_range: Tuple[float, float]) -> np.ndarray:
    """Pose-only score: :func:`angle_weight` summed over the virtual points each source sees."""
    pts = _virtual_points(ref, depth_range)
    out = np.zeros(len(others))
    for i, o in enumerate(others):
        uv, z = project(pts, o.K, o.pose)
        seen = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= o.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= o.height - 1)
        if seen.any():
            out[i] = float(angle_weight(_angles(pts[seen], ref.center, o.center)).sum())
    return out


def select_source_views(views: Sequence[View], ref_index: int, num: int, *,
                        pairs: Optional[Dict[int, Sequence[Tuple[int, float]]]] = None,
                        model: Optional[ColmapModel] = None,
                        depth_range: Optional[Tuple[float, float]] = None,
                        candidates: Optional[Sequence[int]] = None) -> List[Tuple[int, float]]:
    """Up to ``num`` source views for ``views[ref_index]`` as ``(index into views, score)``, best first.

    ``pairs`` (from ``pair.txt``, keyed by view id), ``model`` (COLMAP, for shared points) and
    ``depth_range`` (for the pose-only rule) select the rule as the module docstring says;
    ``candidates`` restricts the choice (default: every other view)."""
    if num < 1:
        return []
    ref = views[ref_index]
    cand = [i for i in (range(len(views)) if candidates is None else candidates) if i != ref_index]
    if pairs is not None and ref.id in pairs:
        by_id = {v.id: i for i, v in enumerate(views)}
        allowed = set(cand)
        chosen = [(by_id[s], sc) for s, sc in pairs[ref.id] if s in by_id and by_id[s] in allowed]
        return chosen[:num]
    others = [views[i] for i in cand]
    scores = np.zeros(len(others))
    if model is not None and model.points3D:
        scores = score_shared_points(model, ref, others)
    if not np.any(scores > 0) and depth_range is not None:
        scores = score_virtual_points(ref, others, depth_range)
    order = np.argsort(-scores, kind="stable")
    return [(cand[j], float(scores[j])) for j in order if scores[j] > 0][:num]


def depth_range_from_points(model: ColmapModel, view: View, percentiles: Tuple[float, float] = (1.0, 99.0),
                            margin: float = 0.1, min_points: int = 5) -> Optional[Tuple[float, float]]:
    """``(d_min, d_max)`` for ``view`` from the model's 3-D points (module docstring), or ``None``
    when fewer than ``min_points`` points are available."""
    if not model.points3D:
        return None
    im = model.images.get(view.id)
    xyz = np.zeros((0, 3))
    if im is not None:
        ids = [int(i) for i in im.point3D_ids if i >= 0 and int(i) in model.points3D]
        if ids:
            xyz = np.stack([model.points3D[i].xyz for i in ids])
    inside = None
    if len(xyz) < min_points:
        _, xyz = model.points_xyz()
        uv, _ = project(xyz, view.K, view.pose)
        inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= view.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= view.height - 0.5)
    z = xyz @ view.pose[2, :3] + view.pose[2, 3]
    ok = np.isfinite(z) & (z > 0)
    if inside is not None:
        ok &= inside
    z = z[ok]
    if len(z) < min_points:
        return None
    lo, hi = np.percentile(z, percentiles)
    return float(lo / (1.0 + margin)), float(hi * (1.0 + margin))
