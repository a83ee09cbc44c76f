"""The predict API: padding, input conversion and validation, depth and point clouds, PLY files."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest
import torch

from _support.io import FakeStereoModel, expected_fake_disparity, random_rgb
from monsterpp.core.errors import InputError
from monsterpp.inference.oneshot import predict
from monsterpp.inference.steps import InputPadder
from monsterpp.io.depth import disparity_to_depth, disparity_to_pointcloud
from monsterpp.io.formats import write_image
from monsterpp.io.pointclouds import write_ply


# ------------------------------------------------------------------------------------------ padder
@pytest.mark.parametrize("h, w", [(32, 64), (33, 65), (100, 37), (1, 1)])
def test_padder_pads_to_multiples_of_32_and_unpads_exactly(h, w):
    x = torch.randn(2, 3, h, w)
    padder = InputPadder(x.shape)
    (padded,) = padder.pad_tensors(x)
    assert padded.shape[-2] % 32 == 0 and padded.shape[-1] % 32 == 0
    assert padded.shape[-2] - h < 32 and padded.shape[-1] - w < 32
    torch.testing.assert_close(padder.unpad(padded), x, rtol=0, atol=0)


def test_padder_splits_evenly_and_replicates_edges():
    x = torch.arange(30, dtype=torch.float32).reshape(1, 1, 5, 6)  # pads 27 rows, 26 columns
    padder = InputPadder(x.shape, divis_by=32)
    assert padder.pad == (13, 13, 13, 14)  # (left, right, top, bottom): the odd one goes to the bottom
    (p,) = padder.pad_tensors(x)
    assert p.shape == (1, 1, 32, 32)
    assert torch.equal(p[0, 0, 0, :13], torch.zeros(13))  # top-left corner replicates x[0, 0]
    assert torch.equal(p[0, 0, 13:18, 13:19], x[0, 0])
    assert torch.equal(p[0, 0, -1, -1], x[0, 0, -1, -1])


@pytest.mark.parametrize("h, w", [(33, 65), (5, 6)])
def test_padder_pads_numpy_arrays_as_it_pads_tensors(h, w):
    """One padder for both kinds of array: a graph runtime's call stays numpy, with the same values."""
    x = torch.randn(1, 3, h, w)
    padder = InputPadder(x.shape)
    (want,), (got,) = padder.pad_tensors(x), padder.pad_tensors(x.numpy())
    assert isinstance(got, np.ndarray)
    np.testing.assert_array_equal(got, want.numpy())
    np.testing.assert_array_equal(padder.unpad(got), x.numpy())


def test_padder_rejects_other_sizes():
    padder = InputPadder((1, 3, 40, 40))
    with pytest.raises(InputError, match="built for 40x40"):
        padder.pad_tensors(torch.zeros(1, 3, 40, 41))
    with pytest.raises(InputError, match=r"padded size of \(64, 64\)"):
        padder.unpad(torch.zeros(1, 1, 40, 40))


# ----------------------------------------------------------------------------------------- predict
def test_predict_numpy_pair_returns_cropped_disparity():
    model = FakeStereoModel(iters=4)
    left, right = random_rgb(45, 70, seed=1), random_rgb(45, 70, seed=2)
    disp = predict(model, left, right)
    assert disp.dtype == np.float32 and disp.shape == (45, 70)
    np.testing.assert_array_equal(disp, expected_fake_disparity(left, iters=4))
    call = model.calls[-1]
    assert call["shape"] == (1, 3, 64, 96)
    assert call["iters"] is None and call["max_disp"] is None and call["test_mode"] is True
    assert call["grad"] is False


def test_predict_passes_iters_and_max_disp_and_restores_training_mode():
    model = FakeStereoModel()
    model.train()
    left = random_rgb(32, 32)
    disp = predict(model, left, left, iters=7, max_disp=96)
    np.testing.assert_array_equal(disp, expected_fake_disparity(left, iters=7))
    assert model.calls[-1]["iters"] == 7 and model.calls[-1]["max_disp"] == 96
    assert model.calls[-1]["training"] is False and model.training is True


def test_predict_accepts_paths_and_tensors(tmp_path):
    model = FakeStereoModel()
    left, right = random_rgb(40, 50, seed=3), random_rgb(40, 50, seed=4)
    write_image(tmp_path / "l.png", left)
    write_image(tmp_path / "r.png", right)
    expected = expected_fake_disparity(left)
    np.testing.assert_array_equal(predict(model, tmp_path / "l.png", str(tmp_path / "r.png")), expected)

    chw = torch.from_numpy(left).permute(2, 0, 1)
    np.testing.assert_array_equal(predict(model, chw, chw), expected)  # uint8 (3, H, W)
    np.testing.assert_array_equal(predict(model, chw.double(), chw.double()), expected)  # float64 0..255

    batch = torch.stack([chw, torch.from_numpy(right).permute(2, 0, 1)]).float()
    out = predict(model, batch, batch)
    assert out.shape == (2, 40, 50)  # batched inputs keep their batch dimension
    np.testing.assert_array_equal(out[1], expected_fake_disparity(right))
    assert predict(model, batch[:1], batch[:1]).shape == (1, 40, 50)


def test_predict_rejects_mismatched_sizes_naming_both():
    with pytest.raises(InputError) as info:
        predict(FakeStereoModel(), random_rgb(40, 50), random_rgb(40, 52))
    assert str(info.value) == (
        "left and right images differ in size: left is 40x50 (HxW), right is 40x52 (HxW); "
        "a rectified stereo pair has two views of the same size"
    )
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((8, 8), np.uint8), r"uint8 RGB of shape \(H, W, 3\), got uint8 of shape \(8, 8\)"),
        (np.zeros((8, 8, 3), np.float32), r"got float32 of shape \(8, 8, 3\)"),
        (np.zeros((8, 8, 4), np.uint8), r"got uint8 of shape \(8, 8, 4\)"),
        (torch.zeros(8, 8, 3), r"\(3, H, W\) or \(B, 3, H, W\) RGB, got shape \(8, 8, 3\)"),
        (torch.zeros(3, 8, 8, dtype=torch.int32), "uint8 or floating point"),
        ([1, 2, 3], "must be a path, a numpy array or a torch tensor, got list"),
    ],
)
def test_predict_validates_inputs(bad, message):
    with pytest.raises(InputError, match=message):
        predict(FakeStereoModel(), bad, bad)


def test_predict_validates_options_and_model_output():
    img = random_rgb(32, 32)
    with pytest.raises(InputError, match="iters must be at least 1, got 0"):
        predict(FakeStereoModel(), img, img, iters=0)
    with pytest.raises(InputError, match="invalid device 'gpu0'"):
        predict(FakeStereoModel(), img, img, device="gpu0")

    class Broken(FakeStereoModel):
        def forward(self, left, right, **kw):
            return [super().forward(left, right, **kw)]

    with pytest.raises(InputError, match=r"the model returned list, expected disparity of shape \(1, 1, 32, 32\)"):
        predict(Broken(), img, img)


def test_predict_missing_file_is_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="image not found: .*nope.png"):
        predict(FakeStereoModel(), tmp_path / "nope.png", tmp_path / "nope.png")


# ------------------------------------------------------------------------------- depth and points
def test_disparity_to_depth_values_and_invalid():
    d = np.array([[2.0, 0.0], [-1.0, np.nan]], np.float32)
    depth = disparity_to_depth(d, 100.0, 0.5)
    assert depth.dtype == np.float32
    np.testing.assert_array_equal(depth, [[25.0, np.inf], [np.inf, np.inf]])
    t = disparity_to_depth(torch.from_numpy(d), 100.0, 0.5)
    assert isinstance(t, torch.Tensor)
    np.testing.assert_array_equal(t.numpy(), depth)
    with pytest.raises(InputError, match="must be positive"):
        disparity_to_depth(d, 0.0, 0.5)


def test_disparity_to_pointcloud_back_projects_hand_computed_points():
    disp = np.array([[10.0, 0.0], [5.0, 20.0]], np.float32)
    K = np.array([[100.0, 0, 1.0], [0, 50.0, 0.0], [0, 0, 1]])
    image = np.arange(12, dtype=np.uint8).reshape(2, 2, 3)
    pts, cols = disparity_to_pointcloud(disp, K, 0.2, image)
    # z = fx * B / d; x = (u - cx) z / fx; y = (v - cy) z / fy; the invalid pixel (0, 1) is skipped.
    np.testing.assert_allclose(pts, [[-0.02, 0.0, 2.0], [-0.04, 0.08, 4.0], [0.0, 0.02, 1.0]], rtol=1e-6)
    np.testing.assert_array_equal(cols, image.reshape(4, 3)[[0, 2, 3]])
    pts_near, none = disparity_to_pointcloud(disp, K, 0.2, max_depth=2.5)
    assert none is None and len(pts_near) == 2
    with pytest.raises(InputError, match="3x3"):
        disparity_to_pointcloud(disp, np.eye(4), 0.2)
    with pytest.raises(InputError, match=r"uint8 of shape \(2, 2, 3\)"):
        disparity_to_pointcloud(disp, K, 0.2, image[:1])


def test_write_ply_binary_and_ascii(tmp_path):
    pts = np.array([[1.5, -2.0, 3.0], [0.25, 0.5, 8.0]], np.float32)
    cols = np.array([[255, 0, 7], [1, 2, 3]], np.uint8)
    write_ply(tmp_path / "b.ply", pts, cols)
    data = (tmp_path / "b.ply").read_bytes()
    header = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
        b"property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    assert data == header + struct.pack("<fffBBB", 1.5, -2.0, 3.0, 255, 0, 7) + struct.pack(
        "<fffBBB", 0.25, 0.5, 8.0, 1, 2, 3
    )
    write_ply(tmp_path / "a.ply", pts, binary=False)
    text = (tmp_path / "a.ply").read_text()
    assert text.endswith("end_header\n1.5 -2 3\n0.25 0.5 8\n") and "format ascii 1.0" in text
    assert "red" not in text
    with pytest.raises(InputError, match=r"points must be \(N, 3\)"):
        write_ply(tmp_path / "c.ply", pts[:, :2])
    assert sorted(os.listdir(tmp_path)) == ["a.ply", "b.ply"]


# ------------------------------------------------------------------------------------ colourising
def test_colorize_disparity_range_invalid_and_outliers():
    from monsterpp.io.viz import colorize_disparity, turbo

    disp = np.array([[0.0, 10.0, 20.0, np.nan]], np.float32)
    rgb = colorize_disparity(disp, min_disp=0.0, max_disp=20.0)
    assert rgb.dtype == np.uint8 and rgb.shape == (1, 4, 3)
    np.testing.assert_array_equal(rgb[0, :3], turbo(np.array([0.0, 0.5, 1.0])))
    np.testing.assert_array_equal(rgb[0, 3], [0, 0, 0])  # invalid is black
    masked = colorize_disparity(disp, valid=np.array([[True, False, True, True]]), min_disp=0, max_disp=20)
    np.testing.assert_array_equal(masked[0, 1], [0, 0, 0])
    # near is warm (red high), far is cool (blue high)
    assert rgb[0, 2, 0] > rgb[0, 2, 2] and rgb[0, 0, 2] > rgb[0, 0, 0]

    # One huge outlier must not squash everything else into the bottom colour.
    ramp = np.tile(np.linspace(0, 50, 200, dtype=np.float32), (5, 1))
    ramp[0, 0] = 1e6
    auto = colorize_disparity(ramp)
    assert len(np.unique(auto.reshape(-1, 3), axis=0)) > 100
    # A constant map still gets colour and no warnings about division by zero.
    assert colorize_disparity(np.full((2, 2), 3.0)).any()
    assert not colorize_disparity(np.full((2, 2), np.nan)).any()
