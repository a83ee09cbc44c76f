"""File formats: PFM, KITTI disparity PNG, image reading, atomic writes, the shipped sample pair."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest
from PIL import Image

from _support.io import SAMPLE_DIR, load_sample_generator, png_bytes
from monsterpp.core.errors import InputError
from monsterpp.io.formats import (FormatError, atomic_write, read_image, read_kitti_disparity, read_pfm, write_image,
                                  write_kitti_disparity, write_pfm)


# ------------------------------------------------------------------------------------------- PFM
@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("shape", [(5, 7), (4, 6, 3)])
def test_pfm_round_trip_is_exact(tmp_path, little_endian, shape):
    rng = np.random.default_rng(1)
    arr = (rng.standard_normal(shape) * 100).astype(np.float32)
    arr.flat[0] = np.inf  # Middlebury marks unknown disparity with inf; it must survive
    path = tmp_path / "a.pfm"
    write_pfm(path, arr, little_endian=little_endian)
    back = read_pfm(path)
    assert back.dtype == np.float32 and back.shape == shape
    np.testing.assert_array_equal(back, arr)
    assert path.read_bytes()[:2] == (b"PF" if len(shape) == 3 else b"Pf")


def test_write_pfm_matches_hand_built_bytes(tmp_path):
    arr = np.array([[1, 2, 3], [4, 5, 6]], dtype=np.float32)  # top row first in memory
    write_pfm(tmp_path / "le.pfm", arr)
    write_pfm(tmp_path / "be.pfm", arr, little_endian=False)
    # PFM stores the bottom row first; a negative scale means little endian.
    assert (tmp_path / "le.pfm").read_bytes() == b"Pf\n3 2\n-1.000000\n" + struct.pack("<6f", 4, 5, 6, 1, 2, 3)
    assert (tmp_path / "be.pfm").read_bytes() == b"Pf\n3 2\n1.000000\n" + struct.pack(">6f", 4, 5, 6, 1, 2, 3)


def test_read_pfm_hand_built_colour_big_endian_and_loose_header(tmp_path):
    # 2x1 PF, whitespace other than single newlines between header fields, scale magnitude ignored.
    data = b"PF\n1 2  \n  0.5\n" + struct.pack(">6f", 10, 11, 12, 20, 21, 22)
    (tmp_path / "c.pfm").write_bytes(data)
    out = read_pfm(tmp_path / "c.pfm")
    np.testing.assert_array_equal(out, np.array([[[20, 21, 22]], [[10, 11, 12]]], dtype=np.float32))


def test_write_pfm_accepts_single_channel_3d(tmp_path):
    write_pfm(tmp_path / "a.pfm", np.ones((2, 2, 1)))
    assert read_pfm(tmp_path / "a.pfm").shape == (2, 2)


def test_truncated_pfm_names_file_and_sizes(tmp_path):
    path = tmp_path / "cut.pfm"
    path.write_bytes(b"Pf\n3 2\n-1.000000\n" + b"\x00" * 10)
    with pytest.raises(FormatError) as info:
        read_pfm(path)
    assert str(info.value) == (
        f"PFM file {path} is truncated: its header promises 3x2x1 float32 values (24 bytes) "
        "but 10 bytes of pixel data follow"
    )
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "data, message",
    [
        (b"P6\n3 2\n255\n", "is not a PFM file"),
        (b"Pf\n3 x\n-1\n" + b"\x00" * 24, "malformed PFM header"),
        (b"Pf\n3 2\nabc\n" + b"\x00" * 24, "scale b'abc' is not a number"),
        (b"Pf\n3 2\n0\n" + b"\x00" * 24, "scale 0.0 must be a non-zero finite number"),
        (b"Pf\n0 2\n-1\n", "size 0x2 is empty"),
        (b"Pf\n1 1\n-1\n" + b"\x00" * 8, "is too long"),
    ],
)
def test_malformed_pfm_raises_clear_error(tmp_path, data, message):
    path = tmp_path / "bad.pfm"
    path.write_bytes(data)
    with pytest.raises(FormatError, match=message) as info:
        read_pfm(path)
    assert str(path) in str(info.value)


def test_missing_pfm_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="PFM file not found: .*nope.pfm"):
        read_pfm(tmp_path / "nope.pfm")


def test_write_pfm_rejects_wrong_shape(tmp_path):
    with pytest.raises(InputError, match=r"got shape \(2, 2, 2\)"):
        write_pfm(tmp_path / "a.pfm", np.zeros((2, 2, 2)))
    assert not os.listdir(tmp_path)


# ------------------------------------------------------------------------------------------ KITTI
def test_kitti_disparity_round_trip(tmp_path):
    disp = np.array([[0.0, 1.5, 255.99], [np.nan, 300.0, -2.0]], dtype=np.float32)
    valid = np.array([[True, True, True], [True, True, False]])
    path = tmp_path / "d.png"
    write_kitti_disparity(path, disp, valid)
    raw = np.asarray(Image.open(path))
    assert Image.open(path).mode == "I;16"
    # 0 -> 1 (still valid), 1.5*256, round(255.99*256), NaN -> 0, saturated, masked out -> 0
    np.testing.assert_array_equal(raw, [[1, 384, 65533], [0, 65535, 0]])
    back, ok = read_kitti_disparity(path)
    np.testing.assert_array_equal(ok, [[True, True, True], [False, True, False]])
    np.testing.assert_array_equal(back, np.array([[1, 384, 65533], [0, 65535, 0]], dtype=np.float32) / 256)
    assert back.dtype == np.float32


def test_kitti_reader_rejects_8_bit_png(tmp_path):
    path = tmp_path / "eight.png"
    Image.fromarray(np.full((2, 2), 7, np.uint8)).save(path)
    with pytest.raises(FormatError) as info:
        read_kitti_disparity(path)
    assert str(info.value) == (
        f"KITTI disparity PNG {path} must be 16-bit grayscale (disparity * 256), but it is 8-bit (Pillow mode 'L')"
    )


# ----------------------------------------------------------------------------------------- images
def test_read_image_conversions(tmp_path):
    rgba = np.array([[[10, 20, 30, 0], [40, 50, 60, 255]]], np.uint8)
    Image.fromarray(rgba, "RGBA").save(tmp_path / "rgba.png")
    np.testing.assert_array_equal(read_image(tmp_path / "rgba.png"), rgba[..., :3])  # alpha dropped, not blended

    Image.fromarray(np.array([[0, 128, 255]], np.uint8), "L").save(tmp_path / "gray.png")
    np.testing.assert_array_equal(read_image(tmp_path / "gray.png"), [[[0] * 3, [128] * 3, [255] * 3]])

    Image.fromarray(np.array([[[9, 200]]], np.uint8), "LA").save(tmp_path / "la.png")
    np.testing.assert_array_equal(read_image(tmp_path / "la.png"), [[[9, 9, 9]]])

    pal = Image.new("P", (2, 1))
    pal.putpalette([0, 0, 0, 255, 10, 20] + [0] * 762)
    pal.putpixel((1, 0), 1)
    pal.save(tmp_path / "pal.png")
    np.testing.assert_array_equal(read_image(tmp_path / "pal.png"), [[[0, 0, 0], [255, 10, 20]]])


def test_read_image_16_bit_keeps_top_byte(tmp_path):
    gray = np.array([[[0], [255], [256], [257 * 100], [65535]]])
    (tmp_path / "g16.png").write_bytes(png_bytes(gray, color_type=0, bit_depth=16))
    out = read_image(tmp_path / "g16.png")
    assert out.dtype == np.uint8 and out.shape == (1, 5, 3)
    np.testing.assert_array_equal(out[..., 0], [[0, 0, 1, 100, 255]])
    np.testing.assert_array_equal(out[..., 0], out[..., 2])

    rgb = np.array([[[0, 257, 65535], [1000, 51400, 128]]])
    (tmp_path / "rgb48.png").write_bytes(png_bytes(rgb, color_type=2, bit_depth=16))
    np.testing.assert_array_equal(read_image(tmp_path / "rgb48.png"), [[[0, 1, 255], [3, 200, 0]]])


def test_read_image_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="image not found: .*missing.png"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"this is not an image at all")
    with pytest.raises(FormatError, match="cannot read image .*junk.png: not an image in a format Pillow knows"):
        read_image(tmp_path / "junk.png")
    Image.fromarray(np.zeros((64, 64, 3), np.uint8) + 3).save(tmp_path / "full.png")
    (tmp_path / "cut.png").write_bytes((tmp_path / "full.png").read_bytes()[:60])
    with pytest.raises(FormatError, match="cannot read image .*cut.png: the file is corrupt or truncated"):
        read_image(tmp_path / "cut.png")
    with pytest.raises(FormatError, match="is a directory"):
        read_image(tmp_path)


def test_write_image_round_trip(tmp_path):
    img = np.random.default_rng(0).integers(0, 256, (3, 4, 3), dtype=np.uint8)
    write_image(tmp_path / "x.png", img)
    np.testing.assert_array_equal(read_image(tmp_path / "x.png"), img)
    with pytest.raises(InputError, match="uint8"):
        write_image(tmp_path / "y.png", img.astype(np.float32))


# ---------------------------------------------------------------------------------- atomic writes
def test_atomic_write_leaves_target_untouched_on_failure(tmp_path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_write(target) as f:
            f.write(b"new, half")
            raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["out.bin"]


def test_atomic_write_replaces_and_respects_umask(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "o.bin") as f:
            f.write(b"abc")
    finally:
        os.umask(old)
    assert (tmp_path / "o.bin").read_bytes() == b"abc"
    if os.name == "posix":
        assert (os.stat(tmp_path / "o.bin").st_mode & 0o777) == 0o644
    assert os.listdir(tmp_path) == ["o.bin"]


# ------------------------------------------------------------------------------------ sample pair
def test_shipped_sample_pair_matches_its_generator():
    gen = load_sample_generator()
    left, right, disp = gen.render()
    np.testing.assert_array_equal(read_image(os.path.join(SAMPLE_DIR, "left.png")), left)
    np.testing.assert_array_equal(read_image(os.path.join(SAMPLE_DIR, "right.png")), right)
    np.testing.assert_array_equal(read_pfm(os.path.join(SAMPLE_DIR, "disp_gt.pfm")), disp)


def test_sample_pair_is_photo_consistent_with_its_disparity():
    left = read_image(os.path.join(SAMPLE_DIR, "left.png")).astype(np.float32)
    right = read_image(os.path.join(SAMPLE_DIR, "right.png")).astype(np.float32)
    disp = read_pfm(os.path.join(SAMPLE_DIR, "disp_gt.pfm"))
    assert disp.shape == (256, 512) and 6.0 <= disp.min() and disp.max() <= 48.0
    h, w = disp.shape
    y, x = np.mgrid[0:h, 0:w]
    xr = x - disp
    x0 = np.floor(xr).astype(int)
    inside = (x0 >= 0) & (x0 + 1 < w)
    t = (xr - x0)[inside][:, None]
    warped = right[y[inside], x0[inside]] * (1 - t) + right[y[inside], x0[inside] + 1] * t
    err = np.abs(warped - left[inside]).mean(axis=1)
    # Everything but occluded pixels (a few percent at the shapes' left edges) matches to within rounding.
    assert np.mean(err < 2.0) > 0.93
    # And a wrong disparity would not: shifting by 3 px breaks the match almost everywhere.
    xs = np.clip(x0[inside] + 3, 0, w - 1)
    assert np.mean(np.abs(right[y[inside], xs] - left[inside]).mean(axis=1) < 2.0) < 0.3
