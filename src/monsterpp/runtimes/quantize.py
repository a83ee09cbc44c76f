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
"""

from __future__ import annotations

from typing import Any, Dict, Iterator, List, Optional, Tuple

import numpy as np

from .cache import CacheEntry
from .sessions import require

__all__ = ["calibration_pairs", "quantize_entry", "float_ops", "module_scopes", "CALIBRATION_SEED",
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


def _feeds(inputs: List[str], left: np.ndarray, right: np.ndarray, disp: np.ndarray) -> Dict[str, np.ndarray]:
    feed = {"left": left.transpose(2, 0, 1)[None].astype(np.float32),
            "right": right.transpose(2, 0, 1)[None].astype(np.float32)}
    if "init_disp" in inputs:  # a warm-start graph: start from the truth, as a good previous frame would
        feed["init_disp"] = disp[None, None].astype(np.float32)
    return {k: feed[k] for k in inputs}


def module_scopes(entry: CacheEntry) -> Dict[str, str]:
    """ONNX node name -> the path of the model's module that made it (``model.aggregation.conv1``, ...),
    from the exporter's ``pkg.torch.onnx.name_scopes`` metadata."""
    import ast

    import onnx

    graph = onnx.load(str(entry.artefact("onnx") / "model.onnx"), load_external_data=False).graph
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


def float_ops(entry: CacheEntry, model: Any) -> List[str]:
    """The OpenVINO convolutions and matrix products of :data:`FLOAT_MODULES`, which stay float32."""
    scopes = module_scopes(entry)

    def top(name: str) -> str:
        path = scopes.get(name.split("/")[0], "")
        return (path.split(".") + ["", ""])[1] if path.startswith("model.") else ""

    return [op.get_friendly_name() for op in model.get_ordered_ops() if op.get_type_name() in QUANTISED_TYPES
            and top(op.get_friendly_name()).startswith(FLOAT_MODULES)]


def quantize_entry(entry: CacheEntry, pairs: int) -> Dict[str, Any]:
    """Write ``entry``'s ``openvino-int8`` artefact from its ``openvino`` IR; returns its record."""
    ov = require("openvino", "openvino")
    nncf = require("nncf", "openvino (`precision` int8)")
    key = entry.key
    h, w = key.shape if key.shape is not None else DYNAMIC_CALIBRATION_SIZE
    model = ov.Core().read_model(str(entry.artefact("openvino") / "model.xml"))
    inputs = [i.get_any_name() for i in model.inputs]
    data = [_feeds(inputs, *p) for p in calibration_pairs(pairs, h, w, max_disp=min(key.max_disp * 0.8, w / 4))]
    record = {"method": "nncf.quantize (PERFORMANCE preset, fast bias correction)", "calibration_pairs": pairs,
              "calibration_seed": CALIBRATION_SEED, "calibration_size": f"{h}x{w}", "nncf": nncf.__version__}
    # Only convolutions and matrix products run in int8: NNCF would also quantise element-wise inputs,
    # among them the disparity iterate and the sampling coordinates (a step of 1/127 of their range).
    others = sorted({op.get_type_name() for op in model.get_ordered_ops()} - set(QUANTISED_TYPES)
                    - {"Parameter", "Result", "Constant"})
    kept = float_ops(entry, model)
    record.update(int8_ops=list(QUANTISED_TYPES), float_modules=list(FLOAT_MODULES), float_ops=len(kept))
    with entry.building("openvino-int8", **record) as tmp:
        quantized = nncf.quantize(model, nncf.Dataset(data), subset_size=len(data),
                                  preset=nncf.QuantizationPreset.PERFORMANCE, fast_bias_correction=True,
                                  ignored_scope=nncf.IgnoredScope(names=kept, types=others, validate=False))
        ov.save_model(quantized, str(tmp / "model.xml"), compress_to_fp16=False)
    return record
