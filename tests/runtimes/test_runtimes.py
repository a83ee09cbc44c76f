"""predict(..., runtime=...) and the commands' --runtime on cached graphs (monsterpp.runtimes: base, build,
runner, sessions, deployed, quantize).

One module-wide cache folder and checkpoint (RT-MonSter++ of the official layout with the golden case's
weights, tests/fixtures/parity/rt_vits_96x320.npz), so that the whole file exports three graphs: the
disparity graph at the golden size (the fixture's first run, which every runtime, command and cache test
shares), one with a confidence output and a warm-start input, and the app's, with a confidence output.
No test depends on another having run before it (``--order reverse`` / ``shuffle``).
"""

import importlib.util
import json
import logging
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

import monsterpp
from monsterpp.cli import main
from monsterpp.core.errors import InputError
from monsterpp.inference.oneshot import predict
from monsterpp.inference.oneshot import clear_predictors as close_sessions
from monsterpp.io.formats import read_pfm, write_image
from monsterpp.runtimes import CacheEntry, OnnxRuntime, OpenVINORuntime, make_runtime
from monsterpp.runtimes.build import cache_key, weights_id
from monsterpp.weights.catalogue import WEIGHTS
from monsterpp.weights.env import show_licence_once

from _support.cli import one_error
from _support.parity import DATA, official_state_dict

HAS_OPENVINO = importlib.util.find_spec("openvino") is not None
needs_openvino = pytest.mark.skipif(not HAS_OPENVINO, reason="needs openvino (pip install 'monsterpp[deploy]')")
GRAPH_RUNTIMES = ["onnxruntime", pytest.param("openvino", marks=needs_openvino)]
# The ONNX tests' tolerance (tests/export/test_onnx.py) against eager PyTorch, and the parity tests' against
# the official code's golden output (tests/models/test_parity.py).
MEAN_TOL, MAX_TOL = 1e-3, 5e-2
GOLDEN_MEAN_TOL, GOLDEN_MAX_TOL = 2e-3, 5e-2
SRC = Path(__file__).resolve().parents[2] / "src"


@pytest.fixture(scope="module")
def rt(tmp_path_factory):
    root = tmp_path_factory.mktemp("runtimes")
    g = np.load(DATA / "rt_vits_96x320.npz")
    ckpt = root / "rt_vits.pth"
    torch.save(official_state_dict("rt_vits", int(g["seed"])), ckpt)
    torch.set_num_threads(2)
    model = monsterpp.load_model(ckpt, max_disp=int(g["max_disp"]))
    iters, max_disp = int(g["iters"]), int(g["max_disp"])
    eager = predict(model, g["left"], g["right"], iters=iters)
    ns = SimpleNamespace(root=root, cache=root / "runtimes", ckpt=ckpt, model=model, g=g, iters=iters,
                         max_disp=max_disp, eager=eager, left=g["left"], right=g["right"])
    ns.runtime = lambda name, **kw: make_runtime(name, threads=2, weights_file=ckpt, cache_dir=ns.cache, **kw)
    ns.entry = CacheEntry(ns.cache, cache_key(model, weights_id(model, str(ckpt), str(ns.cache)), (96, 320),
                                              iters=iters, max_disp=None))
    # The first run of each graph runtime on the empty cache, here so that it is the first whatever order
    # the tests run in: its results and what it logged (the export, once).
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    logger = logging.getLogger("monsterpp")
    level = logger.level
    logger.setLevel(logging.INFO)
    logger.addHandler(handler)
    try:
        ns.first = {name: predict(model, ns.left, ns.right, iters=iters, runtime=ns.runtime(name))
                    for name in ["onnxruntime"] + (["openvino"] if HAS_OPENVINO else [])}
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    ns.first_messages = [r.getMessage() for r in records]
    yield ns
    close_sessions()


def _close(a, b, mean=MEAN_TOL, max_=MAX_TOL):
    d = np.abs(np.asarray(a) - np.asarray(b))
    assert a.shape == b.shape and d.mean() <= mean and d.max() <= max_, (d.mean(), d.max())


def _messages(caplog):
    return [r.getMessage() for r in caplog.records if r.name == "monsterpp"]


# ------------------------------------------------------------------------------ runs, parity, cache
def test_first_run_exports_then_every_runtime_matches_eager_and_the_golden_output(rt):
    out = rt.first  # the first run on the empty cache (the fixture's)
    for name in ["onnxruntime"] + (["openvino"] if HAS_OPENVINO else []):
        _close(out[name], rt.eager)
        _close(out[name], rt.g["disp"], GOLDEN_MEAN_TOL, GOLDEN_MAX_TOL)
    assert np.abs(rt.eager).mean() > 1  # a real disparity map, not a trivially matching constant
    said = rt.first_messages
    assert sum("exporting RT-MonSter++ (rt vits, 96x320, 4 iterations" in m for m in said) == 1, said
    assert any(m.startswith("exported in ") and str(rt.entry.path) in m for m in said)
    assert rt.entry.has("onnx") and (rt.entry.has("openvino") or not HAS_OPENVINO)
    # Another runtime object for the same weights file (the default threads): the same entry, the same numbers.
    again = predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=OnnxRuntime(cache_dir=rt.cache,
                                                                                      weights_file=rt.ckpt))
    np.testing.assert_array_equal(again, out["onnxruntime"])


@pytest.mark.parametrize("name", GRAPH_RUNTIMES)
def test_a_later_run_starts_from_the_cache(rt, name, caplog):
    predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime(name))
    graph = rt.entry.artefact("onnx") / "model.onnx"
    stamp = graph.stat().st_mtime_ns
    close_sessions()  # as a new process: nothing open
    caplog.set_level(logging.INFO, logger="monsterpp")
    disp = predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime(name))
    assert _messages(caplog) == []  # no export, no conversion
    assert graph.stat().st_mtime_ns == stamp
    _close(disp, rt.eager)


def test_another_weights_file_or_setting_is_another_entry(rt, tmp_path):
    copy = tmp_path / "copy.pth"
    shutil.copy(rt.ckpt, copy)
    same = weights_id(rt.model, str(copy), str(rt.cache))
    assert same == weights_id(rt.model, str(rt.ckpt), str(rt.cache))  # the content counts, not the name
    with open(copy, "ab") as f:
        f.write(b"\0")  # a changed weights file
    changed = weights_id(rt.model, str(copy), str(rt.cache))
    assert changed != same
    key = lambda w, **kw: cache_key(rt.model, w, (96, 320), iters=kw.pop("iters", rt.iters), max_disp=None, **kw)
    assert key(same) == rt.entry.key
    for other in (key(changed), key(same, iters=rt.iters + 1), key(same, confidence=True),
                  cache_key(rt.model, same, (128, 320), iters=rt.iters, max_disp=None),
                  cache_key(rt.model, same, (96, 320), iters=rt.iters, max_disp=rt.max_disp + 32)):
        # Another folder (it exists where another test made that graph, e.g. the confidence one).
        assert other.name != rt.entry.key.name and CacheEntry(rt.cache, other).path != rt.entry.path
    # A model built in Python: a hash of its state dict, which follows an in-place change of a weight.
    model = monsterpp.create_model("monsterpp_tiny")
    before = weights_id(model)
    assert weights_id(model) == before
    with torch.no_grad():
        next(model.parameters()).add_(1.0)
    assert weights_id(model) != before


@needs_openvino
def test_a_damaged_cache_file_is_rebuilt_never_run(rt, caplog):
    predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime("openvino"))
    weights = rt.entry.artefact("openvino") / "model.bin"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0x55
    weights.write_bytes(bytes(data))
    close_sessions()
    caplog.set_level(logging.INFO, logger="monsterpp")
    disp = predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime("openvino"))
    said = _messages(caplog)
    assert any("openvino/model.bin does not match the sha256 its manifest records; rebuilding it" in m
               for m in said), said
    assert not any("exporting" in m for m in said)  # the ONNX graph was fine: only the IR was rebuilt
    rt.entry.verify("openvino")
    _close(disp, rt.eager)


def test_what_a_runtime_does_not_run_is_refused_in_one_line(rt):
    run = lambda **kw: predict(rt.model, rt.left, rt.right, iters=rt.iters, **kw)
    with pytest.raises(InputError, match=r"^`runtime` onnxruntime does not run `precision` int8 \(`runtime` "
                                         r"openvino\); it runs fp32$"):
        run(runtime=rt.runtime("onnxruntime"), precision="int8")
    with pytest.raises(InputError, match=r"^`runtime` torch does not run `precision` int8 \(`runtime` openvino\)"):
        run(precision="int8")
    with pytest.raises(InputError, match=r"^`runtime` onnxruntime does not run `precision` bf16 \(`runtime` "):
        run(runtime="onnxruntime", precision="bf16")
    with pytest.raises(InputError, match=r"^`runtime` openvino runs on the CPU, not on `device` cuda"):
        run(runtime=OpenVINORuntime(), device="cuda")
    with pytest.raises(monsterpp.MonsterError, match=r"unknown runtime 'tensorrt'; known: onnxruntime, openvino, torch"):
        run(runtime="tensorrt")
    with pytest.raises(ValueError, match=r"`runtime` torch takes no `weights_file`"):
        make_runtime("torch", weights_file="x")


@needs_openvino
def test_openvino_bf16_after_fp32_in_the_same_entry(rt):
    """bf16 is the hint of another compiled model of the same IR (its own compiled-model cache: OpenVINO's
    one cache for both gave NaN). OpenVINO runs more in bf16 than eager autocast does (tests/core/test_precision.py
    holds that to 0.08 / 0.5 px): measured 0.11 px mean, 0.59 px max here."""
    predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime("openvino"))
    close_sessions()
    disp = predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime("openvino"), precision="bf16")
    assert np.isfinite(disp).all()
    d = np.abs(disp - rt.eager)
    assert 1e-4 < d.mean() < 0.2 and d.max() < 1.0, (d.mean(), d.max())


@pytest.mark.parametrize("name", GRAPH_RUNTIMES)
def test_confidence_and_warm_start_are_exported(rt, name):
    init = rt.g["init_disp"]
    ref_disp, ref_conf = predict(rt.model, rt.left, rt.right, iters=rt.iters, init_disp=init, confidence=True)
    disp, conf = predict(rt.model, rt.left, rt.right, iters=rt.iters, init_disp=init, confidence=True,
                         runtime=rt.runtime(name))
    _close(disp, ref_disp)
    _close(conf, ref_conf, 1e-4, 1e-2)
    assert np.abs(ref_disp - rt.eager).mean() > 1e-2  # the warm start did change the result
    assert 0 <= conf.min() and conf.max() <= 1 and conf.std() > 1e-3


@needs_openvino
def test_int8_quantisation_at_toy_size(rt, caplog, capsys):
    pytest.importorskip("nncf")
    caplog.set_level(logging.INFO, logger="monsterpp")
    runtime = rt.runtime("openvino", calibration_pairs=2)
    disp = predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=runtime, precision="int8")
    assert any("quantising to int8 with NNCF on 2 generated pairs" in m for m in _messages(caplog))
    out = capsys.readouterr()
    assert "Statistics collection" not in out.out + out.err  # NNCF's progress bars stay off; the log line says it
    manifest = rt.entry.verify("openvino-int8")
    assert manifest["calibration_pairs"] == 2 and manifest["calibration_size"] == "96x320"
    assert manifest["float_ops"] > 0  # the cost-volume aggregation and the upsampling stay float32
    assert "FakeQuantize" in (rt.entry.artefact("openvino-int8") / "model.xml").read_text()
    d = np.abs(disp - rt.eager)
    assert disp.shape == rt.eager.shape and np.isfinite(disp).all()
    assert 1e-3 < d.mean() < 0.25 * np.abs(rt.eager).mean(), d.mean()  # quantised, and still the same map


# ------------------------------------------------------------------------------ without torch
_NO_TORCH = r"""
import json, sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "PIL", "onnx", "onnxscript", "nncf"):
            raise ImportError("hidden by the test: " + name)
sys.meta_path.insert(0, Block())
import numpy as np
from monsterpp.runtimes.deployed import DeployedModel
a = json.loads(sys.argv[1])
g = np.load(a["golden"])
out = {}
for runtime in a["runtimes"]:
    out[runtime] = DeployedModel(a["entry"], runtime=runtime, threads=1).predict(g["left"], g["right"]).tolist()
try:
    DeployedModel(a["entry"], runtime="onnxruntime").predict(g["left"][:64], g["right"][:64])
except Exception as e:
    out["error"] = type(e).__name__ + ": " + str(e)
out["modules"] = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "PIL"))
print(json.dumps(out))
"""


def test_a_cached_graph_runs_with_numpy_and_the_runtime_only(rt):
    predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime("openvino" if HAS_OPENVINO else
                                                                             "onnxruntime"))
    runtimes = ["onnxruntime"] + (["openvino"] if HAS_OPENVINO else [])
    res = subprocess.run([sys.executable, "-c", _NO_TORCH, json.dumps({
        "golden": str(DATA / "rt_vits_96x320.npz"), "entry": str(rt.entry.path), "runtimes": runtimes})],
        capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["modules"] == []
    for runtime in runtimes:
        _close(np.array(out[runtime], dtype=np.float32), rt.eager)
    assert out["error"] == ("InputError: these graphs were exported for a padded size of 96x320 (HxW); these "
                            "images are 64x320, padded 64x320: export them for this size (any runtime run with "
                            "torch does) or use a dynamic-shape entry")


def test_a_damaged_entry_is_refused_where_it_cannot_be_rebuilt(rt, tmp_path):
    from monsterpp.runtimes import CacheCorruptError, DeployedModel

    predict(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime("onnxruntime"))
    copy = tmp_path / rt.entry.path.name
    shutil.copytree(rt.entry.path, copy, ignore=shutil.ignore_patterns("openvino*"))
    graph = copy / "onnx" / "model.onnx"
    graph.write_bytes(graph.read_bytes()[:-100])
    with pytest.raises(CacheCorruptError, match=r"onnx/model.onnx has \d+ bytes instead of \d+"):
        DeployedModel(copy, runtime="onnxruntime")


@pytest.mark.parametrize("notice_shown_before", [False, True], ids=["new-machine", "used-machine"])
def test_a_missing_runtime_package_is_one_line(rt, tmp_path, notice_shown_before):
    """On a new machine the default's licence notice comes first (once), then the one error line."""
    if notice_shown_before:
        show_licence_once(WEIGHTS["default"])
    write_image(tmp_path / "l.png", rt.left)
    write_image(tmp_path / "r.png", rt.right)
    code = ("import sys\n"
            "class Block:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'openvino': raise ImportError(name)\n"
            "sys.meta_path.insert(0, Block())\n"
            "from monsterpp.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    res = subprocess.run([sys.executable, "-c", code, "predict", "--runtime", "openvino", "--left", "l.png",
                          "--right", "r.png", "--out", str(tmp_path / "out")], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert res.returncode == 2
    err = res.stderr.strip().splitlines()
    if not notice_shown_before:
        assert "monsterpp_tiny" in err[0] and "Apache License 2.0" in err[0] and "(shown once per machine)" in err[0], err
        err = err[1:]
    assert one_error("\n".join(err)) == ("monsterpp: error: --runtime openvino needs the Python package 'openvino', "
                                         "which is not installed: pip install 'monsterpp[deploy]'")
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------ the commands
@pytest.fixture
def pair_files(rt, tmp_path, monkeypatch):
    monkeypatch.setenv("MONSTERPP_CACHE", str(rt.root))  # the module's cache: the commands hit its entry
    write_image(tmp_path / "left.png", rt.left)
    write_image(tmp_path / "right.png", rt.right)
    return tmp_path / "left.png", tmp_path / "right.png"


@pytest.mark.parametrize("name", GRAPH_RUNTIMES)
def test_cli_predict_and_demo_with_a_runtime(rt, name, pair_files, tmp_path, capsys):
    left, right = pair_files
    common = ["--weights", str(rt.ckpt), "--iters", str(rt.iters), "--max-disp", str(rt.max_disp),
              "--runtime", name, "--threads", "1"]
    assert main(["predict", "--left", str(left), "--right", str(right), "--out", str(tmp_path / "p")] + common) == 0
    _close(read_pfm(tmp_path / "p" / "left.pfm"), rt.eager)
    assert main(["demo", "--left", str(left), "--right", str(right), "--out", str(tmp_path / "d")] + common) == 0
    _close(read_pfm(tmp_path / "d" / "disparity.pfm"), rt.eager)
    capsys.readouterr()
    assert main(["predict", "--left", str(left), "--right", str(right), "--out", str(tmp_path / "x"), "--device",
                 "cuda"] + common) == 2
    assert one_error(capsys.readouterr().err) == (f"monsterpp: error: --runtime {name} runs on the CPU, not on "
                                                  "--device cuda; use --runtime torch for a GPU")
    assert not (tmp_path / "x").exists()


def test_cli_video_with_a_runtime(rt, pair_files, tmp_path, capsys):
    pytest.importorskip("av")
    for side, img in (("L", rt.left), ("R", rt.right)):
        (tmp_path / side).mkdir()
        for t in range(2):
            write_image(tmp_path / side / f"{t:04d}.png", img)
    assert main(["predict", "--weights", str(rt.ckpt), "--iters", str(rt.iters), "--max-disp", str(rt.max_disp),
                 "--runtime", "onnxruntime", "--video", str(tmp_path / "L"), str(tmp_path / "R"), "--save-frames",
                 "--out", str(tmp_path / "v")]) == 0, capsys.readouterr().err
    for t in range(2):
        _close(read_pfm(tmp_path / "v" / "L_frames" / f"{t:06d}.pfm"), rt.eager)


def test_evaluate_method_model_takes_the_runtime(rt, pair_files, tmp_path, capsys):
    from monsterpp.methods.stereo import ModelPredictor

    loader = lambda weights, device, max_disp: rt.model  # noqa: E731
    predictor = ModelPredictor.from_options({"weights": str(rt.ckpt), "iters": rt.iters, "loader": loader,
                                             "runtime": rt.runtime("onnxruntime")})
    _close(predictor(rt.left, rt.right), rt.eager)
    rc = main(["evaluate", "--method", "sgbm", "--dataset", "kitti15", "--root", str(tmp_path), "--runtime",
               "openvino"])
    assert rc == 2 and one_error(capsys.readouterr().err) == (
        "monsterpp: error: --runtime, --threads and --precision apply to --method model on a stereo benchmark")


def test_the_app_offers_runtimes_and_registered_weights(rt):
    from monsterpp.app import ModelCache, estimate

    res = estimate(rt.model, rt.left, rt.right, iters=rt.iters, runtime=rt.runtime("onnxruntime"))
    _close(res.disparity, rt.eager)
    cache = ModelCache()
    model = cache.get("default")  # a registered name, not only a path
    assert model.config.encoder == "vitt" and cache.weights_file.endswith("monsterpp_tiny.safetensors")
    if importlib.util.find_spec("gradio") is None:
        return
    from monsterpp.app import build_app

    demo = build_app("default", cache=cache, runtime="openvino")
    boxes = {c.elem_id: c for c in demo.blocks.values() if getattr(c, "elem_id", None)}
    assert [v for v, _ in boxes["runtime"].choices] == ["onnxruntime", "openvino", "torch"]
    assert boxes["runtime"].value == "openvino"
    assert "default" in [v for v, _ in boxes["weights_names"].choices]
