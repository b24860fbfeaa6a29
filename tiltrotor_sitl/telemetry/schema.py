"""The payloads the vehicle publishes over Zenoh, and their schema (pure: no Zenoh import).

Every payload is one JSON object carrying ``schema`` (name/version, e.g. ``tiltrotor.state/1``),
``seq`` (a per-topic counter from 0) and ``t_us`` (simulation time).  The state sample's
numeric fields are the SAMPLE columns of the core's one state-row definition
(``layout.STATE_ROW``: world ENU, body FLU, SI units), taken from the Snapshot's values by
name; :data:`STATE_FIELDS`, :data:`STATE_INT_FIELDS` and :data:`STATE_META_TYPES` are the
machine-readable schema the logger checks every sample against (``log_schema.py``).  The
sink that publishes them is ``zenoh_sink.py``; the README (section zenoh-missions-logs)
documents the fields.
"""

from __future__ import annotations

import operator
from typing import Any, Mapping

import orjson

from ..core import layout
from ..core.snapshot import Snapshot
from ..service.sinks import VehicleStatus

SCHEMA_VERSION = 1
STATE_SCHEMA = f"tiltrotor.state/{SCHEMA_VERSION}"
STATUS_SCHEMA = f"tiltrotor.status/{SCHEMA_VERSION}"
GAIT_SCHEMA = f"tiltrotor.gait/{SCHEMA_VERSION}"
PARAM_SCHEMA = f"tiltrotor.param/{SCHEMA_VERSION}"

#: numeric fields of a state sample, in order: the SAMPLE columns of the core's one state-row
#: definition (layout.STATE_ROW; world frame ENU, body frame FLU, SI units)
STATE_FIELDS = layout.SAMPLE_COLUMNS
#: the numeric fields above that are integers (the others are floats; null = not finite)
STATE_INT_FIELDS = frozenset(layout.INTEGER_COLUMNS & set(STATE_FIELDS))
#: each state field's value, found by name in a Snapshot's values
_STATE_VALUES = operator.itemgetter(*(layout.LOG_INDEX[name] for name in STATE_FIELDS))
#: non-numeric fields of a state sample and their JSON types (what a subscriber checks)
STATE_META_TYPES: Mapping[str, type] = {
    "schema": str, "seq": int, "t_us": int, "sysid": int, "mode": str, "armed": bool,
    "landed_state": str, "on_ground": bool, "failsafe": str, "exit_reason": str,
}
STATE_META_FIELDS = tuple(STATE_META_TYPES)


def state_sample(seq: int, snap: Snapshot, status: VehicleStatus, sysid: int) -> dict[str, Any]:
    """The ``state`` payload for one snapshot (before JSON encoding); ``sysid`` as in the key.
    The numbers are the snapshot's own columns, by name (error = reference - position, as in
    the core's state table)."""
    out = {
        "schema": STATE_SCHEMA, "seq": seq, "t_us": snap.t_us, "sysid": sysid,
        "mode": status.mode, "armed": status.armed, "landed_state": status.landed_state,
        "on_ground": snap.on_ground, "failsafe": status.failsafe, "exit_reason": snap.exit_reason.name,
    }
    out.update(zip(STATE_FIELDS, _STATE_VALUES(snap.values)))
    for name in STATE_INT_FIELDS:
        out[name] = int(out[name])
    return out


def gait_sample(seq: int, snap: Snapshot, status: VehicleStatus, colour: str, sysid: int) -> dict[str, Any]:
    a = snap.tilt_rad
    return {"schema": GAIT_SCHEMA, "seq": seq, "t_us": snap.t_us, "sysid": sysid,
            "gait": status.gait, "colour": colour, "gait_phase": snap.gait_phase,
            "alpha1_rad": a[0], "alpha2_rad": a[1], "alpha3_rad": a[2], "alpha4_rad": a[3],
            "det_ratio": snap.det_ratio}


def encode_json(obj: Mapping[str, Any]) -> bytes:
    """Strict JSON (RFC 8259 has no NaN/Infinity): orjson writes non-finite numbers as null."""
    return orjson.dumps(obj, default=_plain)


def _plain(value: Any) -> Any:
    """NumPy scalars (e.g. a parameter value) as plain numbers; anything else as text."""
    return value.item() if hasattr(value, "item") else str(value)
