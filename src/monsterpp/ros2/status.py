"""What a running node reports: input and output rates, latency, skipped pairs and iterations
(:class:`NodeStatus`, on ``/diagnostics`` and as a periodic log line), and warnings that repeat at most once
per period (:class:`RateLimited`). Nothing here imports rclpy."""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Callable, Deque, Dict, List, Optional, Tuple

__all__ = ["NodeStatus", "RateLimited", "StatusSnapshot", "OK", "WARN", "ERROR"]

#: ``diagnostic_msgs/DiagnosticStatus`` levels.
OK, WARN, ERROR = 0, 1, 2
#: What a node says before its first image.
WAITING_FOR_IMAGES = "waiting for images"
#: A stamp-to-publish latency above this many seconds is not a latency (a replayed recording's stamps, a camera
#: clock not set): such pairs, and those stamped ahead of this node's clock, are left out of the mean.
LATENCY_BOUND = 60.0


class RateLimited:
    """``warn(message)`` for each ``key`` (a topic and what is wrong with it) at most once per ``period``
    seconds; a message logged after a quiet spell says how many were held back."""

    def __init__(self, warn: Callable[[str], None], period: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.warn, self.period, self.clock = warn, float(period), clock
        self._last: Dict[str, float] = {}
        self._held: Dict[str, int] = {}
        self._lock = threading.Lock()

    def __call__(self, key: str, message: str) -> bool:
        """Log ``message`` unless ``key`` was logged less than ``period`` ago; returns whether it was."""
        now = self.clock()
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < self.period:
                self._held[key] = self._held.get(key, 0) + 1
                return False
            self._last[key] = now
            held = self._held.pop(key, 0)
        self.warn(message + (f" ({held} more like it in the last {now - last:.0f} s)" if held and last is not None
                             else ""))
        return True


@dataclass(frozen=True)
class StatusSnapshot:
    """The node's state over the last ``window`` seconds: pairs matched per second (``input_rate``), outputs
    published per second (``output_rate``), mean ``latency`` from the left image's stamp to publishing and
    ``processing`` from the pair's arrival to publishing (seconds), the mean ``network`` time, the
    ``iterations`` of the last output; and since the start: ``outputs``, ``skipped`` pairs (overtaken by a
    newer one before the network was free), ``failed`` and ``rejected`` (bad input) pairs, and the outputs
    whose stamps are ahead of this node's clock or more than :data:`LATENCY_BOUND` s behind it, left out of
    ``latency`` (``latency_left_out``). ``level`` and ``message`` are the diagnostic's."""

    input_rate: float
    output_rate: float
    latency: Optional[float]
    processing: Optional[float]
    network: Optional[float]
    iterations: Optional[int]
    outputs: int
    skipped: int
    failed: int
    rejected: int
    level: int
    message: str
    latency_left_out: int = 0

    def line(self) -> str:
        """One log line: rates, latency, counts."""
        ms = lambda v: "-" if v is None else f"{1000 * v:.0f} ms"  # noqa: E731
        left_out = (f"; {self.latency_left_out} left out: stamped ahead of this clock or over {LATENCY_BOUND:g} s "
                    "old" if self.latency_left_out else "")
        return (f"{self.input_rate:.2f} pairs/s in, {self.output_rate:.2f} out; latency {ms(self.latency)} "
                f"(stamp to publish{left_out}), {ms(self.processing)} (arrival to publish), network "
                f"{ms(self.network)}; "
                f"{self.outputs} published, {self.skipped} skipped, {self.failed} failed, {self.rejected} rejected"
                + (f"; {self.iterations} iterations" if self.iterations is not None else "")
                + ("" if self.level == OK else f"; {self.message}"))

    def values(self) -> List[Tuple[str, str]]:
        """``(key, value)`` pairs of a ``DiagnosticStatus``."""
        sec = lambda v: "" if v is None else f"{v:.4f}"  # noqa: E731
        return [("input rate (pairs/s)", f"{self.input_rate:.3f}"),
                ("output rate (pairs/s)", f"{self.output_rate:.3f}"),
                ("latency, stamp to publish (s)", sec(self.latency)),
                ("latency, arrival to publish (s)", sec(self.processing)), ("network (s)", sec(self.network)),
                ("iterations", "" if self.iterations is None else str(self.iterations)),
                ("published", str(self.outputs)), ("skipped pairs", str(self.skipped)),
                ("failed pairs", str(self.failed)), ("rejected pairs", str(self.rejected)),
                ("latency left out (pairs)", str(self.latency_left_out))]


class NodeStatus:
    """Counts and times of a running node, fed by its source (pairs in, skipped, rejected) and its sink
    (outputs), read by the diagnostics timer (thread-safe)."""

    def __init__(self, window: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.window, self.clock = float(window), clock
        self._inputs: Deque[float] = collections.deque()
        self._outputs: Deque[Tuple[float, float, float, float]] = collections.deque()  # time, latency, proc, net
        self.outputs = self.skipped = self.failed = self.rejected = self.latency_left_out = 0
        self.iterations: Optional[int] = None
        self.waiting: Optional[str] = WAITING_FOR_IMAGES
        self._start = clock()
        self._problem: Optional[Tuple[str, float]] = None
        self._lock = threading.Lock()

    def _trim(self, now: float) -> None:
        while self._inputs and now - self._inputs[0] > self.window:
            self._inputs.popleft()
        while self._outputs and now - self._outputs[0][0] > self.window:
            self._outputs.popleft()

    def pair_in(self) -> None:
        with self._lock:
            self._inputs.append(self.clock())

    def count(self, what: str, n: int = 1) -> None:
        """Add to ``skipped``, ``failed`` or ``rejected``."""
        with self._lock:
            setattr(self, what, getattr(self, what) + n)

    def output(self, latency: Optional[float], processing: Optional[float], network: Optional[float],
               iterations: Optional[int]) -> Optional[str]:
        """A published output: its times in seconds (``None``: unknown) and the iterations it ran. Returns, for
        the first output whose latency is left out (:class:`StatusSnapshot`), the line that says why."""
        nan = float("nan")
        said = None
        if latency is not None and not 0.0 <= latency <= LATENCY_BOUND:
            with self._lock:
                self.latency_left_out += 1
                if self.latency_left_out == 1:
                    ahead = latency < 0
                    said = (f"a pair's stamp is {abs(latency):.3f} s {'ahead of' if ahead else 'behind'} this node's "
                            f"clock; the stamp-to-publish latency leaves out such pairs (stamped ahead of this clock "
                            f"or over {LATENCY_BOUND:g} s old) and counts them")
            latency = None
        with self._lock:
            times = (nan if v is None else float(v) for v in (latency, processing, network))
            self._outputs.append((self.clock(), *times))
            self.outputs += 1
            self.iterations = iterations
            self.waiting = None
        return said

    def snapshot(self) -> StatusSnapshot:
        import math

        now = self.clock()
        with self._lock:
            self._trim(now)
            span = min(self.window, max(1e-9, now - self._start))  # rates over the first seconds: since the start
            outs = list(self._outputs)
            n_in = len(self._inputs)
            counts = (self.outputs, self.skipped, self.failed, self.rejected)
            waiting, iterations, left_out = self.waiting, self.iterations, self.latency_left_out
            problem = self._problem[0] if self._problem is not None and now - self._problem[1] <= self.window else None

        def mean(k: int) -> Optional[float]:
            vals = [o[k] for o in outs if not math.isnan(o[k])]
            return sum(vals) / len(vals) if vals else None

        level, message = OK, "publishing"
        if waiting:
            level, message = WARN, waiting
        elif problem:
            level, message = WARN, problem
        elif not outs:
            level, message = WARN, f"no output in the last {self.window:g} s"
        return StatusSnapshot(n_in / span, len(outs) / span, mean(1), mean(2), mean(3), iterations, *counts,
                              level=level, message=message, latency_left_out=left_out)

    def set_waiting(self, what: Optional[str], *, only: Optional[str] = None) -> None:
        """What the node waits for (a diagnostic warning until the next output), or ``None``; with ``only``,
        only while it waits for that."""
        with self._lock:
            if only is None or self.waiting == only:
                self.waiting = what

    def note(self, problem: str) -> None:
        """A problem the diagnostics report as a warning for the next ``window`` seconds (images lost on the
        way, say), while outputs may still come."""
        with self._lock:
            self._problem = (problem, self.clock())

    def image_in(self) -> None:
        """An image arrived: the node no longer waits for images (it may wait for something else)."""
        with self._lock:
            if self.waiting == WAITING_FOR_IMAGES:
                self.waiting = None
