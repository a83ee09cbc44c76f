"""The accuracy model's stage graphs on the graph runtimes (monsterpp.export.staged, monsterpp.runtimes.staged,
runner.GraphStages): the ViT-S golden case through begin -> steps -> finish graphs, one cache entry for every
iteration count, no export or compilation when the count changes, a warm cache reopened without exporting,
the anytime modes and the monocular maps on the graphs (``monsterpp export --staged`` and the torch-free
DeployedModel: tests/runtimes/test_export_staged.py).

One module-wide cache and checkpoint (MonSter++ ViT-S in the official layout with the golden case's weights,
tests/fixtures/parity/monster_vits_96x320.npz): the file exports one staged entry of it, which every test
shares.
"""

import importlib.util
import logging
from types import SimpleNamespace

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

import monsterpp
from monsterpp.runtimes import CacheEntry, make_runtime

from _support.parity import DATA, official_state_dict

HAS_OPENVINO = importlib.util.find_spec("openvino") is not None
HAS_NNCF = HAS_OPENVINO and importlib.util.find_spec("nncf") is not None
RUNTIMES = ["onnxruntime"] + (["openvino"] if HAS_OPENVINO else [])
# The parity tests' tolerance against the official code's golden output (tests/models/test_parity.py), and
# the graph tests' against eager PyTorch (tests/runtimes/test_runtimes.py).
GOLDEN_MEAN_TOL, GOLDEN_MAX_TOL = 2e-3, 5e-2
MEAN_TOL, MAX_TOL = 1e-3, 5e-2


class _Log(logging.Handler):
    def __init__(self):
        super().__init__()
        self.messages = []

    def emit(self, record):
        self.messages.append(record.getMessage())


@pytest.fixture(scope="module")
def vits(tmp_path_factory):
    root = tmp_path_factory.mktemp("staged")
    g = np.load(DATA / "monster_vits_96x320.npz")
    ckpt = root / "monster_vits.pth"
    torch.save(official_state_dict("monster_vits", int(g["seed"])), ckpt)
    torch.set_num_threads(2)
    model = monsterpp.load_model(ckpt, max_disp=int(g["max_disp"]))
    ns = SimpleNamespace(root=root, cache=root / "runtimes", ckpt=ckpt, model=model, g=g, iters=int(g["iters"]),
                         left=g["left"], right=g["right"])
    ns.runtime = lambda name: make_runtime(name, threads=2, cache_dir=ns.cache)
    ns.eager = {n: monsterpp.predict(model, ns.left, ns.right, iters=n) for n in (3, ns.iters)}
    # The first predictor of each runtime on the empty cache (the export, once), and what it logged.
    log, logger = _Log(), logging.getLogger("monsterpp")
    level = logger.level
    logger.setLevel(logging.INFO)
    logger.addHandler(log)
    try:
        ns.predictors = {name: monsterpp.Predictor(model, runtime=ns.runtime(name)) for name in RUNTIMES}
        ns.first = {name: p(ns.left, ns.right, iters=ns.iters) for name, p in ns.predictors.items()}
    finally:
        logger.removeHandler(log)
        logger.setLevel(level)
    ns.first_messages = log.messages
    yield ns
    for p in ns.predictors.values():
        p.close()


def _close(a, b, mean=MEAN_TOL, max_=MAX_TOL):
    d = np.abs(np.asarray(a) - np.asarray(b))
    assert a.shape == b.shape and d.mean() <= mean and d.max() <= max_, (d.mean(), d.max())


@pytest.mark.parametrize("name", RUNTIMES)
def test_the_golden_case_through_the_stage_graphs(vits, name):
    res = vits.first[name]
    assert res.iterations == vits.iters == len(res.step_times)
    _close(res.disparity, vits.g["disp"], GOLDEN_MEAN_TOL, GOLDEN_MAX_TOL)
    _close(res.disparity, vits.eager[vits.iters])
    assert np.abs(res.disparity).mean() > 1  # a real disparity map, not a trivially matching constant


def test_one_entry_serves_every_iteration_count(vits):
    exports = [m for m in vits.first_messages if m.startswith("exporting MonSter++")]
    # Every call (with a confidence or without) shares the one entry, which has the confidence output.
    assert exports == ["exporting MonSter++ (monster vits, 96x320, stage graphs (any iteration count), max_disp 192, "
                       "with confidence) to ONNX for the runtime cache (once; later runs reuse it) ..."]
    entries = [p for p in vits.cache.iterdir() if not p.name.startswith(".")]
    assert [p.name.split("-")[3] for p in entries] == ["staged"]
    entry = CacheEntry.open(entries[0])
    assert entry.key.staged and entry.key.iters == 0
    # The model was loaded from a file in Python: the entry is keyed by that file's sha256, as the command
    # line's --weights of the same file is (one entry however the weights were loaded).
    import hashlib

    assert entry.key.weights == hashlib.sha256(vits.ckpt.read_bytes()).hexdigest()
    graphs = sorted(p.name for p in entry.artefact("onnx").glob("*.onnx"))
    assert graphs == ["align.onnx", "begin.onnx", "finish.onnx", "step-mutual.onnx", "step-stereo.onnx"]


def test_each_stage_graph_takes_only_the_state_it_reads(vits):
    # A runtime gives every input its own buffers: a step graph has none for what it does not read.
    import json

    import onnx

    entry = CacheEntry.open(next(p for p in vits.cache.iterdir() if not p.name.startswith(".")))
    folder = entry.artefact("onnx")
    stages = json.loads((folder / "stages.json").read_text())
    for name, spec in stages["graphs"].items():
        graph = onnx.load(str(folder / spec["file"])).graph
        read = {i for node in graph.node for i in node.input}
        assert [i.name for i in graph.input] == spec["inputs"], name
        assert set(spec["inputs"]) <= read, (name, set(spec["inputs"]) - read)
    assert stages["graphs"]["align"]["inputs"] == ["state", "mono"]
    stereo = stages["graphs"]["step-stereo"]["inputs"]
    assert "geometry.geo_fn.geo_pyramid.0" in stereo and "net_mono.0" not in stereo and "geometry.left" not in stereo


@pytest.mark.parametrize("name", RUNTIMES)
def test_changing_iters_exports_and_compiles_nothing(vits, name, caplog):
    p = vits.predictors[name]
    opened = p.stages.sessions_opened
    assert opened == 5  # begin, the stereo and mutual steps, the alignment, finish: each opened once
    caplog.set_level(logging.INFO, logger="monsterpp")
    three = p(vits.left, vits.right, iters=3)  # fewer steps than the schedule's mutual ones: no alignment
    assert three.iterations == 3
    _close(three.disparity, vits.eager[3])
    for n in (1, 12):
        assert p(vits.left, vits.right, iters=n).iterations == n
    assert p.stages.sessions_opened == opened
    assert [r.getMessage() for r in caplog.records if r.name == "monsterpp"] == []


def test_predict_in_a_loop_reuses_one_predictor(vits, caplog):
    from monsterpp.inference.oneshot import _PREDICTORS, clear_predictors

    runtime = vits.runtime("onnxruntime")
    caplog.set_level(logging.INFO, logger="monsterpp")
    # 9 steps: stereo, align and mutual ones (ViT-S's schedule has 7 mutual steps); 2: mutual ones only.
    out = [monsterpp.predict(vits.model, vits.left, vits.right, iters=n, runtime=runtime) for n in (9, 2, 9)]
    kept = [p for p in _PREDICTORS.values() if p.runtime is runtime]
    assert len(kept) == 1 and kept[0].stages.sessions_opened == 5  # opened by the first call, then reused
    np.testing.assert_array_equal(out[0], out[2])
    assert [r.getMessage() for r in caplog.records if r.name == "monsterpp"] == []
    clear_predictors()
    assert not any(p.runtime is runtime for p in _PREDICTORS.values())


@pytest.mark.parametrize("name", RUNTIMES)
def test_a_new_predictor_on_the_warm_cache_exports_nothing(vits, name, caplog):
    caplog.set_level(logging.INFO, logger="monsterpp")
    with monsterpp.Predictor(vits.model, runtime=vits.runtime(name)) as p:
        res = p(vits.left, vits.right, iters=vits.iters)
    assert [r.getMessage() for r in caplog.records if r.name == "monsterpp"] == []
    np.testing.assert_allclose(res.disparity, vits.first[name].disparity, atol=1e-4)
    # onnxruntime opens every graph before the first pass (their weights then sit below the pass's working
    # memory in the shared arena); OpenVINO opens each on first use.
    with monsterpp.Predictor(vits.model, runtime=vits.runtime(name)) as p:
        assert p(vits.left, vits.right, iters=2).iterations == 2
        assert p.stages.sessions_opened == (5 if name == "onnxruntime" else 3)
    # The same weights file loaded by name in another way (a copy, the CLI's sha256): the same entry.
    entries = [p for p in vits.cache.iterdir() if not p.name.startswith(".")]
    assert len(entries) == 1
    if name == "openvino":
        # Compiled blobs of `begin` and `finish` only: the steps' graphs, compiled with an open batch, keep none.
        blobs = list((entries[0] / "openvino-blobs" / "fp32-t2").glob("*.blob"))
        assert len(blobs) == 2, blobs


def test_anytime_modes_and_the_monocular_maps_on_the_graphs(vits):
    p = vits.predictors["onnxruntime"]
    mutual = vits.model.config.mutual_iters
    quick = p(vits.left, vits.right, iters=20, until=1e9)
    assert quick.iterations == mutual + 1
    np.testing.assert_array_equal(quick.disparity, p(vits.left, vits.right, iters=mutual + 1).disparity)
    assert p(vits.left, vits.right, iters=20, time_budget=1e-3).iterations == mutual
    # The prior's map comes out of the begin graph, the confidence out of finish: the eager maps, within the
    # graphs' tolerance.
    res = p(vits.left, vits.right, iters=vits.iters, mono=True, confidence=True)
    ref = monsterpp.predict(vits.model, vits.left, vits.right, iters=vits.iters, mono=True, confidence=True)
    for name in ("disparity", "mono", "mono_disparity", "confidence"):
        _close(getattr(res, name), getattr(ref, name))


@pytest.mark.skipif(not HAS_NNCF, reason="needs openvino and nncf")
@pytest.mark.filterwarnings("ignore:iters=4 is fewer")
def test_int8_stage_graphs_serve_every_iteration_count_and_until_from_one_entry(vits, caplog):
    runtime = make_runtime("openvino", threads=2, cache_dir=vits.cache, calibration_pairs=1)
    p = monsterpp.Predictor(vits.model, runtime=runtime, precision="int8")
    first = p(vits.left, vits.right, iters=4)  # calibrates each stage graph (once)
    caplog.set_level(logging.INFO, logger="monsterpp")
    eight = p(vits.left, vits.right, iters=8)
    mutual = vits.model.config.mutual_iters
    quick = p(vits.left, vits.right, iters=20, until=1e9)
    assert (first.iterations, eight.iterations, quick.iterations) == (4, 8, mutual + 1)
    np.testing.assert_array_equal(quick.disparity, p(vits.left, vits.right, iters=mutual + 1).disparity)
    assert p(vits.left, vits.right, iters=20, time_budget=1e-3).iterations == mutual
    assert p.stages.sessions_opened == 5 and not p.stages.fused
    assert [r.getMessage() for r in caplog.records if r.name == "monsterpp"] == []  # no export, no calibration
    entries = [e for e in vits.cache.iterdir() if not e.name.startswith(".")]
    assert len(entries) == 1
    record = CacheEntry.open(entries[0]).verify("openvino-int8")
    # finish's modules (upsampling, refinement) all stay float32, align has nothing to quantise.
    assert record["int8_graphs"] == ["begin", "step-mutual", "step-stereo"]
    assert record["float_ops"]["step-stereo"] == 0 and record["float_ops"]["finish"] > 0
    # Quantised, so not the float32 result, but within a pixel of it on average.
    f32 = vits.predictors["openvino"](vits.left, vits.right, iters=8).disparity
    d = np.abs(eight.disparity - f32)
    assert 0 < d.mean() <= 1.0, d.mean()
    p.close()


@pytest.mark.skipif(not HAS_OPENVINO, reason="needs openvino")
def test_predict_bag_on_openvino_equals_torch(vits, tmp_path, monkeypatch, capsys):
    """``predict --bag --runtime openvino`` (the staged entry the module exported) against ``--runtime torch``
    on the same frames, with confidence and depth: the graph runtime's tolerance (a warm start would need the
    entry with the warm-start input, another export)."""
    pytest.importorskip("rosbags")
    from monsterpp import cli
    from monsterpp.io.formats import read_pfm
    from monsterpp.testing.bags import stereo_sequence_bag

    monkeypatch.setenv("MONSTERPP_CACHE", str(vits.root))  # its runtimes/ folder holds the module's export
    h, w = vits.left.shape[:2]
    frames = [(vits.left, vits.right), (np.roll(vits.left, 2, axis=1), np.roll(vits.right, 2, axis=1))]
    bag, _ = stereo_sequence_bag(str(tmp_path / "drive"), "ros2", frames=frames, fx=100.0, baseline=0.2, cx=w / 2,
                                 cy=h / 2, doffs=0.0)
    outs = {}
    for runtime in ("torch", "openvino"):
        out = tmp_path / runtime
        rc = cli.main(["predict", "--weights", str(vits.ckpt), "--max-disp", str(int(vits.g["max_disp"])),
                       "--bag", bag, "--left-topic", "/cam/left/image_raw", "--right-topic", "/cam/right/image_raw",
                       "--runtime", runtime, "--threads", "2", "--iters", "8",
                       "--confidence", "--out", str(out)])
        printed = capsys.readouterr().out
        assert rc == 0 and "wrote 2 disparity maps" in printed, printed
        outs[runtime] = out
    names = sorted(p.name for p in outs["torch"].iterdir())
    assert names == sorted(p.name for p in outs["openvino"].iterdir()) and len(names) == 2 * 8
    for name in names:
        if name.endswith(".pfm") and "_depth" not in name:
            _close(read_pfm(outs["openvino"] / name), read_pfm(outs["torch"] / name))
