"""The 3-D scene of one vehicle, from one state row: the ONE definition of what the live view
(``tiltrotor-sitl view``), the MCAP logger and the README picture show.

A row (the logger's columns, ``log_schema.LOG_COLUMN_NAMES``) becomes plain dicts shaped
exactly like the Foxglove schemas (``foxglove.FrameTransform``, ``foxglove.SceneUpdate``,
``foxglove.Log``; field names as in those schemas, times in integer nanoseconds), so the
same data feeds the Foxglove SDK (``foxglove_messages.py`` turns them into its messages)
and matplotlib (``analysis`` renders the README picture from them).

Frames are the core's (docs/model.md §2), which are also ROS's and Foxglove's: the world
``world`` is ENU (Z up) and each vehicle's body frame ``vehicle<sysid>`` is FLU.

Geometry, from the plant's own matrices (paper eq. 2, ``core.model.thrust_matrix``): rotor
i sits at ``L * ARM_AXES[i]`` in the body frame and tilts about its own arm by alpha_i, so
its disc normal is the column i of F(alpha) / K_f times the spin sign; its thrust arrow has
the length ``ARROW_M_PER_N * K_f * varpi_i^2``.

Pure: no I/O, no clock.  The only state is the bounded trail kept by :class:`SceneBuilder`.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, Mapping

from ..core.params import VehicleParams

WORLD_FRAME = "world"
#: rotor i's arm, a unit vector in the body frame (FLU): 1 front, 2 left, 3 back, 4 right
#: (where tau(alpha) of paper eq. 4 puts them)
ARM_AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0))
#: drawn rotor radius as a share of the arm length (the model has no propeller size)
ROTOR_RADIUS_OF_ARM = 0.4
DISC_THICKNESS_M = 0.008
ARM_THICKNESS_M = 0.012
#: thrust arrows: metres per newton (hover, about 1.05 N a rotor, draws 0.16 m)
ARROW_M_PER_N = 0.15
#: the flown trail and the reference path keep this many points (a bound: 60 s at 50 Hz)
TRAIL_POINTS = 3000
#: the trail, reference path and grid are re-sent this often in vehicle time, so a player
#: that seeks into an MCAP file has them within a second
SLOW_PERIOD_US = 1_000_000
GRID_HALF_SIZE_M = 5.0
GRID_STEP_M = 0.5
ROTOR_COLOURS = ((0.90, 0.30, 0.25, 1.0), (0.25, 0.60, 0.90, 1.0), (0.95, 0.75, 0.20, 1.0), (0.35, 0.80, 0.40, 1.0))
_GREY = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 1.0}
_REF = {"r": 1.0, "g": 0.2, "b": 0.8, "a": 1.0}
_TRAIL = {"r": 0.1, "g": 0.8, "b": 0.9, "a": 1.0}
_LINE_STRIP, _LINE_LIST = 0, 2  # foxglove.LinePrimitive type


def vehicle_frame(sysid: int) -> str:
    return f"vehicle{int(sysid)}"


def _colour(rgba) -> dict[str, float]:
    return dict(zip("rgba", rgba))


def _vec(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _quat(w: float, x: float, y: float, z: float) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _axis_angle(axis, angle_rad: float) -> tuple[float, float, float, float]:
    h = 0.5 * angle_rad
    s = math.sin(h)
    return (math.cos(h), axis[0] * s, axis[1] * s, axis[2] * s)


def _qmul(a, b) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


#: an arrow points along its pose's +x; this turns +x onto +z (the disc normal)
_X_TO_Z = _axis_angle((0.0, 1.0, 0.0), -0.5 * math.pi)


def rotor_orientation(i: int, alpha_rad: float) -> tuple[float, float, float, float]:
    """Rotor i's disc in the body frame, (w, x, y, z): a turn of alpha_i about its own arm.
    Its +z is the model's thrust direction, column i of F(alpha)/K_f times the spin sign."""
    return _axis_angle(ARM_AXES[i], alpha_rad)


def tilt_from_orientation(i: int, q: Mapping[str, float]) -> float:
    """alpha_i back from a rotor disc's orientation (the inverse of :func:`rotor_orientation`)."""
    ax = ARM_AXES[i]
    return 2.0 * math.atan2(q["x"] * ax[0] + q["y"] * ax[1] + q["z"] * ax[2], q["w"])


def _num(row: Mapping[str, Any], name: str) -> float:
    v = row.get(name)
    return 0.0 if v is None or not math.isfinite(float(v)) else float(v)


def _time(t_us: int) -> int:
    return int(t_us) * 1000


def frame_transform(row: Mapping[str, Any]) -> dict[str, Any]:
    """world -> vehicle<sysid>: the vehicle's position (ENU) and attitude (quaternion, FLU)."""
    qw, qx, qy, qz = (_num(row, n) for n in ("qw", "qx", "qy", "qz"))
    if qw == qx == qy == qz == 0.0:
        qw = 1.0
    return {"timestamp": _time(row["t_us"]), "parent_frame_id": WORLD_FRAME,
            "child_frame_id": vehicle_frame(row["sysid"]),
            "translation": _vec(_num(row, "x_m"), _num(row, "y_m"), _num(row, "z_m")),
            "rotation": _quat(qw, qx, qy, qz)}


def airframe_entity(row: Mapping[str, Any], vehicle: VehicleParams) -> dict[str, Any]:
    """The body: four arms, four tilted discs and four thrust arrows (body frame)."""
    L = vehicle.arm_length_m
    kf = vehicle.k_f_N_s2_rad2
    frame = vehicle_frame(row["sysid"])
    arms, discs, arrows = [], [], []
    for i, axis in enumerate(ARM_AXES):
        tip = _vec(L * axis[0], L * axis[1], L * axis[2])
        arms += [_vec(0, 0, 0), tip]
        q = rotor_orientation(i, _num(row, f"tilt{i + 1}_rad"))
        discs.append({"pose": {"position": tip, "orientation": _quat(*q)},
                      "size": _vec(2 * ROTOR_RADIUS_OF_ARM * L, 2 * ROTOR_RADIUS_OF_ARM * L, DISC_THICKNESS_M),
                      "bottom_scale": 1.0, "top_scale": 1.0, "color": _colour(ROTOR_COLOURS[i])})
        w = _num(row, f"rotor{i + 1}_rad_s")
        thrust_N = kf * w * w  # |thrust| = K_f varpi^2 (paper eq. 2)
        arrows.append({"pose": {"position": tip, "orientation": _quat(*_qmul(q, _X_TO_Z))},
                       "shaft_length": ARROW_M_PER_N * thrust_N, "shaft_diameter": 0.008,
                       "head_length": 0.03, "head_diameter": 0.02, "color": _colour(ROTOR_COLOURS[i])})
    return {"timestamp": _time(row["t_us"]), "frame_id": frame, "id": f"{frame}/airframe",
            "lifetime": 0, "frame_locked": True,
            "metadata": [{"key": "mode", "value": str(row.get("mode") or "")},
                         {"key": "armed", "value": str(bool(row.get("armed")))}],
            "lines": [{"type": _LINE_LIST, "pose": {"position": _vec(0, 0, 0), "orientation": _quat(1, 0, 0, 0)},
                       "thickness": ARM_THICKNESS_M, "scale_invariant": False, "points": arms,
                       "color": _GREY}],
            "cylinders": discs, "arrows": arrows}


def reference_entity(row: Mapping[str, Any]) -> dict[str, Any]:
    """The reference point (world frame)."""
    frame = vehicle_frame(row["sysid"])
    p = _vec(_num(row, "ref_x_m"), _num(row, "ref_y_m"), _num(row, "ref_z_m"))
    return {"timestamp": _time(row["t_us"]), "frame_id": WORLD_FRAME, "id": f"{frame}/reference",
            "lifetime": 0, "frame_locked": False,
            "spheres": [{"pose": {"position": p, "orientation": _quat(1, 0, 0, 0)},
                         "size": _vec(0.06, 0.06, 0.06), "color": _REF}]}


def _path_entity(t_us: int, ident: str, points, colour, thickness_m: float) -> dict[str, Any]:
    return {"timestamp": _time(t_us), "frame_id": WORLD_FRAME, "id": ident, "lifetime": 0, "frame_locked": False,
            "lines": [{"type": _LINE_STRIP, "pose": {"position": _vec(0, 0, 0), "orientation": _quat(1, 0, 0, 0)},
                       "thickness": thickness_m, "scale_invariant": False,
                       "points": [_vec(*p) for p in points], "color": colour}]}


def ground_grid_entity(t_us: int) -> dict[str, Any]:
    """A square grid on z = 0 (world frame), GRID_STEP_M apart."""
    n = int(round(GRID_HALF_SIZE_M / GRID_STEP_M))
    h = GRID_HALF_SIZE_M
    pts = []
    for k in range(-n, n + 1):
        c = k * GRID_STEP_M
        pts += [_vec(c, -h, 0), _vec(c, h, 0), _vec(-h, c, 0), _vec(h, c, 0)]
    return {"timestamp": _time(t_us), "frame_id": WORLD_FRAME, "id": "ground_grid", "lifetime": 0,
            "frame_locked": False,
            "lines": [{"type": _LINE_LIST, "pose": {"position": _vec(0, 0, 0), "orientation": _quat(1, 0, 0, 0)},
                       "thickness": 0.005, "scale_invariant": False, "points": pts,
                       "color": {"r": 0.45, "g": 0.45, "b": 0.45, "a": 0.6}}]}


class SceneBuilder:
    """Rows in, Foxglove-shaped messages out; keeps each vehicle's trail (TRAIL_POINTS at most)."""

    def __init__(self, vehicle: VehicleParams | None = None, *, trail_points: int = TRAIL_POINTS):
        self.vehicle = vehicle or VehicleParams()
        self.trail_points = trail_points
        self._trail: dict[int, deque] = {}
        self._ref_path: dict[int, deque] = {}
        self._next_slow_us: dict[int, int] = {}

    def update(self, row: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(frame_transform, scene_update)`` for one row; every SLOW_PERIOD_US of vehicle
        time the scene update also carries the trail, the reference path and the grid."""
        sysid, t_us = int(row["sysid"]), int(row["t_us"])
        trail = self._trail.setdefault(sysid, deque(maxlen=self.trail_points))
        ref = self._ref_path.setdefault(sysid, deque(maxlen=self.trail_points))
        trail.append((_num(row, "x_m"), _num(row, "y_m"), _num(row, "z_m")))
        ref.append((_num(row, "ref_x_m"), _num(row, "ref_y_m"), _num(row, "ref_z_m")))
        entities = [airframe_entity(row, self.vehicle), reference_entity(row)]
        due = self._next_slow_us.get(sysid)
        if due is None or t_us >= due or t_us < due - SLOW_PERIOD_US:  # first, due, or the clock went back
            self._next_slow_us[sysid] = t_us + SLOW_PERIOD_US
            entities += self.slow_entities(sysid, t_us)
        return frame_transform(row), {"deletions": [], "entities": entities}

    def slow_entities(self, sysid: int, t_us: int) -> list[dict[str, Any]]:
        frame = vehicle_frame(sysid)
        return [_path_entity(t_us, f"{frame}/trail", self._trail.get(sysid, ()), _TRAIL, 0.01),
                _path_entity(t_us, f"{frame}/reference_path", self._ref_path.get(sysid, ()), _REF, 0.006),
                ground_grid_entity(t_us)]


_LOG_LEVEL = {0: 5, 1: 5, 2: 5, 3: 4, 4: 3, 5: 2, 6: 2, 7: 1}  # MAV_SEVERITY -> foxglove.LogLevel


def status_log(event: Mapping[str, Any]) -> dict[str, Any] | None:
    """A foxglove.Log for a status event of the vehicle (``<prefix>/<sysid>/status``), or None."""
    t_us = event.get("t_us")
    if not isinstance(t_us, int) or isinstance(t_us, bool) or t_us < 0:
        return None
    kind = event.get("event")
    if kind == "statustext":
        sev = event.get("severity")
        level = _LOG_LEVEL.get(sev, 2) if isinstance(sev, int) else 2
        text = str(event.get("text", ""))
    elif kind in ("state_change", "initial"):
        level = 2
        text = " ".join(f"{name}={event.get(name)}" for name in ("mode", "armed", "landed_state", "failsafe"))
        if kind == "state_change":
            text += " (changed: " + ",".join(str(c) for c in event.get("changed") or ()) + ")"
    else:
        return None
    return {"timestamp": _time(t_us), "level": level, "message": text[:1024],
            "name": vehicle_frame(event.get("sysid") or 0), "file": "", "line": 0}
