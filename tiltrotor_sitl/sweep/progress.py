"""Sweep progress: cases done, failed (the vehicle's run failed), errors (the case raised) and
remaining, with the rate and an ETA.  A tqdm bar on a terminal; elsewhere (a log, CI) one line
every :data:`LINE_EVERY_S` seconds and a last one at the end."""

from __future__ import annotations

import sys
import time

LINE_EVERY_S = 10.0


class Progress:
    def __init__(self, total: int, already: int, mode: str = "auto", stream=None):
        self.stream = stream or sys.stderr
        self.total, self.done, self.failed, self.errors = total, already, 0, 0
        self.already = already
        self.t0 = self.last = time.monotonic()
        show_bar = mode == "always" or (mode == "auto" and self.stream.isatty())
        self.lines = mode != "never" and not show_bar
        self.bar = None
        if show_bar:
            from tqdm import tqdm
            self.bar = tqdm(total=total, initial=already, unit="case", file=self.stream, dynamic_ncols=True)

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.lines:
            self._line()

    def rate(self) -> float:
        dt = time.monotonic() - self.t0
        return (self.done - self.already) / dt if dt > 0 else 0.0

    def text(self) -> str:
        rate = self.rate()
        left = self.total - self.done
        eta = f"{left / rate:.0f} s" if rate > 0 else "?"
        return (f"{self.done}/{self.total} done ({self.failed} failed, {self.errors} errors), {left} remaining, "
                f"{rate:.1f} cases/s, ETA {eta}")

    def _line(self) -> None:
        print(f"sweep: {self.text()}", file=self.stream, flush=True)
        self.last = time.monotonic()

    def update(self, n: int, failed: int, errors: int) -> None:
        self.done += n
        self.failed += failed
        self.errors += errors
        if self.bar is not None:
            self.bar.set_postfix(failed=self.failed, errors=self.errors, refresh=False)
            self.bar.update(n)
        elif self.lines and time.monotonic() - self.last >= LINE_EVERY_S:
            self._line()
