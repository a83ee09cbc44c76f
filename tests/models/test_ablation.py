"""The module ablation (paper Tab. "ablation"): one model tree, each row a config of it.

Rows (``monsterpp.train.recipes.ABLATION_ROWS``): the IGEV-like baseline, Mono+Conv (a hourglass
of MGR's size fuses once), Mono+MGR, Mono+MGR+Conv (a convolution refines the monocular map instead
of SGA), Mono+MGR+SGA and the full model (feature sharing too).
"""

from __future__ import annotations

import pytest
import torch

from monsterpp.core.config import tiny_config
from monsterpp.models.checkpoints import detect_mono, save_model
from monsterpp.models.factory import build_model, load_model
from monsterpp.train.recipes import ABLATION_ROWS, RECIPES, recipe

ROWS = list(ABLATION_ROWS)
# The modules each row owns (True) or lacks (False), beyond the parts every row shares.
PARTS = {
    "baseline": {"mono": False, "cnn_features": True, "gru_mgr": False, "fusion_conv": False, "gru_sga": False,
                 "mono_conv": False, "refinement": False},
    "mono_conv": {"mono": True, "cnn_features": True, "gru_mgr": False, "fusion_conv": True, "gru_sga": False,
                  "mono_conv": False, "refinement": False},
    "mono_mgr": {"mono": True, "cnn_features": True, "gru_mgr": True, "fusion_conv": False, "gru_sga": False,
                 "mono_conv": False, "refinement": True},
    "mono_mgr_conv": {"mono": True, "cnn_features": True, "gru_mgr": True, "fusion_conv": False, "gru_sga": False,
                      "mono_conv": True, "refinement": True},
    "mono_mgr_sga": {"mono": True, "cnn_features": True, "gru_mgr": True, "fusion_conv": False, "gru_sga": True,
                     "mono_conv": False, "refinement": True},
    "full": {"mono": True, "cnn_features": False, "gru_mgr": True, "fusion_conv": False, "gru_sga": True,
             "mono_conv": False, "refinement": True},
}
ITERS = 5  # tiny_config runs the mutual refinement in the last 4


def _config(row: str, **extra):
    return tiny_config(**ABLATION_ROWS[row][1], **extra)


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    return {row: build_model(_config(row)) for row in ROWS}


def _pair(h=64, w=96, seed=0):
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(1, 3, h, w, generator=g) * 255
    return left, torch.roll(left, shifts=-5, dims=-1)


def _has(model, name) -> bool:
    return getattr(model, name, None) is not None


def test_rows_match_the_paper_table():
    assert ROWS == ["baseline", "mono_conv", "mono_mgr", "mono_mgr_conv", "mono_mgr_sga", "full"]
    assert {f"sceneflow_ablation_{r}" for r in ROWS} <= set(RECIPES)
    for row in ROWS:
        cfg = recipe(f"sceneflow_ablation_{row}")
        assert cfg["model"]["config"] == ABLATION_ROWS[row][1]
        # Same data, schedule and model otherwise: the rows differ only in their modules.
        base = recipe("sceneflow")
        assert {k: v for k, v in cfg.items() if k not in ("model", "recipe", "description")} == \
            {k: v for k, v in base.items() if k not in ("model", "recipe", "description")}


@pytest.mark.parametrize("row", ROWS)
def test_each_row_builds_exactly_its_modules(row, models):
    model = models[row]
    assert {name: _has(model, name) for name in PARTS[row]} == PARTS[row]


def test_the_full_row_is_monsterpp_unchanged(models):
    plain = build_model(tiny_config())
    assert models["full"].state_dict().keys() == plain.state_dict().keys()
    assert tiny_config().to_dict() == _config("full").to_dict()


def test_the_hourglass_has_about_the_parameters_of_mgr(models):
    mgr = sum(p.numel() for p in models["mono_mgr"].gru_mgr.parameters())
    conv = sum(p.numel() for p in models["mono_conv"].fusion_conv.parameters())
    assert abs(conv - mgr) / mgr < 0.1, (conv, mgr)


@pytest.mark.parametrize("row", ROWS)
def test_keys_tell_each_row(row, models):
    expected = dict(ABLATION_ROWS[row][1])
    found = detect_mono(models[row].state_dict(), "vitt")
    assert found == expected


@pytest.mark.parametrize("row", ROWS)
def test_training_forward_and_gradients(row, models):
    """Training mode: the official prediction list (one per stereo-only iteration, two per mutual
    one), and the loss reaches every trained module of the row, never the frozen prior."""
    model = models[row].train()
    model.zero_grad(set_to_none=True)
    left, right = _pair()
    out = model(left, right, iters=ITERS, test_mode=False)
    mutual = 0 if ABLATION_ROWS[row][1].get("fusion") in ("none", "conv") else 4
    assert len(out.disp_preds) == (ITERS - mutual) + 2 * mutual
    assert out.disp.shape == (1, 1, 64, 96) and torch.isfinite(out.disp).all()
    assert (out.depth_mono is None) == (row == "baseline")
    sum(p.float().mean() for p in out.disp_preds).backward()
    for name in ("cnn_features", "fusion_conv", "gru_mgr", "gru_sga", "mono_conv"):
        if PARTS[row][name]:
            grads = [p.grad for p in getattr(model, name).parameters()]
            assert any(g is not None and g.abs().sum() > 0 for g in grads), f"{name} gets no gradient"
    if model.mono is not None:
        assert all(p.grad is None for m in model.mono.pretrained() for p in m.parameters())
    model.zero_grad(set_to_none=True)
    model.eval()


@pytest.mark.parametrize("row", ROWS)
def test_inference_and_confidence(row, models):
    model = models[row].eval()
    left, right = _pair(seed=1)
    with torch.inference_mode():
        disp, conf = model(left, right, iters=ITERS, return_confidence=True)
        again = model(left, right, iters=ITERS)
    assert disp.shape == conf.shape == (1, 1, 64, 96)
    assert torch.equal(disp, again)
    assert ((conf >= 0) & (conf <= 1)).all()


def test_rows_compute_different_functions(models):
    """The stand-ins change the output (not merely the parameter list): the same shared weights, the
    ablated module swapped, give another disparity."""
    full = models["mono_mgr_sga"].state_dict()
    left, right = _pair(seed=2)
    outs = {}
    for row in ("mono_mgr", "mono_mgr_conv", "mono_mgr_sga"):
        model = models[row].eval()
        model.load_state_dict({k: v for k, v in full.items() if k in model.state_dict()}, strict=False)
        with torch.inference_mode():
            outs[row] = model(left, right, iters=ITERS)
    assert not torch.allclose(outs["mono_mgr"], outs["mono_mgr_sga"])
    assert not torch.allclose(outs["mono_mgr"], outs["mono_mgr_conv"])


@pytest.mark.parametrize("row", ["baseline", "mono_conv", "mono_mgr_conv"])
def test_a_saved_row_loads_as_that_row(row, models, tmp_path):
    model = models[row].eval()
    path = save_model(model, tmp_path / f"{row}.safetensors")
    loaded = load_model(path).eval()
    assert loaded.config == model.config
    left, right = _pair(seed=3)
    with torch.inference_mode():
        assert torch.equal(loaded(left, right, iters=ITERS), model(left, right, iters=ITERS))


@pytest.mark.parametrize("fields, message", [
    ({"mono": "none"}, "nothing to share or fuse"),
    ({"fusion": "none"}, "use mono='none'"),
    ({"fusion": "conv"}, "use mono_update='none'"),
    ({"fusion": "hourglass"}, "fusion must be one of"),
    ({"mono_update": "gru"}, "mono_update must be one of"),
])
def test_invalid_combinations_are_named(fields, message):
    with pytest.raises(ValueError, match=message):
        tiny_config(**fields)


def test_rows_by_name_and_fields():
    """The trainer's path: a registered name plus a row's fields (``mono`` among them) in one call."""
    from monsterpp.models.factory import create_model

    with torch.device("meta"):
        model = create_model("monsterpp_tiny", **ABLATION_ROWS["baseline"][1], max_disp=192)
        again = create_model(tiny_config(), mono="none", feature_sharing=False, fusion="none", mono_update="none")
    assert model.mono is None and model.config.max_disp == 192
    assert again.config == model.config.replace(max_disp=again.config.max_disp)
