"""StageGraphs on stand-in sessions: which graph runs for each step, when a graph's working memory is handed
back, and which calls int8 calibration records (the runtimes themselves: tests/runtimes/test_staged.py)."""

import numpy as np

from monsterpp.runtimes.sessions import Session
from monsterpp.runtimes.staged import OUTPUT_PREFIX, StageGraphs, repeated_graphs, step_kinds

SCHEDULE = {"rule": "mutual", "mutual": True, "mutual_iters": 2, "always_align": False}
GRAPHS = {
    "begin": {"inputs": ["left", "right"], "outputs": ["disp", "volume"]},
    "step-stereo": {"inputs": ["disp", "volume"], "outputs": ["disp", "delta"]},
    "align": {"inputs": ["disp"], "outputs": ["disp"]},
    "step-mutual": {"inputs": ["disp", "volume"], "outputs": ["disp", "delta"]},
    "finish": {"inputs": ["disp"], "outputs": ["disparity"]},
}
MANIFEST = {"schedule": SCHEDULE, "graphs": GRAPHS, "default_iters": 5,
            "steps": {"stereo": ["step-stereo"], "align": ["align", "step-mutual"], "mutual": ["step-mutual"]}}


def _graphs(events, opens=None):
    def open_graph(name, repeated):
        if opens is not None:
            opens.append((name, repeated))
        spec = GRAPHS[name]

        def run(feeds):
            events.append(("run", name))
            disp = feeds.get("disp", np.zeros((1, 1, 2, 2), np.float32))
            step = {"begin": 0.0, "step-stereo": 1.0, "align": 10.0, "step-mutual": 100.0, "finish": 0.0}[name]
            out = {"disp": disp + step, "volume": np.ones((1, 4, 2, 2), np.float32), "delta": np.full_like(disp, step),
                   "disparity": disp}
            return {OUTPUT_PREFIX + n: out[n] for n in spec["outputs"]}

        return Session("stand-in", run, spec["inputs"], [OUTPUT_PREFIX + n for n in spec["outputs"]], name,
                       release=lambda: events.append(("release", name)))

    return StageGraphs(MANIFEST, open_graph)


def test_the_repeated_graphs_are_those_the_steps_run():
    assert repeated_graphs(MANIFEST) == {"step-stereo", "align", "step-mutual"}
    assert repeated_graphs(dict(MANIFEST, steps={"stereo": ["step-stereo"]})) == {"step-stereo"}
    opens = []
    _graphs([], opens).open_all()  # and they are the ones opened as repeated
    assert sorted(opens) == sorted((g, g not in ("begin", "finish")) for g in GRAPHS)


def test_a_graph_hands_its_memory_back_when_the_next_graph_takes_over():
    events = []
    graphs = _graphs(events)
    kinds = step_kinds(SCHEDULE, 5)
    assert kinds == ("stereo", "stereo", "stereo", "align", "mutual")
    out = graphs.run({"left": np.zeros((1, 3, 2, 2), np.float32), "right": np.zeros((1, 3, 2, 2), np.float32)},
                     kinds)
    np.testing.assert_array_equal(out["disparity"], np.full((1, 1, 2, 2), 3 + 10 + 2 * 100, np.float32))
    # One release per change of graph, of the graph that ran last; a block of steps of one kind runs on
    # without any.
    assert events == [("run", "begin"), ("release", "begin"),
                      ("run", "step-stereo"), ("run", "step-stereo"), ("run", "step-stereo"),
                      ("release", "step-stereo"), ("run", "align"), ("release", "align"),
                      ("run", "step-mutual"), ("run", "step-mutual"), ("release", "step-mutual"),
                      ("run", "finish")]
    # The next pass starts by handing back the last pass's finish graph.
    events.clear()
    graphs.run({"left": np.zeros((1, 3, 2, 2), np.float32), "right": np.zeros((1, 3, 2, 2), np.float32)},
               ("mutual",))
    assert events[:2] == [("release", "finish"), ("run", "begin")]


def test_calibration_records_each_step_graph_once_per_pair_moving_through_the_loop():
    from monsterpp.runtimes.stage_quantize import _Recorder, record_stage_feeds

    events, recorders = [], {}

    def opened(name, repeated):
        recorders[name] = _Recorder(_graphs(events)._open(name, repeated))
        return recorders[name]

    graphs = StageGraphs(MANIFEST, opened)
    graphs.open_all()
    kinds = step_kinds(SCHEDULE, 5)  # stereo x3, align (align + step-mutual), mutual: step-mutual runs twice
    pairs = [{"left": np.full((1, 3, 2, 2), k, np.float32), "right": np.zeros((1, 3, 2, 2), np.float32)}
             for k in range(4)]
    got = record_stage_feeds(graphs, recorders, pairs, kinds)
    assert {g: len(v) for g, v in got.items()} == {g: 4 for g in GRAPHS}  # one feed per graph and pair
    assert [f["left"][0, 0, 0, 0] for f in got["begin"]] == [0, 1, 2, 3]
    # Pair k's recorded stereo step is its call k mod 3: the iterates 0, 1, 2, then 0 again.
    assert [float(f["disp"][0, 0, 0, 0]) for f in got["step-stereo"]] == [0.0, 1.0, 2.0, 0.0]
    # step-mutual runs after the alignment (disp 3 + 10) and after one more step (+100): calls 0, 1, 0, 1.
    assert [float(f["disp"][0, 0, 0, 0]) for f in got["step-mutual"]] == [13.0, 113.0, 13.0, 113.0]
    assert [float(f["disp"][0, 0, 0, 0]) for f in got["finish"]] == [213.0] * 4
    assert set(got["step-stereo"][0]) == {"disp", "volume"}  # a graph's feeds are its inputs by name
