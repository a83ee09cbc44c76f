"""monsterpp.weights.catalogue: the model names and the weights names (case, suffixes, aliases)."""

import pytest

from monsterpp.weights.catalogue import MODELS, WEIGHTS, find_weights, model_config


def test_model_names_and_weights_names():
    assert model_config("rt_monsterpp").variant == "rt" and model_config("monsterpp_tiny").encoder == "vitt"
    assert model_config("monsterpp_vitl", max_disp=416).max_disp == 416
    assert {"monsterpp_vits", "monsterpp_mvs_tiny", "rt_monsterpp"} <= set(MODELS.names())
    with pytest.raises(ValueError, match="unknown model 'monsterpp_vitx'; known: .*monsterpp_vits"):
        model_config("monsterpp_vitx")
    # weights names: case, suffixes and aliases
    assert find_weights("MIX_ALL_LARGE.pth") is WEIGHTS.get("mix_all_large")
    assert find_weights("default") is find_weights("monsterpp_tiny.safetensors")
    assert find_weights("nothing") is None
