"""Operator messages (STATUSTEXT and their console echo) collapsed and rate-limited (README "Hardening report", class 6).

A client can make the vehicle talk: every refused PARAM_SET, unknown command or bad
setpoint is answered with a STATUSTEXT.  Unlimited, 3000 refused PARAM_SETs were 2000
STATUSTEXT/s on every link, in the tlog and on the console.  Flight controllers bound this:
PX4 queues operator messages in a uORB queue of 8 (``MavlinkLog.ORB_QUEUE_LENGTH``, the
oldest overwritten), ArduPilot in a bounded ``GCS::StatusTextQueue`` that overwrites the
oldest and prunes entries older than 5 s.  Here, in simulation time (the vehicle's clock,
as every other rate of the service):

* **Repeats collapse.**  The same (severity, text) within :data:`REPEAT_WINDOW_US` of its
  first sending is not sent again; when the window closes, one ``"<text> ...repeated N
  times"`` is sent (as syslog's "last message repeated N times").  At most
  :data:`MAX_TRACKED` texts are tracked; the oldest is closed early when more arrive.
* **A rate limit per severity class** (token buckets): :data:`RATE_HZ` messages per second
  with bursts of :data:`BURST` for ERROR and below, and a separate bucket of the same size
  for CRITICAL and worse, so a flood of refusals can never hide a crash or a failsafe.
  What the limit holds back is counted and summarised once tokens return:
  ``"N messages suppressed (rate limit 10/s)"``.

Pure: no clocks, no I/O; the caller passes ``t_us`` and sends what comes back.
"""

from __future__ import annotations

from dataclasses import dataclass

#: the same text again within this much simulation time is counted, not sent
REPEAT_WINDOW_US = 1_000_000
#: texts tracked for repeats at once
MAX_TRACKED = 64
#: messages per simulated second per severity class, and the burst
RATE_HZ = 10.0
BURST = 20
#: MAV_SEVERITY_CRITICAL: this and worse have their own bucket
URGENT = 2
WARNING = 4

Message = tuple[int, str]


@dataclass
class _Bucket:
    tokens: float = float(BURST)
    t_us: int = 0
    suppressed: int = 0
    worst: int = 7

    def take(self, t_us: int) -> bool:
        if t_us > self.t_us:
            self.tokens = min(float(BURST), self.tokens + (t_us - self.t_us) * 1e-6 * RATE_HZ)
            self.t_us = t_us
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class TextLimiter:
    """Feed every operator message to :meth:`offer`; call :meth:`tick` as time passes."""

    def __init__(self):
        self._recent: dict[Message, list[int]] = {}  # key -> [window end t_us, repeats]
        self._buckets = (_Bucket(), _Bucket())  # (routine, urgent)
        self._next_end_us = 1 << 62  # the earliest open window's end (tick's fast path)
        #: totals, for tests and the stop line
        self.collapsed = 0
        self.suppressed = 0

    @property
    def pending(self) -> bool:
        return bool(self._recent or self._buckets[0].suppressed or self._buckets[1].suppressed)

    def offer(self, t_us: int, severity: int, text: str) -> list[Message]:
        """What to send now for this message (possibly nothing)."""
        key = (severity, text)
        entry = self._recent.get(key)
        if entry is not None and t_us < entry[0]:
            entry[1] += 1
            self.collapsed += 1
            return []
        out: list[Message] = []
        if entry is not None:
            self._close(key, out)
        elif len(self._recent) >= MAX_TRACKED:
            self._close(next(iter(self._recent)), out)  # dicts keep insertion order: the oldest
        self._recent[key] = [t_us + REPEAT_WINDOW_US, 0]
        self._next_end_us = min(self._next_end_us, t_us + REPEAT_WINDOW_US)
        out.append(key)
        return self._limit(t_us, out)

    def tick(self, t_us: int) -> list[Message]:
        """Summaries due at ``t_us``: closed repeat windows, then suppression counts."""
        out: list[Message] = []
        if t_us >= self._next_end_us:
            for key in [k for k, (end, _) in self._recent.items() if end <= t_us]:
                self._close(key, out)
            self._next_end_us = min((end for end, _ in self._recent.values()), default=1 << 62)
            out = self._limit(t_us, out)
        for b in self._buckets:
            if b.suppressed and b.take(t_us):
                out.append((min(b.worst, WARNING), f"{b.suppressed} messages suppressed (rate limit "
                                                   f"{RATE_HZ:g}/s)"))
                b.suppressed, b.worst = 0, 7
        return out

    def _close(self, key: Message, out: list[Message]) -> None:
        _, repeats = self._recent.pop(key)
        if repeats:
            sev, text = key
            out.append((sev, f"{text} ...repeated {repeats} times"))

    def _limit(self, t_us: int, msgs: list[Message]) -> list[Message]:
        sent = []
        for sev, text in msgs:
            b = self._buckets[1 if sev <= URGENT else 0]
            if b.take(t_us):
                sent.append((sev, text))
            else:
                b.suppressed += 1
                b.worst = min(b.worst, sev)
                self.suppressed += 1
        return sent
