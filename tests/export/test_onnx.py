"""ONNX export of RT-MonSter++: the graph run by onnxruntime matches PyTorch on fresh inputs."""

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

import onnxruntime as ort

import monsterpp
from monsterpp.cli import main
from _support.parity import official_state_dict


@pytest.fixture(scope="module")
def rt_checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("rt") / "KITTI_2015.pth"
    torch.save(official_state_dict("rt_vits", seed=8), path)  # golden seed: a live monocular branch
    return path


def test_cli_export_dynamic_shape_matches_pytorch(rt_checkpoint, tmp_path, capsys):
    out = tmp_path / "rt.onnx"
    rc = main(["export", "--weights", str(rt_checkpoint), "--format", "onnx", "--height", "64", "--width", "128",
               "--dynamic-shape", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "onnxruntime vs PyTorch on a fresh input" in printed and out.is_file()

    model = monsterpp.load_model(rt_checkpoint)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["left", "right"]
    g = torch.Generator().manual_seed(7)
    for h, w in ((64, 128), (96, 160)):  # the export size and another one
        left = torch.rand(1, 3, h, w, generator=g) * 255
        right = torch.roll(left, shifts=-5, dims=-1) + torch.rand(1, 3, h, w, generator=g) * 10
        onnx_disp = sess.run(["disparity"], {"left": left.numpy(), "right": right.numpy()})[0]
        with torch.inference_mode():
            ref = model(left, right).numpy()
        assert onnx_disp.shape == ref.shape == (1, 1, h, w)
        diff = np.abs(onnx_disp - ref)
        assert diff.mean() < 1e-3 and diff.max() < 5e-2, (h, w, diff.mean(), diff.max())
        assert np.abs(ref).mean() > 1  # a real disparity map, not a trivially matching constant


def test_export_rejects_sizes_that_are_not_multiples_of_32(rt_checkpoint, tmp_path, capsys):
    rc = main(["export", "--weights", str(rt_checkpoint), "--height", "100", "--width", "128",
               "--out", str(tmp_path / "x.onnx")])
    assert rc == 2
    assert "monsterpp: error: export size must be positive multiples of 32, got 100x128" in capsys.readouterr().err
    assert not (tmp_path / "x.onnx").exists()


class _TinyRidge(torch.nn.Module):
    """A stand-in stereo model whose output is 0 / (0 + 1e-12): a least-squares ridge as small as the
    monocular alignment's ``eps * eps``."""

    config = type("Cfg", (), {"iters": 1, "max_disp": 8})()

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None):
        zero = (left[:, :1] - right[:, :1]) * self.w
        return zero / (zero * zero + 1e-12)


def test_export_keeps_tiny_constants(tmp_path):
    """onnxscript's no-op rewrites treat constants within 1e-8 of zero as zero (x + 1e-12 -> x), which
    turned the alignment's empty fit into 0 / 0 = NaN; the export runs the optimisation without them."""
    from monsterpp.export.onnx import export_onnx

    path = export_onnx(_TinyRidge(), tmp_path / "ridge.onnx", 32, 32)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).random((1, 3, 32, 32), dtype=np.float32)
    out = sess.run(["disparity"], {"left": x, "right": x})[0]
    assert out.shape == (1, 1, 32, 32) and np.isfinite(out).all() and not out.any()
