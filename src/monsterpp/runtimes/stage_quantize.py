"""int8 of a staged cache entry: NNCF calibration of each stage graph on the states it is fed at run time
(:mod:`monsterpp.runtimes.quantize` has the rules: generated pairs only, which operations run in int8 and
which modules stay float32).

The entry's float32 OpenVINO stage graphs run every calibration pair through ``begin``, the steps of the
model's default iteration count and ``finish``; a recording wrapper around each graph keeps what it was fed:
every call of ``begin`` and ``finish``, and one call of each step graph per pair, the ``k``-th call of pair
``k`` (modulo the graph's calls in a pass), so that the calibration states cover the loop from its first
steps to its last. The recorded feeds hold references to the state's arrays, which the loop replaces rather
than overwrites, so the volumes and features a pair's steps share are kept once.
"""

from __future__ import annotations

import shutil
from typing import Any, Dict, List

import numpy as np

from .cache import CacheEntry
from .quantize import (FLOAT_MODULES, QUANTISED_TYPES, calibration_disparity, calibration_pairs, calibration_record,
                       float_ops, graph_feeds, quantize_model)
from .sessions import Session, open_graph, require
from .staged import STAGES_MANIFEST, StageGraphs, read_stages

__all__ = ["quantize_stages", "record_stage_feeds"]

Feeds = Dict[str, np.ndarray]


class _Recorder:
    """A session that keeps the feeds of the calls :attr:`keep` names (indices of its calls in the pass)."""

    def __init__(self, session: Session) -> None:
        self.session, self.inputs, self.outputs = session, session.inputs, session.outputs
        self.calls, self.keep, self.kept = 0, set(), []

    def run(self, feeds: Feeds) -> Feeds:
        if self.calls in self.keep:
            self.kept.append(dict(feeds))
        self.calls += 1
        return self.session.run(feeds)

    def release(self) -> None:
        self.session.release()


def record_stage_feeds(graphs: StageGraphs, recorders: Dict[str, _Recorder], pairs: List[Feeds],
                       kinds: tuple) -> Dict[str, List[Feeds]]:
    """Run each of ``pairs`` (``begin``'s feeds) through ``graphs`` (opened on ``recorders``) over the steps
    ``kinds``; returns each graph's recorded feeds (module docstring: which calls)."""
    calls = {g: sum(g in graphs.manifest["steps"][k] for k in kinds) for g in recorders}
    for k, feeds in enumerate(pairs):
        for g, rec in recorders.items():
            n = calls[g] if g not in ("begin", "finish") else 1
            rec.calls, rec.keep = 0, {k % n} if n else set()
        graphs.run(feeds, kinds)
    return {g: rec.kept for g, rec in recorders.items()}


def quantize_stages(entry: CacheEntry, pairs: int) -> Dict[str, Any]:
    """Write the staged ``entry``'s ``openvino-int8`` artefact, graph by graph; returns its record."""
    ov = require("openvino", "openvino")
    nncf = require("nncf", "openvino (`precision` int8)")
    src = entry.artefact("openvino")
    manifest = read_stages(src)
    h, w = entry.key.shape
    recorders: Dict[str, _Recorder] = {}

    def opened(graph: str, repeated: bool) -> _Recorder:
        recorders[graph] = _Recorder(open_graph(src / f"{graph}.xml", "openvino", "fp32", repeated=repeated))
        return recorders[graph]

    graphs = StageGraphs(manifest, opened)
    graphs.open_all()
    inputs = graphs.inputs
    feeds = [graph_feeds(inputs, *p) for p in calibration_pairs(pairs, h, w, max_disp=calibration_disparity(entry.key, w))]
    kinds = graphs.kinds(None)
    recorded = record_stage_feeds(graphs, recorders, feeds, kinds)
    graphs.close()
    recorders.clear()  # the float32 graphs are no longer needed
    quantised, float_counts = {}, {}
    for graph in manifest["graphs"]:
        model = ov.Core().read_model(str(src / f"{graph}.xml"))
        kept = float_ops(entry, model, graph)
        quantisable = [op for op in model.get_ordered_ops() if op.get_type_name() in QUANTISED_TYPES]
        float_counts[graph] = len(kept)
        if len(quantisable) > len(kept) and recorded[graph]:
            quantised[graph] = quantize_model(nncf, model, recorded[graph], kept)
        recorded[graph] = []  # its states are no longer needed
    record = calibration_record(pairs, nncf, h, w)
    record.update(int8_ops=list(QUANTISED_TYPES), float_modules=list(FLOAT_MODULES), calibration_iters=len(kinds),
                  int8_graphs=sorted(quantised), float_ops=float_counts)
    with entry.building("openvino-int8", **record) as tmp:
        for graph in manifest["graphs"]:
            if graph in quantised:
                ov.save_model(quantised[graph], str(tmp / f"{graph}.xml"), compress_to_fp16=False)
            else:  # nothing to quantise (align; finish, all of whose modules stay float32): as it is
                for suffix in (".xml", ".bin"):
                    shutil.copyfile(src / f"{graph}{suffix}", tmp / f"{graph}{suffix}")
        shutil.copyfile(src / STAGES_MANIFEST, tmp / STAGES_MANIFEST)
    return record
