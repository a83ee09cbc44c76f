"""A predictor's stage runner on cached graphs (:class:`GraphStages`).

The accuracy models (``iterations_at_run_time``) run as **stage graphs** (:mod:`monsterpp.export.staged`):
``begin``, one graph per step kind and ``finish``, exported once per weights, padded size and interface
(a confidence output, a warm-start input) into one cache entry that serves every iteration count; the
:class:`~monsterpp.Predictor` runs the loop over them (:class:`~monsterpp.runtimes.staged.StageGraphs`),
at every precision (for int8 each stage graph is calibrated on its own states:
:mod:`monsterpp.runtimes.stage_quantize`). RT-MonSter++ (a fixed schedule) and a dynamic-shape graph run the
one **unrolled** graph of the key instead (``fused``: the whole pass is one call).

A :class:`GraphStages` owns its open sessions (a few per predictor, the most recently used kept) and the
weights' content hash, recomputed only when one of the model's tensors changes in place. Its stages take
and return numpy arrays (the padded views, the warm start, the disparity, the state between the graphs):
torch serves only to export the model. Batches run item by item through the batch-1 graphs.
"""

from __future__ import annotations

import collections
import logging
from dataclasses import dataclass
from typing import Any, List, Optional, Tuple

import numpy as np
import torch

from monsterpp.models.memory import estimate_bytes

from .build import cache_key, ensure_artefact, state_stamp, weights_id
from .sessions import Session, artefact_for, open_session
from .staged import StageGraphs, read_stages

__all__ = ["GraphStages", "openvino_extra_bytes"]

log = logging.getLogger("monsterpp")

#: Open graphs kept per predictor (padded sizes x interfaces).
_MAX_OPEN = 4

#: What OpenVINO's CPU plugin keeps per unrolled GRU iteration of the accuracy model's graph (measured on
#: MonSter++ ViT-S at 96x320 and 192x640, 2 and 8 iterations, OpenVINO 2026.5: docs, deployment, "Memory").
OPENVINO_BYTES_PER_ITERATION = 16 * 2 ** 20
OPENVINO_BYTES_PER_PIXEL_ITERATION = 800


def openvino_extra_bytes(iters: int, height: int, width: int) -> int:
    """The estimated memory OpenVINO needs beyond eager PyTorch's for the accuracy model's unrolled graph."""
    return int(iters * (OPENVINO_BYTES_PER_ITERATION + OPENVINO_BYTES_PER_PIXEL_ITERATION * height * width))


def _warn_openvino_memory(model: torch.nn.Module, iters: int, shape: Tuple[int, int]) -> None:
    h, w = shape
    eager = estimate_bytes(model, h, w)
    extra = openvino_extra_bytes(iters, h, w)
    if extra > eager:  # more than twice eager's peak
        log.warning("OpenVINO keeps every unrolled iteration's working memory of this graph: about %.1f GiB for "
                    "%d iterations at %dx%d against %.1f GiB in eager PyTorch; the stage graphs (any precision "
                    "at a fixed size) need far less (docs: deployment, memory)", (eager + extra) / 2 ** 30,
                    iters, h, w, eager / 2 ** 30)


@dataclass
class _State:
    """The loop's state on the graphs: one ``{name: array}`` table per batch item."""

    graphs: StageGraphs
    items: List[dict]
    confidence: bool


def _feeds(left: np.ndarray, right: np.ndarray, init: Optional[np.ndarray], i: int) -> dict:
    """The graph inputs of batch item ``i`` (the graphs are batch-1): views of the padded arrays."""
    feeds = {"left": left[i:i + 1], "right": right[i:i + 1]}
    if init is not None:
        feeds["init_disp"] = init[i:i + 1]
    return feeds


class GraphStages:
    """``runtime`` (:class:`~monsterpp.runtimes.base.GraphRuntime`) running ``model``'s exported graphs at
    ``precision``; the stage-runner interface of :class:`monsterpp.runtimes.eager.TorchStages`, plus ``fused``
    (the unrolled graph: :meth:`run` does the whole pass) and ``sessions_opened`` (how many graphs this
    runner has opened, i.e. compiled or loaded)."""

    exported = True

    def __init__(self, runtime: Any, model: torch.nn.Module, *, precision: str = "fp32",
                 max_disp: Optional[int] = None) -> None:
        self.runtime, self.model, self.precision, self.max_disp = runtime, model, precision, max_disp
        self.fused = not (getattr(model, "iterations_at_run_time", False) and runtime.staged
                          and not runtime.dynamic_shape)
        self._open: "collections.OrderedDict[Tuple[Any, ...], Any]" = collections.OrderedDict()
        self._weights: Optional[Tuple[Tuple[int, ...], str]] = None
        self.sessions_opened = 0

    # ------------------------------------------------------------------------------ graphs
    def weights(self) -> str:
        """The weights' content hash of the cache key (recomputed only after an in-place change)."""
        stamp = state_stamp(self.model)
        if self._weights is None or self._weights[0] != stamp:
            self._weights = (stamp, weights_id(self.model, self.runtime.weights_file, self.runtime.cache_dir))
        return self._weights[1]

    def _key(self, shape: Tuple[int, int], confidence: bool, warm_start: bool, iters: int) -> Any:
        return cache_key(self.model, self.weights(), None if self.runtime.dynamic_shape else shape, iters=iters,
                         max_disp=self.max_disp, confidence=confidence, warm_start=warm_start,
                         staged=not self.fused)

    def _cached(self, key: Any, make) -> Any:
        memo = (key, self.precision)
        opened = self._open.get(memo)
        if opened is None:
            opened = self._open[memo] = make()
            while len(self._open) > _MAX_OPEN:
                self._open.popitem(last=False)
        self._open.move_to_end(memo)
        return opened

    def _open_session(self, entry: Any, graph: str = "model", verified: Any = None, repeated: bool = False) -> Session:
        self.sessions_opened += 1
        return open_session(entry, self.runtime.name, self.precision, self.runtime.threads, graph, verified, repeated)

    def stage_graphs(self, shape: Tuple[int, int], confidence: bool, warm_start: bool) -> StageGraphs:
        """The stage graphs of a padded ``shape`` (exported into the cache and opened if need be). A model
        with a confidence gets it from every staged entry (its cost is the finish graph's few operations), so
        that calls with and without it share one entry; the output is dropped where it was not asked for."""
        key = self._key(shape, bool(getattr(self.model, "supports_confidence", False)), warm_start, 0)

        def make() -> StageGraphs:
            entry = ensure_artefact(self.model, key, self.runtime.name, self.precision, self.runtime.cache_dir,
                                    self.runtime.calibration_pairs)
            name = artefact_for(self.runtime.name, self.precision)
            verified = entry.verify(name)
            manifest = read_stages(entry.artefact(name))
            graphs = StageGraphs(manifest, lambda graph, repeated: self._open_session(entry, graph, verified, repeated))
            if self.runtime.opens_stage_graphs_together:
                graphs.open_all()
            return graphs

        return self._cached(key, make)

    def session(self, shape: Tuple[int, int], confidence: bool, warm_start: bool, iters: int) -> Session:
        """The unrolled graph of ``iters`` steps at a padded ``shape`` (exported and opened if need be)."""
        key = self._key(shape, confidence, warm_start, iters)

        def make() -> Session:
            if self.runtime.name == "openvino" and key.variant == "monster":
                _warn_openvino_memory(self.model, key.iters, shape)
            entry = ensure_artefact(self.model, key, self.runtime.name, self.precision, self.runtime.cache_dir,
                                    self.runtime.calibration_pairs)
            return self._open_session(entry)

        return self._cached(key, make)

    def prepare(self, height: int, width: int, confidence: bool, warm_start: bool) -> None:
        """Export and open (compile) every graph of a padded size now."""
        if self.fused:
            self.session((height, width), confidence, warm_start, len(self.kinds(None)))
        else:
            self.stage_graphs((height, width), confidence, warm_start).open_all()

    def close(self) -> None:
        self._open.clear()

    # ------------------------------------------------------------------------------ the stages
    def kinds(self, iters: Optional[int]) -> Tuple[str, ...]:
        return tuple(self.model.step_kinds(self.model.config.iters if iters is None else int(iters)))

    def run(self, left: np.ndarray, right: np.ndarray, init: Optional[np.ndarray], confidence: bool,
            iters: Optional[int]) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """The whole pass through the unrolled graph of ``iters`` steps (``fused``) on padded ``(B, 3, H, W)``
        float32 views (and ``(B, 1, H, W)`` warm start): ``(disparity, confidence or None)``, ``(B, 1, H, W)``."""
        b, _, h, w = left.shape
        sess = self.session((h, w), confidence, init is not None, len(self.kinds(iters)))
        disps, confs = [], []
        for i in range(b):
            out = sess.run(_feeds(left, right, init, i))
            disps.append(out["disparity"])
            if confidence:
                confs.append(out["confidence"])
        return _stack(disps), _stack(confs) if confidence else None

    def begin(self, left: np.ndarray, right: np.ndarray, init: Optional[np.ndarray], confidence: bool) -> _State:
        b, _, h, w = left.shape
        graphs = self.stage_graphs((h, w), confidence, init is not None)
        items = []
        for i in range(b):
            items.append(graphs.begin(_feeds(left, right, init, i)))
        return _State(graphs, items, confidence)

    def step(self, state: _State, kind: str) -> None:
        for item in state.items:
            state.graphs.step(item, kind)

    @staticmethod
    def update_size(state: _State) -> float:
        return float(np.mean([StageGraphs.update_size(item) for item in state.items]))

    def finish(self, state: _State) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        outs = [state.graphs.finish(item) for item in state.items]
        disp = _stack([o["disparity"] for o in outs])
        conf = _stack([o["confidence"] for o in outs]) if state.confidence else None
        return disp, conf

    def prior(self, state: _State) -> Optional[np.ndarray]:
        name = state.graphs.manifest.get("prior_map")
        if name is None or name not in state.items[0]:
            return None
        return _stack([item[name] for item in state.items])


def _stack(arrays: List[np.ndarray]) -> np.ndarray:
    """The batch items' ``(1, ...)`` arrays as one ``(B, ...)`` array (one item: itself)."""
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)
