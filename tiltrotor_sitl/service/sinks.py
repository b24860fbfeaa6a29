"""The contract between the service loop and its edge adapters (MAVLink, Zenoh, logs).

The service loop owns the Simulation.  After each loop iteration it hands every sink
an immutable :class:`~tiltrotor_sitl.core.snapshot.Snapshot` plus a :class:`VehicleStatus`
(mode, arming, parameters: what the flight logic knows and the core does not).
Sinks decide their own rates in *simulation* time (``snapshot.t_us``); they never
read the wall clock for rates, never touch the Simulation, and never raise: a sink
that fails reports it through its own channel and keeps the loop alive.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Protocol

from ..core.snapshot import Snapshot


@dataclass(frozen=True)
class VehicleStatus:
    """What the flight logic adds to a snapshot."""

    system_id: int
    #: PX4-style mode name, e.g. "AUTO.LOITER", "OFFBOARD", "POSCTL"
    mode: str
    armed: bool
    #: MAV_LANDED_STATE name without prefix: ON_GROUND, TAKEOFF, IN_AIR, LANDING
    landed_state: str
    #: active failsafe, "" when none (e.g. "offboard setpoint loss: hold")
    failsafe: str = ""
    gait: str = ""
    #: every MAVLink parameter, name -> value (what PARAM_REQUEST_LIST returns)
    params: Mapping[str, float] = field(default_factory=dict)


class TelemetrySink(Protocol):
    def publish(self, snapshot: Snapshot, status: VehicleStatus) -> None:
        """Called after every loop iteration; publish what is due at ``snapshot.t_us``."""

    def status_text(self, t_us: int, severity: int, text: str) -> None:
        """A human-readable event (MAV_SEVERITY numbering: 0 emergency .. 7 debug)."""

    def close(self) -> None:
        """Flush and release everything; called once at shutdown (also on SIGINT/SIGTERM)."""
