"""What a run computes and writes beside the disparity (:class:`ExtraOptions`), and the geometry it uses
(:func:`resolve_geometry`): from a calibration file, a focal length and baseline, raw cameras to rectify,
or the source's own (a bag's ``camera_info``). Every check of these options is here, once."""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields
from typing import Optional, Tuple

from monsterpp.core.errors import InputError
from monsterpp.io.calib import StereoCalibration
from monsterpp.io.formats import FormatError

__all__ = ["ExtraOptions", "Geometry", "SourceGeometry", "resolve_geometry", "MONO_SUFFIXES"]

log = logging.getLogger("monsterpp")

#: What ``save_mono`` writes beside the disparity (``NAME`` + suffix).
MONO_SUFFIXES = ("_mono.pfm", "_mono_disp.pfm", "_mono_color.png")


@dataclass(frozen=True)
class ExtraOptions:
    """What a ``predict`` run computes and writes beside the disparity; the defaults: nothing.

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
      or skip the pair checks (raw cameras run them unless ``no_preflight``).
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
        """Whether any field differs from its default (else a run writes the disparity only)."""
        return any(getattr(self, f.name) not in (None, False) for f in fields(self))

    @property
    def needs_confidence(self) -> bool:
        """Whether the network's confidence is computed (written, or thresholded)."""
        return bool(self.confidence or self.lr_check or self.min_confidence is not None)

    @property
    def writes_confidence(self) -> bool:
        return bool(self.confidence or self.lr_check)

    @property
    def explicit_geometry(self) -> bool:
        """Whether the options give the geometry themselves (a file, focal/baseline, raw cameras)."""
        return bool(self.calib or self.focal is not None or self.baseline is not None or self.doffs is not None
                    or self.rectify)


@dataclass(frozen=True)
class Geometry:
    """A run's geometry: ``rectified`` (depth, points) or ``raw`` cameras (rectify first), and where it comes
    from (``source``: a file, ``focal/baseline``, or the source's ``camera_info``)."""

    rectified: Optional[StereoCalibration] = None
    raw: Optional[StereoCalibration] = None
    source: str = ""

    @property
    def known(self) -> bool:
        return self.rectified is not None or self.raw is not None


@dataclass(frozen=True)
class SourceGeometry:
    """The geometry a source carries (a bag's ``camera_info``): its ``calibration``, or ``error`` (why it could
    not be read), ``owner`` names its holder in messages (``the bag's``), ``what`` its topics
    (``/cam/left/camera_info + /cam/right/camera_info``), and ``missing`` says what is absent when there is
    none (``PATH has no camera_info beside ...``)."""

    calibration: Optional[StereoCalibration] = None
    error: Optional[str] = None
    owner: str = "the source's"
    what: str = ""
    missing: str = ""


def _from_options(o: ExtraOptions) -> Geometry:
    from monsterpp.io.calib import calibration_from_focal_baseline, read_stereo_calibration

    manual = o.focal is not None or o.baseline is not None or o.doffs is not None
    if manual and (o.focal is None or o.baseline is None):
        raise InputError("`focal` and `baseline` go together (and `doffs` needs them): give both, or `calib` FILE")
    given = [f for f, on in (("`calib`", o.calib), ("`focal`/`baseline`", manual), ("`rectify`", o.rectify)) if on]
    if len(given) > 1:
        raise InputError(f"{' and '.join(given)} both give the geometry; give one (`rectify`'s calibration "
                         "already holds the rectified one)")
    if o.calib:
        calib = read_stereo_calibration(o.calib, unit=o.calib_unit)
        if not calib.has_rectified:
            raise InputError(f"{o.calib} holds raw camera parameters (K1, D1, K2, D2, R, T) but no rectified "
                             "projections (P1/P2 or Q): pass it as `rectify` to rectify the pair first")
        geometry = Geometry(rectified=calib, source=o.calib)
    elif manual:
        geometry = Geometry(rectified=calibration_from_focal_baseline(o.focal, o.baseline, o.doffs or 0.0),
                            source="focal/baseline")
    elif o.rectify:
        raw = read_stereo_calibration(o.rectify, unit=o.calib_unit)
        if not raw.has_raw:
            raise InputError(f"{o.rectify} has no raw cameras (K1, D1, K2, D2, R, T); for an already "
                             "rectified pair pass it as `calib`")
        geometry = Geometry(raw=raw, source=o.rectify)
    else:
        if o.calib_unit:
            raise InputError("`calib_unit` applies to `calib` or `rectify` files")
        geometry = Geometry()
    if o.rectify_alpha is not None and not o.rectify:
        raise InputError("`rectify_alpha` applies to `rectify` CALIB")
    return geometry


def _depth_options(o: ExtraOptions) -> Tuple[str, ...]:
    return tuple(f"`{n}`" for n in ("max_depth", "min_confidence", "no_ply") if getattr(o, n) not in (None, False))


def resolve_geometry(options: ExtraOptions, source: Optional[SourceGeometry] = None, *,
                     needed: bool = False) -> Geometry:
    """The geometry of a run: the options' own, else the source's (``source``: what it carries, ``None``
    for sources that carry none, such as image files). Refuses contradicting options, and depth options
    (``max_depth``, ``min_confidence``, ``no_ply``) or ``needed`` without a geometry, in one line each."""
    if options.preflight and options.no_preflight:
        raise InputError("`preflight` and `no_preflight` contradict each other; give one")
    if source is None or options.explicit_geometry:
        geometry = _from_options(options)
        if source is not None and (source.calibration is not None or source.error is not None):
            log.warning("warning: the calibration given (%s) replaces %s camera_info (%s)",
                        options.calib or options.rectify or "focal/baseline", source.owner,
                        source.what or "its camera_info topics")
        if not geometry.known:
            for flag in _depth_options(options):
                raise InputError(f"{flag} applies to depth and point clouds: it needs `calib` FILE, "
                                 "`focal`/`baseline` or `rectify` CALIB")
            if needed:
                raise InputError("this needs the focal length and baseline: give `calib` FILE, or `focal` and "
                                 "`baseline`")
        return geometry
    if options.calib_unit:
        raise InputError("`calib_unit` applies to `calib` or `rectify` files")
    calib = source.calibration
    if calib is None:
        depth_opts = _depth_options(options)
        if source.error is not None and (needed or depth_opts):
            raise FormatError(source.error)
        if needed or depth_opts:
            what = " and ".join(depth_opts) + " need" if depth_opts else "this needs"
            raise InputError(f"{what} the focal length and baseline, and {source.missing}")
        if options.rectify_alpha is not None:
            raise InputError("`rectify_alpha` applies to raw cameras (`rectify` CALIB, or a camera_info of "
                             "unrectified images)")
        return Geometry()
    if options.rectify_alpha is not None and calib.has_rectified:
        raise InputError(f"`rectify_alpha` applies to raw cameras; {source.owner} camera_info describe rectified "
                         "images")
    if calib.has_rectified:
        return Geometry(rectified=calib, source=calib.source)
    return Geometry(raw=calib, source=calib.source)

