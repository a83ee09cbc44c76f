"""Confidence, depth, point-cloud and raw-camera outputs of a ``predict`` run over files.

:class:`ExtraOptions` says what to write; :meth:`PredictExtras.from_options` returns ``None`` when it
asks for nothing, so the run then writes the disparity only. Otherwise :meth:`PredictExtras.run`
handles one pair: (rectify) -> (preflight) -> model -> extra files, and returns the disparity that is
written as usual (``NAME.pfm``, ``NAME.png``, ``NAME_color.png``). Preflight warnings go to the
``monsterpp`` logger.

Extra files, beside the disparity (``NAME`` = the output name of the pair):

==========================  ====================================================================
``NAME_conf.png`` / ``.pfm``  confidence, 16-bit ``round(c * 65535)`` / float32 in [0, 1] (``--confidence``)
``NAME_depth.pfm``           depth in metres, float32, 0 = invalid (with a calibration)
``NAME_depth.png``           depth in millimetres, 16-bit, 0 = invalid or beyond 65.535 m
``NAME.ply``                 binary little-endian PLY, x y z (m, OpenCV camera frame) + RGB (``--no-ply`` skips)
``NAME_rect_left/right.png`` the rectified views (``--rectify``)
``NAME_orig.pfm`` / ``.png`` disparity mapped onto the original left image (inf / 0 = invalid; ``--rectify``)
``NAME_depth_orig.*``, ``NAME_conf_orig.*``  depth (original camera's z) and confidence there
``NAME_mono.pfm``            the monocular prior's relative inverse depth, float32 (``--save-mono``)
``NAME_mono_disp.pfm``       that map globally aligned to the disparity, pixels (:mod:`monsterpp.results`)
``NAME_mono_color.png``      the aligned map in the disparity's colours (one scale for both)
==========================  ====================================================================
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, fields
from typing import Any, Dict, Optional, Tuple

import numpy as np

from monsterpp.errors import InputError
from monsterpp.results import StereoResult

__all__ = ["ExtraOptions", "PredictExtras", "write_confidence", "write_depth", "write_mono", "mono_color",
           "depth_valid_mask", "MONO_SUFFIXES"]

log = logging.getLogger("monsterpp")

MAX_DEPTH_PNG_MM = 65535
#: What ``save_mono`` writes beside the disparity (``NAME`` + suffix).
MONO_SUFFIXES = ("_mono.pfm", "_mono_disp.pfm", "_mono_color.png")


@dataclass(frozen=True)
class ExtraOptions:
    """What a ``predict`` run writes beside the disparity (module docstring); the defaults write nothing.

    Field names are the ``monsterpp predict`` options' (``focal`` is ``--focal``, ``no_ply`` is
    ``--no-ply``), and errors name them in backticks.

    * ``confidence``: write ``NAME_conf.png/.pfm``; ``lr_check``: multiply it by a left-right check
      (a second forward pass).
    * ``calib``: calibration file of the rectified pair (Middlebury ``calib.txt``, KITTI, OpenCV
      YAML/XML/JSON), ``calib_unit`` its baseline's unit; or ``focal`` (px), ``baseline`` (m) and
      ``doffs`` (px): depth and point-cloud outputs.
    * ``max_depth`` (m), ``min_confidence``: drop depth and points beyond / below; ``no_ply``: no
      point cloud.
    * ``rectify``: OpenCV calibration of raw cameras (rectify first, outputs also mapped back onto the
      original left image), ``rectify_alpha`` its free scaling; ``preflight`` / ``no_preflight``: run
      or skip the pair checks (``rectify`` runs them unless ``no_preflight``).
    * ``save_mono``: write the monocular branch's maps (in the rectified frame with ``rectify``).
    """

    confidence: bool = False
    lr_check: bool = False
    calib: Optional[str] = None
    calib_unit: Optional[str] = None
    focal: Optional[float] = None
    baseline: Optional[float] = None
    doffs: Optional[float] = None
    max_depth: Optional[float] = None
    min_confidence: Optional[float] = None
    no_ply: bool = False
    rectify: Optional[str] = None
    rectify_alpha: Optional[float] = None
    preflight: bool = False
    no_preflight: bool = False
    save_mono: bool = False

    @property
    def requested(self) -> bool:
        """Whether any field differs from its default (else ``predict`` writes the disparity only)."""
        return any(getattr(self, f.name) not in (None, False) for f in fields(self))


class PredictExtras:
    """One ``predict`` run's extra work (module docstring). Build with :meth:`from_options`."""

    def __init__(self, options: ExtraOptions) -> None:
        from monsterpp.data.calib import calibration_from_focal_baseline, read_stereo_calibration

        self.options = args = options
        if args.preflight and args.no_preflight:
            raise InputError("`preflight` and `no_preflight` contradict each other; give one")
        manual = args.focal is not None or args.baseline is not None or args.doffs is not None
        if manual and (args.focal is None or args.baseline is None):
            raise InputError("`focal` and `baseline` go together (and `doffs` needs them): give both, or `calib` FILE")
        given = [f for f, on in (("`calib`", args.calib), ("`focal`/`baseline`", manual), ("`rectify`", args.rectify))
                 if on]
        if len(given) > 1:
            raise InputError(f"{' and '.join(given)} both give the geometry; give one (`rectify`'s calibration "
                             "already holds the rectified one)")
        self.calib = None
        self.raw = None
        if args.calib:
            self.calib = read_stereo_calibration(args.calib, unit=args.calib_unit)
            if not self.calib.has_rectified:
                raise InputError(f"{args.calib} holds raw camera parameters (K1, D1, K2, D2, R, T) but no rectified "
                                 "projections (P1/P2 or Q): pass it as `rectify` to rectify the pair first")
        elif manual:
            self.calib = calibration_from_focal_baseline(args.focal, args.baseline, args.doffs or 0.0)
        elif args.rectify:
            self.raw = read_stereo_calibration(args.rectify, unit=args.calib_unit)
            if not self.raw.has_raw:
                raise InputError(f"{args.rectify} has no raw cameras (K1, D1, K2, D2, R, T); for an already "
                                 "rectified pair pass it as `calib`")
        elif args.calib_unit:
            raise InputError("`calib_unit` applies to `calib` or `rectify` files")
        if args.rectify_alpha is not None and not args.rectify:
            raise InputError("`rectify_alpha` applies to `rectify` CALIB")
        self.geometry = self.calib is not None or self.raw is not None
        for flag, value in (("`max_depth`", args.max_depth), ("`min_confidence`", args.min_confidence),
                            ("`no_ply`", args.no_ply or None)):
            if value is not None and not self.geometry:
                raise InputError(f"{flag} applies to depth and point clouds: it needs `calib` FILE, "
                                 "`focal`/`baseline` or `rectify` CALIB")
        self.need_conf = bool(args.confidence or args.lr_check or args.min_confidence is not None)
        self.preflight = bool(args.preflight or (args.rectify and not args.no_preflight))
        self._rectifiers: Dict[Tuple[int, int], Any] = {}
        self.max_disp: Optional[int] = None
        self.model: Any = None

    @classmethod
    def from_options(cls, options: ExtraOptions) -> Optional["PredictExtras"]:
        """``None`` when ``options`` asks for nothing (``predict`` then writes the disparity only)."""
        return cls(options) if options.requested else None

    @property
    def suffixes(self) -> Tuple[str, ...]:
        """File-name suffixes this run may write (for the check that no input gets overwritten)."""
        out = ["_conf.png", "_conf.pfm"] if self.need_conf else []
        if self.geometry:
            out += ["_depth.pfm", "_depth.png", ".ply"]
        if self.raw is not None:
            out += ["_rect_left.png", "_rect_right.png", "_orig.pfm", "_orig.png", "_depth_orig.pfm",
                    "_depth_orig.png", "_conf_orig.png", "_conf_orig.pfm"]
        if self.options.save_mono:
            out += list(MONO_SUFFIXES)
        return tuple(out)

    def bind(self, model: Any, max_disp: Optional[int]) -> None:
        """The model to run, and the maximum disparity the preflight range check compares with."""
        self.model = model
        cfg = getattr(model, "config", None)
        self.max_disp = max_disp if max_disp is not None else getattr(cfg, "max_disp", None)

    def _rectifier(self, width: int, height: int) -> Any:
        from monsterpp.camera.rectify import StereoRectifier

        key = (width, height)
        if key not in self._rectifiers:
            self._rectifiers[key] = StereoRectifier(self.raw, width, height,
                                                     alpha=self.options.rectify_alpha or 0.0)
        return self._rectifiers[key]

    def run(self, name: str, left_path: str, right_path: str, stem: str, **predict_kw: Any) -> np.ndarray:
        """Process one pair; writes the extra files under ``stem`` and returns the (rectified-frame) disparity."""
        from monsterpp.data.formats import read_image, write_image
        from monsterpp.inference import predict

        left, right = read_image(left_path), read_image(right_path)
        if left.shape != right.shape:
            raise InputError(f"left and right images differ in size: {left.shape[1]}x{left.shape[0]} vs "
                             f"{right.shape[1]}x{right.shape[0]} (WxH); a stereo pair has two views of the same size")
        os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
        rect = None
        if self.raw is not None:
            rect = self._rectifier(left.shape[1], left.shape[0])
            left, right = rect.rectify(left, right)
            write_image(stem + "_rect_left.png", left)
            write_image(stem + "_rect_right.png", right)
        if self.preflight:
            from monsterpp.camera.preflight import check_pair

            report = check_pair(left, right, max_disp=self.max_disp)
            for issue in report.warnings:
                log.warning("preflight warning: %s: %s", name, issue)
            report.raise_if_unusable(name)
        out = predict(self.model, left, right, confidence=self.need_conf, lr_check=self.options.lr_check,
                      mono=self.options.save_mono, **predict_kw)
        disp, conf = (out.disparity, out.confidence) if isinstance(out, StereoResult) else (out, None)
        if self.options.save_mono:
            write_mono(stem, out)
        if self.options.confidence or self.options.lr_check:
            write_confidence(stem + "_conf", conf)
        calib = self.calib if rect is None else rect.rectified
        if calib is not None:
            calib = calib.for_size(disp.shape[1], disp.shape[0])
            depth = calib.depth(disp)
            keep = depth_valid_mask(depth, conf, self.options.max_depth, self.options.min_confidence)
            if rect is not None:
                keep &= rect.valid_left  # no depth for the black border of the rectified view
            write_depth(stem + "_depth", np.where(keep, depth, 0.0))
            if not self.options.no_ply:
                self._write_ply(stem + ".ply", disp, calib, left, keep, rect)
        if rect is not None:
            from monsterpp.data.formats import write_kitti_disparity, write_pfm

            disp_o = rect.to_original(np.where(rect.valid_left, disp, np.inf))
            write_pfm(stem + "_orig.pfm", disp_o)
            write_kitti_disparity(stem + "_orig.png", np.where(np.isfinite(disp_o), disp_o, 0.0), np.isfinite(disp_o))
            write_depth(stem + "_depth_orig", rect.depth_to_original(np.where(keep, depth, 0.0)))
            if conf is not None and (self.options.confidence or self.options.lr_check):
                write_confidence(stem + "_conf_orig", np.nan_to_num(rect.to_original(conf, invalid=0.0)))
        return disp

    def _write_ply(self, path: str, disp: np.ndarray, calib: Any, image: np.ndarray, keep: np.ndarray,
                   rect: Any) -> None:
        from monsterpp.data.pointclouds import write_ply
        from monsterpp.inference import disparity_to_pointcloud

        pts, colors = disparity_to_pointcloud(disp, calib.K, float(calib.baseline), image, doffs=calib.doffs,
                                              valid=keep)
        if rect is not None:  # rectified camera frame -> the original left camera's frame: X_o = R1^T X_r
            pts = (pts.astype(np.float64) @ rect.R1).astype(np.float32)
        write_ply(path, pts, colors)


def depth_valid_mask(depth: np.ndarray, conf: Optional[np.ndarray], max_depth: Optional[float],
                     min_confidence: Optional[float]) -> np.ndarray:
    """Pixels kept for depth and points: finite positive depth, within ``max_depth``, confidence >= ``min_confidence``."""
    keep = np.isfinite(depth) & (depth > 0)
    if max_depth is not None:
        keep &= depth <= max_depth
    if min_confidence is not None and conf is not None:
        keep &= conf >= min_confidence
    return keep


def write_confidence(stem: str, conf: np.ndarray) -> None:
    """``stem.png`` (16-bit, ``round(c * 65535)``) and ``stem.pfm`` (float32) of a confidence map in [0, 1]."""
    from monsterpp.data.encodings import write_png_uint16
    from monsterpp.data.formats import write_pfm

    c = np.clip(np.asarray(conf, dtype=np.float32), 0.0, 1.0)
    write_png_uint16(stem + ".png", np.rint(c.astype(np.float64) * 65535.0).astype(np.uint16))
    write_pfm(stem + ".pfm", c)


def mono_color(result: StereoResult) -> np.ndarray:
    """The aligned monocular map coloured on the disparity's scale (the 1st-99th percentiles that
    ``NAME_color.png`` uses), so the two images compare."""
    from monsterpp.viz import colorize_disparity

    d = result.disparity[np.isfinite(result.disparity)]
    lo, hi = (float(v) for v in np.percentile(d, (1.0, 99.0))) if d.size else (0.0, 1.0)
    return colorize_disparity(result.mono_disparity, min_disp=lo, max_disp=hi)


def write_mono(stem: str, result: StereoResult, suffixes: Tuple[str, str, str] = MONO_SUFFIXES) -> None:
    """``stem_mono.pfm`` (relative inverse depth), ``stem_mono_disp.pfm`` (aligned, pixels) and
    ``stem_mono_color.png`` (:func:`mono_color`), or ``stem`` + other ``suffixes`` in that order."""
    from monsterpp.data.formats import write_image, write_pfm

    write_image(stem + suffixes[2], mono_color(result))
    write_pfm(stem + suffixes[1], np.asarray(result.mono_disparity, dtype=np.float32))
    write_pfm(stem + suffixes[0], np.asarray(result.mono, dtype=np.float32))


def write_depth(stem: str, depth_m: np.ndarray) -> None:
    """``stem.pfm`` (float32 metres) and ``stem.png`` (16-bit millimetres); 0 = invalid in both, and in
    the PNG also beyond 65.535 m (which 16 bits of millimetres cannot hold)."""
    from monsterpp.data.encodings import write_png_uint16
    from monsterpp.data.formats import write_pfm

    z = np.asarray(depth_m, dtype=np.float64)
    z = np.where(np.isfinite(z) & (z > 0), z, 0.0)
    write_pfm(stem + ".pfm", z.astype(np.float32))
    mm = np.rint(z * 1000.0)
    write_png_uint16(stem + ".png", np.where(mm <= MAX_DEPTH_PNG_MM, mm, 0).astype(np.uint16))
