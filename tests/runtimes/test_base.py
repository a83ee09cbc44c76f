"""monsterpp.runtimes.base on its own: the registry of runtimes (RUNTIMES), what each runtime class declares
(precisions, devices, exported, its package), the constructors' argument checks, check_device, and what
stages() hands back. No model and no export: the stage runners are built around stand-in models (the runs
themselves are tests/runtimes/test_runtimes.py's and test_staged.py's)."""

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from monsterpp.core.errors import InputError, MonsterError, UnknownNameError
from monsterpp.runtimes import base, check_precision, make_runtime, resolve_runtime, runtime_names
from monsterpp.runtimes.base import (DEFAULT_CALIBRATION_PAIRS, RUNTIMES, GraphRuntime, OnnxRuntime,
                                     OpenVINORuntime, Runtime, TorchRuntime)

SRC = Path(__file__).resolve().parents[2] / "src"


# ------------------------------------------------------------------------------ the registry
def test_the_registry_holds_the_three_runtimes_by_name():
    assert RUNTIMES.kind == "runtime"
    assert RUNTIMES.names() == ["onnxruntime", "openvino", "torch"] == runtime_names()
    assert RUNTIMES.get("torch") is TorchRuntime
    assert RUNTIMES.get("onnxruntime") is OnnxRuntime
    assert RUNTIMES.get("openvino") is OpenVINORuntime
    for name in RUNTIMES.names():  # every entry is registered under its own class's name
        assert RUNTIMES.get(name).name == name and issubclass(RUNTIMES.get(name), Runtime)


@pytest.mark.parametrize("typed,cls", [("  OpenVINO ", OpenVINORuntime), ("TORCH", TorchRuntime),
                                       ("OnnxRuntime\n", OnnxRuntime)])
def test_names_are_case_and_space_insensitive(typed, cls):
    assert RUNTIMES.get(typed) is cls and typed in RUNTIMES
    assert RUNTIMES.key(typed) == cls.name


def test_an_unknown_name_lists_the_known_ones_and_the_closest():
    with pytest.raises(UnknownNameError, match=r"^unknown runtime 'tensorrt'; known: onnxruntime, openvino, "
                                               r"torch$"):
        RUNTIMES.get("tensorrt")
    with pytest.raises(UnknownNameError, match=r"known: onnxruntime, openvino, torch \(did you mean "
                                               r"'openvino'\?\)$"):
        RUNTIMES.get("openvin")
    # The same error from every door that takes a name.
    for call in (lambda: resolve_runtime("tensorrt"), lambda: make_runtime("tensorrt"),
                 lambda: check_precision("fp32", "tensorrt")):
        with pytest.raises(UnknownNameError, match=r"^unknown runtime 'tensorrt'"):
            call()
    assert "tensorrt" not in RUNTIMES and RUNTIMES.find("tensorrt") is None


def test_a_taken_name_is_not_registered_twice():
    with pytest.raises(ValueError, match=r"^runtime 'Torch' is registered already$"):
        RUNTIMES.register("Torch", Runtime)
    assert RUNTIMES.get("torch") is TorchRuntime


def test_a_stand_in_runtime_enters_the_precision_checks(monkeypatch):
    class Fake(Runtime):
        name = "fake"
        precisions = ("fp32", "int8")

    monkeypatch.setitem(RUNTIMES, "fake", Fake)
    assert resolve_runtime("FAKE").__class__ is Fake
    assert check_precision("int8", "fake") == "int8"
    # A runtime that does not run int8 names every registered runtime that does, itself excluded.
    with pytest.raises(InputError, match=r"^`runtime` onnxruntime does not run `precision` int8 \(`runtime` "
                                         r"fake or openvino\); it runs fp32$"):
        check_precision("int8", "onnxruntime")


# ------------------------------------------------------------------------------ what each runtime declares
@pytest.mark.parametrize("cls,precisions,devices,exported", [
    (TorchRuntime, ("fp32", "bf16"), None, False),
    (OnnxRuntime, ("fp32",), ("cpu",), True),
    (OpenVINORuntime, ("fp32", "bf16", "int8"), ("cpu",), True),
])
def test_each_runtime_declares_its_precisions_devices_and_graphs(cls, precisions, devices, exported):
    assert cls.precisions == precisions and cls.devices == devices and cls.exported is exported
    assert issubclass(cls, GraphRuntime) is exported
    runtime = cls()  # the declarations are read off instances too (what a predictor holds)
    assert (runtime.precisions, runtime.devices, runtime.exported) == (precisions, devices, exported)
    for precision in precisions:
        assert check_precision(precision, cls.name) == precision
        assert check_precision(precision, runtime) == precision


def test_the_graph_runtimes_name_their_package_and_pip_extra():
    assert (OnnxRuntime.package, OnnxRuntime.extra) == ("onnxruntime", "export")
    assert (OpenVINORuntime.package, OpenVINORuntime.extra) == ("openvino", "deploy")
    assert Runtime.name == "" and Runtime.precisions == ("fp32",) and Runtime.devices is None
    assert not Runtime.exported


@pytest.mark.parametrize("name,precision,message", [
    ("torch", "int8", r"^`runtime` torch does not run `precision` int8 \(`runtime` openvino\); it runs fp32, bf16$"),
    ("onnxruntime", "bf16", r"^`runtime` onnxruntime does not run `precision` bf16 \(`runtime` openvino or torch\); "
                            r"it runs fp32$"),
    ("openvino", "fp16", r"^precision must be one of fp32, bf16, int8, got 'fp16'$"),
    ("torch", None, r"^precision must be one of fp32, bf16, got None$"),
])
def test_a_precision_a_runtime_does_not_declare_is_refused_in_one_line(name, precision, message):
    with pytest.raises(InputError, match=message):
        check_precision(precision, name)


# ------------------------------------------------------------------------------ constructors
@pytest.mark.parametrize("cls", [TorchRuntime, OnnxRuntime, OpenVINORuntime])
def test_threads_must_be_a_positive_count(cls):
    assert cls().threads is None
    assert cls(threads=3).threads == 3
    assert cls(threads="2").threads == 2 and isinstance(cls(threads="2").threads, int)
    for bad in (0, -1, True, False):
        with pytest.raises(InputError, match=rf"^`threads` must be at least 1, got {bad!r}$"):
            cls(threads=bad)


def test_graph_runtime_options_and_their_defaults(tmp_path):
    rt = OpenVINORuntime()
    assert (rt.weights_file, rt.cache_dir, rt.dynamic_shape, rt.staged) == (None, None, False, True)
    assert rt.calibration_pairs == DEFAULT_CALIBRATION_PAIRS == 12
    rt = OnnxRuntime(threads=2, weights_file=tmp_path / "w.pth", cache_dir=tmp_path / "cache", dynamic_shape=1,
                     calibration_pairs="3", staged=0)
    assert rt.weights_file == str(tmp_path / "w.pth") and isinstance(rt.weights_file, str)
    assert rt.cache_dir == str(tmp_path / "cache") and isinstance(rt.cache_dir, str)
    assert rt.dynamic_shape is True and rt.staged is False and rt.calibration_pairs == 3
    for bad in (0, -4):
        with pytest.raises(InputError, match=rf"^`calibration_pairs` must be at least 1, got {bad}$"):
            OpenVINORuntime(calibration_pairs=bad)


def test_make_runtime_passes_options_and_refuses_those_torch_does_not_take(tmp_path):
    rt = make_runtime("openvino", threads=2, cache_dir=tmp_path, calibration_pairs=4)
    assert type(rt) is OpenVINORuntime and rt.threads == 2 and rt.calibration_pairs == 4
    assert make_runtime("torch", threads=1).threads == 1
    with pytest.raises(ValueError, match=r"^`runtime` torch takes no `cache_dir`, `staged`$"):
        make_runtime("torch", staged=False, cache_dir=tmp_path)
    with pytest.raises(TypeError):  # a graph runtime's constructor refuses what it does not know
        make_runtime("onnxruntime", tiles=2)


def test_repr_shows_the_settings(tmp_path):
    assert repr(TorchRuntime(threads=4)) == "TorchRuntime(threads=4)"
    assert repr(Runtime()) == "Runtime(threads=None)"
    assert repr(OnnxRuntime(weights_file="w.pth", dynamic_shape=True)) == (
        "OnnxRuntime(threads=None, weights_file='w.pth', dynamic_shape=True, staged=True)")
    assert repr(OpenVINORuntime(threads=2, staged=False)) == (
        "OpenVINORuntime(threads=2, weights_file=None, dynamic_shape=False, staged=False)")


# ------------------------------------------------------------------------------ devices
@pytest.mark.parametrize("cls", [OnnxRuntime, OpenVINORuntime])
def test_a_graph_runtime_runs_on_the_cpu_only(cls):
    rt = cls()
    for ok in (None, "cpu", "cpu:0", torch.device("cpu")):
        rt.check_device(ok)
    for bad in ("cuda", "cuda:1", torch.device("cuda", 0), "mps"):
        with pytest.raises(InputError, match=rf"^`runtime` {cls.name} runs on the CPU, not on `device` {bad}; "
                                             r"use `runtime` torch for a GPU$"):
            rt.check_device(bad)


def test_torch_runs_on_any_device():
    for device in (None, "cpu", "cuda:3", "mps", torch.device("meta")):
        TorchRuntime().check_device(device)  # no device list: nothing is refused


# ------------------------------------------------------------------------------ stages()
def test_the_base_class_has_no_stages():
    with pytest.raises(NotImplementedError):
        Runtime().stages(object())


def test_torch_stages_wrap_the_model_and_set_threads(monkeypatch):
    from monsterpp.runtimes.eager import TorchStages

    calls = []
    monkeypatch.setattr(torch, "set_num_threads", calls.append)
    model = torch.nn.Identity()  # no begin/step/finish: the one-call ("fused") runner
    stages = TorchRuntime().stages(model, precision="bf16", max_disp=64)
    assert type(stages) is TorchStages and stages.model is model and stages.max_disp == 64
    assert stages.fused and not stages.exported and stages.kinds(6) == ()
    assert calls == []  # no `threads`: torch's own setting is left alone
    TorchRuntime(threads=3).stages(model)
    assert calls == [3]


def test_torch_stages_of_a_staged_model_list_its_step_kinds():
    model = SimpleNamespace(begin=None, step=None, finish=None, config=SimpleNamespace(iters=4),
                            step_kinds=lambda n: ["stereo"] * (n - 1) + ["mutual"])
    stages = TorchRuntime().stages(model)
    assert not stages.fused
    assert stages.kinds(None) == ("stereo", "stereo", "stereo", "mutual")  # the config's count
    assert stages.kinds(2) == ("stereo", "mutual")


@pytest.mark.parametrize("options,precision,staged_model,fused", [
    ({}, "fp32", True, False),                      # stage graphs: any iteration count from one entry
    ({"staged": False}, "fp32", True, True),        # the one unrolled graph on request
    ({"dynamic_shape": True}, "fp32", True, True),  # a dynamic shape runs the unrolled graph
    ({}, "int8", True, False),                      # int8: the stage graphs, each calibrated on its states
    ({"staged": False}, "int8", True, True),        # int8 unrolled on request
    ({}, "fp32", False, True),                      # RT-MonSter++: a fixed schedule
])
def test_graph_stages_choose_stage_graphs_or_the_unrolled_one(options, precision, staged_model, fused):
    pytest.importorskip("openvino")  # stages() checks the package first
    from monsterpp.runtimes.runner import GraphStages

    runtime = OpenVINORuntime(**options)
    model = SimpleNamespace(iterations_at_run_time=staged_model)
    stages = runtime.stages(model, precision=precision, max_disp=96)
    assert type(stages) is GraphStages and stages.exported
    assert stages.runtime is runtime and stages.model is model
    assert (stages.precision, stages.max_disp, stages.fused, stages.sessions_opened) == (precision, 96, fused, 0)


@pytest.mark.parametrize("cls,extra", [(OnnxRuntime, "export"), (OpenVINORuntime, "deploy")])
def test_a_graph_runtime_without_its_package_says_what_to_install(cls, extra, monkeypatch):
    monkeypatch.setitem(sys.modules, cls.package, None)  # the import now fails as if it were not installed
    message = (rf"^`runtime` {cls.name} needs the Python package '{cls.package}', which is not installed: "
               rf"pip install 'monsterpp\[{extra}\]'$")
    with pytest.raises(MonsterError, match=message):
        cls().check_available()
    with pytest.raises(MonsterError, match=message):  # before any stage runner is made
        cls().stages(SimpleNamespace())


@pytest.mark.parametrize("cls", [OnnxRuntime, OpenVINORuntime])
def test_check_available_passes_where_the_package_is_installed(cls):
    pytest.importorskip(cls.package)
    assert cls().check_available() is None


def test_the_module_imports_without_torch_or_numpy():
    code = ("import json, sys\n"
            "import monsterpp.runtimes.base as b\n"
            "print(json.dumps([sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'numpy')),"
            " b.RUNTIMES.names()]))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env=dict(__import__("os").environ, PYTHONPATH=str(SRC)))
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout.strip().splitlines()[-1]) == [[], ["onnxruntime", "openvino", "torch"]]
    assert base.__all__ == ["RUNTIMES", "Runtime", "TorchRuntime", "GraphRuntime", "OnnxRuntime",
                            "OpenVINORuntime", "DEFAULT_CALIBRATION_PAIRS"]
