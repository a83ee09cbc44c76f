"""The refinement loop over a model's stage graphs, with numpy and the runtime's package only.

A staged export (:func:`monsterpp.export.staged.export_stages`) is ``begin``, one graph per step kind
and ``finish``, plus ``stages.json``: each graph's input names (state names) and outputs (the same
names, prefixed ``out.`` in the graph), the graphs each step kind runs, and the schedule rule. :class:`StageGraphs` keeps the state as
a ``{name: array}`` table: ``begin`` fills it, each step feeds a graph the names it takes and stores
what it returns, ``finish`` reads the result. :func:`step_kinds` lays the steps out for an iteration
count exactly as :meth:`monsterpp.models.base.AccuracyParts.step_kinds` does (a test holds the two equal).

Nothing here imports torch: the torch-side runner (:mod:`monsterpp.runtimes.runner`) and the deployed
one (:mod:`monsterpp.runtimes.deployed`) share it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from monsterpp.core.errors import InputError, MonsterError

from .sessions import Session

__all__ = ["StageGraphs", "step_kinds", "read_stages", "repeated_graphs", "STAGES_MANIFEST", "OUTPUT_PREFIX"]

STAGES_MANIFEST = "stages.json"  # the same names as monsterpp.export.staged
OUTPUT_PREFIX = "out."
STAGES_FORMAT = 2

State = Dict[str, np.ndarray]


def read_stages(folder: Union[str, Path]) -> Dict[str, Any]:
    """The ``stages.json`` of a staged export in ``folder`` (one line when it is missing or unreadable)."""
    path = Path(folder) / STAGES_MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise MonsterError(f"{folder} holds no staged export ({STAGES_MANIFEST} is missing)") from None
    except (OSError, ValueError) as e:
        raise MonsterError(f"{path} is unreadable: {e}") from None
    if manifest.get("format") != STAGES_FORMAT:
        raise MonsterError(f"{path} is of stage format {manifest.get('format')!r}; this version reads "
                           f"{STAGES_FORMAT}: export it again")
    return manifest


def step_kinds(schedule: Dict[str, Any], iters: Optional[int] = None) -> Tuple[str, ...]:
    """The step kinds of ``iters`` refinement steps under a manifest's ``schedule`` rule (module docstring);
    a fixed schedule refuses another count in one line."""
    if schedule["rule"] == "fixed":
        kinds = tuple(schedule["kinds"])
        if iters is not None and int(iters) != len(kinds):
            raise InputError(f"this model runs a fixed schedule of {len(kinds)} steps; `iters` does not apply")
        return kinds
    if iters is None or int(iters) < 1:
        raise InputError(f"iters must be at least 1, got {iters}")
    iters = int(iters)
    if not schedule["mutual"]:
        return ("stereo",) * iters
    mutual = int(schedule["mutual_iters"])
    n_stereo = max(iters - mutual, 0)
    align_at = n_stereo if iters >= mutual or schedule["always_align"] else None
    return tuple("stereo" if i < n_stereo else "align" if i == align_at else "mutual" for i in range(iters))


def repeated_graphs(manifest: Dict[str, Any]) -> frozenset:
    """The graphs a manifest's refinement steps run (the ``repeated`` graphs of
    :func:`monsterpp.runtimes.sessions.open_graph`): every one but ``begin`` and ``finish``."""
    return frozenset(g for graphs in manifest["steps"].values() for g in graphs)


class StageGraphs:
    """The stage graphs of one staged export, opened through ``open_graph(name, repeated) -> Session`` (each on
    first use; ``begin``, ``step-<kind>``, ``finish``), where ``repeated`` says whether the refinement steps run
    the graph (:func:`repeated_graphs`; :func:`monsterpp.runtimes.sessions.open_graph` opens such a graph so
    that its memory is reused across the steps). ``manifest``: its ``stages.json``."""

    def __init__(self, manifest: Dict[str, Any], open_graph: Callable[[str, bool], Session]) -> None:
        self.manifest = manifest
        self.schedule = manifest["schedule"]
        self._open = open_graph
        self._repeated = repeated_graphs(manifest)
        self._sessions: Dict[str, Session] = {}
        self._last: Optional[str] = None

    @property
    def inputs(self) -> List[str]:
        """What ``begin`` takes: ``left``, ``right`` (and ``init_disp`` for a warm-start export)."""
        return list(self.manifest["graphs"]["begin"]["inputs"])

    def kinds(self, iters: Optional[int] = None) -> Tuple[str, ...]:
        return step_kinds(self.schedule, self.manifest["default_iters"] if iters is None else iters)

    def session(self, graph: str) -> Session:
        sess = self._sessions.get(graph)
        if sess is None:
            if graph not in self.manifest["graphs"]:
                raise MonsterError(f"this staged export has no graph {graph!r} (it has "
                                   f"{', '.join(self.manifest['graphs'])})")
            sess = self._sessions[graph] = self._open(graph, graph in self._repeated)
        return sess

    def open_all(self) -> None:
        """Open (compile) every graph now rather than on first use."""
        for graph in self.manifest["graphs"]:
            self.session(graph)

    def _run(self, graph: str, state: State) -> State:
        spec = self.manifest["graphs"][graph]
        sess = self.session(graph)
        if self._last is not None and self._last != graph:
            # The steps of a kind run in one block (stereo..., align, mutual...), so a graph's working memory
            # is handed back when the next graph takes over: the process holds one graph's at a time, not
            # the sum of every graph's (docs: deployment, memory).
            self._sessions[self._last].release()
        self._last = graph
        out = sess.run({n: state[n] for n in spec["inputs"]})
        return {n: out[OUTPUT_PREFIX + n] for n in spec["outputs"]}

    def begin(self, feeds: State) -> State:
        """The state after ``begin`` from ``left``, ``right`` (``(1, 3, H, W)`` float32, padded) and, for a
        warm-start export, ``init_disp`` ``(1, 1, H, W)``."""
        state = dict(feeds)
        state.update(self._run("begin", feeds))
        return state

    def step(self, state: State, kind: str) -> None:
        """One refinement step of ``kind`` on ``state`` (updated in place): the graphs the manifest lists for
        it, in order (the alignment step: ``align``, then ``step-mutual``)."""
        graphs = self.manifest["steps"].get(kind)
        if graphs is None:
            raise MonsterError(f"this staged export has no step kind {kind!r} (it has "
                               f"{', '.join(self.manifest['steps'])})")
        for graph in graphs:
            state.update(self._run(graph, state))

    def finish(self, state: State) -> State:
        """``{"disparity": (1, 1, H, W)[, "confidence": ...]}`` after the last step. What only the steps
        read (the volumes, the matching features) is dropped from ``state`` first, so that the full-resolution
        stages do not run beside it; the prior's map stays."""
        keep = set(self.manifest["graphs"]["finish"]["inputs"]) | {self.manifest.get("prior_map")}
        for name in [n for n in state if n not in keep]:
            del state[name]
        return self._run("finish", state)

    def run(self, feeds: State, kinds: Sequence[str]) -> State:
        """``begin`` on ``feeds``, the steps ``kinds`` (:meth:`kinds`), ``finish``: one whole pass."""
        state = self.begin(feeds)
        for kind in kinds:
            self.step(state, kind)
        return self.finish(state)

    @staticmethod
    def update_size(state: State) -> float:
        """Mean absolute update of the last step, pixels at 1/4 resolution (``nan`` before any step)."""
        delta = state.get("delta")
        return float("nan") if delta is None else float(np.abs(delta).mean())

    def close(self) -> None:
        self._sessions.clear()
        self._last = None
