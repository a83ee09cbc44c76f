"""Where a stream's frames come from. Each source is an iterable of
:class:`~monsterpp.stream.frames.StereoFrame` and states its delivery policy (``live``):

* recorded sources (image pairs, folders and globs, videos and image sequences, bags, arrays): every frame, in
  input order (``live = False``);
* live sources (:mod:`monsterpp.stream.live`): the latest frame wins, drops are counted (``live = True``).
"""

from __future__ import annotations

import copy
from typing import Any, Iterable, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.stream.frames import StereoFrame

__all__ = ["Source", "PairFiles", "VideoFrames", "BagFrames", "ArrayFrames", "open_recording"]


class Source:
    """A recorded source: ``len(source)`` frames, every one delivered in order. ``geometry``: the calibration
    the source carries (:class:`~monsterpp.stream.options.SourceGeometry`), or ``None``."""

    live = False
    frames: List[Any] = []
    geometry: Any = None

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[StereoFrame]:
        raise NotImplementedError

    def select(self, indices: Sequence[int]) -> "Source":
        """The same source narrowed to its frames at ``indices`` (ascending): only those are read."""
        narrowed = copy.copy(self)
        narrowed.frames = [self.frames[i] for i in indices]
        return narrowed


class PairFiles(Source):
    """Image pairs on disk, ``[(name, left path, right path)]``
    (:func:`monsterpp.io.inputs.pair_inputs`); the views are read when the frame is processed."""

    def __init__(self, pairs: Sequence[Tuple[str, str, str]]) -> None:
        self.frames = list(pairs)

    def __iter__(self) -> Iterator[StereoFrame]:
        from monsterpp.io.formats import read_image

        for k, (name, left, right) in enumerate(self.frames):
            yield StereoFrame(k, name, where=f"{left} and {right}", mentions=(left, right), label=name,
                              item=(name, left, right),
                              loader=lambda lp=left, rp=right: (read_image(lp), read_image(rp)))


class VideoFrames(Source):
    """The frame pairs of a stereo recording (:class:`monsterpp.io.video.StereoSource`: two videos, one
    side-by-side video, two image sequences); frame ``i`` is named ``000000``, ... and reported as ``frame i``.
    ``picked``: deliver only the frames at these indices (the others are decoded and passed over)."""

    def __init__(self, source: Any, picked: Optional[Iterable[int]] = None) -> None:
        self.source = source
        self.picked = None if picked is None else frozenset(int(i) for i in picked)

    def __len__(self) -> int:
        return len(self.source) if self.picked is None else len(self.picked)

    def __iter__(self) -> Iterator[StereoFrame]:
        for i, (left, right) in enumerate(self.source):
            if self.picked is None or i in self.picked:
                yield StereoFrame(i, f"{i:06d}", left, right, where=f"frame {i}", label=f"frame {i}")

    def select(self, indices: Sequence[int]) -> "VideoFrames":
        return VideoFrames(self.source, indices)


class BagFrames(Source):
    """The matched pairs ``pairs`` of a :class:`monsterpp.io.ros.bags.StereoBag`, decoded in one pass; a frame
    is named by its stamp (ns) and reported by its topic, number and stamp. A message that does not decode
    becomes a frame with its ``error``."""

    def __init__(self, bag: Any, pairs: Sequence[Any]) -> None:
        self.bag, self.frames = bag, list(pairs)
        self.geometry = self.geometry_of(bag)

    @staticmethod
    def geometry_of(bag: Any) -> Any:
        """The geometry ``bag`` carries (its ``camera_info``), as a
        :class:`~monsterpp.stream.options.SourceGeometry`."""
        from monsterpp.stream.options import SourceGeometry

        return SourceGeometry(
            bag.calibration, bag.calibration_error, "the bag's",
            " + ".join(t for t in bag.info_topics if t) or "its camera_info topics",
            f"{bag.path} has no camera_info beside {bag.left_topic} and {bag.right_topic}; give `left_info_topic` "
            "and `right_info_topic`, or `calib` FILE, or `focal` and `baseline`")

    @staticmethod
    def frame(pair: Any, left: Optional[np.ndarray] = None, right: Optional[np.ndarray] = None,
              error: Optional[BaseException] = None) -> StereoFrame:
        where = pair.left.where()
        return StereoFrame(pair.index, pair.name, left, right, stamp=pair.stamp, frame_id=pair.frame_id, where=where,
                           mentions=(where, pair.right.where()), label=where, error=error, item=pair)

    def __iter__(self) -> Iterator[StereoFrame]:
        failed: List[StereoFrame] = []
        for pair, left, right in self.bag.frames(self.frames, on_error=lambda p, e: failed.append(self.frame(p, error=e))):
            yield from failed
            failed.clear()
            yield self.frame(pair, left, right)
        yield from failed


class ArrayFrames(Source):
    """Pairs already in memory (``[(left, right)]`` uint8 RGB arrays, or ``[(name, left, right)]``): a Python
    caller's frames, the app's uploads. Errors name the pair (``pair NAME: ...``) when there are several."""

    def __init__(self, pairs: Iterable[Tuple[Any, ...]]) -> None:
        self.frames = list(pairs)

    def __iter__(self) -> Iterator[StereoFrame]:
        several = len(self.frames) > 1
        for k, item in enumerate(self.frames):
            name, left, right = item if len(item) == 3 else (f"{k:06d}", *item)
            yield StereoFrame(k, str(name), np.asarray(left), np.asarray(right),
                              where=f"pair {name}" if several else "", label=str(name))


def open_recording(*, left: Optional[str] = None, right: Optional[str] = None, video: Sequence[str] = (),
                   side_by_side: bool = False, bag: Optional[str] = None, left_topic: Optional[str] = None,
                   right_topic: Optional[str] = None, sync_tolerance: float = 0.0, start: Optional[int] = None,
                   end: Optional[int] = None, every: Optional[int] = None) -> Tuple[Source, str]:
    """The recorded source of ``predict``'s inputs, and a line naming it: image pairs, folders or globs
    (``left``, ``right``), a stereo video (``video``: two videos or sequences, or one with ``side_by_side``),
    or a bag's matched pairs (``bag`` with its topics, ``start``/``end``/``every`` in matched pairs). Exactly
    one kind of input; errors name the parameter."""
    given = [name for name, v in (("left", left or right), ("video", video), ("bag", bag)) if v]
    if len(given) != 1:
        raise InputError("give one input: `left` and `right` (images, folders or globs), `video`, or `bag` "
                         f"(got {', '.join(given) or 'none'})")
    if bag:
        from monsterpp.io.ros.bags import StereoBag, select_pairs

        if not (left_topic and right_topic):
            raise InputError("`bag` needs `left_topic` and `right_topic` (its image topics)")
        opened = StereoBag.open(bag, left_topic, right_topic, sync_tolerance=sync_tolerance)
        pairs = select_pairs(opened.pairs, start, end, every)
        if not pairs:
            raise InputError(f"no pairs in {opened.path}: {len(opened.pairs)} matched"
                             + ("" if opened.pairs else "; no stamps match: give `sync_tolerance` SECONDS"))
        return BagFrames(opened, pairs), f"bag {opened.path} ({left_topic}, {right_topic}), {len(pairs)} pairs"
    if any(v is not None for v in (start, end, every)) or left_topic or right_topic:
        raise InputError("`left_topic`, `right_topic`, `start`, `end` and `every` apply to `bag` only")
    if video:
        from monsterpp.io.video import open_stereo_source

        if len(video) > 2:
            raise InputError(f"`video` takes one side-by-side video or two (left, right), got {len(video)} paths")
        opened_video = open_stereo_source(video[0], video[1] if len(video) > 1 else None, side_by_side=side_by_side)
        return VideoFrames(opened_video), f"video {' '.join(video)}, {len(opened_video)} frames"
    if not (left and right):
        raise InputError("`left` and `right` go together (images, folders or globs)")
    from monsterpp.io.inputs import pair_inputs

    files = pair_inputs(left, right)
    return PairFiles(files), f"pairs {left} / {right}, {len(files)} pairs"
