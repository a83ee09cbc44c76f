"""Our models reproduce the official implementation's outputs (golden files in tests/fixtures/parity).

Each golden case was produced by the official code with deterministic pseudo-random weights
(rule in ``parity_weights``). The weights are written to disk in an official-style wrapped
checkpoint and loaded through ``monsterpp.load_model``: the same conversion path users take.
"""

from pathlib import Path

import numpy as np
import pytest
import torch

import monsterpp
from _support.parity import DATA, official_state_dict

CASES = sorted(p.stem for p in DATA.glob("*.npz"))
MEAN_TOL, MAX_TOL = 2e-3, 5e-2  # px, from shared/parity/README.md


def _load_case(name):
    g = np.load(DATA / f"{name}.npz")
    to_t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).permute(2, 0, 1)[None].float()
    return g, to_t(g["left"]), to_t(g["right"])


def _write_official(tmp_path: Path, layout: str, seed: int) -> Path:
    # As released checkpoints are often saved: wrapped and with DataParallel's prefix.
    sd = {f"module.{k}": v for k, v in official_state_dict(layout, seed).items()}
    path = tmp_path / f"{layout}_seed{seed}.pth"
    torch.save({"state_dict": sd, "epoch": 1}, path)
    return path


def _assert_close(ours: torch.Tensor, ref: np.ndarray, what: str, mean_tol=MEAN_TOL, max_tol=MAX_TOL):
    ours = ours.detach().squeeze().numpy()
    ref = np.asarray(ref).squeeze()
    assert ours.shape == ref.shape, f"{what}: shape {ours.shape} vs {ref.shape}"
    diff = np.abs(ours - ref)
    assert diff.mean() <= mean_tol and diff.max() <= max_tol, (
        f"{what}: mean |diff| {diff.mean():.2e}, max {diff.max():.2e} (ref mean {np.abs(ref).mean():.3g})")


def test_golden_cases_present():
    assert {"monster_vits_128x256", "monster_vits_96x320", "rt_vits_128x256", "rt_vits_96x320",
            "monster_vitb_128x256", "monster_vitl_96x320", "rt_vits_md416_128x320"} <= set(CASES)


@pytest.mark.parametrize("case", CASES)
def test_parity(case, tmp_path):
    g, left, right = _load_case(case)
    variant, encoder = str(g["variant"]), str(g["encoder"])
    layout = f"{'rt' if variant == 'rt' else 'monster'}_{encoder}"
    path = _write_official(tmp_path, layout, int(g["seed"]))
    model = monsterpp.load_model(path, max_disp=int(g["max_disp"]))
    assert model.config.variant == ("rt" if variant == "rt" else "monster")
    iters = int(g["iters"])
    with torch.inference_mode():
        disp = model(left, right, iters=iters, test_mode=True)
        train = model(left, right, iters=iters, test_mode=False)
    _assert_close(disp, g["disp"], "disp (test mode)")
    _assert_close(train.disp, g["disp"], "disp (train mode)")
    _assert_close(train.init_disp, g["init_disp"], "init_disp")
    # Relative inverse depth has values around 1: hold it to a tighter absolute bound.
    _assert_close(train.depth_mono, g["depth_mono"], "depth_mono", 1e-4, 1e-3)
    preds = g["disp_preds"]
    assert len(train.disp_preds) == len(preds)
    for i, (a, b) in enumerate(zip(train.disp_preds, preds)):
        _assert_close(a, b, f"disp_preds[{i}]")


def test_parity_detects_a_wrong_weight(tmp_path):
    """The comparison is sensitive: perturbing one GRU bias moves the output well past tolerance."""
    g, left, right = _load_case("rt_vits_128x256")
    sd = official_state_dict("rt_vits", int(g["seed"]))
    sd["update_block_mix_stereo.disp_head.conv2.bias"] += 0.5
    path = tmp_path / "bad.pth"
    torch.save(sd, path)
    model = monsterpp.load_model(path, max_disp=int(g["max_disp"]))
    with torch.inference_mode():
        disp = model(left, right, iters=int(g["iters"]))
    with pytest.raises(AssertionError):
        _assert_close(disp, g["disp"], "disp")
