"""The service's console: lines that can never block the vehicle's loop (README "Hardening report", class 6).

Every line the service prints (start-up, the operator messages it also sends as STATUSTEXT,
tracebacks, the stop line) goes through Python ``logging`` into a bounded queue
(:class:`logging.handlers.QueueHandler`); one listener thread
(:class:`logging.handlers.QueueListener`) writes them to stdout and stderr.  A terminal or a
pipe that nobody reads then blocks only that thread, never the loop:

* the queue holds at most :data:`QUEUE_LINES` lines; a line that finds it full is dropped
  and counted (:attr:`Console.dropped`, printed in the stop line);
* the listener writes with ``os.write`` on the raw descriptors (no Python buffer lock is
  held while it is blocked, so the interpreter can always exit past it); a write that fails
  (EPIPE, EIO once the terminal is gone) counts the line as lost;
* at the stop, the final lines wait at most :data:`CLOSE_WAIT_S` for room and for the
  listener to write them, then the process exits anyway.

Outside the service (library use, tests that drive the loop in a thread) no console is
started: :func:`out` lines go nowhere and :func:`err` lines reach stderr through logging's
last-resort handler, as before.
"""

from __future__ import annotations

import logging
import logging.handlers
import os
import queue
import sys

#: lines the console queue holds (a flood beyond this is dropped and counted, never waited for)
QUEUE_LINES = 1000
#: at the stop, the last lines wait at most this long (wall seconds) for an unread console
CLOSE_WAIT_S = 2.0

LOG = logging.getLogger("tiltrotor_sitl.console")
LOG.setLevel(logging.INFO)
LOG.propagate = False
_ERR = {"to_stderr": True}


def out(line: str) -> None:
    """A line for stdout (start-up, operator messages, the stop line)."""
    LOG.info(line)


def err(line: str, exc: BaseException | None = None) -> None:
    """A line for stderr, with ``exc``'s traceback when given."""
    LOG.warning(line, exc_info=(type(exc), exc, exc.__traceback__) if exc is not None else None, extra=_ERR)


class _DroppingQueueHandler(logging.handlers.QueueHandler):
    """QueueHandler that never waits: a full queue drops the line (counted)."""

    def __init__(self, q: queue.Queue):
        super().__init__(q)
        self.dropped = 0

    def emit(self, record: logging.LogRecord) -> None:
        if self.queue.full():  # skip formatting (a traceback) for a line that cannot be kept
            self.dropped += 1
            return
        super().emit(record)

    def enqueue(self, record: logging.LogRecord) -> None:
        try:
            self.queue.put_nowait(record)
        except queue.Full:
            self.dropped += 1


class _FdHandler(logging.Handler):
    """Writes whole lines to a raw file descriptor (runs on the listener thread only)."""

    def __init__(self, fd: int, want_stderr: bool):
        super().__init__()
        self.fd = fd
        self.lost = 0
        self.addFilter(lambda r: bool(getattr(r, "to_stderr", False)) == want_stderr)

    def emit(self, record: logging.LogRecord) -> None:
        data = (record.getMessage() + "\n").encode("utf-8", "replace")
        try:
            while data:
                data = data[os.write(self.fd, data):]
        except OSError:  # EPIPE (reader gone), EIO (terminal closed): the vehicle flies on
            self.lost += 1


class _Listener(logging.handlers.QueueListener):
    def enqueue_sentinel(self) -> None:  # the stdlib's put_nowait raises on a full queue
        try:
            self.queue.put(self._sentinel, timeout=CLOSE_WAIT_S)
        except queue.Full:
            pass

    def stop_within(self, timeout_s: float) -> bool:
        """Ask the thread to finish what is queued; True if it did within ``timeout_s``."""
        thread = self._thread
        if thread is None:
            return True
        self.enqueue_sentinel()
        thread.join(timeout_s)
        self._thread = None
        return not thread.is_alive()


def _fileno(stream, default: int) -> int:
    try:
        return stream.fileno()
    except (AttributeError, OSError, ValueError):  # replaced by an object without a descriptor
        return default


class Console:
    """The running console of one service process (see the module docstring)."""

    def __init__(self, queue_lines: int = QUEUE_LINES, stdout_fd: int | None = None, stderr_fd: int | None = None):
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()  # what print() wrote before the console started comes first
            except (OSError, ValueError, AttributeError):
                pass
        self.queue: queue.Queue = queue.Queue(queue_lines)
        self.handler = _DroppingQueueHandler(self.queue)
        self.handler.setFormatter(logging.Formatter("%(message)s"))
        self.outputs = [_FdHandler(_fileno(sys.stdout, 1) if stdout_fd is None else stdout_fd, False),
                        _FdHandler(_fileno(sys.stderr, 2) if stderr_fd is None else stderr_fd, True)]
        self.listener = _Listener(self.queue, *self.outputs, respect_handler_level=False)
        self.listener.start()
        LOG.addHandler(self.handler)

    @property
    def dropped(self) -> int:
        """Lines lost: dropped at a full queue, or failed to write."""
        return self.handler.dropped + sum(h.lost for h in self.outputs)

    def final(self, line: str) -> None:
        """A stop-time line: waits (at most CLOSE_WAIT_S) for room rather than being dropped."""
        record = LOG.makeRecord(LOG.name, logging.INFO, __file__, 0, line, None, None)
        try:
            self.queue.put(self.handler.prepare(record), timeout=CLOSE_WAIT_S)
        except queue.Full:
            self.handler.dropped += 1

    def close(self) -> bool:
        """Write out what is queued (bounded wait); True if everything was written."""
        LOG.removeHandler(self.handler)
        return self.listener.stop_within(CLOSE_WAIT_S)
