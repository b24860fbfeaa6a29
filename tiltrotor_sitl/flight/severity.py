"""Operator-message severities: MAVLink's MAV_SEVERITY levels (RFC 5424's), defined once.

The flight logic is pure (no pymavlink), so the numbers live here; the MAVLink edge sends a
``Severity`` as it is (``tests/unit/test_mavlink_codec.py`` checks it against pymavlink's
``MAV_SEVERITY_*``), the console and the Zenoh status stream print its name.
"""

from __future__ import annotations

import enum


class Severity(enum.IntEnum):
    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


#: index = severity number
SEVERITY_NAMES: tuple[str, ...] = tuple(s.name for s in Severity)


def severity_name(severity: int) -> str:
    """The name of a severity number; an out-of-range number as itself (a client may send one)."""
    return SEVERITY_NAMES[severity] if 0 <= severity < len(SEVERITY_NAMES) else str(severity)
