"""The model's stages as separate ONNX graphs: ``begin``, one graph per step kind, ``finish``.

A model's inference is ``begin`` -> ``step(kind)`` x N -> ``finish`` (:mod:`monsterpp.models.base`).
Exported as one graph, every iteration is unrolled: the iteration count is frozen and a runtime that
keeps each node's buffers (OpenVINO's CPU plugin) grows with it. Exported as stages, the loop runs in
Python over the stage graphs, so one export serves every iteration count and the working memory is
one step's.

Between the graphs the state travels as named tensors. :func:`flatten` walks the state object (the
model's :class:`~monsterpp.models.base.Refinement`, its geometry and lookup objects, lists of hidden
states) and names every tensor by its path (``state``, ``net.0``, ``geometry.geo_fn.geo_pyramid.1``);
those names are the graphs' input names and, prefixed ``out.``, their output names, so a runner needs no torch to wire them: it
keeps a ``{name: array}`` table, feeds each graph the names it takes and stores what it returns
(:mod:`monsterpp.runtimes.staged`). :func:`unflatten` rebuilds the state from a template and tensors.

:func:`export_stages` writes the graphs and ``stages.json``: the graphs' files and names, the graphs each
step kind runs (``steps``: the accuracy models' alignment step is a small ``align`` graph, then the mutual
step's), and the rule that lays the kinds out for an iteration count (:func:`schedule_rule`).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import torch
import torch.nn as nn

from monsterpp.core.errors import InputError

# The torch-free reader (monsterpp.runtimes.staged) defines the same three; a test holds them equal.
STAGES_MANIFEST = "stages.json"
#: A graph's output ``X`` is named ``out.X`` (an ONNX value has one name, and a step returns the names it takes).
OUTPUT_PREFIX = "out."
#: Bumped when the layout of the stage graphs or of ``stages.json`` changes.
STAGES_FORMAT = 2

__all__ = ["flatten", "unflatten", "Slot", "export_stages", "schedule_rule", "STAGES_MANIFEST", "STAGES_FORMAT"]



@dataclasses.dataclass(frozen=True)
class Slot:
    """Where a tensor was in a flattened state (its path name)."""

    name: str


def _is_state_object(obj: Any) -> bool:
    # The package's own state holders (refinement states, geometries, lookups, encodings); never a module.
    return (not isinstance(obj, (nn.Module, type)) and hasattr(obj, "__dict__")
            and type(obj).__module__.startswith("monsterpp."))


def flatten(obj: Any, prefix: str = "") -> Tuple[Any, Dict[str, torch.Tensor]]:
    """``(template, {path name: tensor})`` of a state: tensors replaced by :class:`Slot` in a copy of
    its structure (lists, tuples, the package's state objects); other values are kept as they are."""
    tensors: Dict[str, torch.Tensor] = {}

    def walk(x: Any, path: str) -> Any:
        if isinstance(x, torch.Tensor):
            tensors[path] = x
            return Slot(path)
        if isinstance(x, (list, tuple)):
            items = [walk(v, f"{path}.{i}" if path else str(i)) for i, v in enumerate(x)]
            return type(x)(items) if isinstance(x, list) else tuple(items)
        if _is_state_object(x):
            clone = copy.copy(x)
            for k, v in vars(x).items():
                object.__setattr__(clone, k, walk(v, f"{path}.{k}" if path else k))
            return clone
        return x

    return walk(obj, prefix), tensors


def unflatten(template: Any, tensors: Dict[str, torch.Tensor]) -> Any:
    """The state of ``template`` (:func:`flatten`) with its slots filled from ``tensors``."""

    def walk(x: Any) -> Any:
        if isinstance(x, Slot):
            return tensors[x.name]
        if isinstance(x, list):
            return [walk(v) for v in x]
        if isinstance(x, tuple):
            return tuple(walk(v) for v in x)
        if _is_state_object(x):
            clone = copy.copy(x)
            for k, v in vars(x).items():
                object.__setattr__(clone, k, walk(v))
            return clone
        return x

    return walk(template)


def schedule_rule(model: nn.Module) -> Dict[str, Any]:
    """How the model lays out its step kinds for an iteration count, as data a torch-free runner reads
    (:func:`monsterpp.runtimes.staged.step_kinds`): ``{"rule": "accuracy", "mutual_iters", "always_align",
    "mutual"}`` (stereo steps, then the alignment and the mutual steps) or ``{"rule": "fixed", "kinds"}``."""
    cfg = model.config
    if getattr(model, "iterations_at_run_time", False):
        return {"rule": "accuracy", "mutual_iters": int(cfg.mutual_iters),
                "always_align": bool(getattr(model, "always_align", False)), "mutual": cfg.fusion == "mgr"}
    return {"rule": "fixed", "kinds": list(model.step_kinds(cfg.iters))}


class _Stage(nn.Module):
    """One stage as a traceable module: names in, names out (module docstring)."""

    def __init__(self, model: nn.Module, run, in_names: Sequence[str], out_names: Sequence[str]) -> None:
        super().__init__()
        self.model, self.run = model, run
        self.in_names, self.out_names = list(in_names), list(out_names)
        self.eval()

    def forward(self, inputs: List[torch.Tensor]) -> Tuple[torch.Tensor, ...]:
        out = self.run(dict(zip(self.in_names, inputs)))
        # A tensor returned under two names (begin's two GRU branches start from one hidden state) is
        # copied: an ONNX value is one graph output.
        seen, res = set(), []
        for n in self.out_names:
            t = out[n]
            res.append(t.clone() if id(t) in seen else t)
            seen.add(id(t))
        return tuple(res)


def _step_inputs(model: nn.Module, st: Any) -> Any:
    """The state a step graph takes: the step's write-only fields cleared, so that every step of a kind
    sees the same names whatever ran before it."""
    st = copy.copy(st)
    for name in getattr(type(st), "step_writes", ()):
        setattr(st, name, None)
    return st


def _finish_inputs(st: Any) -> Any:
    """The state the finish graph takes: the geometry without what only the steps read."""
    st = copy.copy(st)
    geometry = getattr(st, "geometry", None)
    if geometry is not None and getattr(st, "test_mode", True):
        st.geometry = copy.copy(geometry)
        st.geometry.release()
    return st


def _export_graph(module: _Stage, example: List[torch.Tensor], path: Path, opset: int) -> List[str]:
    """Write ``module`` as an ONNX graph at ``path``; returns the input names it keeps (those it reads)."""
    from .onnx import _optimize

    # One tensor under two names (the GRU branches' shared start) would be one input to the tracer.
    seen: set = set()
    example = [t.clone() if id(t) in seen or seen.add(id(t)) else t for t in example]
    with torch.inference_mode(False), torch.no_grad():
        program = torch.onnx.export(module, (example,), dynamo=True, opset_version=opset,
                                    input_names=module.in_names,
                                    output_names=[OUTPUT_PREFIX + n for n in module.out_names],
                                    verbose=False, optimize=False)
    _optimize(program.model)
    _drop_unread_inputs(program.model.graph)
    program.save(str(path), external_data=False)
    return [v.name for v in program.model.graph.inputs]


def _drop_unread_inputs(graph: Any) -> None:
    """Remove the graph inputs no node reads (a stage takes the whole state; a step reads part of it).

    OpenVINO gives every input of a compiled model its own buffer, in the compiled model and again in its
    infer request, even one no node reads: at MonSter++ ViT-S 384x1248 the five graphs' loads and requests
    hold 1.93 GiB with only what they read, 2.46 GiB with the whole state (``benchmarks/bench_graph_memory.py``)."""
    for value in list(graph.inputs):
        if not value.uses() and not any(out is value for out in graph.outputs):
            graph.inputs.remove(value)


def export_stages(model: nn.Module, folder: Union[str, "os.PathLike[str]"], height: int, width: int, *,
                  max_disp: Optional[int] = None, confidence: bool = False, warm_start: bool = False,
                  opset: int = 18) -> Dict[str, Any]:
    """Export ``model``'s stages at the padded size ``height`` x ``width`` (multiples of 32, batch 1)
    into ``folder``: ``begin.onnx``, ``step-<kind>.onnx`` per step kind, ``finish.onnx`` and
    ``stages.json`` (module docstring). Returns the manifest written."""
    if height % 32 or width % 32 or height <= 0 or width <= 0:
        raise InputError(f"export size must be positive multiples of 32, got {height}x{width}")
    if confidence and not getattr(model, "supports_confidence", False):
        raise InputError(f"{type(model).__name__} does not compute a confidence; export it without `confidence`")
    model = model.eval()
    cfg = model.config
    max_disp = int(cfg.max_disp if max_disp is None else max_disp)
    device = next(model.parameters()).device
    g = torch.Generator().manual_seed(0)
    left = (torch.rand(1, 3, height, width, generator=g) * 255).to(device)
    right = torch.roll(left, shifts=-4, dims=-1)
    inputs = {"left": left, "right": right}
    if warm_start:
        inputs["init_disp"] = torch.full((1, 1, height, width), 4.0, device=device)
    begin_kw = dict(max_disp=max_disp, test_mode=True, return_confidence=confidence)

    def run_begin(x: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
        st = model.begin(x["left"], x["right"], init_disp=x.get("init_disp"), **begin_kw)
        return flatten(_step_inputs(model, st))[1]

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    graphs: Dict[str, Dict[str, Any]] = {}
    with torch.inference_mode(False), torch.no_grad():
        st = model.begin(left, right, init_disp=inputs.get("init_disp"), **begin_kw)
    template, tensors = flatten(_step_inputs(model, st))
    begin = _Stage(model, run_begin, list(inputs), list(tensors))
    graphs["begin"] = {"file": "begin.onnx", "inputs": _export_graph(begin, list(inputs.values()),
                                                                    folder / "begin.onnx", opset),
                       "outputs": begin.out_names}

    rule = schedule_rule(model)
    final, steps = _export_steps(model, folder, st, rule, opset, graphs)
    ftmpl, fins = flatten(_finish_inputs(final))

    def run_finish(x: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
        out = model.finish(unflatten(ftmpl, x))
        out = out if isinstance(out, tuple) else (out,)
        return dict(zip(("disparity", "confidence"), out))

    out_names = ["disparity"] + (["confidence"] if confidence else [])
    fin = _Stage(model, run_finish, list(fins), out_names)
    graphs["finish"] = {"file": "finish.onnx", "inputs": _export_graph(fin, list(fins.values()),
                                                                      folder / "finish.onnx", opset),
                        "outputs": fin.out_names}
    manifest = {"format": STAGES_FORMAT, "variant": str(cfg.variant), "encoder": str(cfg.encoder),
                "shape": [height, width], "max_disp": max_disp, "default_iters": int(cfg.iters),
                "confidence": bool(confidence), "warm_start": bool(warm_start), "schedule": rule, "steps": steps,
                "prior_map": "depth_mono" if getattr(model, "keeps_prior_map", False) else None,
                "graphs": graphs}
    _write_json(folder / STAGES_MANIFEST, manifest)
    return manifest


def _export_steps(model: nn.Module, folder: Path, st: Any, rule: Dict[str, Any], opset: int,
                  graphs: Dict[str, Dict[str, Any]]) -> Tuple[Any, Dict[str, List[str]]]:
    """Export one graph per step kind (into ``graphs``); returns the state after the last traced step (what
    ``finish`` is traced on) and each kind's graphs in order. The accuracy models' ``"align"`` step is the
    alignment alone (a small graph) followed by the ``"mutual"`` graph: :meth:`AccuracyParts.step` aligns,
    then runs exactly a mutual step, so one GRU graph fewer is compiled and kept."""
    fixed = rule["rule"] == "fixed"
    kinds = list(rule["kinds"]) if fixed else ["stereo"] + (["mutual"] if rule["mutual"] else [])
    state = after = st
    for kind in kinds:
        tmpl, ins = flatten(_step_inputs(model, state))

        def run_step(x: Dict[str, torch.Tensor], tmpl=tmpl, kind=kind) -> Dict[str, torch.Tensor]:
            s = unflatten(tmpl, x)
            model.step(s, kind)
            return _step_outputs(s)

        with torch.inference_mode(False), torch.no_grad():
            after = model.step(unflatten(tmpl, ins), kind)
        # What the step passes through unchanged (a stereo step leaves the monocular branch) is not an
        # output: the runner keeps the value it has.
        outs = [n for n, t in _step_outputs(after).items() if t is not ins.get(n)]
        _add_graph(graphs, f"step-{kind}", _Stage(model, run_step, list(ins), outs), list(ins.values()),
                   folder, opset)
        if fixed:
            state = after  # a fixed schedule: each kind is traced on the state the one before left
    steps = {k: [f"step-{k}"] for k in kinds}
    if not fixed and rule["mutual"]:
        tmpl, ins = flatten(_step_inputs(model, st))

        def run_align(x: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
            s = unflatten(tmpl, x)
            return {"mono": s.geometry.align(s.mono, s.state.detach())}

        _add_graph(graphs, "align", _Stage(model, run_align, list(ins), ["mono"]), list(ins.values()), folder,
                   opset)
        steps["align"] = ["align", "step-mutual"]
    return (state if fixed else after), steps


def _add_graph(graphs: Dict[str, Dict[str, Any]], name: str, stage: "_Stage", example: List[torch.Tensor],
               folder: Path, opset: int) -> None:
    graphs[name] = {"file": f"{name}.onnx", "inputs": _export_graph(stage, example, folder / f"{name}.onnx", opset),
                    "outputs": stage.out_names}


def _step_outputs(st: Any) -> Dict[str, torch.Tensor]:
    """What a step graph returns: the fields the step changes (the state's ``loop_fields``)."""
    fields = getattr(type(st), "loop_fields", None)
    if fields is None:
        return flatten(st)[1]
    out: Dict[str, torch.Tensor] = {}
    for name in fields:
        out.update(flatten(getattr(st, name), name)[1])
    return out


def _write_json(path: Path, data: Dict[str, Any]) -> None:
    fd, tmp = tempfile.mkstemp(dir=str(path.parent), prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=1)
    os.replace(tmp, path)

