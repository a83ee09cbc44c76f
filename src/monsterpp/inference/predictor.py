"""A stereo model bound to a runtime, called once per pair: :class:`Predictor`.

::

    predictor = monsterpp.Predictor("default", runtime="openvino")   # a model, a weights file or a name
    predictor.prepare(384, 1248)                                      # export, compile, warm up (optional)
    result = predictor(left, right, confidence=True, iters=8)         # StereoResult
    result.disparity, result.confidence, result.iterations, result.step_times

A predictor is built once and owns what running the model needs: the model on its device, the
runtime's stage runner (eager PyTorch, :class:`monsterpp.runtimes.eager.TorchStages`, or the graph
runtimes' sessions of the cached stage graphs, :class:`monsterpp.runtimes.runner.GraphStages`) and the
step times it has measured. Each call runs the model's stages (:mod:`monsterpp.models.base`):
``begin`` -> ``step`` x N -> ``finish``. For the accuracy models
(``iterations_at_run_time``) N is the caller's per call: ``iters``, or one of the anytime modes, which
shorten the stereo-only steps and always run the schedule's mutual steps at the end:

* ``until=PX``: stop the stereo steps once the mean absolute update at 1/4 resolution falls below PX
  pixels (one host synchronisation per step);
* ``time_budget=MS``: as many stereo steps as fit in MS milliseconds for the whole pair, from the step
  times this predictor has measured (the first call measures them as it goes).

Around any runner the predictor writes, once, what a call can add: the left-right check (a second
pass on the mirrored, swapped pair, with the steps the first pass ran), row strips under a memory
budget (:mod:`monsterpp.inference.tiling`), and the monocular maps (:mod:`monsterpp.inference.results`:
from ``begin``'s prior map where the model keeps one, else one more prior pass).

Calls are serialised on the predictor's lock, so one predictor may be shared by several threads (they
take turns); one predictor per thread, each with its own model, runs them in parallel.
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, ContextManager, Dict, List, Optional, Tuple, Union

import numpy as np
import torch
import torch.nn.functional as F

from monsterpp.core.errors import InputError, MonsterError
from monsterpp.core.precision import autocast
from monsterpp.core.types import is_tensor
from monsterpp.inference import tiling
from monsterpp.inference.results import StereoResult, check_mono_model
from monsterpp.inference.steps import (ImageInput, eval_mode, finish_outputs, model_device, prepare_pair,
                                       run_network)

__all__ = ["Predictor", "PassStats", "split_iters", "check_anytime"]

#: Relative cost of a step kind before this predictor has timed one (a mutual step runs two GRUs).
_PRIOR_COST = {"stereo": 1.0, "align": 2.0, "mutual": 2.0, "finish": 1.0}


@dataclass
class PassStats:
    """What one pass through the stages ran: ``kinds`` of the steps, ``step_times`` (seconds each), and the
    ``begin`` and ``finish`` times."""

    kinds: Tuple[str, ...] = ()
    step_times: List[float] = field(default_factory=list)
    begin: float = 0.0
    finish: float = 0.0


@dataclass
class _Plan:
    kinds: Tuple[str, ...]
    iters: Optional[int] = None  # as asked (a fused pass takes the count itself)
    until: Optional[float] = None
    budget: Optional[float] = None  # seconds
    started: float = 0.0


class Predictor:
    """``model_or_weights`` bound to ``runtime``: built once, called per pair (module docstring).

    Args:
        model_or_weights: a loaded model (:func:`monsterpp.load_model`), or what ``load_model`` takes (a
            weights file, a release name, ``"default"``), loaded here.
        runtime: ``"torch"`` (default), ``"onnxruntime"`` or ``"openvino"`` (:data:`monsterpp.runtimes.RUNTIMES`),
            or a configured runtime object (:mod:`monsterpp.runtimes`).
        device: where to run (the model is moved there); ``None``: the model's device.
        precision: ``"fp32"`` (default), ``"bf16"``, ``"int8"`` (OpenVINO), as the runtime declares.
        iters, max_disp: the model's defaults for every call (``None``: its config's); ``iters`` may be
            changed per call for models whose iterations are chosen at run time.
        threads: CPU threads of the runtime (``torch.set_num_threads`` for eager PyTorch).
        strip_rows, strip_overlap: run every call in row strips of this height (:func:`monsterpp.predict`).
    """

    #: Calls are serialised on a lock: a predictor may be called from several threads, one call at a time.
    thread_safe = True

    def __init__(self, model_or_weights: Union[torch.nn.Module, str, "os.PathLike[str]"], *, runtime: Any = "torch",
                 device: Optional[Union[str, torch.device]] = None, precision: Optional[str] = None,
                 iters: Optional[int] = None, max_disp: Optional[int] = None, threads: Optional[int] = None,
                 strip_rows: Optional[int] = None, strip_overlap: Optional[int] = None) -> None:
        weights_file = None
        if isinstance(model_or_weights, torch.nn.Module):
            model = model_or_weights
        elif isinstance(model_or_weights, (str, os.PathLike)):
            from monsterpp.models.factory import load_model
            from monsterpp.weights import resolve_weights

            weights_file = str(resolve_weights(model_or_weights, kind="stereo"))
            model = load_model(weights_file)
        else:
            raise InputError(f"Predictor takes a model, a weights file or a release name, got "
                             f"{type(model_or_weights).__name__}")
        if getattr(model, "task", "stereo") != "stereo":
            raise InputError(f"Predictor runs rectified stereo models; {type(model).__name__} is not one "
                             "(MonSter++ MVS: monsterpp.mvs)")
        for name, value in (("iters", iters), ("max_disp", max_disp)):
            if value is not None and (isinstance(value, bool) or int(value) < 1):
                raise InputError(f"{name} must be at least 1, got {value}")
        self.runtime = _runtime(runtime, threads, weights_file)
        self.precision = self.runtime.check_precision("fp32" if precision is None else precision)
        self.runtime.check_device(device)
        if device is not None:
            try:
                model.to(torch.device(device))
            except (RuntimeError, TypeError) as e:
                raise InputError(f"invalid device {device!r}: {e}") from None
        self.model = model
        self.iters = None if iters is None else int(iters)
        self.max_disp = None if max_disp is None else int(max_disp)
        self.strip_rows, self.strip_overlap = strip_rows, strip_overlap
        self.stages = self.runtime.stages(model, precision=self.precision, max_disp=self.max_disp)
        self._lock = threading.Lock()
        self._times: Dict[str, float] = {}
        self._closed = False
        self._warned_unaligned = False

    # ------------------------------------------------------------------------------ lifecycle
    def prepare(self, height: int, width: int, *, confidence: bool = False, warm_start: bool = False,
                max_memory: Optional[Union[int, str]] = None) -> "Predictor":
        """Make the first pair of this size (before padding) as fast as the later ones: export and compile
        what the runtime needs, then run one pass on a generated pair (which also times the steps for
        ``time_budget``). ``max_memory``: the pairs' memory budget; where it takes row strips, the strips'
        graphs are the ones prepared. A size above the pixel limit of every input
        (:data:`monsterpp.io.formats.MAX_PIXELS`), or one that no strip of the budget fits, is refused in one
        line before anything is allocated. Returns the predictor."""
        from monsterpp.io.formats import check_pixels
        from monsterpp.runtimes.padding import InputPadder

        height, width = int(height), int(width)
        check_pixels(height, width, "the size to prepare the network for", hint="")
        ph, pw = InputPadder((height, width)).padded_shape
        rows, _ = tiling.resolve_strips(self.model, (1, 3, ph, pw), max_memory, self.strip_rows, self.strip_overlap)
        with self._lock:
            self._check_open()
            self.stages.prepare(ph if rows is None else rows, pw, confidence, warm_start)
        rng = np.random.default_rng(0)
        left = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        init = np.full((height, width), 8.0, np.float32) if warm_start else None
        self(left, np.roll(left, -8, axis=1), confidence=confidence, init_disp=init, max_memory=max_memory)
        return self

    def exclusive(self) -> ContextManager[Any]:
        """The predictor held between calls: no call runs while the caller holds it (online adaptation changes
        the model's weights there)."""
        return self._lock

    def close(self) -> None:
        """Release the runtime's sessions; a closed predictor refuses calls."""
        with self._lock:
            self.stages.close()
            self._closed = True

    def __enter__(self) -> "Predictor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def device(self) -> torch.device:
        """Where the model's eager parts run (the CPU for a model bound to a graph runtime)."""
        return model_device(self.model)

    @property
    def max_disparity(self) -> Optional[int]:
        """The largest disparity the model searches, in pixels: ``max_disp`` if given, else its config's
        (``None`` for a model without one)."""
        return self.max_disp or getattr(getattr(self.model, "config", None), "max_disp", None)

    def __repr__(self) -> str:
        return (f"Predictor({type(self.model).__name__}, runtime={self.runtime.name!r}, precision={self.precision!r}, "
                f"iters={self.iters}, max_disp={self.max_disp})")

    def _check_open(self) -> None:
        if self._closed:
            raise MonsterError("this Predictor is closed; make a new one")

    # ------------------------------------------------------------------------------ a call
    def __call__(self, left: ImageInput, right: ImageInput, *, confidence: bool = False, mono: bool = False,
                 init_disp: Optional[Union[np.ndarray, torch.Tensor]] = None, iters: Optional[int] = None,
                 until: Optional[float] = None, time_budget: Optional[float] = None, lr_check: bool = False,
                 max_memory: Optional[Union[int, str]] = None, strip_rows: Optional[int] = None,
                 strip_overlap: Optional[int] = None) -> StereoResult:
        """Disparity of one rectified pair (or a batch), as :func:`monsterpp.predict` takes them.

        ``confidence``, ``lr_check``, ``mono``, ``init_disp``, ``max_memory``, ``strip_rows``,
        ``strip_overlap``: as for :func:`monsterpp.predict`. ``iters``: refinement steps of this call;
        ``until`` (pixels) and ``time_budget`` (milliseconds): the anytime modes (module docstring).

        Returns a :class:`~monsterpp.inference.results.StereoResult`: ``disparity`` (and ``confidence``, ``mono``,
        ``mono_disparity`` where asked for), ``iterations`` (the refinement steps run; the fewest over row
        strips) and ``step_times`` (seconds per step of the first pass)."""
        with self._lock:
            self._check_open()
            plan = self._plan(iters, until, time_budget)
            confidence = confidence or lr_check
            self._check_options(confidence, mono)
            return self._run(left, right, plan, confidence=confidence, mono=mono, init_disp=init_disp,
                             lr_check=lr_check, max_memory=max_memory,
                             strip_rows=self.strip_rows if strip_rows is None else strip_rows,
                             strip_overlap=self.strip_overlap if strip_overlap is None else strip_overlap)

    def _check_options(self, confidence: bool, mono: bool) -> None:
        """What the call asks of the model, checked in one place (one line each)."""
        if confidence and not getattr(self.model, "supports_confidence", False):
            raise InputError(f"{type(self.model).__name__} does not compute a confidence (it does not declare "
                             "supports_confidence); use a MonSter++ or RT-MonSter++ model")
        if mono:
            check_mono_model(self.model)

    def _plan(self, iters: Optional[int], until: Optional[float], time_budget: Optional[float]) -> _Plan:
        run_time = getattr(self.model, "iterations_at_run_time", False)
        asked = [n for n, v in (("iters", iters), ("until", until), ("time_budget", time_budget)) if v is not None]
        if asked and not run_time:
            raise InputError(f"{type(self.model).__name__} runs a fixed refinement schedule; "
                             f"{', '.join('`' + a + '`' for a in asked)} per call does not apply to it")
        if iters is not None and (isinstance(iters, bool) or int(iters) < 1):
            raise InputError(f"iters must be at least 1, got {iters}")
        for name, v in (("until", until), ("time_budget", time_budget)):
            if v is not None and not (float(v) > 0 and np.isfinite(float(v))):
                raise InputError(f"{name} must be a positive number, got {v}")
        if self.stages.fused and (until is not None or time_budget is not None):
            raise InputError(f"`until` and `time_budget` need the stage graphs; `runtime` {self.runtime.name} runs "
                             "one unrolled graph here (a dynamic shape, or staged=False): use a fixed size "
                             "and the stage graphs")
        iters = self.iters if iters is None else int(iters)
        kinds = self.stages.kinds(iters)
        mutual = getattr(self.model.config, "mutual_iters", None) if run_time else None
        if mutual and kinds and "align" not in kinds and not self._warned_unaligned and \
                "align" in self.stages.kinds(mutual):
            # The official schedule: fewer steps than its mutual ones never align the prior. Only a schedule
            # that aligns at all says so (RT-MonSter++'s fixed one, say, has no alignment step).
            self._warned_unaligned = True
            warnings.warn(f"iters={len(kinds)} is fewer than the schedule's {self.model.config.mutual_iters} mutual "
                          "steps, so the monocular map enters the refinement unaligned (as the "
                          "official model runs it); on the shipped default that is unusable (docs: performance, "
                          f"iterations at run time): use iters >= {self.model.config.mutual_iters}", stacklevel=3)
        return _Plan(kinds, iters, None if until is None else float(until),
                     None if time_budget is None else float(time_budget) / 1000.0)

    def _run(self, left: ImageInput, right: ImageInput, plan: _Plan, *, confidence: bool, mono: bool,
             init_disp: Any, lr_check: bool, max_memory: Any, strip_rows: Optional[int],
             strip_overlap: Optional[int]) -> StereoResult:
        # A graph runtime's call is numpy from end to end (and applies its precision itself); eager PyTorch's
        # is tensors on the model's device.
        exported = self.stages.exported
        pair = prepare_pair(None if exported else self.model, left, right, init_disp=init_disp,
                            precision=self.precision)
        rows, overlap = tiling.resolve_strips(self.model, pair.left.shape, max_memory, strip_rows, strip_overlap)
        if max_memory is not None:
            from monsterpp.inference.hostmem import limit_heap_retention

            limit_heap_retention()  # a memory budget asked for: freed maps go back to the OS at once
        passes: List[PassStats] = []
        runner = self._runner(plan, confidence, lr_check, mono, passes)
        if exported:
            out, conf = run_network(runner, pair, rows, overlap)
        else:
            with eval_mode(self.model), torch.inference_mode(), autocast(pair.device, self.precision):
                out, conf = run_network(runner, pair, rows, overlap)
        mono_maps = None
        if mono:
            strips = rows is not None and len(tiling.plan_strips(pair.left.shape[-2], rows, overlap)) > 1
            out, aligned, depth = out[:, :1], out[:, 1:2], out[:, 2:]
            mono_maps = (aligned if strips else depth, aligned)
        res = finish_outputs(pair, out, conf, mono=mono_maps)
        res.iterations = min(len(p.kinds) for p in passes)
        res.step_times = tuple(passes[0].step_times)
        return res

    # ------------------------------------------------------------------------------ the loop
    def padded_runner(self, *, confidence: bool = False, lr_check: bool = False, iters: Optional[int] = None
                      ) -> Callable[..., Tuple[torch.Tensor, Optional[torch.Tensor]]]:
        """The network step alone, for :func:`monsterpp.inference.steps.run_network`: ``runner(left, right, init) ->
        (disparity, confidence or None)`` on padded ``(B, 3, H, W)`` arrays as
        :func:`~monsterpp.inference.steps.prepare_pair` makes them for this predictor's runtime (tensors on the
        model's device for eager PyTorch, numpy for a graph runtime; no padding, no lock, no eval mode or
        no-grad of its own: the caller's)."""
        self._check_open()
        return self._runner(self._plan(iters, None, None), confidence or lr_check, lr_check, False, [])

    def _runner(self, plan: _Plan, confidence: bool, lr_check: bool, mono: bool, passes: List[PassStats]):
        def runner(left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor]):
            plan.started = time.perf_counter()
            out, conf, prior, stats = self._pass(left, right, init, confidence, plan)
            passes.append(stats)
            if lr_check:
                conf = conf * self._lr_factor(left, right, out, _Plan(stats.kinds, plan.iters))
            if mono:
                out = _mono_maps(self.model, left, out, prior)
            return out, conf

        return runner

    def _pass(self, left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor], confidence: bool,
              plan: _Plan) -> Tuple[torch.Tensor, Optional[torch.Tensor], Optional[torch.Tensor], PassStats]:
        """``begin`` -> the planned steps -> ``finish`` on a padded batch: ``(disparity, confidence, the
        prior's map or None, stats)``."""
        stages, stats = self.stages, PassStats()
        t0 = time.perf_counter()
        if stages.fused:  # one unrolled graph: the whole pass is one call
            out, conf = stages.run(left, right, init, confidence, plan.iters)
            stats.begin, stats.kinds = self._timed("fused", t0), plan.kinds
            return out, conf, None, stats
        sync = _synchroniser(left) if plan.budget is not None else (lambda: None)
        state = stages.begin(left, right, init, confidence)
        sync()
        stats.begin = self._timed("begin", t0)
        kinds = plan.kinds
        n_stereo = next((i for i, k in enumerate(kinds) if k != "stereo"), len(kinds))
        tail = kinds[n_stereo:]
        ran: List[str] = []
        for i, kind in enumerate(kinds):
            if i < n_stereo and self._stop_early(plan, state, i, tail):
                continue
            t = time.perf_counter()
            stages.step(state, kind)
            sync()
            stats.step_times.append(self._timed(kind, t))
            ran.append(kind)
        t = time.perf_counter()
        out, conf = stages.finish(state)
        sync()
        stats.finish = self._timed("finish", t)
        stats.kinds = tuple(ran)
        return out, conf, stages.prior(state), stats

    def _stop_early(self, plan: _Plan, state: Any, i: int, tail: Tuple[str, ...]) -> bool:
        """Whether stereo step ``i`` is left out: the last update fell below ``until``, or what is left of the
        time budget does not fit this step, the schedule's mutual steps and ``finish``."""
        if plan.until is not None and i > 0 and self.stages.update_size(state) < plan.until:
            return True
        if plan.budget is not None:
            elapsed = time.perf_counter() - plan.started
            need = self._estimate("stereo") + sum(self._estimate(k) for k in tail) + self._estimate("finish")
            return elapsed + need > plan.budget
        return False

    def _timed(self, kind: str, t0: float) -> float:
        dt = time.perf_counter() - t0
        old = self._times.get(kind)
        self._times[kind] = dt if old is None else 0.5 * (old + dt)  # follows load changes within a few calls
        return dt

    def _estimate(self, kind: str) -> float:
        if kind in self._times:
            return self._times[kind]
        unit = self._times.get("stereo")
        if unit is None:  # nothing measured yet: the first stereo step runs and is timed
            return 0.0
        return unit * _PRIOR_COST.get(kind, 1.0)

    def _lr_factor(self, left: Any, right: Any, disp: Any, plan: _Plan) -> Any:
        """Left-right consistency of ``disp`` against the right-view disparity, which the model gives for the
        mirrored pair with the views swapped (the mirrored right view is then a left view), with the steps
        the first pass ran (``plan``)."""
        from monsterpp.models.confidence import left_right_consistency

        flipped, _, _, _ = self._pass(_mirror(right), _mirror(left), None, False, plan)
        return left_right_consistency(disp, _mirror(flipped))


def check_anytime(model: Any, *, until: Optional[float] = None, time_budget: Optional[float] = None) -> None:
    """Refuse ``until`` / ``time_budget`` (those given) for a model that runs a fixed schedule, in one line,
    before any pair is read (a call would refuse them too, pair by pair)."""
    given = [n for n, v in (("until", until), ("time_budget", time_budget)) if v is not None]
    if given and not getattr(model, "iterations_at_run_time", False):
        names = " and ".join(f"`{n}`" for n in given)
        raise InputError(f"{names} {'apply' if len(given) > 1 else 'applies'} to models whose iterations are chosen "
                         f"at run time (MonSter++); {type(model).__name__} runs a fixed schedule")


def split_iters(model: Any, iters: Optional[int]) -> Tuple[Optional[int], Optional[int]]:
    """``(at construction, per call)`` of a run's iteration count: the models that declare
    ``iterations_at_run_time`` take it per call (one predictor and one set of graphs serve every count), a
    fixed schedule (RT-MonSter++, plug-ins) takes it when the predictor is built."""
    return (None, iters) if getattr(model, "iterations_at_run_time", False) else (iters, None)


def _mono_maps(model: torch.nn.Module, left: Any, disp: Any, prior: Optional[Any]) -> Any:
    """``(B, 3, H, W)``: the disparity, the prior's map aligned to it and the prior's map (one array, so that
    row strips blend the three alike); tensors or numpy arrays as ``disp`` is. The prior runs once more,
    in eager PyTorch, where ``begin`` kept no map (the unrolled graph returns none)."""
    from monsterpp.models.common import normalize_image
    from monsterpp.mono import align_scale_shift

    if prior is None:
        view = left if is_tensor(left) else torch.from_numpy(np.ascontiguousarray(left))
        with eval_mode(model), torch.inference_mode():
            prior = model.mono.depth(normalize_image(view.to(model_device(model))))
            # The models resize the prior's map to the input the same way before aligning it.
            prior = F.interpolate(prior, size=view.shape[-2:], mode="bilinear", align_corners=False)
        if not is_tensor(disp):
            prior = prior.float().cpu().numpy()
    if is_tensor(disp):
        prior = prior.to(disp.device, torch.float32)
        return torch.cat((disp.float(), align_scale_shift(prior, disp.float()), prior), 1)
    prior = np.asarray(prior, dtype=np.float32)
    return np.concatenate((disp.astype(np.float32), align_scale_shift(prior, disp), prior), 1)


def _mirror(a: Any) -> Any:
    """``a`` mirrored left to right (its last axis), a tensor or a numpy array."""
    return a.flip(-1) if is_tensor(a) else np.ascontiguousarray(a[..., ::-1])


def _synchroniser(array: Any):
    """What waits for the device's queued work before a step is timed (a CUDA tensor's only)."""
    if is_tensor(array) and array.device.type == "cuda":
        return torch.cuda.synchronize
    return lambda: None


def _runtime(runtime: Any, threads: Optional[int], weights_file: Optional[str]) -> Any:
    """The runtime object of a name or an object; a name gets ``threads`` and the weights file."""
    if isinstance(runtime, str) or runtime is None:
        from monsterpp.runtimes import RUNTIMES, make_runtime

        cls = RUNTIMES.get("torch" if runtime is None else runtime)  # an unknown name: one line, the known ones
        options: Dict[str, Any] = {"threads": threads}
        if cls.exported and weights_file is not None:
            options["weights_file"] = weights_file
        return make_runtime(cls.name, **options)
    if threads is not None:
        raise InputError("`threads` goes to the runtime object itself when one is passed")
    return runtime
