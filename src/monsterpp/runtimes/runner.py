"""The network step of :func:`monsterpp.inference.predict` on a cached graph (:class:`GraphRunner`).

``runner(left, right, init) -> (disparity, confidence or None)`` on padded ``(B, 3, H, W)`` tensors, as
:class:`monsterpp.inference.TorchRunner`: the graph of the right key (weights, iterations, ``max_disp``,
padded size, confidence output, warm-start input) is exported into the cache on first use
(:func:`monsterpp.runtimes.build.ensure_artefact`) and opened once per process (a small table of open
sessions), so a video or an evaluation opens it once for all its frames. Batches run item by item
through the batch-1 graph. ``lr_check`` runs the mirrored, swapped pair through the disparity-only
graph and multiplies the confidence by :func:`monsterpp.models.confidence.left_right_consistency`.
"""

from __future__ import annotations

import collections
import logging
from typing import Any, Optional, Tuple

import numpy as np
import torch

from monsterpp.errors import InputError

from .build import cache_key, ensure_artefact, weights_id
from .sessions import Session, open_session

__all__ = ["GraphRunner", "open_sessions", "close_sessions", "openvino_extra_bytes"]

log = logging.getLogger("monsterpp")

_MAX_OPEN = 4
_SESSIONS: "collections.OrderedDict[Tuple[Any, ...], Session]" = collections.OrderedDict()


def open_sessions() -> int:
    """How many graph sessions this process keeps open."""
    return len(_SESSIONS)


def close_sessions() -> None:
    """Close every open session (they are reopened from the cache on next use)."""
    _SESSIONS.clear()


#: What OpenVINO's CPU plugin keeps per unrolled GRU iteration of the accuracy model's graph (measured on
#: MonSter++ ViT-S at 96x320 and 192x640, 2 and 8 iterations, OpenVINO 2026.5: docs, deployment, "Memory").
OPENVINO_BYTES_PER_ITERATION = 16 * 2 ** 20
OPENVINO_BYTES_PER_PIXEL_ITERATION = 800


def openvino_extra_bytes(iters: int, height: int, width: int) -> int:
    """The estimated memory OpenVINO needs beyond eager PyTorch's for the accuracy model's graph."""
    return int(iters * (OPENVINO_BYTES_PER_ITERATION + OPENVINO_BYTES_PER_PIXEL_ITERATION * height * width))


def _warn_openvino_memory(model: torch.nn.Module, key: Any, shape: Tuple[int, int]) -> None:
    from monsterpp.tiling import estimate_bytes

    h, w = shape
    eager = estimate_bytes(model, h, w)
    extra = openvino_extra_bytes(key.iters, h, w)
    if extra > eager:  # more than twice eager's peak
        log.warning("OpenVINO keeps every unrolled iteration's working memory of this graph: about %.1f GiB for "
                    "%d iterations at %dx%d against %.1f GiB in eager PyTorch; `runtime` torch needs far less "
                    "(docs: deployment, memory)", (eager + extra) / 2 ** 30, key.iters, h, w,
                    eager / 2 ** 30)


class GraphRunner:
    """The graph runtime ``runtime`` (:class:`~monsterpp.runtimes.base.GraphRuntime`) running ``model``'s
    exported graph; the arguments are :class:`monsterpp.inference.TorchRunner`'s and ``precision``."""

    def __init__(self, runtime: Any, model: torch.nn.Module, *, iters: Optional[int] = None,
                 max_disp: Optional[int] = None, confidence: bool = False, lr_check: bool = False,
                 precision: str = "fp32") -> None:
        if confidence and not getattr(model, "supports_confidence", False):
            raise InputError(f"{type(model).__name__} does not compute a confidence")
        self.runtime, self.model = runtime, model
        self.iters, self.max_disp, self.precision = iters, max_disp, precision
        self.confidence, self.lr_check = confidence or lr_check, lr_check
        self.weights = weights_id(model, runtime.weights_file, runtime.cache_dir)

    def session(self, shape: Tuple[int, int], *, confidence: bool, warm_start: bool) -> Session:
        """The open session of the graph for a padded ``shape`` (exported and compiled if need be)."""
        key = cache_key(self.model, self.weights, None if self.runtime.dynamic_shape else shape, iters=self.iters,
                        max_disp=self.max_disp, confidence=confidence, warm_start=warm_start)
        memo = (self.runtime.cache_dir, key, self.runtime.name, self.precision, self.runtime.threads)
        sess = _SESSIONS.get(memo)
        if sess is not None:
            _SESSIONS.move_to_end(memo)
            return sess
        if self.runtime.name == "openvino" and key.variant == "monster":
            _warn_openvino_memory(self.model, key, shape)
        entry = ensure_artefact(self.model, key, self.runtime.name, self.precision, self.runtime.cache_dir,
                                self.runtime.calibration_pairs)
        sess = open_session(entry, self.runtime.name, self.precision, self.runtime.threads)
        _SESSIONS[memo] = sess
        while len(_SESSIONS) > _MAX_OPEN:
            _SESSIONS.popitem(last=False)
        return sess

    def _run(self, left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor], confidence: bool
             ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        b, _, h, w = left.shape
        sess = self.session((h, w), confidence=confidence, warm_start=init is not None)
        disps, confs = [], []
        for i in range(b):
            feeds = {"left": left[i:i + 1].float().cpu().numpy(), "right": right[i:i + 1].float().cpu().numpy()}
            if init is not None:
                feeds["init_disp"] = init[i:i + 1].float().cpu().numpy()
            out = sess.run(feeds)
            disps.append(out["disparity"])
            if confidence:
                confs.append(out["confidence"])
        disp = torch.from_numpy(np.concatenate(disps)).to(left.device)
        conf = torch.from_numpy(np.concatenate(confs)).to(left.device) if confidence else None
        return disp, conf

    def __call__(self, left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor]
                 ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        disp, conf = self._run(left, right, init, self.confidence)
        if self.lr_check:
            from monsterpp.models.confidence import left_right_consistency

            flipped, _ = self._run(right.flip(-1), left.flip(-1), None, False)
            conf = conf * left_right_consistency(disp, flipped.flip(-1))
        return disp, conf
