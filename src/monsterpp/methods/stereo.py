"""Stereo methods: a MonSter++ checkpoint, and OpenCV's semi-global block matching as a baseline."""

from __future__ import annotations

import math
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np

from monsterpp.core.errors import InputError, MonsterError

from .base import Method

__all__ = ["ModelPredictor", "SGBMPredictor"]


class ModelPredictor(Method):
    """A MonSter++ / RT-MonSter++ checkpoint as a stereo predictor (:func:`monsterpp.load_model`, then each pair
    through :func:`monsterpp.inference.oneshot.predict`: padding to a multiple of 32, centred and replicated).

    ``weights``: a file or a registered name (downloaded on first use). ``loader``: the function that
    loads it (default :func:`monsterpp.load_model`; tests pass a fake). ``precision``, ``runtime``: as in
    :func:`monsterpp.inference.oneshot.predict` (a runtime name or object; ``torch`` by default)."""

    def __init__(self, weights: str, device: Any = "cpu", iters: Optional[int] = None,
                 max_disp: Optional[int] = None, *, loader: Optional[Callable[..., Any]] = None,
                 precision: str = "fp32", runtime: Any = "torch") -> None:
        if loader is None:
            from monsterpp.models.factory import load_model as loader
        self.device, self.iters, self.max_disp = device, iters, max_disp
        self.precision, self.runtime = precision, runtime
        self.model = loader(weights, device=device, max_disp=max_disp)

    @classmethod
    def from_options(cls, options: Dict[str, Any]) -> "ModelPredictor":
        if not options.get("weights"):
            raise InputError("`method` model needs `weights` PATH or a registered name such as default or "
                             "Mix_all_large (or use `method` sgbm, which needs none)")
        return cls(options["weights"], options.get("device") or "cpu", options.get("iters"),
                   options.get("max_disp"), loader=options.get("loader"), precision=options.get("precision") or "fp32",
                   runtime=options.get("runtime") or "torch")

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        from monsterpp.inference.oneshot import predict

        return predict(self.model, left, right, iters=self.iters, max_disp=self.max_disp, device=self.device,
                       precision=self.precision, runtime=self.runtime)


class SGBMPredictor(Method):
    """OpenCV semi-global block matching (``cv2.StereoSGBM``, 3-way mode) as a baseline.

    Search range: ``num_disparities`` when given (``max_disp``), else the sample's calibration
    ``ndisp`` (Middlebury / ETH3D ``calib.txt``, passed by :func:`monsterpp.eval.evaluate.evaluate` as
    ``ndisp=``), else 192; rounded up to a multiple of 16 (an OpenCV requirement).

    ``pad_left`` (default): both views are padded on the left by the search range (replicated edge)
    before matching and the result cropped back, as classical pipelines do. OpenCV cannot search the
    first ``numDisparities`` columns and marks them invalid; without the padding a 192-px range
    leaves a 192-px band of a 741-px Middlebury image without any estimate. Pixels SGBM rejects
    (uniqueness, left-right check, speckles) come back as ``inf`` = no estimate.
    """

    uses_ndisp = True
    DEFAULT_RANGE = 192

    def __init__(self, num_disparities: Optional[int] = None, block_size: int = 5, pad_left: bool = True) -> None:
        try:
            import cv2
        except ImportError:
            raise MonsterError("`method` sgbm needs OpenCV: pip install 'monsterpp[eval]' "
                               "(opencv-python-headless)") from None
        self._cv2 = cv2
        self.num_disparities = None if num_disparities is None else self._round16(num_disparities)
        self.block_size, self.pad_left = block_size, pad_left
        self._matchers: Dict[int, Any] = {}

    @classmethod
    def from_options(cls, options: Dict[str, Any]) -> "SGBMPredictor":
        return cls(options.get("max_disp"))

    @staticmethod
    def _round16(n: int) -> int:
        return int(math.ceil(max(int(n), 16) / 16.0) * 16)

    def matcher(self, n: int) -> Any:
        """The ``cv2.StereoSGBM`` for a search range of ``n`` (a multiple of 16), built once."""
        if n not in self._matchers:
            bs = self.block_size
            self._matchers[n] = self._cv2.StereoSGBM_create(
                minDisparity=0, numDisparities=n, blockSize=bs,
                P1=8 * 3 * bs * bs, P2=32 * 3 * bs * bs, disp12MaxDiff=1, uniquenessRatio=10,
                speckleWindowSize=100, speckleRange=2, mode=self._cv2.STEREO_SGBM_MODE_SGBM_3WAY)
        return self._matchers[n]

    def __call__(self, left: np.ndarray, right: np.ndarray, ndisp: Optional[int] = None) -> np.ndarray:
        cv2 = self._cv2
        n = self.num_disparities or (self._round16(ndisp) if ndisp else self.DEFAULT_RANGE)
        views = [cv2.cvtColor(left, cv2.COLOR_RGB2BGR), cv2.cvtColor(right, cv2.COLOR_RGB2BGR)]
        if self.pad_left:
            views = [cv2.copyMakeBorder(v, 0, 0, n, 0, cv2.BORDER_REPLICATE) for v in views]
        raw = self.matcher(n).compute(views[0], views[1])
        if self.pad_left:
            raw = raw[:, n:]
        disp = raw.astype(np.float32) / 16.0  # fixed point with 4 fractional bits
        disp[raw < 0] = np.inf  # (minDisparity - 1) * 16 marks rejected pixels
        return disp

    def right_view(self, left: np.ndarray, right: np.ndarray, ndisp: Optional[int] = None) -> np.ndarray:
        """The right view's disparity (positive: a right pixel ``x`` matches left ``x + d``), by matching the
        mirrored views (the right one as the reference); ``inf`` where rejected."""
        disp = self(np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1]), ndisp)
        return np.ascontiguousarray(disp[:, ::-1])

    def proxies(self, left: np.ndarray, right: np.ndarray, min_confidence: float = 0.5,
                ndisp: Optional[int] = None) -> Tuple[np.ndarray, np.ndarray]:
        """Sparse pseudo-labels for adaptation without labels: ``(disparity, confidence)``, both float32
        ``(H, W)``. The left view's matches are checked against the right view's
        (:func:`monsterpp.models.confidence.left_right_consistency`: ``exp(-|d_left - d_right|)``, 0 where the
        match leaves the image or either side rejected the pixel); the disparity is NaN where the confidence
        is below ``min_confidence`` (0.5: the two views agree within 0.69 px)."""
        from monsterpp.models.confidence import left_right_consistency

        if not 0.0 <= min_confidence <= 1.0:
            raise InputError(f"min_confidence must be within [0, 1], got {min_confidence}")
        dl, dr = self(left, right, ndisp), self.right_view(left, right, ndisp)
        rejected = ~np.isfinite(dl)
        conf = left_right_consistency(np.where(rejected, 0.0, dl)[None, None],
                                      np.where(np.isfinite(dr), dr, -1e4)[None, None])[0, 0].astype(np.float32)
        conf[rejected] = 0.0
        return np.where(conf >= max(min_confidence, 1e-6), dl, np.nan).astype(np.float32), conf
