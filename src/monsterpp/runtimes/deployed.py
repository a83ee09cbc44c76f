"""A cached graph run with numpy and the runtime's package only: the deployment path, without torch.

::

    from monsterpp.runtimes.deployed import DeployedModel
    model = DeployedModel("~/.cache/huggingface/monsterpp/runtimes/rt-vits-384x1248-it4-...", runtime="openvino")
    disp = model.predict(left_rgb, right_rgb)          # uint8 (H, W, 3) views -> float32 (H, W) disparity

:class:`DeployedModel` opens one cache entry (:mod:`monsterpp.runtimes.cache`; ``monsterpp cache list``
shows them), checks its files against their manifest, and does what :func:`monsterpp.inference.predict`
does around the network: the same padding (to multiples of 32, centred, replicated edges, as
:class:`monsterpp.inference.InputPadder`), the same crop, float32 ``(H, W)`` out (and the confidence,
for an entry exported with one). A fixed-shape entry takes only images that pad to its size, and says
so otherwise; a dynamic-shape entry takes any size. Nothing here imports torch or PIL.
"""

from __future__ import annotations

import os
from typing import Optional, Tuple, Union

import numpy as np

from monsterpp.errors import InputError

from .cache import CacheEntry
from .sessions import open_session

__all__ = ["DeployedModel", "pad_amounts"]


def pad_amounts(height: int, width: int, divis_by: int = 32) -> Tuple[int, int, int, int]:
    """``(left, right, top, bottom)`` padding of :class:`monsterpp.inference.InputPadder`."""
    pad_h, pad_w = (-height) % divis_by, (-width) % divis_by
    return pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2


class DeployedModel:
    """One cache entry in ``runtime`` (``"openvino"`` or ``"onnxruntime"``) at ``precision``, on ``threads``
    CPU threads. ``entry``: the entry's folder. Raises
    :class:`~monsterpp.runtimes.cache.CacheCorruptError` for a damaged entry, one line naming the
    package for a missing runtime."""

    def __init__(self, entry: Union[str, "os.PathLike[str]"], runtime: str = "openvino", precision: str = "fp32",
                 threads: Optional[int] = None) -> None:
        if runtime not in ("openvino", "onnxruntime"):
            raise InputError(f"`runtime` must be openvino or onnxruntime for a deployed graph, got {runtime!r}")
        if precision not in ("fp32", "bf16", "int8") or (runtime == "onnxruntime" and precision != "fp32"):
            raise InputError(f"`runtime` {runtime} does not run `precision` {precision}")
        self.entry = CacheEntry.open(os.path.expanduser(os.fspath(entry)))
        self.key = self.entry.key
        self.runtime, self.precision = runtime, precision
        self.session = open_session(self.entry, runtime, precision, threads)

    def predict(self, left: np.ndarray, right: np.ndarray, init_disp: Optional[np.ndarray] = None
                ) -> Union[np.ndarray, Tuple[np.ndarray, np.ndarray]]:
        """Disparity ``(H, W)`` float32 of a rectified pair of uint8 ``(H, W, 3)`` RGB views (with a
        confidence output: ``(disparity, confidence)``). ``init_disp`` ``(H, W)``: the warm start of an
        entry exported with one (and only there)."""
        for name, img in (("left", left), ("right", right)):
            if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise InputError(f"{name} image must be a uint8 RGB array of shape (H, W, 3), got "
                                 f"{getattr(img, 'dtype', type(img).__name__)} of shape {getattr(img, 'shape', '?')}")
        if left.shape != right.shape:
            raise InputError(f"left and right images differ in size: {left.shape[:2]} and {right.shape[:2]}")
        h, w = left.shape[:2]
        pl, pr, pt, pb = pad_amounts(h, w)
        ph, pw = h + pt + pb, w + pl + pr
        if self.key.shape is not None and (ph, pw) != tuple(self.key.shape):
            raise InputError(f"this cache entry was exported for a padded size of {self.key.shape[0]}x{self.key.shape[1]} "
                             f"(HxW); these images are {h}x{w}, padded {ph}x{pw}: export one for their size "
                             "(any runtime run with torch does) or use a dynamic-shape entry")
        warm = "init_disp" in self.session.inputs
        if warm != (init_disp is not None):
            raise InputError("this entry was exported with a warm-start input: pass `init_disp`" if warm else
                             "this entry was exported without a warm-start input: `init_disp` does not apply")

        def pad(a: np.ndarray) -> np.ndarray:
            return np.pad(a, ((0, 0), (0, 0), (pt, pb), (pl, pr)), mode="edge")

        feeds = {"left": pad(left.transpose(2, 0, 1)[None].astype(np.float32)),
                 "right": pad(right.transpose(2, 0, 1)[None].astype(np.float32))}
        if warm:
            d = np.asarray(init_disp, dtype=np.float32)
            if d.shape != (h, w) or not np.isfinite(d).all():
                raise InputError(f"init_disp must be a finite (H, W) = ({h}, {w}) disparity, got shape {d.shape}")
            feeds["init_disp"] = pad(d[None, None])
        out = self.session.run(feeds)
        crop = (0, 0, slice(pt, pt + h), slice(pl, pl + w))
        disp = np.ascontiguousarray(out["disparity"][crop], dtype=np.float32)
        if "confidence" in out:
            return disp, np.ascontiguousarray(out["confidence"][crop], dtype=np.float32)
        return disp
