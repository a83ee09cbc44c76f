"""``monsterpp export --staged DIR`` (monsterpp.cli.export, monsterpp.export.staged) and the stage graphs run by
the torch-free DeployedModel (monsterpp.runtimes.deployed, monsterpp.runtimes.staged), at iteration counts
chosen per call. The shipped default model, whose export is the quickest."""

import importlib.util
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

import monsterpp
from monsterpp.cli import main

from _support.cli import one_error

HAS_OPENVINO = importlib.util.find_spec("openvino") is not None
RUNTIMES = ["onnxruntime"] + (["openvino"] if HAS_OPENVINO else [])
MEAN_TOL, MAX_TOL = 1e-3, 5e-2  # against eager PyTorch (tests/runtimes/test_runtimes.py)


def _close(a, b, mean=MEAN_TOL, max_=MAX_TOL):
    d = np.abs(np.asarray(a) - np.asarray(b))
    assert a.shape == b.shape and d.mean() <= mean and d.max() <= max_, (d.mean(), d.max())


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
    """The default model's stage graphs in a folder, run without torch at counts other than its default."""
    import json

    folder = tmp_path / "stages"
    assert main(["export", "--weights", "default", "--height", "64", "--width", "160", "--staged", str(folder)]) == 0
    said = capsys.readouterr().out
    assert "graphs: begin.onnx, step-stereo.onnx, step-mutual.onnx, align.onnx, finish.onnx" in said
    mean = float(said.split("mean |diff| ")[1].split(" px")[0])
    assert mean < MEAN_TOL
    model = monsterpp.load_model("default")
    manifest = json.loads((folder / "stages.json").read_text())
    assert manifest["schedule"] == {"rule": "accuracy", "mutual_iters": model.config.mutual_iters,
                                    "always_align": False, "mutual": True}
    assert manifest["steps"] == {"stereo": ["step-stereo"], "mutual": ["step-mutual"],
                                 "align": ["align", "step-mutual"]}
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
