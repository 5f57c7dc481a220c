"""Real-time playback: a clock in simulation seconds that advances with wall time x speed and
shows the saved step at each clock time, in a background thread (60 ticks per second)."""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np

__all__ = ["Player", "advance", "frame_at_time"]

TICK_S = 1 / 60  # s of wall time between clock ticks


def frame_at_time(times: np.ndarray, t: float) -> int:
    """The saved step shown at simulation time ``t``: the last with ``times[k] <= t``.

    Args:
      times: (T,) ascending simulation times, s.
      t: s.

    Returns:
      k in [0, T - 1] (0 before the first time).
    """
    return int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))


def advance(t: float, elapsed: float, speed: float, t_first: float, t_last: float,
            loop: bool) -> tuple[float, bool]:
    """One tick of the playback clock.

    Args:
      t: clock, s of simulation time.
      elapsed: wall time since the last tick, s.
      speed: simulated seconds per wall second.
      t_first, t_last: the run's first and last saved times, s.
      loop: wrap to ``t_first`` past the end (else stop at ``t_last``).

    Returns:
      ``(t, playing)``: the new clock and whether playback goes on.
    """
    t = t + elapsed * speed
    if t > t_last:
        return (t_first, True) if loop else (t_last, False)
    return t, True


class Player:
    """A playback clock over the shown rollout's saved times.

    Args:
      times: returns the shown rollout's (T,) saved times, s.
      frame: returns the frame shown now.
      show: shows frame k (called from the playback thread).
      on_change: called with ``playing`` when playback starts or stops.

    Attributes:
      speed: simulated seconds per wall second.
      loop: wrap to the first frame past the last (else stop there).
      time: the clock, s of simulation time.
    """

    def __init__(self, times: Callable[[], np.ndarray], frame: Callable[[], int],
                 show: Callable[[int], None], on_change: Callable[[bool], None] | None = None):
        self._times, self._frame, self._show = times, frame, show
        self._on_change = on_change or (lambda playing: None)
        self.speed = 1.0
        self.loop = True
        self.time = 0.0
        self._playing = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def playing(self) -> bool:
        """Whether the clock runs."""
        return self._playing

    def play(self) -> None:
        """Start the clock at the shown frame's time (from the first frame when the last is
        shown)."""
        times = self._times()
        if self._frame() >= len(times) - 1:
            self._show(0)
        self.time = float(times[self._frame()])
        self._playing = True
        self._on_change(True)
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._run, daemon=True,
                                            name="jaxsim-viewer-playback")
            self._thread.start()

    def pause(self) -> None:
        """Stop the clock; the shown frame stays."""
        self._playing = False
        self._on_change(False)

    def follow(self, k: int) -> None:
        """Set the clock to frame ``k``'s time: the frame was chosen outside playback (the
        slider, a step button). Calls from the playback thread itself are ignored."""
        if threading.current_thread() is self._thread:
            return
        times = self._times()
        self.time = float(times[int(np.clip(k, 0, len(times) - 1))])

    def stop(self) -> None:
        """Stop the clock and end the playback thread."""
        self._playing = False
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        last = time.perf_counter()
        while not self._stop.wait(TICK_S):
            now = time.perf_counter()
            if not self._playing:
                last = now
                continue
            times = self._times()
            self.time, playing = advance(self.time, now - last, float(self.speed),
                                         float(times[0]), float(times[-1]), self.loop)
            last = now
            if not playing:
                self.pause()
            k = frame_at_time(times, self.time)
            if k != self._frame():
                self._show(k)
