"""monsterpp.methods: one load_method for stereo and multi-view methods, the plug-in convention, the
declared capabilities."""

import sys
import types

import numpy as np
import pytest

from monsterpp.core.errors import CheckpointError, InputError
from monsterpp.methods import (MVS_METHODS, STEREO_METHODS, MVSModelPredictor, PlaneSweepPredictor, Method,
                               SGBMPredictor, load_method)


def _plugin_module(monkeypatch, **attrs):
    mod = types.ModuleType("fake_monsterpp_methods")
    for k, v in attrs.items():
        setattr(mod, k, v)
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    return mod.__name__


def test_plug_ins_a_predictor_a_class_with_options_and_one_without(monkeypatch):
    def function(left, right):
        return left[..., 0].astype(np.float32)

    class WithOptions:
        def __init__(self, options):
            self.options = options

        def __call__(self, left, right):
            return np.zeros(left.shape[:2], np.float32)

    class WithoutOptions(Method):
        def __call__(self, left, right):
            return np.ones(left.shape[:2], np.float32)

    class Broken:
        def __init__(self, options):
            raise TypeError("the plug-in's own error")

    mod = _plugin_module(monkeypatch, function=function, WithOptions=WithOptions, WithoutOptions=WithoutOptions,
                         Broken=Broken)
    assert load_method(f"{mod}:function", {}) is function
    made = load_method(f"{mod}:WithOptions", {"weights": "w.pth", "device": "cpu"})
    assert isinstance(made, WithOptions) and made.options["weights"] == "w.pth"
    assert isinstance(load_method(f"{mod}:WithoutOptions", {"iters": 3}), WithoutOptions)
    with pytest.raises(TypeError, match="the plug-in's own error"):  # not mistaken for "takes no options"
        load_method(f"{mod}:Broken", {})
    with pytest.raises(InputError, match=rf"`method` {mod}:nothing: cannot load 'nothing'"):
        load_method(f"{mod}:nothing", {})


def test_registered_names_per_task_and_errors_naming_the_parameter():
    assert STEREO_METHODS.names() == ["model", "sgbm"] and MVS_METHODS.names() == ["model", "planesweep"]
    with pytest.raises(InputError, match=r"unknown `method` 'sgbmm'; use one of model, sgbm or package.module:callable"):
        load_method("sgbmm", {})
    with pytest.raises(InputError, match="unknown `method` 'sgbm'; use one of model, planesweep"):
        load_method("sgbm", {}, task="mvs")
    with pytest.raises(InputError, match="`method` model needs `weights` PATH"):
        load_method("model", {"weights": None})
    with pytest.raises(InputError, match="unknown task 'depth'"):
        load_method("model", {}, task="depth")


def test_capabilities_are_declared():
    assert SGBMPredictor.uses_ndisp and not Method.uses_ndisp
    assert MVSModelPredictor.task == PlaneSweepPredictor.task == "mvs" and MVSModelPredictor.multiple == 32
    assert isinstance(load_method("planesweep", {"device": "cpu", "num_depths": 24}, task="mvs"), PlaneSweepPredictor)


def test_model_methods_use_the_given_loader(tmp_path):
    import torch

    class FakeMVS(torch.nn.Module):
        task = "mvs"

    class FakeStereo(torch.nn.Module):
        pass

    weights = tmp_path / "w.safetensors"
    weights.write_bytes(b"never read")
    seen = []
    p = load_method("model", {"weights": str(weights), "device": "cpu",
                              "loader": lambda path, **kw: seen.append((path, kw)) or FakeMVS()}, task="mvs")
    assert isinstance(p.model, FakeMVS) and seen == [(str(weights), {"device": torch.device("cpu")})]
    with pytest.raises(CheckpointError, match="holds a stereo model \\(FakeStereo\\), not the MVS model"):
        load_method("model", {"weights": str(weights), "loader": lambda path, **kw: FakeStereo()}, task="mvs")
    s = load_method("model", {"weights": "anything", "max_disp": 64,
                              "loader": lambda path, **kw: seen.append((path, kw)) or FakeStereo()})
    assert seen[-1] == ("anything", {"device": "cpu", "max_disp": 64}) and s.max_disp == 64
