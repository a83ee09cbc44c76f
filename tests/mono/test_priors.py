"""The other monocular priors (Depth Anything V1, MiDaS v3.1 BEiT-L/16 512) compute the official functions.

Golden outputs in ``tests/fixtures/parity/priors`` (copies of ``../shared/parity``, kept out of the
folder that ``test_parity`` scans for stereo cases) were made by the official code with the
deterministic weights of :mod:`monsterpp.testing` in the official layouts. Each model loads its
official layout strictly under the official key names, so released checkpoints load as they are.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from monsterpp.mono.beit import relative_position_index
from monsterpp.mono.dav1 import DepthAnythingV1, dav1_input
from monsterpp.mono.midas import MidasDPT, midas_input
from monsterpp.testing import seeded_param

DATA = Path(__file__).resolve().parents[1] / "fixtures" / "parity" / "priors"

BUILDERS = {
    "prior_dav1_vits": lambda: DepthAnythingV1("vits", 64, [48, 96, 192, 384]),
    "prior_dav1_vitl": lambda: DepthAnythingV1("vitl", 256, [256, 512, 1024, 1024]),
    "prior_midas_beitl512": lambda: MidasDPT("beitl16_512", non_negative=True),
}
CASES = {
    "prior_dav1_vits_140x280": "prior_dav1_vits",
    "prior_dav1_vitl_112x196": "prior_dav1_vitl",
    "prior_midas_beitl512_128x192": "prior_midas_beitl512",
    "prior_midas_beitl512_224x160": "prior_midas_beitl512",
}
INPUTS = {"prior_dav1_vits": dav1_input, "prior_dav1_vitl": dav1_input, "prior_midas_beitl512": midas_input}


def _layout(name):
    return [tuple(x) for x in json.loads((DATA / f"{name}.json").read_text())]


def _case(name):
    g = np.load(DATA / f"{name}.npz")
    return g, torch.from_numpy(g["x"])


def _diffs(ours: torch.Tensor, ref: np.ndarray):
    """``(mean |diff|, max |diff|, mean tolerance, max tolerance)`` of the README's rule."""
    ours = ours.detach().numpy()
    assert ours.shape == ref.shape, f"shape {ours.shape} vs {ref.shape}"
    diff = np.abs(ours - ref)
    return diff.mean(), diff.max(), 1e-4 * np.abs(ref).mean(), 1e-3 * np.abs(ref).max()


def _within(ours, ref) -> bool:
    mean, peak, mean_tol, max_tol = _diffs(ours, ref)
    return bool(mean <= mean_tol and peak <= max_tol)


class _Models:
    """Each prior built once; weights reloaded only when the seed changes."""

    def __init__(self):
        self.models, self.seeds = {}, {}

    def get(self, layout: str, seed: int) -> torch.nn.Module:
        if layout not in self.models:
            self.models[layout] = BUILDERS[layout]().eval()
        model = self.models[layout]
        if self.seeds.get(layout) != seed:
            built = model.state_dict()
            # Floating-point tensors follow the weight rule; integer buffers (BEiT's offset index)
            # keep the values the model builds, as the golden runs did.
            sd = {k: seeded_param(k, s, seed) if d.startswith("float") else built[k] for k, s, d in _layout(layout)}
            model.load_state_dict(sd, strict=True)
            self.seeds[layout] = seed
        return model


@pytest.fixture(scope="module")
def models():
    cache = _Models()
    yield cache
    cache.models.clear()


def test_golden_cases_present():
    assert {p.stem for p in DATA.glob("*.npz")} == set(CASES)
    assert {p.stem for p in DATA.glob("*.json")} == set(BUILDERS)


@pytest.mark.parametrize("layout", sorted(BUILDERS))
def test_official_layout_loads_strictly(layout):
    with torch.device("meta"):  # shapes only
        model = BUILDERS[layout]()
    ours = {k: (list(t.shape), str(t.dtype).replace("torch.", "")) for k, t in model.state_dict().items()}
    official = {k: (list(s), d) for k, s, d in _layout(layout)}
    assert set(ours) == set(official)
    assert ours == official


def test_dav1_vitb_matches_the_v1_layout_pattern():
    """vitb has no golden case: its keys are those of vits (both 12 blocks), with vitb widths."""
    with torch.device("meta"):
        model = DepthAnythingV1("vitb")
    sd = model.state_dict()
    assert set(sd) == {k for k, _, _ in _layout("prior_dav1_vits")}
    assert model.layers == (8, 9, 10, 11)
    assert sd["pretrained.pos_embed"].shape == (1, 1370, 768)
    assert [sd[f"depth_head.projects.{i}.weight"].shape[0] for i in range(4)] == [96, 192, 384, 768]
    assert sd["depth_head.scratch.layer1_rn.weight"].shape == (128, 96, 3, 3)


def test_dav1_reads_the_last_four_blocks():
    with torch.device("meta"):
        assert DepthAnythingV1("vits").layers == (8, 9, 10, 11)
        assert DepthAnythingV1("vitl").layers == (20, 21, 22, 23)


@pytest.mark.parametrize("case", sorted(CASES))
def test_preprocessing_gives_the_official_input(case):
    g, x = _case(case)
    image = torch.from_numpy(g["image"]).permute(2, 0, 1)[None]
    assert torch.allclose(INPUTS[CASES[case]](image), x, atol=1e-6)


@pytest.mark.parametrize("case", sorted(CASES))
def test_prior_parity(case, models):
    g, x = _case(case)
    model = models.get(CASES[case], int(g["seed"]))
    with torch.inference_mode():
        out = model(x)
    mean, peak, mean_tol, max_tol = _diffs(out, g["out"])
    assert mean <= mean_tol and peak <= max_tol, (
        f"{case}: mean |diff| {mean:.2e} (tol {mean_tol:.2e}), max {peak:.2e} (tol {max_tol:.2e})")


@pytest.mark.parametrize("case, key, index, delta", [
    ("prior_dav1_vits_140x280", "pretrained.blocks.9.attn.proj.bias", (0,), 0.5),
    # One head's bias for the zero offset in one block: the resampled bias really reaches the
    # output. (Shifting a whole table would not: softmax ignores a constant added to every score.)
    ("prior_midas_beitl512_224x160", "pretrained.model.blocks.11.attn.relative_position_bias_table",
     (31 * 63 + 31, 0), 2.0),
])
def test_parity_detects_a_wrong_weight(case, key, index, delta, models):
    g, x = _case(case)
    model = models.get(CASES[case], int(g["seed"]))
    param = model.state_dict()[key]
    saved = param.clone()
    try:
        with torch.no_grad():
            param[index] += delta
        with torch.inference_mode():
            assert not _within(model(x), g["out"])
    finally:
        with torch.no_grad():
            param.copy_(saved)


def test_relative_position_index_layout():
    """Offsets index the (2h-1) x (2w-1) grid row-major; the class token uses the last three rows."""
    index = relative_position_index((2, 3))
    n = 3 * 5
    assert index.shape == (7, 7) and index.dtype == torch.int64
    assert index[0, 0] == n + 2 and (index[0, 1:] == n).all() and (index[1:, 0] == n + 1).all()
    assert index[1, 1] == 1 * 5 + 2  # zero offset: centre of the grid
    assert index[1, 6] == (0 - 1 + 1) * 5 + (0 - 2 + 2)  # query (0, 0), key (1, 2)
    assert torch.equal(relative_position_index((32, 32)).diagonal()[1:], torch.full((1024,), 31 * 63 + 31))


def test_dav1_output_has_the_input_size_off_the_patch_grid(models):
    """Inputs that are not multiples of 14 get a full-size map (resized, as the official code)."""
    g, x = _case("prior_dav1_vits_140x280")
    model = models.get("prior_dav1_vits", int(g["seed"]))
    with torch.inference_mode():
        out = model(x[..., :137, :275])
    assert out.shape == (1, 137, 275) and (out >= 0).all()
