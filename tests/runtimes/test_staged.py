"""The accuracy model's stage graphs on the graph runtimes (monsterpp.export.staged, monsterpp.runtimes.staged,
runner.GraphStages): the ViT-S golden case through begin -> steps -> finish graphs, one cache entry for every
iteration count, no export or compilation when the count changes, a warm cache reopened without exporting,
the anytime modes and the monocular maps on the graphs, and ``monsterpp export --staged`` run by the torch-free
DeployedModel.

One module-wide cache and checkpoint (MonSter++ ViT-S in the official layout with the golden case's weights,
tests/fixtures/parity/monster_vits_96x320.npz): the file exports one staged entry of it, which every test
but the last shares; the last exports the shipped default model into a ``--staged`` folder.
"""

import importlib.util
import logging
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

import monsterpp
from monsterpp.cli import main
from monsterpp.errors import InputError
from monsterpp.runtimes import CacheEntry, make_runtime

from _support.cli import one_error
from _support.parity import DATA, official_state_dict

HAS_OPENVINO = importlib.util.find_spec("openvino") is not None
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
    graphs = sorted(p.name for p in entry.artefact("onnx").glob("*.onnx"))
    assert graphs == ["begin.onnx", "finish.onnx", "step-align.onnx", "step-mutual.onnx", "step-stereo.onnx"]


@pytest.mark.parametrize("name", RUNTIMES)
def test_changing_iters_exports_and_compiles_nothing(vits, name, caplog):
    p = vits.predictors[name]
    opened = p.stages.sessions_opened
    assert opened == 5  # begin, the three step kinds, finish: each opened once
    caplog.set_level(logging.INFO, logger="monsterpp")
    three = p(vits.left, vits.right, iters=3)  # fewer steps than the schedule's mutual ones: no alignment
    assert three.iterations == 3
    _close(three.disparity, vits.eager[3])
    for n in (1, 12):
        assert p(vits.left, vits.right, iters=n).iterations == n
    assert p.stages.sessions_opened == opened
    assert [r.getMessage() for r in caplog.records if r.name == "monsterpp"] == []


@pytest.mark.parametrize("name", RUNTIMES)
def test_a_new_predictor_on_the_warm_cache_exports_nothing(vits, name, caplog):
    caplog.set_level(logging.INFO, logger="monsterpp")
    with monsterpp.Predictor(vits.model, runtime=vits.runtime(name)) as p:
        res = p(vits.left, vits.right, iters=vits.iters)
    assert [r.getMessage() for r in caplog.records if r.name == "monsterpp"] == []
    np.testing.assert_allclose(res.disparity, vits.first[name].disparity, atol=1e-4)
    # The same weights file loaded by name in another way (a copy, the CLI's sha256): the same entry.
    entries = [p for p in vits.cache.iterdir() if not p.name.startswith(".")]
    assert len(entries) == 1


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


_NO_TORCH = r"""
import json, sys
import numpy as np
from monsterpp.runtimes.deployed import DeployedModel
a = json.loads(sys.argv[1])
pair = np.load(a["pair"])
model = DeployedModel(a["folder"], runtime=a["runtime"], threads=2)
out = {str(n): model.predict(pair["left"], pair["right"], iters=n).tolist() for n in (3, 9)}
out["modules"] = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "PIL"))
print(json.dumps(out))
"""


def test_export_staged_runs_without_torch(tmp_path, capsys):
    """The shipped default model (small, so that its export is quick) exported as stage graphs into a folder,
    run where torch cannot be imported, at counts other than its default."""
    import json

    folder = tmp_path / "stages"
    assert main(["export", "--weights", "default", "--height", "64", "--width", "160", "--staged", str(folder)]) == 0
    said = capsys.readouterr().out
    assert "graphs: begin.onnx, step-stereo.onnx, step-align.onnx, step-mutual.onnx, finish.onnx" in said
    mean = float(said.split("mean |diff| ")[1].split(" px")[0])
    assert mean < MEAN_TOL
    model = monsterpp.load_model("default")
    manifest = json.loads((folder / "stages.json").read_text())
    assert manifest["schedule"] == {"rule": "accuracy", "mutual_iters": model.config.mutual_iters,
                                    "always_align": False, "mutual": True}
    rng = np.random.default_rng(5)
    left = rng.integers(0, 256, (60, 150, 3), dtype=np.uint8)  # padded to the export's 64x160
    right = np.roll(left, -4, axis=1)
    np.savez(tmp_path / "pair.npz", left=left, right=right)
    for runtime in RUNTIMES:
        res = subprocess.run([sys.executable, "-c", _NO_TORCH, json.dumps({
            "pair": str(tmp_path / "pair.npz"), "folder": str(folder), "runtime": runtime})],
            capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr[-3000:]
        out = json.loads(res.stdout.strip().splitlines()[-1])
        assert out["modules"] == []
        for n in (3, 9):
            _close(np.array(out[str(n)], dtype=np.float32), monsterpp.predict(model, left, right, iters=n))
    # Another export over it replaces it whole; a folder that holds something else is left alone, said in
    # one line before any export.
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    code = main(["export", "--weights", "default", "--height", "64", "--width", "160", "--staged", str(other)])
    assert code != 0
    assert one_error(capsys.readouterr().err) == (f"monsterpp: error: {other} already holds files that are not a "
                                                  "staged export; choose an empty or new folder")
    assert [p.name for p in other.iterdir()] == ["notes.txt"] and (other / "notes.txt").read_text() == "mine"
