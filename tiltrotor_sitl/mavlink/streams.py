"""Telemetry streams: PX4 SITL's default rates per link profile, scheduled in simulation time.

The profiles come from PX4's own stream tables (:mod:`.px4_streams`): ``gcs`` is PX4's
*normal* mode with SITL's overrides, ``api`` its *onboard* mode, minus the messages this
vehicle declines (each with its reason), plus the product's extras.

A :class:`StreamSchedule` belongs to one link.  Each stream has an interval (µs of
simulation time) and the time it is next due; a due stream is sent once and its next
time advances by whole intervals from where it was (never from "now"), so the average
rate is exact however the loop's chunks fall: 1800 LOCAL_POSITION_NED in 60 s at 30 Hz.
The service advances the simulation to the next due time, rounded up to the grid of the
fastest stream (see MavlinkEndpoint.next_due_us).

Bandwidth budget (README "Resource bounds"), as PX4 has one per mavlink instance (its ``-r`` data rate;
``Mavlink::update_rate_mult`` scales streams whose theoretical bandwidth exceeds it): a link
declares ``budget_B_s``, bytes per *simulated* second, and the streams' theoretical bandwidth
(sum of frame bytes x rate, the frame counted at its full, signed size) never exceeds it.  A
rate request (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM) that would is clamped to what is left
(:meth:`StreamSchedule.fit_interval`); the endpoint reports the clamp.  Unlike PX4, which scales
*every* stream down, only the requested stream is limited: a request cannot slow the
HEARTBEAT or the position stream another client relies on.
"""

from __future__ import annotations

import math
from typing import Callable

from pymavlink.dialects.v20 import common as mav

from .px4_streams import PX4_PROFILE_LISTS, profile_rates_by_name

M = mav  # short alias for the ids below

#: msgid -> Hz per link profile, derived from PX4's own lists (px4_streams.py, the one definition)
PROFILE_RATES_HZ: dict[str, dict[int, float]] = {
    profile: {getattr(mav, "MAVLINK_MSG_ID_" + name): hz for name, hz in profile_rates_by_name(profile).items()}
    for profile in PX4_PROFILE_LISTS
}

#: REQUEST_DATA_STREAM groups (ArduPilot's grouping, which MAVProxy expects)
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                    M.MAVLINK_MSG_ID_SCALED_PRESSURE),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                                        M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS),
    M.MAV_DATA_STREAM_RAW_CONTROLLER: (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, M.MAVLINK_MSG_ID_NAMED_VALUE_INT,
                               M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_SYSTEM_TIME,
                               M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_ODOMETRY,
                               M.MAVLINK_MSG_ID_ALTITUDE, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS, M.MAVLINK_MSG_ID_WIND_COV,
                               M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, M.MAVLINK_MSG_ID_PING, M.MAVLINK_MSG_ID_TIMESYNC),
}
DATA_STREAM_GROUPS[M.MAV_DATA_STREAM_ALL] = tuple(sorted({m for g in DATA_STREAM_GROUPS.values() for m in g}))

#: the fastest stream allowed (one message per physics step at 1 kHz)
MIN_INTERVAL_US = 1000
#: the slowest rate a clamped request is granted (PX4's MAVLINK_MAX_INTERVAL is 10 s as well)
MAX_INTERVAL_US = 10_000_000
#: per-link bandwidth budget, bytes per simulated second (``--mavlink-rate``): about 3x what the
#: busiest default profile (api, 27 kB/s counted at full signed frame size) needs, so a client
#: may raise a few streams to 100-250 Hz, while 31 requests for 1 kHz streams (1.24 MB/s
#: on the tlog) are refused.  PX4 SITL declares 4 MB/s (``-r 4000000``) for a C++ loop; this
#: loop is Python and every byte it sends also lands in the tlog.
DEFAULT_BUDGET_B_S = 80_000


def interval_us(rate_hz: float) -> int:
    return max(MIN_INTERVAL_US, int(round(1e6 / rate_hz)))


class StreamSchedule:
    """One link's streams: msgid -> [interval_us, next_due_us]."""

    def __init__(self, profile: str, t0_us: int = 0, streamable: frozenset[int] | None = None):
        self.profile = profile
        self.defaults = {m: interval_us(hz) for m, hz in PROFILE_RATES_HZ[profile].items()}
        self.streamable = streamable
        self.streams: dict[int, list[int]] = {m: [iv, t0_us] for m, iv in self.defaults.items()}
        self._next = t0_us
        self._min_iv: int | None = None
        #: streams whose rate a REQUEST_DATA_STREAM set: rates.py restores their defaults when the
        #: link's clients have all gone silent (SET_MESSAGE_INTERVAL's changes last, as in PX4)
        self.group_set: set[int] = set()

    def next_due_us(self) -> int | None:
        return self._next if self.streams else None

    def min_interval_us(self) -> int:
        if self._min_iv is None:
            self._min_iv = min((s[0] for s in self.streams.values()), default=1_000_000)
        return self._min_iv

    def due(self, t_us: int) -> list[int]:
        """The streams due at ``t_us`` (each once), in a stable order; advances their schedules."""
        if not self.streams or t_us < self._next:
            return []
        out = []
        nxt = None
        for msgid, slot in self.streams.items():
            iv, due = slot
            if due <= t_us:
                out.append(msgid)
                due += iv
                if due <= t_us:  # we were late by more than an interval: skip, do not burst
                    due += ((t_us - due) // iv + 1) * iv
                slot[1] = due
            if nxt is None or due < nxt:
                nxt = due
        self._next = nxt if nxt is not None else t_us
        return out

    def restore_group_rates(self, t_us: int) -> None:
        """The streams a REQUEST_DATA_STREAM set back at the profile's defaults (off when the
        profile has none), due at ``t_us``."""
        for msgid in self.group_set:
            self.set_interval(msgid, 0, t_us)
        self.group_set = set()

    def interval(self, msgid: int) -> int:
        """MESSAGE_INTERVAL semantics: µs, -1 when off."""
        slot = self.streams.get(msgid)
        return slot[0] if slot else -1

    def set_interval(self, msgid: int, interval: int, t_us: int) -> None:
        """``interval`` µs > 0 sets, -1 stops, 0 restores the profile default (SET_MESSAGE_INTERVAL)."""
        if interval == 0:
            interval = self.defaults.get(msgid, -1)
        if interval < 0:
            self.streams.pop(msgid, None)
        else:
            iv = max(MIN_INTERVAL_US, int(interval))
            self.streams[msgid] = [iv, t_us]
        self._recompute()

    def bandwidth_B_s(self, size_of: Callable[[int], int], exclude: int | None = None) -> float:
        """The streams' theoretical bandwidth, bytes per simulated second (``size_of``: frame
        bytes one emission of a message costs)."""
        return sum(size_of(m) * 1e6 / slot[0] for m, slot in self.streams.items() if m != exclude)

    def fit_interval(self, msgid: int, interval: int, budget_B_s: float, size_of: Callable[[int], int]) -> int | None:
        """The interval (µs) to grant a request for ``interval``: itself when it fits in the
        budget next to the other streams, else the shortest that fits, or None when not even
        one message per ``MAX_INTERVAL_US`` fits."""
        room = budget_B_s - self.bandwidth_B_s(size_of, exclude=msgid)
        size = size_of(msgid)
        iv = max(MIN_INTERVAL_US, int(interval))
        if size * 1e6 / iv <= room:
            return iv
        if room <= 0 or size * 1e6 / room > MAX_INTERVAL_US:
            return None
        return max(iv, math.ceil(size * 1e6 / room))

    def scale_to(self, budget_B_s: float, size_of: Callable[[int], int]) -> float:
        """PX4's rate multiplier for a profile that does not fit its link: every stream slowed
        by the same factor (returned; 1.0 when it fits)."""
        total = 1.0
        for _ in range(16):  # streams pinned at MAX_INTERVAL_US leave the rest a bigger factor
            used = self.bandwidth_B_s(size_of)
            free = [slot for slot in self.streams.values() if slot[0] < MAX_INTERVAL_US]
            if used <= budget_B_s or not free:
                break
            factor = used / budget_B_s
            total *= factor
            for slot in free:
                slot[0] = min(MAX_INTERVAL_US, max(MIN_INTERVAL_US, math.ceil(slot[0] * factor)))
        self._recompute()
        return total

    def set_rate(self, msgid: int, rate_hz: float, t_us: int) -> None:
        self.set_interval(msgid, interval_us(rate_hz) if rate_hz > 0 else -1, t_us)

    def _recompute(self) -> None:
        self._min_iv = None
        self._next = min((s[1] for s in self.streams.values()), default=0)
