"""int8 post-training quantisation of a cache entry's OpenVINO IR with NNCF.

Calibration data are **generated pairs only** (:func:`calibration_pairs`: the varied scenes of
:func:`monsterpp.data.scenes.render_rich_pair`, at the graph's input size, on seeds of their own:
``CALIBRATION_SEED + i``, apart from the training sets' and from the held-out scenes the benchmarks
score on), never a benchmark image. NNCF (``PERFORMANCE`` preset, fast bias correction) quantises the
inputs and weights of convolutions and matrix products only (:data:`QUANTISED_TYPES`), outside the
modules that measured sensitive (:data:`FLOAT_MODULES`: the cost-volume aggregation and the
full-resolution upsampling and refinement); every other operation is in its ignored scope and stays
float32, so the softmaxes over disparity hypotheses, the lookups and their coordinates and the
disparity iterate keep full precision.

A staged entry (:mod:`monsterpp.runtimes.staged`) is quantised graph by graph: its float32 stage graphs run
the calibration pairs at the model's default iteration count, and what each graph was fed is recorded
(every pair's ``begin`` and ``finish``, and one call of each step graph per pair, at a step that moves
through the loop from pair to pair), so each step graph calibrates on the states it meets at run time. A
graph with nothing left to quantise (``align``; ``finish``, whose modules all stay float32) is kept as it
is. One int8 entry then serves every iteration count, ``until`` and ``time_budget``, as float32 does.
"""

from __future__ import annotations

from typing import Any, Dict, Iterator, List, Optional, Tuple

import numpy as np

from .cache import CacheEntry
from .sessions import require

__all__ = ["calibration_pairs", "quantize_entry", "quantize_model", "graph_feeds", "calibration_record",
           "calibration_disparity", "float_ops", "module_scopes", "CALIBRATION_SEED",
           "DYNAMIC_CALIBRATION_SIZE", "QUANTISED_TYPES", "FLOAT_MODULES"]

#: Seeds of the calibration scenes (the held-out scenes of benchmarks/bench_default_model.py use 7_000_000+).
CALIBRATION_SEED = 9_100_000
#: The OpenVINO operations whose inputs and weights are quantised (everything else stays float32).
QUANTISED_TYPES = ("Convolution", "GroupConvolution", "ConvolutionBackpropData", "MatMul")
#: Modules whose convolutions stay float32 (the model's attribute names): the cost-volume aggregation and
#: classification, and the full-resolution upsampling and refinement. Quantised one group at a time on the
#: shipped default model (256x512, generated scenes), these cost 0.47 px (volume) and 0.56 px (refinement and
#: upsampling) of mean |diff| to float32, the monocular branch 0.07, the features 0.08 and the GRUs 0.12.
FLOAT_MODULES = ("aggregation", "classifier", "volume_att", "volume_stem", "refinement", "upsampler", "stage_up")
#: How many producers back an operation without a scope of its own looks for one (:func:`float_ops`).
_SCOPE_HOPS = 8
#: Input size a dynamic-shape graph is calibrated at.
DYNAMIC_CALIBRATION_SIZE = (256, 512)


def calibration_pairs(n: int, height: int, width: int, *, seed: int = CALIBRATION_SEED,
                      max_disp: Optional[float] = None) -> Iterator[Tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``n`` generated pairs ``(left, right, disparity)`` of ``height x width`` (uint8 RGB, float32 px)."""
    from monsterpp.data.scenes import render_rich_pair

    for i in range(n):
        rng = np.random.default_rng(seed + i)
        md = float(max_disp) if max_disp is not None else float(rng.uniform(16, max(24.0, width / 5)))
        r = render_rich_pair(height, width, seed=seed + i, max_disp=md)
        yield r["left"], r["right"], r["disp"]


def graph_feeds(inputs: List[str], left: np.ndarray, right: np.ndarray, disp: np.ndarray) -> Dict[str, np.ndarray]:
    feed = {"left": left.transpose(2, 0, 1)[None].astype(np.float32),
            "right": right.transpose(2, 0, 1)[None].astype(np.float32)}
    if "init_disp" in inputs:  # a warm-start graph: start from the truth, as a good previous frame would
        feed["init_disp"] = disp[None, None].astype(np.float32)
    return {k: feed[k] for k in inputs}


def module_scopes(entry: CacheEntry, graph_name: str = "model") -> Dict[str, str]:
    """ONNX node name -> the path of the model's module that made it (``model.aggregation.conv1``, ...),
    from the exporter's ``pkg.torch.onnx.name_scopes`` metadata of the entry's graph ``graph_name``."""
    import ast

    import onnx

    graph = onnx.load(str(entry.artefact("onnx") / f"{graph_name}.onnx"), load_external_data=False).graph
    out = {}
    for node in graph.node:
        meta = {p.key: p.value for p in node.metadata_props}
        try:
            scopes = ast.literal_eval(meta.get("pkg.torch.onnx.name_scopes", "[]"))
        except (ValueError, SyntaxError):
            continue
        if len(scopes) > 1:
            out[node.name] = str(scopes[-2])
    return out


def float_ops(entry: CacheEntry, model: Any, graph_name: str = "model") -> List[str]:
    """The OpenVINO convolutions and matrix products of :data:`FLOAT_MODULES` in the entry's graph
    ``graph_name``, which stay float32."""
    scopes = module_scopes(entry, graph_name)

    def scope(op: Any) -> Optional[str]:
        return scopes.get(op.get_friendly_name().split("/")[0])

    def top(op: Any) -> str:
        path = scope(op)
        if path is None and hasattr(op, "input_values"):
            # An operation OpenVINO's conversion made (a transposed convolution split up, a folded batch
            # norm: ``Multiply_123``) has no scope of its own: it takes that of the nearest operation with
            # one, along what feeds its data input, else along what it feeds (a graph input feeds it).
            path = _nearest(op, scope, lambda n: [v.get_node() for v in n.input_values()[:1]]) or \
                _nearest(op, scope, lambda n: [t.get_node() for o in n.outputs() for t in o.get_target_inputs()])
        path = path or ""
        return (path.split(".") + ["", ""])[1] if path.startswith("model.") else ""

    return [op.get_friendly_name() for op in model.get_ordered_ops() if op.get_type_name() in QUANTISED_TYPES
            and top(op).startswith(FLOAT_MODULES)]


def _nearest(op: Any, scope, step, hops: int = _SCOPE_HOPS) -> Optional[str]:
    """The scope of the nearest operation from ``op`` along ``step`` (its neighbours one way), breadth first,
    within ``hops`` operations."""
    frontier = [op]
    for _ in range(hops):
        frontier = [n for f in frontier for n in step(f)]
        for n in frontier:
            found = scope(n)
            if found is not None:
                return found
    return None


def calibration_record(pairs: int, nncf: Any, h: int, w: int) -> Dict[str, Any]:
    """The manifest fields every int8 artefact records: the method, the calibration pairs and their size."""
    return {"method": "nncf.quantize (PERFORMANCE preset, fast bias correction)", "calibration_pairs": pairs,
            "calibration_seed": CALIBRATION_SEED, "calibration_size": f"{h}x{w}", "nncf": nncf.__version__}


def quantize_model(nncf: Any, model: Any, data: List[Dict[str, np.ndarray]], kept: List[str]) -> Any:
    """``model`` with the inputs and weights of its :data:`QUANTISED_TYPES` operations outside ``kept`` in
    int8, calibrated on ``data`` (feeds by input name)."""
    # Only convolutions and matrix products run in int8: NNCF would also quantise element-wise inputs,
    # among them the disparity iterate and the sampling coordinates (a step of 1/127 of their range).
    others = sorted({op.get_type_name() for op in model.get_ordered_ops()} - set(QUANTISED_TYPES)
                    - {"Parameter", "Result", "Constant"})
    return nncf.quantize(model, nncf.Dataset(data), subset_size=len(data),
                         preset=nncf.QuantizationPreset.PERFORMANCE, fast_bias_correction=True,
                         ignored_scope=nncf.IgnoredScope(names=kept, types=others, validate=False))


def quantize_entry(entry: CacheEntry, pairs: int) -> Dict[str, Any]:
    """Write ``entry``'s ``openvino-int8`` artefact from its one-graph ``openvino`` IR; returns its record (a
    staged entry: :func:`monsterpp.runtimes.stage_quantize.quantize_stages`)."""
    ov = require("openvino", "openvino")
    nncf = require("nncf", "openvino (`precision` int8)")
    key = entry.key
    h, w = key.shape if key.shape is not None else DYNAMIC_CALIBRATION_SIZE
    model = ov.Core().read_model(str(entry.artefact("openvino") / "model.xml"))
    inputs = [i.get_any_name() for i in model.inputs]
    data = [graph_feeds(inputs, *p) for p in calibration_pairs(pairs, h, w, max_disp=calibration_disparity(key, w))]
    record = calibration_record(pairs, nncf, h, w)
    kept = float_ops(entry, model)
    record.update(int8_ops=list(QUANTISED_TYPES), float_modules=list(FLOAT_MODULES), float_ops=len(kept))
    with entry.building("openvino-int8", **record) as tmp:
        ov.save_model(quantize_model(nncf, model, data, kept), str(tmp / "model.xml"), compress_to_fp16=False)
    return record


def calibration_disparity(key: Any, width: int) -> float:
    """The largest disparity of the calibration scenes: below the model's volume (``0.8 max_disp``) and a
    quarter of the width."""
    return min(key.max_disp * 0.8, width / 4)
