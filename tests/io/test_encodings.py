"""Dataset encodings: hand-computed pixel values and the validation of what is read."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from monsterpp.io import encodings as E


def _png(path, arr):
    Image.fromarray(arr).save(path)
    return str(path)


def test_sintel_hand_values(tmp_path):
    # (R, G, B) = (1, 32, 0) -> 4 + 0.5 ; (75, 16, 64) -> 300 + 0.25 + 64/16384 (no uint8 wrap)
    rgb = np.array([[[1, 32, 0], [75, 16, 64]]], np.uint8)
    d = E.read_sintel_disparity(_png(tmp_path / "d.png", rgb))
    np.testing.assert_allclose(d, [[4.5, 300.25 + 64 / 16384]], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(E.encode_sintel_disparity(np.array([[4.5]])), [[[1, 32, 0]]])


def test_fsd_base_255(tmp_path):
    rgb = np.array([[[1, 2, 3], [0, 0, 250]]], np.uint8)
    d = E.read_fsd_disparity(_png(tmp_path / "d.png", rgb))
    np.testing.assert_allclose(d, [[(65025 + 510 + 3) / 1000.0, 0.25]], atol=1e-4)
    np.testing.assert_allclose(E.decode_fsd_disparity(E.encode_fsd_disparity(np.array([[123.456]]))), 123.456, atol=1e-4)


def test_uint16_encodings(tmp_path):
    raw = np.array([[0, 32, 6400]], np.uint16)
    p = _png(tmp_path / "d.png", raw)
    np.testing.assert_allclose(E.read_crestereo_disparity(p), [[0, 1, 200]])
    d, v = E.read_instereo2k_disparity(p)
    np.testing.assert_allclose(d, [[0, 0.32, 64]])
    np.testing.assert_array_equal(v, [[False, True, True]])
    np.testing.assert_allclose(E.read_drivingstereo_disparity(p)[0], [[0, 0.125, 25]])
    np.testing.assert_allclose(E.read_drivingstereo_disparity(p, full_size=True)[0], [[0, 0.25, 50]])


def test_depth_conversions(tmp_path):
    np.save(tmp_path / "d.npy", np.array([[1.0, 8.0, 0.0]], np.float32))
    d, v = E.read_tartanair_disparity(tmp_path / "d.npy")
    np.testing.assert_allclose(d, [[80.0, 10.0, 0.0]])
    np.testing.assert_array_equal(v, [[True, True, False]])
    # VKITTI2: 1000 cm -> 10 m; 65535 (sky, 655.35 m) is invalid
    d, v = E.read_vkitti2_disparity(_png(tmp_path / "v.png", np.array([[1000, 65535]], np.uint16)))
    np.testing.assert_allclose(d[0, 0], 725.0087 * 0.532725 / 10.0, rtol=1e-6)
    assert v.tolist() == [[True, False]]
    # FallingThings: fx * 600 / depth
    cam = tmp_path / "_camera_settings.json"
    cam.write_text(json.dumps({"camera_settings": [{"intrinsic_settings": {"fx": 768.0}}]}))
    d, v = E.read_fallingthings_disparity(_png(tmp_path / "f.png", np.array([[4800, 0]], np.uint16)), cam)
    np.testing.assert_allclose(d, [[96.0, 0.0]])
    np.testing.assert_array_equal(v, [[True, False]])
    assert E.kenburns_focal(90.0) == pytest.approx(256.0)
    z = E.disparity_to_depth(np.array([[10.0, -15.0]]), 100.0, 2.0, doffs=10.0)
    assert z[0, 0] == pytest.approx(10.0) and np.isinf(z[0, 1])
    assert E.depth_to_disparity(np.array([[10.0]]), 100.0, 2.0, doffs=10.0)[0][0, 0] == pytest.approx(10.0)
    raw = np.array([[np.float16(2.5).view(np.uint16)]], np.uint16)
    assert E.decode_dynamic_replica_depth(raw)[0, 0] == 2.5


def test_validation_errors_name_the_file(tmp_path):
    p8 = _png(tmp_path / "eight.png", np.zeros((2, 2), np.uint8))
    with pytest.raises(ValueError, match="eight.png.*16-bit"):
        E.read_crestereo_disparity(p8)
    with pytest.raises(ValueError, match="eight.png.*RGB"):
        E.read_sintel_disparity(p8)
    prgb = _png(tmp_path / "rgb.png", np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(ValueError, match="rgb.png.*single-channel"):
        E.read_png_gray8(prgb)
    good = _png(tmp_path / "good.png", np.arange(4096, dtype=np.uint16).reshape(64, 64))
    data = open(good, "rb").read()
    (tmp_path / "trunc.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="trunc.png"):
        E.read_crestereo_disparity(tmp_path / "trunc.png")
    (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(ValueError, match="bad.npy"):
        E.read_tartanair_disparity(tmp_path / "bad.npy")
    np.save(tmp_path / "three.npy", np.zeros((2, 2, 3)))
    with pytest.raises(ValueError, match=r"three.npy.*\(H, W\)"):
        E.read_npy_disparity(tmp_path / "three.npy")
    with pytest.raises(FileNotFoundError, match="missing.png"):
        E.read_fsd_disparity(tmp_path / "missing.png")


def test_exr_roundtrip(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    a = np.arange(6, dtype=np.float32).reshape(2, 3) + 1
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Z": a}).write(str(tmp_path / "d.exr"))
    np.testing.assert_array_equal(E.read_exr(tmp_path / "d.exr"), a)
    (tmp_path / "bad.exr").write_bytes(b"not an exr")
    with pytest.raises(ValueError, match="bad.exr"):
        E.read_exr(tmp_path / "bad.exr")
