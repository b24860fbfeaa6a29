"""The compiled telemetry path: one call per loop iteration builds every due payload and frames
it for every link (:mod:`.telemetry_kernel`), byte for byte what :class:`.codec.Telemetry` and
:class:`.wire.Framer` produce.

This side derives each message's layout from pymavlink's generated class (declared order,
wire offsets from ``ordered_fieldnames``/``array_lengths``, types, ``crc_extra``; nothing is
re-declared), fills the kernel's input slots from the snapshot and the vehicle, and falls
back to Python where the kernel cannot answer:

* a message whose builder is not compiled (ORBIT_EXECUTION_STATUS, built only while an orbit
  runs) or that Python built already in this iteration (``Telemetry._cache``: the budget check,
  a rate request) is handed to the kernel as Python's payloads;
* a message the kernel reports FAILED (a value Python could not pack) is built by Python,
  which reports the exception once and sends nothing, exactly as the Python path;
* a geodetic fix outside the anchor (``LocalGeodetic``, re-anchored by pymap3d) makes the
  whole iteration run on the Python path;
* signed links always take the Python path (the signature is Python's, signing.py).
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mav

from ..core import kernel as core_kernel
from ..core.geodesy import ANCHOR_RADIUS_M
from . import codec, px4, px4_messages
from . import telemetry_kernel as tk

#: the compiled builders' message classes, in telemetry_kernel's K_<MESSAGE NAME> order
COMPILED = tuple(mav.mavlink_map[getattr(mav, "MAVLINK_MSG_ID_" + name[2:])]
                 for name, _ in sorted(((n, k) for n, k in vars(tk).items() if n.startswith("K_")), key=lambda nk: nk[1]))
assert len(COMPILED) == tk.N_KINDS

_TYPES = {"uint8_t": tk.T_U8, "int8_t": tk.T_I8, "uint16_t": tk.T_U16, "int16_t": tk.T_I16, "uint32_t": tk.T_U32,
          "int32_t": tk.T_I32, "uint64_t": tk.T_U64, "int64_t": tk.T_I64, "float": tk.T_F32, "double": tk.T_F64,
          "char": tk.T_CHAR}


def field_rows(cls) -> list[tuple[int, int, int]]:
    """(wire offset, type, elements) of each field of a pymavlink message class, in declared order."""
    offset_of = {}
    off = 0
    for w, name in enumerate(cls.ordered_fieldnames):
        t = _TYPES[cls.fieldtypes[cls.fieldnames.index(name)]]
        n = max(1, cls.array_lengths[w])
        offset_of[name] = (off, t, n)
        off += int(tk._SIZE[t]) * n
    assert off == cls.unpacker.size, cls.msgname
    return [offset_of[name] for name in cls.fieldnames]


#: message ids with a builder (Telemetry.builders) that the kernel cannot build: Python's payloads
def _external_ids() -> list[int]:
    return sorted(codec.Telemetry(None, None, 0).streamable - {cls.id for cls in COMPILED})


EXTERNAL = tuple(_external_ids())
#: msgid -> code (a row of LAYOUT)
CODE = {cls.id: k for k, cls in enumerate(COMPILED)} | {m: tk.N_KINDS + j for j, m in enumerate(EXTERNAL)}
N_CODES = len(CODE)


def _layout() -> tuple[np.ndarray, np.ndarray]:
    lay = np.zeros((N_CODES, 6), dtype=np.int64)
    rows: list[tuple[int, int, int]] = []
    for k, cls in enumerate(COMPILED):
        f0 = len(rows)
        rows += field_rows(cls)
        lay[k] = (k, cls.id, cls.crc_extra, f0, len(rows), cls.unpacker.size)
    for m in EXTERNAL:
        cls = mav.mavlink_map[m]
        lay[CODE[m]] = (-1, m, cls.crc_extra, 0, 0, cls.unpacker.size)
    return lay, np.array(rows, dtype=np.int64).reshape(-1, 3)


LAYOUT, FIELDS = _layout()

#: the snapshot groups the kernel reads (kernel.ROW_GROUPS: the one state-row definition), X_* order
_GROUPS = ("position_enu_m", "velocity_enu_m_s", "euler_rad", "quat_enu_flu", "omega_flu_rad_s", "rotor_speed_rad_s",
           "tilt_rad", "reference_position_enu_m", "reference_velocity_enu_m_s", "reference_yaw_rad", "det_ratio",
           "gait_phase", "saturated_steps")
SNAPSHOT_INDEX = np.array([core_kernel.ROW_GROUPS[g][0] for g in _GROUPS], dtype=np.int64)
assert len(SNAPSHOT_INDEX) == tk.N_X

#: what each message needs besides the snapshot, as bits of a mask (filled only when due)
NEED_BATTERY, NEED_SYS, NEED_MISSION = 1, 2, 4
_NEED = {mav.MAVLINK_MSG_ID_SYS_STATUS: NEED_BATTERY | NEED_SYS, mav.MAVLINK_MSG_ID_BATTERY_STATUS: NEED_BATTERY,
         mav.MAVLINK_MSG_ID_MISSION_CURRENT: NEED_MISSION}


def _constants(I: np.ndarray) -> None:
    """The Python path's constants, from the modules that define them."""
    for slot, value in ((tk.I_C_TYPE, mav.MAV_TYPE_QUADROTOR), (tk.I_C_AUTOPILOT, mav.MAV_AUTOPILOT_PX4),
                        (tk.I_C_MAVLINK_VERSION, 3), (tk.I_C_VTOL, mav.MAV_VTOL_STATE_UNDEFINED),
                        (tk.I_C_FIX, mav.GPS_FIX_TYPE_3D_FIX), (tk.I_C_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_NED),
                        (tk.I_C_FRAME_BODY_FRD, mav.MAV_FRAME_BODY_FRD), (tk.I_C_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_INT),
                        (tk.I_C_TARGET_MASK, px4_messages._TARGET_MASK), (tk.I_C_EST_TYPE, mav.MAV_ESTIMATOR_TYPE_AUTOPILOT),
                        (tk.I_C_EST_GOOD, px4_messages._ESTIMATOR_GOOD), (tk.I_C_IMU_FIELDS, codec.HIGHRES_IMU_FIELDS),
                        (tk.I_C_BAT_FUNCTION, mav.MAV_BATTERY_FUNCTION_ALL), (tk.I_C_BAT_TYPE, mav.MAV_BATTERY_TYPE_LIPO),
                        (tk.I_C_BAT_CHARGE, mav.MAV_BATTERY_CHARGE_STATE_OK), (tk.I_C_INT16_MAX, codec.INT16_MAX),
                        (tk.I_C_UINT16_MAX, codec.UINT16_MAX)):
        I[slot] = value
    for slot, name in ((tk.I_NAME_DET, codec.NAME_DET_RATIO), (tk.I_NAME_PHASE, codec.NAME_GAIT_PHASE),
                       (tk.I_NAME_SAT, codec.NAME_SAT_COUNT)):
        I[slot:slot + 10] = list(name.ljust(10, b"\0"))


class CompiledTelemetry:
    """The kernel's buffers for one endpoint, and the iteration's inputs (module doc)."""

    def __init__(self, tel: codec.Telemetry, n_links: int):
        self.tel = tel
        ns = len(core_kernel.SNAPSHOT_COLUMNS)
        sizes = tk.work_sizes(N_CODES, len(FIELDS), n_links, ns)
        self.ST = np.zeros(sizes[0], dtype=np.int64)
        self.ST[:2] = N_CODES, len(FIELDS)
        self.ST[2:] = np.concatenate([LAYOUT.ravel(), FIELDS.ravel(), SNAPSHOT_INDEX])
        self.Wf = np.zeros(sizes[1])
        self.Wi = np.zeros(sizes[2], dtype=np.int64)
        self.Wi[0] = n_links
        self.Wb = np.zeros(sizes[3], dtype=np.uint8)
        (_, _, _, self.F, self.S, self.I, self.pln, self.pll, self.meta, self.plan, self.ends, self.pl,
         self.out) = tk.views(self.ST, self.Wf, self.Wi, self.Wb)
        self.pln[:] = tk.TO_BUILD
        _constants(self.I)
        self.F[tk.F_TWO] = 2.0
        self._measured = self._status = self._config = self._home = self._anchor = None
        #: iterations the kernel handed to Python (re-anchoring), messages Python built for it
        self.python_iterations = 0
        self.python_payloads = 0
        self.plan[:, 0] = 0
        self._call()  # compile, or load numba's cache, now: not in the loop's first iteration

    def _call(self) -> int:
        return tk.build(self.ST, self.Wf, self.Wi, self.Wb)

    # ------------------------------------------------------------------ inputs
    def _slow_inputs(self) -> None:
        """What changes only with a parameter, a new home, a re-anchor or a mode change."""
        tel, F, I = self.tel, self.F, self.I
        v = tel.vehicle
        cfg = v.config
        if cfg is not self._config:
            self._config = cfg
            lim = cfg.limits
            F[tk.F_WMAX], F[tk.F_TILT_MIN], F[tk.F_TILT_MAX] = lim.rotor_speed_max_rad_s, lim.tilt_min_rad, lim.tilt_max_rad
            F[tk.F_WIND:tk.F_WIND + 3] = cfg.plant.wind_enu_m_s
            I[tk.I_ACC_MM] = codec.gps_accuracy_mm(cfg.simulation.gps_noise_m)
        if v.home is not self._home:
            self._home = h = v.home
            o = tel.geo.home
            F[tk.F_HOME:tk.F_HOME + 3] = h.lat_deg, h.lon_deg, h.alt_m
            F[tk.F_ORIGIN:tk.F_ORIGIN + 3] = o.lat_deg, o.lon_deg, o.alt_m
        geo = tel.geo
        if geo._anchor_geo is not self._anchor:
            self._anchor = geo._anchor_geo
            F[tk.F_ANC_ENU:tk.F_ANC_ENU + 3] = geo._anchor_enu
            F[tk.F_ANC_GEO:tk.F_ANC_GEO + 3] = geo._anchor_geo
            F[tk.F_JAC:tk.F_JAC + 9] = [c for row in geo._jac for c in row]
            F[tk.F_RADIUS] = ANCHOR_RADIUS_M
        st = tel.status
        if st is not self._status:
            self._status = st
            I[tk.I_BASE_MODE], I[tk.I_CUSTOM_MODE] = px4.base_mode(st.mode, st.armed), px4.custom_mode(st.mode)
            I[tk.I_SYS_STATE] = codec.system_status(st)
            I[tk.I_LANDED] = codec.LANDED.get(st.landed_state, 0)
            I[tk.I_MISSION_MODE] = codec.mission_mode(st)

    def _inputs(self, snap, need: int) -> None:
        F, I = self.F, self.I
        self.S[:] = snap.values
        I[tk.I_T] = snap.t_us
        m = snap.measured
        if m is not self._measured:
            self._measured = m
            F[tk.F_ACC:tk.F_GNSS_V + 3] = (*m.accel_flu_m_s2, *m.gyro_flu_rad_s, *m.mag_flu_gauss,
                                           *m.gnss_position_enu_m, *m.gnss_velocity_enu_m_s)
            F[tk.F_PRESS], F[tk.F_PALT], F[tk.F_TEMP] = m.pressure_hpa, m.pressure_altitude_m, m.temperature_c
            I[tk.I_IMU_T], I[tk.I_GNSS_T], I[tk.I_BARO_T] = m.imu_t_us, m.gnss_t_us, m.baro_t_us
        self._slow_inputs()
        tel = self.tel
        if need & NEED_BATTERY:
            b = tel.battery
            F[tk.F_CELL_V:tk.F_ENERGY + 1] = b.cell_voltage, b.current_a, b.remaining, b.consumed_mah, b.energy_j
        if need & NEED_SYS:
            v = tel.vehicle
            I[tk.I_PRESENT], I[tk.I_HEALTH] = codec.sensors_present(v), codec.sensors_health(v)
            I[tk.I_LOAD], I[tk.I_ERRORS] = int(v.load_permille), min(v.errors_comm, codec.UINT16_MAX)
        if need & NEED_MISSION:
            v = tel.vehicle
            I[tk.I_MSEQ], I[tk.I_MTOTAL], I[tk.I_MSTATE] = v.mission_seq, v.mission_total, v.mission_state
        I[tk.I_EPOCH] = tel.epoch_us
        I[tk.I_PING] = tel._ping_seq

    def _supply(self, c: int, payloads: list[bytes]) -> bool:
        """Python's payloads for code ``c`` (False: more than the kernel has room for)."""
        if len(payloads) > tk.MAX_PAYLOADS:
            return False
        for w, p in enumerate(payloads):
            base = (c * tk.MAX_PAYLOADS + w) * tk.PAYLOAD_ROOM
            self.pl[base:base + len(p)] = np.frombuffer(p, dtype=np.uint8)
            self.pll[c, w] = len(p)
        self.pln[c] = len(payloads)
        return True

    # ------------------------------------------------------------------ one iteration
    def frames(self, snap, dues: list[list[int]], framers) -> list[list[bytes]] | None:
        """Every link's frames for its due message ids (``dues``, in order), sequence numbers
        from its framer; None: the Python path must build this iteration (nothing changed)."""
        plan = self.plan
        need = 0
        external = []
        for li, due in enumerate(dues):
            n = len(due)
            plan[li, 0] = n
            if n:
                codes = [CODE[m] for m in due]
                plan[li, 1:1 + n] = codes
                for m in due:
                    need |= _NEED.get(m, 0)
                    if m in EXTERNAL:
                        external.append(m)
        tel = self.tel
        cached = tel._cache
        for m in [*external, *(m for m in cached if m in CODE)]:
            if self.pln[CODE[m]] == tk.TO_BUILD and not self._supply(CODE[m], tel.payloads(m)):
                self.pln[:] = tk.TO_BUILD
                return None
        self._inputs(snap, need)
        meta = self.meta
        for li, fr in enumerate(framers):
            meta[li, tk.M_SYSID], meta[li, tk.M_COMPID], meta[li, tk.M_SEQ] = fr.system_id, fr.component_id, fr.seq
        r = self._call()
        if r == 2:
            self.python_iterations += 1
            return None
        if r == 1:
            for c in np.flatnonzero(self.pln == tk.FAILED).tolist():
                self.python_payloads += 1
                self._supply(c, tel.payloads(int(LAYOUT[c, tk.L_MSGID])))  # reports the exception once
            tk.frame_links(self.ST, self.Wf, self.Wi, self.Wb)
        tel._ping_seq = int(self.I[tk.I_PING])
        data = self.out[:meta[-1, tk.M_END]].tobytes()
        result = []
        start = 0
        for li, fr in enumerate(framers):
            fr.seq = int(meta[li, tk.M_SEQ])
            ends = self.ends[li, :meta[li, tk.M_FRAMES]].tolist()
            frames = []
            for e in ends:
                frames.append(data[start:e])
                start = e
            result.append(frames)
        return result
