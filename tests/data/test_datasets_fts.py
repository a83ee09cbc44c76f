"""Full Training Set extras and DrivingStereo over tiny copies of their real layouts."""

from __future__ import annotations

import gzip
import json
import os

import numpy as np
import pytest

from monsterpp.data import datasets as D
from monsterpp.data.encodings_fts import DynamicReplicaCamera, dynamic_replica_depth_to_disparity_scale
from monsterpp.io.formats import FormatError
import monsterpp.testing.layouts_fts as G
from _support.datasets import _by_name, _check


@pytest.mark.parametrize("make,cls,kw", [
    (G.make_va, D.VA, {}), (lambda r: G.make_va(r, "release"), D.VA, {}), (G.make_simsin, D.SimSIN, {}),
    (G.make_unrealstereo4k, D.UnrealStereo4K, {}), (G.make_spring, D.Spring, {}),
    (G.make_dynamic_replica, D.DynamicReplica, {}),
])
def test_fts_sets_decode(tmp_path, make, cls, kw):
    root, truth = make(str(tmp_path))
    ds = cls(root, **kw)
    _check(ds, truth, atol=2e-3)
    assert not cls.sparse


def test_stereoblur_sharp_and_blurred_share_gt(tmp_path):
    pytest.importorskip("OpenEXR")
    root, truth = G.make_stereoblur(str(tmp_path))
    ds = D.StereoBlur(root)
    _check(ds, truth)
    assert D.StereoBlur.sparse
    rights = sorted(os.path.basename(os.path.dirname(ds.records[i].right)) for i in range(2))
    assert rights == ["image_right", "image_right_blur_ga"]


def test_irs_legacy_and_2021_makers_decode(tmp_path):
    pytest.importorskip("OpenEXR")
    for make, cls in ((G.make_irs, D.IRS), (G.make_middlebury_legacy, D.MiddleburyLegacy),
                      (G.make_middlebury2021, D.Middlebury2021)):
        root, truth = make(str(tmp_path / cls.name))
        _check(cls(root), truth)


def test_simsin_root_may_be_the_simsin_folder(tmp_path):
    root, truth = G.make_simsin(str(tmp_path))
    ds = D.SimSIN(os.path.join(root, "SimSIN"))
    assert len(ds) == 1 and ds[0]["disp"].shape == (12, 20)


def test_spring_reads_every_second_pixel_and_drops_nan(tmp_path):
    root, truth = G.make_spring(str(tmp_path))
    s = D.Spring(root)[0]
    assert s["disp"].shape == s["left"].shape[:2] and not s["valid"][0, 0] and s["disp"][0, 0] == 0
    assert (s["disp"][s["valid"]] > 0).all()  # the -7 rows were skipped


def test_va_counts_must_match(tmp_path):
    root, _ = G.make_va(str(tmp_path))
    os.remove(os.path.join(root, "gt_depth_camera_0", "000001.pfm"))
    with pytest.raises(D.DatasetLayoutError, match="2 left images but 1 depth"):
        D.VA(root)


def test_dynamic_replica_pairs_by_frame_and_camera_model(tmp_path):
    root, truth = G.make_dynamic_replica(str(tmp_path))
    ds = D.DynamicReplica(root)
    assert [r.name for r in ds.records] == ["scene_a/000000", "scene_a/000001"]
    assert all("left" in os.path.basename(r.left) and "right" in os.path.basename(r.right) for r in ds.records)
    # pixels from NDC: ndc_norm_image_bounds scales x by W/2, ndc_isotropic by min(H, W)/2
    left = DynamicReplicaCamera((12, 20), (2.0, 3.0), (0, 0), (0.1, 0, 0))
    right = DynamicReplicaCamera((12, 20), (2.0, 3.0), (0, 0), (0.6, 0, 0))
    assert dynamic_replica_depth_to_disparity_scale(left, right) == pytest.approx(20.0 * 0.5)
    iso = DynamicReplicaCamera((12, 20), (2.0, 2.0), (0, 0), (0, 0, 0), "ndc_isotropic")
    assert iso.focal_px() == pytest.approx(12.0)
    with pytest.raises(D.DatasetLayoutError, match="frame_annotations_valid.jgz"):
        D.DynamicReplica(root, split="valid")


def test_dynamic_replica_bad_annotations(tmp_path):
    root, _ = G.make_dynamic_replica(str(tmp_path))
    ann = os.path.join(root, "train", "frame_annotations_train.jgz")
    with open(ann, "wb") as f:
        f.write(b"\x1f\x8b\x08\x00garbage")
    with pytest.raises(FormatError, match="gzip"):
        D.DynamicReplica(root)
    with gzip.open(ann, "wt") as f:
        json.dump([{"sequence_name": "s", "frame_number": 0, "camera_name": "left", "image": {"path": "a.png"}}], f)
    with pytest.raises(FormatError, match="depth.path|image.size"):
        D.DynamicReplica(root)


@pytest.mark.parametrize("split", ["train", "test", "sunny", "cloudy", "foggy", "rainy"])
def test_drivingstereo_splits_half(tmp_path, split):
    root, truth = G.make_drivingstereo(str(tmp_path))
    ds = D.DrivingStereo(root, split)
    prefix = f"{split}/" if split in ("train", "test") else f"{split}/half/"
    want = {k[len(prefix):]: v for k, v in truth.items() if k.startswith(prefix)}
    _check(ds, want)
    assert D.DrivingStereo.sparse


def test_drivingstereo_full_size_divides_by_128(tmp_path):
    root, truth = G.make_drivingstereo(str(tmp_path))
    ds = D.DrivingStereo(root, "foggy", resolution="full")
    _check(ds, {k.split("/")[-1]: v for k, v in truth.items() if k.startswith("foggy/full/")})
    s = ds[0]
    half = _by_name(D.DrivingStereo(root, "foggy"))
    # full-size GT is the half-size GT at twice the resolution: the same raw values mean twice the pixels
    assert s["disp"].shape == (20, 44) and s["left"].shape[:2] == (20, 44)
    assert np.isclose(s["disp"][1, 10], 2 * (truth["train/2018-07-09-16-11-56/2018-07-09-16-11-56_2018-07-09-16-11-56-502"]["disp"][0, 5]))
    assert len(half) == 2
    with pytest.raises(ValueError, match="split must be one of"):
        D.DrivingStereo(root, "snowy")
    with pytest.raises(D.DatasetLayoutError, match="no stereo pairs"):
        D.DrivingStereo(root, "train", resolution="full")
