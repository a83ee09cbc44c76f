"""Exported graphs run with numpy and the runtime's package only: the deployment path, without torch.

::

    from monsterpp.runtimes.deployed import DeployedModel
    model = DeployedModel("~/.cache/huggingface/monsterpp/runtimes/monster-vitt-256x512-staged-...", runtime="openvino")
    disp = model.predict(left_rgb, right_rgb, iters=4)   # uint8 (H, W, 3) views -> float32 (H, W) disparity

:class:`DeployedModel` opens a cache entry (:mod:`monsterpp.runtimes.cache`; ``monsterpp cache list``
shows them; its files are checked against their manifest) or a folder of stage graphs written by
``monsterpp export --staged DIR``, and does what :class:`monsterpp.Predictor` does around the network:
the same padding and crop (:class:`~monsterpp.runtimes.padding.InputPadder`, the one the predictor's
steps use: to multiples of 32, centred, replicated edges), float32 ``(H, W)`` out (and the confidence,
for graphs exported with one). Stage graphs run the refinement loop here (:mod:`monsterpp.runtimes.staged`), so ``iters`` is chosen per call; an
unrolled graph has its count built in. A fixed-shape export takes only images that pad to its size,
and says so otherwise; a dynamic-shape entry takes any size. Nothing here imports torch or PIL.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Tuple, Union

import numpy as np

from monsterpp.core.errors import InputError

from .base import RUNTIMES
from .cache import CacheEntry
from .padding import InputPadder, views_differ
from .sessions import artefact_for, open_graph, open_session
from .staged import STAGES_MANIFEST, StageGraphs, read_stages

__all__ = ["DeployedModel"]


def _graph_runtimes() -> list:
    return [n for n in RUNTIMES.names() if RUNTIMES.get(n).exported]


class DeployedModel:
    """A cache entry or a staged export folder (``path``) in ``runtime`` (a graph runtime of
    :data:`~monsterpp.runtimes.RUNTIMES`) at ``precision``, on ``threads`` CPU threads. Raises
    :class:`~monsterpp.runtimes.cache.CacheCorruptError` for a damaged entry, one line naming the package
    for a missing runtime."""

    def __init__(self, path: Union[str, "os.PathLike[str]"], runtime: str = "openvino", precision: str = "fp32",
                 threads: Optional[int] = None) -> None:
        graph_runtimes = _graph_runtimes()
        if runtime not in graph_runtimes:
            raise InputError(f"`runtime` must be {' or '.join(graph_runtimes)} for a deployed graph, got {runtime!r}")
        RUNTIMES.get(runtime).check_precision(precision)
        folder = Path(os.path.expanduser(os.fspath(path)))
        self.runtime, self.precision = runtime, precision
        self.stages: Optional[StageGraphs] = None
        self.session = None
        if (folder / STAGES_MANIFEST).is_file() and not (folder / "key.json").is_file():
            # `monsterpp export --staged DIR`: the ONNX stage graphs and stages.json (OpenVINO reads ONNX too).
            manifest = read_stages(folder)
            self.shape: Optional[Tuple[int, int]] = tuple(manifest["shape"])
            self.stages = StageGraphs(manifest, lambda g, repeated: open_graph(folder / f"{g}.onnx", runtime, precision,
                                                                               threads, repeated=repeated))
        else:
            self.entry = CacheEntry.open(folder)
            self.shape = self.entry.key.shape
            name = artefact_for(runtime, precision)
            verified = self.entry.verify(name)
            if (self.entry.artefact(name) / STAGES_MANIFEST).is_file():
                manifest = read_stages(self.entry.artefact(name))
                self.stages = StageGraphs(manifest, lambda g, repeated: open_session(self.entry, runtime, precision,
                                                                                     threads, g, verified, repeated))
            else:
                self.session = open_session(self.entry, runtime, precision, threads, verified=verified)
        if self.stages is not None:
            self.stages.open_all()
            self.inputs = self.stages.inputs
        else:
            self.inputs = self.session.inputs

    def predict(self, left: np.ndarray, right: np.ndarray, init_disp: Optional[np.ndarray] = None,
                iters: Optional[int] = None) -> Union[np.ndarray, Tuple[np.ndarray, np.ndarray]]:
        """Disparity ``(H, W)`` float32 of a rectified pair of uint8 ``(H, W, 3)`` RGB views (with a
        confidence output: ``(disparity, confidence)``). ``init_disp`` ``(H, W)``: the warm start of a
        graph exported with one (and only there). ``iters``: refinement steps, for stage graphs of a model
        whose count is chosen at run time (``None``: the model's default)."""
        for name, img in (("left", left), ("right", right)):
            if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise InputError(f"{name} image must be a uint8 RGB array of shape (H, W, 3), got "
                                 f"{getattr(img, 'dtype', type(img).__name__)} of shape {getattr(img, 'shape', '?')}")
        if left.shape != right.shape:
            raise views_differ(*(f"{v.shape[0]}x{v.shape[1]} (HxW)" for v in (left, right)))
        if iters is not None and self.stages is None:
            raise InputError("this graph has its iteration count built in; `iters` needs stage graphs "
                             "(monsterpp export --staged)")
        kinds = self.stages.kinds(iters) if self.stages is not None else ()
        h, w = left.shape[:2]
        padder = InputPadder((h, w))
        ph, pw = padder.padded_shape
        if self.shape is not None and (ph, pw) != tuple(self.shape):
            raise InputError(f"these graphs were exported for a padded size of {self.shape[0]}x{self.shape[1]} "
                             f"(HxW); these images are {h}x{w}, padded {ph}x{pw}: export them for this size "
                             "(any runtime run with torch does) or use a dynamic-shape entry")
        warm = "init_disp" in self.inputs
        if warm != (init_disp is not None):
            raise InputError("these graphs were exported with a warm-start input: pass `init_disp`" if warm else
                             "these graphs were exported without a warm-start input: `init_disp` does not apply")
        views = [img.transpose(2, 0, 1)[None].astype(np.float32) for img in (left, right)]
        feeds = dict(zip(("left", "right"), padder.pad_tensors(*views)))
        if warm:
            d = np.asarray(init_disp, dtype=np.float32)
            if d.shape != (h, w) or not np.isfinite(d).all():
                raise InputError(f"init_disp must be a finite (H, W) = ({h}, {w}) disparity, got shape {d.shape}")
            (feeds["init_disp"],) = padder.pad_tensors(d[None, None])
        out = self.stages.run(feeds, kinds) if self.stages is not None else self.session.run(feeds)
        disp = np.ascontiguousarray(padder.unpad(out["disparity"])[0, 0], dtype=np.float32)
        if "confidence" in out:
            return disp, np.ascontiguousarray(padder.unpad(out["confidence"])[0, 0], dtype=np.float32)
        return disp
