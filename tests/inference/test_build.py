"""monsterpp.inference.build: the one path from names to a bound predictor (the command line's and the ROS 2
node's): the runtime's checks before any weights are resolved, the device a runtime runs on, the loader
injected, a checkpoint that does not fit named."""

from __future__ import annotations

import pytest

from _support.snapshot import SnapshotFake
from monsterpp.core.errors import CheckpointError, MonsterError
from monsterpp.inference.build import RuntimeOptions, open_predictor, open_runtime
from monsterpp.inference.predictor import Predictor


def _loader(calls):
    def load(path, device=None, max_disp=None):
        calls.append((path, str(device), max_disp))
        return SnapshotFake()
    return load


def test_the_predictor_of_a_name_is_loaded_by_the_given_loader_and_bound(tmp_path):
    calls = []
    p = open_predictor("default", RuntimeOptions(device="cpu"), iters=3, max_disp=64, strip_rows=96,
                       load_model=_loader(calls))
    assert isinstance(p, Predictor) and p.runtime.name == "torch" and (p.iters, p.max_disp, p.strip_rows) == (3, 64, 96)
    (path, device, max_disp), = calls
    assert path.endswith("monsterpp_tiny.safetensors") and device == "cpu" and max_disp == 64


@pytest.mark.parametrize("options, message", [
    (RuntimeOptions(precision="int8"), r"^`runtime` torch does not run `precision` int8 \(`runtime` openvino\)"),
    (RuntimeOptions(runtime="openvino", device="cuda:1"), r"^`runtime` openvino runs on the CPU, not on `device` "
                                                          r"cuda:1; use `runtime` torch for a GPU$"),
    (RuntimeOptions(dynamic_shape=True), r"^`dynamic_shape` applies to `runtime` onnxruntime or openvino$"),
    (RuntimeOptions(runtime="tensorrt"), r"unknown runtime 'tensorrt'"),
])
def test_options_are_refused_before_any_weights_are_resolved(options, message):
    calls = []
    with pytest.raises(MonsterError, match=message):
        open_predictor("no-such-weights-file.pth", options, load_model=_loader(calls))
    assert calls == []  # a missing weights file would have been the error otherwise


def test_a_graph_runtime_runs_on_the_cpu_and_keys_its_cache_by_the_file(tmp_path):
    weights = tmp_path / "w.safetensors"
    weights.write_bytes(b"x")
    runtime, device = open_runtime(RuntimeOptions(runtime="onnxruntime", threads=2), str(weights))
    assert str(device) == "cpu" and runtime.weights_file == str(weights) and runtime.threads == 2


def test_a_checkpoint_that_does_not_fit_is_named():
    def bad(path, **kw):
        raise CheckpointError("3 missing: a, b, c")

    with pytest.raises(CheckpointError, match=r"^checkpoint .*monsterpp_tiny.safetensors does not fit: 3 missing"):
        open_predictor("default", RuntimeOptions(device="cpu"), load_model=bad)
