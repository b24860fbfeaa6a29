"""Wall-clock pacing of the lockstep simulation: ``--speedup X`` or ``max``.

The simulation clock is the core's integer microseconds.  Pacing maps a simulation time
to the wall-clock instant it is due at, against an *absolute* start:

    wall(t_sim) = wall_0 + (t_sim - t_sim_0) / speedup

so sleeping never accumulates error (a loop of "sleep one period" drifts by the loop's
own cost every period; this one does not: the 0.1 %-over-10-minutes requirement).  When
the service falls behind (an overloaded machine) it catches up by running without sleeping;
if it falls more than ``MAX_LAG_S`` behind it re-bases instead of sprinting (and counts it),
so a pause does not make the vehicle fly a burst of simulated time afterwards.

Waiting uses the loop's ``selectors`` selector (epoll on Linux: no fd ceiling, unlike
``select()``) over the link sockets, so input that arrives while the service waits wakes it
at once: the service then advances the simulation to the present and applies the input at
the next control step.
"""

from __future__ import annotations

import math
import selectors
import time
from typing import Callable

#: behind real time by more than this, re-base rather than catch up
MAX_LAG_S = 1.0
#: at max speed, look at the sockets at most this often (wall s): a poll per 10 ms of
#: simulation was a tenth of the loop, and input is only "late" against the wall clock anyway
MAX_SPEED_POLL_S = 0.0005


class Pacer:
    def __init__(self, speedup: float | None, clock: Callable[[], float] = time.monotonic):
        """``speedup`` > 0, or None for as fast as possible."""
        if speedup is not None and not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be > 0 or None (max), got {speedup!r}")
        self.speedup = speedup
        self.clock = clock
        self.wall0 = clock()
        self.sim0_us = 0
        self.rebases = 0
        self.busy_s = 0.0  # wall time spent not waiting (for the load figure)
        self._wait_start = self.wall0
        self._next_poll = 0.0

    def start(self, sim_t_us: int) -> None:
        self.wall0 = self.clock()
        self.sim0_us = sim_t_us

    def wall_at(self, sim_t_us: int) -> float:
        return self.wall0 + (sim_t_us - self.sim0_us) * 1e-6 / self.speedup

    def sim_now_us(self) -> float:
        """The simulation time that is due now (inf at max speed)."""
        if self.speedup is None:
            return math.inf
        return self.sim0_us + (self.clock() - self.wall0) * self.speedup * 1e6

    def lag_s(self, sim_t_us: int) -> float:
        """How far the simulation at ``sim_t_us`` is behind the wall clock (s, wall)."""
        if self.speedup is None:
            return 0.0
        return self.clock() - self.wall_at(sim_t_us)

    def wait(self, sim_t_us: int, selector: selectors.BaseSelector | None) -> list:
        """Wait until ``sim_t_us`` is due or a socket is readable; returns the readable sockets."""
        if self.speedup is None:
            if selector is None:
                return []
            now = self.clock()
            if now < self._next_poll:
                return []
            self._next_poll = now + MAX_SPEED_POLL_S
            return _ready(selector, 0)
        now = self.clock()
        if now - self.wall_at(sim_t_us) > MAX_LAG_S:
            # too far behind: re-base (the service will not sprint to catch up)
            self.rebases += 1
            self.wall0 = now
            self.sim0_us = sim_t_us
            return _ready(selector, 0) if selector is not None else []
        timeout = self.wall_at(sim_t_us) - now
        if timeout <= 0:
            return _ready(selector, 0) if selector is not None else []
        if selector is not None:
            return _ready(selector, timeout)
        time.sleep(timeout)
        return []


def _ready(selector: selectors.BaseSelector, timeout: float) -> list:
    if not selector.get_map():
        if timeout > 0:
            time.sleep(timeout)
        return []
    return [key.fileobj for key, _ in selector.select(timeout)]
