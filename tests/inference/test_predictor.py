"""monsterpp.Predictor in eager PyTorch (monsterpp.inference.predictor): a model bound once and called per pair, its
iterations per call and the anytime modes, the options written around the stages, and what it refuses.
The graph runtimes' stage graphs: tests/runtimes/test_staged.py."""

import threading
import types

import numpy as np
import pytest
import torch

import monsterpp
import monsterpp.inference.predictor as predictor_module
from monsterpp.core.errors import InputError, MonsterError
from monsterpp.inference.oneshot import predict
from monsterpp.models.base import schedule
from monsterpp.runtimes.staged import step_kinds


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return monsterpp.create_model("monsterpp_tiny").eval()  # 6 iterations by default, 4 of them mutual


@pytest.fixture(scope="module")
def pair():
    rng = np.random.default_rng(3)
    left = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
    return left, np.roll(left, -5, axis=1)


def test_a_call_is_predict_and_says_what_it_ran(model, pair):
    p = monsterpp.Predictor(model)
    res = p(*pair, confidence=True)
    disp, conf = predict(model, *pair, confidence=True)
    np.testing.assert_array_equal(res.disparity, disp)
    np.testing.assert_array_equal(res.confidence, conf)
    assert res.iterations == model.config.iters == len(res.step_times)
    assert all(t > 0 for t in res.step_times)
    assert repr(p).startswith("Predictor(MonSter, runtime='torch'")


def test_iterations_per_call_on_one_predictor(model, pair):
    p = monsterpp.Predictor(model)
    with pytest.warns(UserWarning, match=r"^iters=1 is fewer than the schedule's 4 mutual steps, so the monocular "
                                         r"map enters the refinement unaligned"):
        p(*pair, iters=1)
    for n in (1, 3, 9, 6):
        res = p(*pair, iters=n)
        assert res.iterations == n
        np.testing.assert_array_equal(res.disparity, predict(model, *pair, iters=n))
    assert p(*pair).iterations == 6  # the default is the model's, unchanged by the calls before
    assert monsterpp.Predictor(model, iters=9)(*pair).iterations == 9


def test_until_stops_the_stereo_steps_and_keeps_the_mutual_ones(model, pair):
    p = monsterpp.Predictor(model)
    mutual = model.config.mutual_iters
    # A threshold no update reaches: the first stereo step runs (it has no update to compare before it), then
    # the schedule's mutual steps, exactly as iters = mutual + 1 lays them out.
    res = p(*pair, iters=20, until=1e9)
    assert res.iterations == mutual + 1
    np.testing.assert_array_equal(res.disparity, p(*pair, iters=mutual + 1).disparity)
    # A threshold every update stays above: all 20 steps.
    assert p(*pair, iters=20, until=1e-12).iterations == 20
    # In between: the steps stop where the measured update first fell below the threshold.
    sizes = []
    with torch.inference_mode():
        ref = model.begin(*[torch.from_numpy(v).permute(2, 0, 1)[None].float() for v in pair])
        for kind in model.step_kinds(20)[:16]:
            model.step(ref, kind)
            sizes.append(float(ref.delta.abs().mean()))
    threshold = float(np.sqrt(sizes[2] * sizes[3])) if sizes[3] < sizes[2] else None
    if threshold is not None:
        expected = next(i for i, s in enumerate(sizes) if s < threshold) + 1 + mutual
        assert p(*pair, iters=20, until=threshold).iterations == expected


def test_a_time_budget_fits_the_steps_to_it(model, pair, monkeypatch):
    # A clock that moves only when a stage runs: begin 10 ms, each step 2 ms, finish 5 ms. What fits a budget
    # is then exact, whatever the machine's load.
    p = monsterpp.Predictor(model)
    now = [0.0]
    monkeypatch.setattr(predictor_module, "time", types.SimpleNamespace(perf_counter=lambda: now[0]))

    def costing(call, seconds):
        def timed(*args, **kwargs):
            now[0] += seconds
            return call(*args, **kwargs)
        return timed

    for name, seconds in (("begin", 0.010), ("step", 0.002), ("finish", 0.005)):
        monkeypatch.setattr(p.stages, name, costing(getattr(p.stages, name), seconds))
    p(*pair, iters=8)  # every kind of step measured
    kinds = p.stages.kinds(40)
    tail = len(kinds) - kinds.count("stereo")
    assert tail >= model.config.mutual_iters
    tight = p(*pair, iters=40, time_budget=1.0)
    assert tight.iterations == tail  # no stereo step fits; the mutual steps always run
    roomy = p(*pair, iters=40, time_budget=1e7)
    assert roomy.iterations == 40 and roomy.step_times == pytest.approx((0.002,) * 40)
    # Stereo step i runs while 10 + 2 i + 2 (itself) + 2 tail + 5 <= budget (ms): 11 of them in 38.5 + 2 tail.
    middle = p(*pair, iters=40, time_budget=38.5 + 2 * tail)
    assert middle.iterations == 11 + tail


def test_the_options_around_the_stages_match_predict(model, pair):
    p = monsterpp.Predictor(model)
    res = p(*pair, lr_check=True, mono=True, strip_rows=96, strip_overlap=64)
    ref = predict(model, *pair, lr_check=True, mono=True, strip_rows=96, strip_overlap=64)
    for name in ("disparity", "confidence", "mono", "mono_disparity"):
        np.testing.assert_array_equal(getattr(res, name), getattr(ref, name))
    warm = p(*pair, init_disp=np.full(pair[0].shape[:2], 5.0, np.float32), iters=2)
    assert warm.iterations == 2 and np.isfinite(warm.disparity).all()


def test_one_predictor_from_several_threads(model, pair):
    p = monsterpp.Predictor(model)
    want = p(*pair, iters=3).disparity
    got, errors = [], []

    def call():
        try:
            got.append(p(*pair, iters=3).disparity)
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=call) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(got) == 3 and all(np.array_equal(g, want) for g in got)
    assert monsterpp.Predictor.thread_safe


def test_prepare_and_close(model, pair):
    p = monsterpp.Predictor(model).prepare(128, 128)
    assert set(p._times) >= {"begin", "stereo", "mutual", "finish"}  # the warm-up pass timed every stage
    with p:
        p(*pair)
    with pytest.raises(MonsterError, match=r"^this Predictor is closed; make a new one$"):
        p(*pair)


def test_weights_by_name(pair):
    p = monsterpp.Predictor("default")
    assert p.model.config.variant == "monster" and p(*pair).disparity.shape == pair[0].shape[:2]


def test_what_does_not_apply_is_refused_in_one_line(model, pair):
    from monsterpp.core.config import rt_config
    from monsterpp.models.factory import build_model

    rt = monsterpp.Predictor(build_model(rt_config("vits")).eval())
    for kw, name in ((dict(iters=8), "`iters`"), (dict(until=0.1), "`until`"), (dict(time_budget=50), "`time_budget`")):
        with pytest.raises(InputError, match=rf"^RTMonSter runs a fixed refinement schedule; {name} per call does "
                                             r"not apply to it$"):
            rt(*pair, **kw)
    p = monsterpp.Predictor(model)
    with pytest.raises(InputError, match=r"^iters must be at least 1, got 0$"):
        p(*pair, iters=0)
    with pytest.raises(InputError, match=r"^until must be a positive number, got -1$"):
        p(*pair, until=-1)
    with pytest.raises(InputError, match=r"^time_budget must be a positive number, got nan$"):
        p(*pair, time_budget=float("nan"))
    with pytest.raises(InputError, match=r"^Predictor takes a model, a weights file or a release name, got int$"):
        monsterpp.Predictor(3)
    with pytest.raises(MonsterError, match=r"unknown runtime 'tensorrt'; known: onnxruntime, openvino, torch"):
        monsterpp.Predictor(model, runtime="tensorrt")
    with pytest.raises(InputError, match=r"^`runtime` torch does not run `precision` int8 \(`runtime` openvino\)"):
        monsterpp.Predictor(model, precision="int8")


def test_the_torch_free_schedule_is_the_models(model):
    import monsterpp.export.staged as writer
    import monsterpp.runtimes.staged as reader

    for name in ("STAGES_MANIFEST", "OUTPUT_PREFIX", "STAGES_FORMAT"):  # the writer's and the reader's names
        assert getattr(writer, name) == getattr(reader, name), name
    rule = {"rule": "accuracy", "mutual_iters": 4, "always_align": False, "mutual": True}
    for n in range(1, 12):
        assert step_kinds(rule, n) == tuple(model.step_kinds(n)), n
        n_stereo, align_at = schedule(n, 4, True)
        kinds = step_kinds(dict(rule, always_align=True), n)
        assert kinds.count("stereo") == n_stereo and (align_at is None or kinds[align_at] == "align")


def test_the_plugin_base_keeps_its_old_name():
    from monsterpp.methods import Method

    with pytest.warns(DeprecationWarning, match=r"^monsterpp.methods.Predictor is monsterpp.methods.Method; "):
        from monsterpp.methods import Predictor as old
    assert old is Method
    assert issubclass(monsterpp.methods.SGBMPredictor, Method)


class _NumpyStages:
    """A graph runtime's stage runner that runs the model's eager stages but only ever sees numpy arrays (as
    onnxruntime and OpenVINO do), and records every kind of array it was handed."""

    exported, fused = True, False

    def __init__(self, model):
        from monsterpp.runtimes.eager import TorchStages

        self.eager, self.seen = TorchStages(model), set()

    def _in(self, *arrays):
        self.seen.update(type(a).__name__ for a in arrays if a is not None)
        return [None if a is None else torch.from_numpy(np.ascontiguousarray(a)) for a in arrays]

    def kinds(self, iters):
        return self.eager.kinds(iters)

    def begin(self, left, right, init, confidence):
        with torch.inference_mode():
            return self.eager.begin(*self._in(left, right, init), confidence)

    def step(self, state, kind):
        with torch.inference_mode():
            self.eager.step(state, kind)

    def finish(self, state):
        with torch.inference_mode():
            disp, conf = self.eager.finish(state)
        return disp.numpy(), None if conf is None else conf.numpy()

    def prior(self, state):
        prior = self.eager.prior(state)
        return None if prior is None else prior.numpy()

    update_size = staticmethod(lambda state: float("nan"))
    prepare = close = lambda self, *a: None


def test_a_graph_runtime_s_call_is_numpy_from_end_to_end(model, pair):
    """Views, warm start, strips, the left-right check and the monocular maps reach a graph runtime's stages as
    numpy and its results need no tensor; the results equal eager PyTorch's."""
    from monsterpp.runtimes.base import Runtime

    class Graphs(Runtime):
        name, exported, devices = "numpy-graphs", True, ("cpu",)

        def stages(self, m, **kw):
            self.runner = _NumpyStages(m)
            return self.runner

    graphs = Graphs()
    p, eager = monsterpp.Predictor(model, runtime=graphs), monsterpp.Predictor(model)
    init = np.full(pair[0].shape[:2], 4.0, np.float32)
    kw = dict(confidence=True, lr_check=True, mono=True, strip_rows=96, strip_overlap=64, init_disp=init, iters=5)
    got, want = p(*pair, **kw), eager(*pair, **kw)
    assert graphs.runner.seen == {"ndarray"}
    for name in ("disparity", "confidence", "mono", "mono_disparity"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-4, atol=1e-4)


def test_prepare_refuses_a_size_above_the_pixel_limit_before_allocating_it(model):
    p = monsterpp.Predictor(model)
    with pytest.raises(InputError, match=r"^the size to prepare the network for: declared size 100000x100000 "
                                         r"exceeds the 67108864-pixel limit$"):
        p.prepare(100_000, 100_000)  # 28 GiB of views, had it allocated them
    with pytest.raises(InputError, match=r"^a 256x8192 pair \(padded\) does not fit `max_memory` 0.59 GiB: one pass "
                                         r"needs about \d+\.\d+ GiB, and even a 96-row strip of this width about "):
        p.prepare(256, 8192, max_memory="600M")  # too wide for any strip of the budget: said before the pass


def test_prepare_under_a_budget_prepares_the_strips(model):
    calls = []

    class Recording(monsterpp.runtimes.TorchRuntime):
        def stages(self, m, **kw):
            runner = super().stages(m, **kw)
            original = runner.prepare
            runner.prepare = lambda h, w, c, ws: (calls.append((h, w)), original(h, w, c, ws))
            return runner

    from monsterpp.models.memory import estimate_bytes

    budget = estimate_bytes(model, 192, 256)  # room for a 192-row strip of a 256-wide pair, not for 512 rows
    monsterpp.Predictor(model, runtime=Recording()).prepare(512, 256, max_memory=budget)
    assert len(calls) == 1 and calls[0][1] == 256 and 64 <= calls[0][0] < 512


@pytest.mark.parametrize("weights", ["rt", "default"])
def test_a_plain_predict_says_nothing_beyond_the_licence_notice(weights, tmp_path):
    """RT-MonSter++ runs its own fixed schedule: no warning about iterations; nor does the default at its
    own count."""
    import subprocess
    import sys

    from monsterpp.io.formats import write_image
    from _support.parity import official_state_dict

    rng = np.random.default_rng(1)
    left = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    write_image(tmp_path / "l.png", left)
    write_image(tmp_path / "r.png", np.roll(left, -3, axis=1))
    spec = "default"
    if weights == "rt":
        spec = str(tmp_path / "rt.pth")
        torch.save(official_state_dict("rt_vits", 0), spec)
    out = subprocess.run([sys.executable, "-m", "monsterpp", "predict", "--weights", spec, "--left", "l.png",
                          "--right", "r.png", "--out", "out", "--device", "cpu"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert all("(shown once per machine)" in line for line in lines), lines  # the licence notice alone
