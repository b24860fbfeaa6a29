"""The offboard converter: an ENU setpoint -> the SegmentReference to fly from the next step.

Field by field (type_mask semantics were resolved by the codec, NaN = unused):

* a given position is held, with its velocity and acceleration as feed-forward;
* a velocity-only axis continues from the current reference position (integrated
  velocity), re-based on the vehicle when the reference ran more than
  ``VELOCITY_REBASE_M`` ahead of it;
* an acceleration-only axis continues from the reference's position and velocity;
* an unused axis holds where its reference is.

Between setpoints the reference extrapolates along its velocity (core/events.py), which keeps a
20 Hz circle smooth.  Yaw: a given yaw is held, else the reference's; a given yaw rate
turns it.
"""

from __future__ import annotations

import math

from ..core.events import SegmentReference
from .types import Setpoint

#: a velocity-only offboard axis re-bases on the vehicle when its reference ran this far ahead
VELOCITY_REBASE_M = 2.0


def setpoint_anchor_us(t_us: int, sp: Setpoint, loss_timeout_s: float) -> int:
    """Where a held position setpoint's extrapolation starts [ours, beyond PX4].

    A position (+ velocity/acceleration) setpoint says where to be at one instant and how to
    move on from there.  PX4 takes that instant to be the arrival; at a high speed-up the
    transport lag of a script then becomes a position error of v * lag.  When the sender
    stamped the message with the *vehicle's* clock (its time_boot_ms lies within the last
    COM_OF_LOSS_T of ours, as MAVSDK-style scripts that follow the vehicle's clock do), the
    extrapolation starts at that stamp instead.  Any other stamp (0, or the sender's own
    boot clock) falls outside the window, and the arrival is used, as PX4 does."""
    if sp.sent_time_boot_ms is None:
        return t_us
    now_ms = (t_us // 1000) & 0xFFFFFFFF
    age_ms = (now_ms - int(sp.sent_time_boot_ms)) & 0xFFFFFFFF  # time_boot_ms wraps at 2^32
    if age_ms <= int(loss_timeout_s * 1000):
        return max(0, t_us - age_ms * 1000)
    return t_us


def reference_from_setpoint(t_us: int, sp: Setpoint, ref: SegmentReference, here_enu_m,
                            loss_timeout_s: float) -> SegmentReference:
    """The reference that flies ``sp`` from ``t_us``, given the reference flown until now and
    the vehicle's position (both ENU)."""
    ref_p, ref_v, ref_yaw = ref.at(t_us)
    pos, vel, acc = sp.position_enu_m, sp.velocity_enu_m_s, sp.acceleration_enu_m_s2
    p0, v0, a0 = [0.0] * 3, [0.0] * 3, [0.0] * 3
    for k in range(3):
        has_p, has_v, has_a = not math.isnan(pos[k]), not math.isnan(vel[k]), not math.isnan(acc[k])
        if has_p:
            p0[k] = float(pos[k])
        elif has_v:
            p0[k] = ref_p[k] if abs(ref_p[k] - here_enu_m[k]) <= VELOCITY_REBASE_M else here_enu_m[k]
        elif has_a:
            p0[k] = ref_p[k]
            v0[k] = ref_v[k]
        else:
            p0[k] = ref_p[k]  # unused axis: hold where its reference is
        if has_v:
            v0[k] = float(vel[k])
        if has_a:
            a0[k] = float(acc[k])
    yaw = ref_yaw if math.isnan(sp.yaw_enu_rad) else sp.yaw_enu_rad
    rate = 0.0 if math.isnan(sp.yaw_rate_enu_rad_s) else sp.yaw_rate_enu_rad_s
    positioned = all(not math.isnan(pos[k]) or (math.isnan(vel[k]) and math.isnan(acc[k])) for k in range(3))
    t0 = setpoint_anchor_us(t_us, sp, loss_timeout_s) if positioned else t_us
    return SegmentReference(tuple(p0), tuple(v0), tuple(a0), yaw, rate, t0)
