"""The logger's table schema and the check every received state sample must pass.

The columns come from the publisher's own definition of the state payload
(``schema.STATE_FIELDS``, ``STATE_INT_FIELDS``, ``STATE_META_TYPES``; the numeric fields
are the SAMPLE columns of the core's one state-row definition, ``layout.STATE_ROW``): t_us,
seq, sysid, the numeric state fields, then mode, armed, landed_state and failsafe.  Nothing
here keeps a second list of field names.

A sample is accepted only if it is a JSON object of at most :data:`MAX_PAYLOAD_BYTES`,
carries the schema ``tiltrotor.state/1``, has every field of that schema with its JSON type
(numbers that are not booleans; integers where the schema says so, within int64 and their
range; ``null`` for a float the publisher could not write as a finite number, as
``zenoh_sink.encode_json`` does; strings of at most :data:`MAX_TEXT_CHARS`; booleans), and a
``sysid`` equal to the one in its key.  Fields the schema does not know are ignored: within a
version, fields are only ever added (README, zenoh-missions-logs), so a newer publisher's
sample is still a v1 sample.  Anything else is a *bad sample*: counted by reason, never
written.
"""

from __future__ import annotations

import hashlib
import math
import sys
from typing import Any

from .schema import STATE_FIELDS, STATE_INT_FIELDS, STATE_META_TYPES, STATE_SCHEMA

LOG_SCHEMA = "tiltrotor.log/1"
#: a real state sample is about 1.4 kB; room for fields added within the version
MAX_PAYLOAD_BYTES = 16 * 1024
#: mode, landed_state, failsafe and exit_reason are short names; room for a long failsafe text
MAX_TEXT_CHARS = 256
_INT64 = (-(1 << 63), (1 << 63) - 1)
_FLOAT_MAX = sys.float_info.max
#: integer fields with a narrower meaning than int64: (low, high) inclusive
_INT_RANGES = {"seq": (0, _INT64[1]), "t_us": (0, _INT64[1]), "sysid": (1, 255),
               "saturated_steps": (0, _INT64[1])}

#: the columns written besides the numeric state fields (a subset of STATE_META_TYPES)
_LEADING = ("t_us", "seq", "sysid")
_TRAILING = ("mode", "armed", "landed_state", "failsafe")


def _arrow_type(name: str) -> str:
    if name in STATE_INT_FIELDS or STATE_META_TYPES.get(name) is int:
        return "int32" if name == "sysid" else "int64"
    if name in STATE_META_TYPES:
        return {str: "string", bool: "bool"}[STATE_META_TYPES[name]]
    return "float64"


LOG_COLUMNS_TYPED: tuple[tuple[str, str], ...] = tuple(
    (name, _arrow_type(name)) for name in (*_LEADING, *STATE_FIELDS, *_TRAILING))
LOG_COLUMN_NAMES = tuple(name for name, _ in LOG_COLUMNS_TYPED)
#: the CSV header line a log of this schema starts with
CSV_HEADER = ",".join(LOG_COLUMN_NAMES)


def digest(payload: bytes) -> int:
    """A 64-bit fingerprint of a payload: two samples with one seq and different digests conflict."""
    return int.from_bytes(hashlib.blake2b(payload, digest_size=8).digest(), "little")


def _json_type(value: Any) -> str:
    return "null" if value is None else type(value).__name__


def _check_field(name: str, value: Any) -> str | None:
    """Why ``value`` is not a valid ``name`` field, or None."""
    want = STATE_META_TYPES.get(name, int if name in STATE_INT_FIELDS else float)
    if want is float:
        if value is None:
            return None  # the publisher writes a non-finite number as null
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{name}: not a number ({_json_type(value)})"
        if not math.isfinite(value) if isinstance(value, float) else abs(value) > _FLOAT_MAX:
            return f"{name}: not finite"
        return None
    if want is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return f"{name}: not an integer ({_json_type(value)})"
        lo, hi = _INT_RANGES.get(name, _INT64)
        return None if lo <= value <= hi else f"{name}: out of range"
    if want is bool:
        return None if isinstance(value, bool) else f"{name}: not a boolean ({_json_type(value)})"
    if not isinstance(value, str):
        return f"{name}: not a string ({_json_type(value)})"
    return None if len(value) <= MAX_TEXT_CHARS else f"{name}: longer than {MAX_TEXT_CHARS} characters"


def validate_state(sample: Any, key_sysid: int | None = None) -> tuple[dict[str, Any] | None, str | None]:
    """``(row, None)`` for a valid state sample (the row holds the logged columns), else
    ``(None, reason)``; reasons are ``field: problem`` from a small fixed set, so they can be
    counted."""
    if not isinstance(sample, dict):
        return None, f"payload: not a JSON object ({_json_type(sample)})"
    if sample.get("schema") != STATE_SCHEMA:
        return None, "schema: not " + STATE_SCHEMA
    for name in (*STATE_META_TYPES, *STATE_FIELDS):
        if name not in sample:
            return None, f"{name}: missing"
        problem = _check_field(name, sample[name])
        if problem:
            return None, problem
    if key_sysid is not None and sample["sysid"] != key_sysid:
        return None, "sysid: not the one in the key"
    row = {}
    for name, typ in LOG_COLUMNS_TYPED:
        v = sample[name]
        row[name] = float(v) if typ == "float64" and v is not None else v  # an int this large: float is finite
    return row, None


def decode_payload(payload: bytes, loads) -> tuple[Any, str | None]:
    """The JSON value of a payload, or ``(None, reason)`` (too large, not UTF-8 JSON)."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        return None, f"payload: larger than {MAX_PAYLOAD_BYTES} bytes"
    try:
        return loads(payload), None
    except Exception:  # orjson.JSONDecodeError: not JSON, not UTF-8, NaN/Infinity, too deep
        return None, "payload: not JSON (RFC 8259, UTF-8)"
