"""Geometric-consistency fusion on hand-made depth maps of a known plane."""

from __future__ import annotations

import numpy as np
import pytest

from monsterpp.mvs.fusion import DepthView, FusionOptions, check_consistency, fuse_depth_maps

H, W = 40, 60
K = np.array([[50.0, 0, 29.5], [0, 50, 19.5], [0, 0, 1]])


def _cam(cx):
    """Camera at (cx, 0, 0) looking down +z (world-to-camera translation -C)."""
    p = np.eye(4)
    p[0, 3] = -cx
    return p


def _plane_view(cx, z=5.0, scale=1.0):
    """Depth of the plane Z = z seen from (cx, 0, 0): constant z (times ``scale`` to break it)."""
    return DepthView(np.full((H, W), z * scale), K, _cam(cx), np.full((H, W, 3), 100, np.uint8))


def test_consistent_where_the_views_overlap():
    ref, src = _plane_view(0.0), _plane_view(0.5)
    m, dre = check_consistency(ref, src, ref.valid(), src.valid())
    # a point of the plane at reference column u appears in the source at u - f * b / z = u - 5
    assert m[:, 5:].all() and not m[:, :5].any()
    np.testing.assert_allclose(dre[m], 5.0, rtol=1e-12)


def test_depth_and_reprojection_thresholds():
    ref = _plane_view(0.0)
    # 0.5 % off: within 1 % relative depth, and the reprojection moves by ~0.03 px only
    m, _ = check_consistency(ref, _plane_view(0.5, scale=1.005), ref.valid(), np.ones((H, W), bool))
    assert m[:, 5:].all()
    # 2 % off fails the depth test
    m, _ = check_consistency(ref, _plane_view(0.5, scale=1.02), ref.valid(), np.ones((H, W), bool))
    assert not m.any()
    # with a loose depth test, the reprojection test decides: 2 % off at baseline 0.5 and f 50
    # moves the round trip by f * b * (1/z - 1/z') = 50 * 0.5 * (1/5 - 1/5.1) = 0.098 px
    m, _ = check_consistency(ref, _plane_view(0.5, scale=1.02), ref.valid(), np.ones((H, W), bool),
                             reproj_px=0.09, rel_depth=0.5)
    assert not m.any()
    m, _ = check_consistency(ref, _plane_view(0.5, scale=1.02), ref.valid(), np.ones((H, W), bool),
                             reproj_px=0.11, rel_depth=0.5)
    assert m[:, 5:].all()


def test_fuse_counts_neighbours_and_averages_depth():
    views = [_plane_view(0.0), _plane_view(0.5), _plane_view(-0.5), _plane_view(1.0, scale=1.5)]
    res = fuse_depth_maps(views, options=FusionOptions(min_views=2))
    # view 0 is consistent with views 1 and 2 (not the bad view 3) where both see it: columns 5..54
    c0 = res.counts[0]
    assert (c0[:, 5:55] == 2).all() and (c0 <= 2).all()
    assert res.masks[0][:, 5:55].all() and not res.masks[0][:, :5].any() and not res.masks[0][:, 55:].any()
    assert not res.masks[3].any()                                         # nobody agrees with the bad view
    np.testing.assert_allclose(res.points[:, 2], 5.0, rtol=1e-6)          # every fused point on the plane
    assert res.colors.shape == res.points.shape and (res.colors == 100).all()
    # min_views above the neighbours available is capped: two views can still fuse
    two = fuse_depth_maps(views[:2], options=FusionOptions(min_views=3))
    assert two.masks[0][:, 5:].all()


def test_invalid_and_low_confidence_pixels_are_ignored():
    ref, src = _plane_view(0.0), _plane_view(0.5)
    src.depth[:, 20] = 0.0                           # a hole: pixels sampling it bilinearly are not consistent
    m, _ = check_consistency(ref, src, ref.valid(), src.valid())
    assert not m[:, 24:26].any() and m[:, 26].all() and m[:, 23].all()
    ref.confidence = np.ones((H, W))
    ref.confidence[:10] = 0.2
    res = fuse_depth_maps([ref, src], options=FusionOptions(min_views=1, min_confidence=0.5))
    assert not res.masks[0][:10].any() and res.masks[0][10:, 30].all()


@pytest.mark.parametrize("bad", [np.nan, -1.0, np.inf])
def test_non_finite_or_negative_depth_is_not_fused(bad):
    ref, src = _plane_view(0.0), _plane_view(0.5)
    ref.depth[0, 0] = bad
    res = fuse_depth_maps([ref, src])
    assert not res.masks[0][0, 0] and np.isfinite(res.points).all()
