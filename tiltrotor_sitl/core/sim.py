"""The simulation: ``Simulation.step(events) -> Snapshot`` on an integer-microsecond clock.

No I/O, no wall clock, no printing.  The only randomness is the sensor stage's seeded
noise (sensors.py), so the same configuration, seed and events give bit-identical output,
measurements included, however the advances are split.

A step is: gait -> controller (on the true state; sensors.py names the estimator seam) ->
plant (RK4) -> ground contact; the sensor stage samples the true state at its own instants
(the kernel logs the row of every instant on the sensor grid during an advance).

Two ways to drive it:
* ``step(events)`` / ``advance(n, events)``: apply events (they take effect at the
  next control step), run one or n physics steps, return a Snapshot.  Adapters (the
  MAVLink service) use these.
* ``run(until_us, log_interval_us)``: the batch path for ``simulate``: the compiled
  kernel runs long stretches and fills the state table itself.

This module is the Simulation (and the batch RunResult); what it is asked (references,
events) is ``events.py``, what it answers (Snapshot, ExitReason) is ``snapshot.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

from . import backend, layout
from .gait import GaitCheck, GaitSpec, check_gait, gait_array, resolve_gait
from .model import hover_det
from .params import SimConfig
from .events import Arm, CircleReference, Disarm, Event, Reference, ResetState, SetConfig, SetReference, reference_array
from .sensors import NoiseStd, SensorStage, Truth
from .snapshot import ExitReason, Snapshot, build_snapshot

_G = layout.ROW_GROUPS  # every offset below is looked up by name in the one state-row definition
_NO_FORCE = (0.0, 0.0, 0.0)
#: the state X from a state-table row (the groups of layout.STATE_ROW that hold X's parts)
_ROW_TO_X = np.empty(layout.N_X, dtype=np.int64)
for _x, _n, _group in ((layout.X_P, 3, "position_enu_m"), (layout.X_V, 3, "velocity_enu_m_s"),
                       (layout.X_Q, 4, "quat_enu_flu"), (layout.X_W, 3, "omega_flu_rad_s"),
                       (layout.X_ROT, 4, "rotor_speed_rad_s"), (layout.X_TILT, 4, "tilt_rad")):
    _ROW_TO_X[_x:_x + _n] = range(*_G[_group])
#: what the sensors read of a row: Truth's position, velocity, attitude, body rates, f_B / m
_POS, _VEL, _QUAT, _RATES, _FORCE = (slice(*_G[g]) for g in (
    "position_enu_m", "velocity_enu_m_s", "quat_enu_flu", "omega_flu_rad_s", "specific_force_flu_m_s2"))
_Z = layout.ROW_P + 2
#: Simulation.run's scratch block without a progress callback: 1024 rows of N_LOG float64 (320 kB)
#: stay in a core's 512 kB L2 between the kernel writing them and the table taking them
RUN_BLOCK_ROWS = 1024

_EXIT_BY_CODE = {
    layout.EXIT_RUNNING: ExitReason.RUNNING,
    layout.EXIT_SINGULAR: ExitReason.SINGULAR,
    layout.EXIT_SATURATED_SINGULAR: ExitReason.SATURATED_SINGULAR,
    layout.EXIT_DIVERGED: ExitReason.DIVERGED,
    layout.EXIT_NONFINITE: ExitReason.NONFINITE,
    layout.EXIT_LOST_CONTROL: ExitReason.LOST_CONTROL,
}

#: what crossed the line when control was lost (layout.C_LOSS_CAUSE), for the failure detail
_LOSS_CAUSE = {
    layout.LOSS_ROLL: "roll {phi:+.1f} deg reached +-90 deg, where det Delta = cos(phi) D_z / m is zero",
    layout.LOSS_PITCH: "pitch {theta:+.1f} deg left the 85 deg Euler chart",
    layout.LOSS_DET_SIGN: "det Delta changed sign between two control steps (roll {phi:+.1f} deg, pitch {theta:+.1f} "
                          "deg): the attitude crossed Delta's singular set",
}


def pack_params(config: SimConfig, armed: bool) -> np.ndarray:
    """Flatten the frozen parameter dataclasses into the kernel's P array."""
    v, pl, lim, c = config.vehicle, config.plant, config.limits, config.controller
    P = np.zeros(layout.N_P)
    P[layout.P_M] = v.mass_kg
    P[layout.P_L] = v.arm_length_m
    P[layout.P_G] = v.gravity_m_s2
    P[layout.P_IXX:layout.P_IZZ + 1] = v.inertia_kg_m2
    P[layout.P_KF] = v.k_f_N_s2_rad2
    P[layout.P_KM] = v.k_m_N_m_s2_rad2
    P[layout.P_S1:layout.P_S4 + 1] = v.spin_signs
    P[layout.P_GYRO] = float(pl.gyroscopic)
    P[layout.P_TAU_ROTOR] = pl.rotor_time_constant_s
    P[layout.P_TAU_TILT] = pl.tilt_time_constant_s
    P[layout.P_TILT_RATE] = pl.tilt_rate_max_rad_s if math.isfinite(pl.tilt_rate_max_rad_s) else 1e300
    P[layout.P_DRAG] = pl.drag_N_s_m
    P[layout.P_WIND_X:layout.P_WIND_Z + 1] = pl.wind_enu_m_s
    P[layout.P_GROUND] = float(pl.ground)
    P[layout.P_WMIN] = lim.rotor_speed_min_rad_s
    P[layout.P_WMAX] = lim.rotor_speed_max_rad_s
    P[layout.P_REVERSIBLE] = float(lim.reversible_motors)
    P[layout.P_TILT_MIN] = lim.tilt_min_rad
    P[layout.P_TILT_MAX] = lim.tilt_max_rad
    P[layout.P_KP_PHI:layout.P_KP_PSI + 1] = c.kp_attitude_1_s2
    P[layout.P_KD_PHI:layout.P_KD_PSI + 1] = c.kd_attitude_1_s
    P[layout.P_KP_XY] = c.kp_xy_1_s2
    P[layout.P_KD_XY] = c.kd_xy_1_s
    P[layout.P_KP_Z] = c.kp_z_1_s2
    P[layout.P_KD_Z] = c.kd_z_1_s
    P[layout.P_TILT_REF_MAX] = c.tilt_ref_max_rad
    P[layout.P_FF_ACC] = float(c.feedforward_acceleration)
    P[layout.P_FF_VEL] = float(c.feedforward_velocity)
    P[layout.P_SINGULAR] = c.singular_det_ratio
    P[layout.P_DIVERGE] = c.divergence_error_m
    P[layout.P_DET_HOVER] = hover_det(v)
    P[layout.P_ARMED] = float(armed)
    return P





@dataclass(frozen=True)
class RunResult:
    """A batch run.  The table's last row is the instant the run ended: the requested end, or
    the failure (the state at which it was detected, never integrated past)."""

    #: (rows, len(layout.LOG_COLUMNS)), stored by column: ``table.T`` is one contiguous array per
    #: column (``table[:, i]`` is column i without a copy)
    table: np.ndarray
    exit_reason: ExitReason
    t_end_us: int
    saturated_steps: int
    clamped_steps: int
    gait_check: GaitCheck
    #: the first control step that clipped a rotor (None: none did)
    first_saturation_us: int | None = None
    #: when control was lost (the LOST_CONTROL instant; None otherwise)
    lost_control_us: int | None = None
    #: one line naming what happened (Simulation.failure_detail)
    failure_detail: str = ""

    @property
    def columns(self) -> tuple[str, ...]:
        return layout.LOG_COLUMNS


class Simulation:
    """One vehicle.  The clock is ``t_us`` (integer microseconds) and advances by ``dt_us``."""

    def __init__(self, config: SimConfig | None = None, *, gait: GaitSpec | None = None,
                 reference: Reference | None = None, armed: bool = True, origin_alt_m: float = 0.0):
        """``origin_alt_m``: the AMSL altitude of the ENU origin (home), for the barometer."""
        self.config = config or SimConfig()
        self.dt_us = self.config.simulation.dt_us
        self.t_us = 0
        self.armed = armed
        self.exit_reason = ExitReason.RUNNING
        self.sensors = SensorStage(self.config.simulation.seed, self.dt_us, noise_std(self.config), origin_alt_m,
                                   self.config.vehicle.gravity_m_s2)
        self._sensor_rows = np.empty((0, layout.N_LOG))
        self._wrench = np.empty((3, 4))  # scratch for kernel.body_wrench
        self._wrench_x = np.zeros(layout.N_X)
        #: (w, f_out, tau_out): body_wrench's arguments, views of _wrench made once (a view is
        #: a new object each time it is sliced; the IMU samples a logged row every other iteration)
        self._wrench_args = (self._wrench[2], self._wrench[0, :3], self._wrench[1, :3])
        self._set_gait(gait or resolve_gait(self.config.gait))
        self.reference: Reference = reference or CircleReference()
        self._R = reference_array(self.reference)
        self._P = pack_params(self.config, armed)
        self.X = np.zeros(layout.N_X)
        self.D = np.zeros(layout.N_D)
        self.C = np.zeros(layout.N_C)
        self._clear_counters()
        sim = self.config.simulation
        self._reset(sim.initial_position_enu_m, sim.initial_yaw_rad, sim.initial_rotor_speed_rad_s,
                    sim.initial_roll_rad, sim.initial_pitch_rad, sim.initial_omega_flu_rad_s)
        self._no_log = np.zeros((0, layout.N_LOG))
        self._on_ground = False

    # ------------------------------------------------------------ internals
    def _set_gait(self, spec: GaitSpec) -> None:
        self.gait_check = check_gait(spec, self.config)  # raises GaitError when refused
        self.gait = spec
        self._G = gait_array(spec, self.config.vehicle)

    def _clear_counters(self) -> None:
        self.C[:] = 0.0
        self.C[layout.C_LAST_CLIP_US] = -1e18
        self.C[layout.C_FIRST_CLIP_US] = -1.0

    def _reset(self, position, yaw, rotor_speed, roll=0.0, pitch=0.0, omega_flu=(0.0, 0.0, 0.0)) -> None:
        self.X[:] = 0.0
        self.X[layout.X_P:layout.X_P + 3] = position
        # q = q_z(yaw) q_y(pitch) q_x(roll): the ZYX Euler angles of docs/model.md §7
        cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
        cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
        cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        self.X[layout.X_Q:layout.X_Q + 4] = (cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
                                             cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr)
        self.X[layout.X_W:layout.X_W + 3] = omega_flu
        signs = np.asarray(self.config.vehicle.spin_signs, float)
        self.X[layout.X_ROT:layout.X_ROT + 4] = signs * rotor_speed
        alpha, _ = backend.gait_alpha_many(np.array([self.t_us * 1e-6]), self._G)
        self.X[layout.X_TILT:layout.X_TILT + 4] = alpha[0]
        # diagnostics of "no step yet": references at t, margin of the current attitude
        self.D[:] = 0.0
        backend.report_reference(self.t_us * 1e-6, self._R, np.empty(11), self.D)
        self.D[layout.D_DET_RATIO] = 1.0

    def apply(self, events: Iterable[Event]) -> None:
        """Apply events; they take effect at the next control step.

        A malformed event (a non-finite reference or reset, a refused gait, a new physics rate)
        raises ValueError/GaitError before it changes anything; every well-formed event, like
        every state, is flown (see kernel.py, Totality)."""
        repack = False
        for ev in events:
            if isinstance(ev, SetReference):  # the common case (setpoint streams): no repack
                self._R = reference_array(ev.reference)
                self.reference = ev.reference
                continue
            repack = True
            if isinstance(ev, Arm):
                self.armed = True
            elif isinstance(ev, Disarm):
                self.armed = False
            elif isinstance(ev, SetConfig):
                # refused before anything changes: the running configuration stays whole
                if ev.config.simulation.dt_us != self.dt_us:
                    raise ValueError("the physics rate cannot change while running")
                if ev.config.gait != self.config.gait:
                    old = self.config
                    self.config = ev.config
                    try:
                        self._set_gait(resolve_gait(ev.config.gait))
                    except Exception:
                        self.config = old
                        raise
                self.config = ev.config
                self.sensors.set_noise(noise_std(ev.config))
                self.sensors.gravity_m_s2 = ev.config.vehicle.gravity_m_s2
            elif isinstance(ev, ResetState):
                if not all(math.isfinite(float(c)) for c in (*ev.position_enu_m, ev.yaw_rad)):
                    raise ValueError(f"reset state has a non-finite field: {ev!r}")
                self.armed = False
                self.exit_reason = ExitReason.RUNNING
                self._clear_counters()
                self._reset(ev.position_enu_m, ev.yaw_rad, 0.0)
            else:
                raise TypeError(f"unknown event {ev!r}")
        if repack:
            self._P = pack_params(self.config, self.armed)
            # new gains, gait or arming: det Delta's sign is compared afresh from the next step
            self.C[layout.C_PREV_DET] = 0.0

    def _run_kernel(self, n_steps: int, log: np.ndarray, log_interval_us: int) -> int:
        if self.exit_reason.failed or n_steps <= 0:
            return 0
        t_us, code, rows = backend.advance(self.X, self.t_us, self.dt_us, n_steps, self._P, self._G, self._R,
                                          self.D, self.C, log, log_interval_us)
        self.t_us = int(t_us)
        self.exit_reason = _EXIT_BY_CODE[int(code)]
        return int(rows)

    # ------------------------------------------------------------ public API
    def step(self, events: Sequence[Event] = ()) -> Snapshot:
        """Apply ``events`` and advance one physics step."""
        return self.advance(1, events)

    def advance(self, n_steps: int, events: Sequence[Event] = ()) -> Snapshot:
        """Apply ``events`` and advance ``n_steps`` physics steps (stops early on failure).

        The kernel logs the state at every instant of the sensor grid on the way, so each
        sensor samples the state of its own instant (module doc)."""
        if events:
            self.apply(events)
        grid = self.sensors.grid_us
        need = max(0, n_steps) * self.dt_us // grid + 2
        if self._sensor_rows.shape[0] < need:
            self._sensor_rows = np.empty((max(need, 2 * self._sensor_rows.shape[0]), layout.N_LOG))
        t0 = self.t_us
        rows = self._run_kernel(n_steps, self._sensor_rows, grid)
        return self.snapshot(self._sensor_rows[:rows], t0)

    def run(self, until_us: int, log_interval_us: int,
            progress: Callable[[int], None] | None = None, chunk_us: int = 1_000_000) -> RunResult:
        """Run to ``until_us`` (or a failure), logging a row every ``log_interval_us``.

        The kernel runs ``chunk_us`` at a time so that ``progress(t_us)`` can be called (without
        ``progress``, stretches of RUN_BLOCK_ROWS rows: each call costs ~9 us of glue).  It
        writes each stretch's rows into a small scratch block (it stays in cache), and the block
        goes into the table column by column: the table is stored one contiguous array per
        column, as Arrow, Parquet and the metrics read it, so nothing transposes or copies the
        whole table afterwards (200 laps: 1.26 M rows, 0.4 GB; README "The paper's simulation")."""
        if log_interval_us <= 0 or log_interval_us % self.dt_us:
            raise ValueError(f"log interval {log_interval_us} us must be a positive multiple of the step {self.dt_us} us")
        if progress is None:
            chunk_us = max(chunk_us, RUN_BLOCK_ROWS * log_interval_us)
        capacity = max((until_us - self.t_us) // log_interval_us + 2, 1)
        columns = np.empty((layout.N_LOG, capacity))
        block = np.empty((min(capacity, chunk_us // log_interval_us + 2), layout.N_LOG))
        rows = 0
        while self.t_us < until_us and not self.exit_reason.failed:
            n = min(chunk_us, until_us - self.t_us) // self.dt_us
            if n <= 0:
                break
            k = self._run_kernel(n, block[:capacity - rows], log_interval_us)
            columns[:, rows:rows + k] = block[:k].T
            rows += k
            if progress is not None:
                progress(self.t_us)
        # the final instant gets its row too, with the diagnostics of the last step; a failed
        # run's last row is the state at which the failure was detected, off the log grid
        final = self.exit_reason.failed or self.t_us % log_interval_us == 0
        if final and rows < capacity and (rows == 0 or columns[0, rows - 1] < self.t_us * 1e-6):
            backend.write_log_row(block[0], self.t_us * 1e-6, self.X, self.D)
            columns[:, rows] = block[0]
            rows += 1
        if self.exit_reason == ExitReason.RUNNING:
            self.exit_reason = ExitReason.COMPLETED
        # a run that failed early leaves most of the table unused: give that memory back
        table = (columns[:, :rows] if 2 * rows >= capacity else columns[:, :rows].copy()).T
        return RunResult(table, self.exit_reason, self.t_us, int(self.C[layout.C_SAT_STEPS]),
                         int(self.C[layout.C_CLAMP_STEPS]), self.gait_check, self.first_saturation_us,
                         self.t_us if self.exit_reason is ExitReason.LOST_CONTROL else None, self.failure_detail)

    @property
    def first_saturation_us(self) -> int | None:
        """The first control step (since start or the last ResetState) that clipped a rotor."""
        t = self.C[layout.C_FIRST_CLIP_US]
        return None if t < 0 else int(t)

    @property
    def failure_detail(self) -> str:
        """One line on how the run ended: for LOST_CONTROL what crossed the line, with the time
        of the first saturation; empty while running or completed."""
        if not self.exit_reason.failed:
            return ""
        t = f"t = {self.t_us / 1e6:.3f} s"
        first = self.first_saturation_us
        sat = f"first rotor saturation at t = {first / 1e6:.3f} s" if first is not None else "no rotor saturated"
        if self.exit_reason is not ExitReason.LOST_CONTROL:
            return f"{self.exit_reason.name} at {t} ({sat})"
        phi, theta, _ = (math.degrees(a) for a in backend.euler_zyx(self.X[layout.X_Q:layout.X_Q + 4]))
        cause = _LOSS_CAUSE.get(int(self.C[layout.C_LOSS_CAUSE]), "the attitude reached Delta's singular set")
        return f"LOST_CONTROL at {t}: {cause.format(phi=phi, theta=theta)}; {sat}"

    # ------------------------------------------------------------ the sensor stage
    def _truth(self, t_us: int, row: np.ndarray) -> Truth:
        """The sensors' view of a state-table row (LOG_COLUMNS layout) at ``t_us``; the specific
        force is the kernel's rotor force of that row's rotor speeds and tilts (not needed, and
        not computed, on the ground: the IMU then reads the floor's reaction)."""
        v = row.tolist()
        on_ground = self._on_ground_row(v)
        f = _NO_FORCE
        if not on_ground:
            X = self._wrench_x
            X[:] = row[_ROW_TO_X]
            w, f_out, tau_out = self._wrench_args
            backend.body_wrench(X, self._P, w, f_out, tau_out)
            m = self._P[layout.P_M]
            fx, fy, fz = f_out.tolist()
            f = (fx / m, fy / m, fz / m)
        return Truth(t_us, tuple(v[_POS]), tuple(v[_VEL]), tuple(v[_QUAT]), tuple(v[_RATES]), f, on_ground)

    def _on_ground_row(self, v) -> bool:
        vx, vy, vz = v[_VEL]
        return bool(self.config.plant.ground and v[_Z] <= 0.0 and vx == vy == vz == 0.0)

    def _sample_sensors(self, v_now, on_ground_now: bool, rows: np.ndarray, t0_us: int) -> None:
        """Every sample due by t_us, from the row the kernel logged at its instant (rows from
        t0_us on, one per sensor grid instant), or from the state now when it is due now.  Only
        the batch path (``run``) leaves no rows: its pending samples take the state now."""
        if self.t_us < self.sensors.next_due_us:
            return
        stage = self.sensors
        grid = stage.grid_us
        first = -(-t0_us // grid) * grid  # the first instant the kernel logged
        t_prev, tr = -1, None
        for sensor, t in stage.due(self.t_us):  # sensors sharing an instant share its truth
            if t != t_prev:
                t_prev = t
                i = (t - first) // grid
                if t != self.t_us and 0 <= i < rows.shape[0] and round(rows[i, 0] * 1e6) == t:
                    tr = self._truth(t, rows[i])
                else:
                    tr = Truth(t, tuple(v_now[_POS]), tuple(v_now[_VEL]), tuple(v_now[_QUAT]), tuple(v_now[_RATES]),
                               tuple(v_now[_FORCE]), on_ground_now)
            stage.take(sensor, tr)
        stage.scheduled()

    def snapshot(self, rows: np.ndarray | None = None, t0_us: int | None = None) -> Snapshot:
        """The state now, with the latest sensor samples (``rows``/``t0_us``: what ``advance`` logged)."""
        # One compiled call gathers every number (adapters snapshot thousands of times per
        # wall second at high speed-up), then one tolist() and the generated builder.
        v = backend.snapshot_values(self.t_us * 1e-6, self.X, self.D, self.C, self._P).tolist()
        on_ground = self._on_ground_row(v)
        if rows is None:
            rows, t0_us = self._no_log, self.t_us
        self._sample_sensors(v, on_ground, rows, t0_us)
        return build_snapshot(v, self.t_us, self.armed, on_ground, self.exit_reason, self.sensors.measured())


def noise_std(config: SimConfig) -> NoiseStd:
    sim = config.simulation
    return NoiseStd(sim.accel_noise_m_s2, sim.gyro_noise_rad_s, sim.gps_noise_m, sim.baro_noise_hpa,
                    sim.mag_noise_gauss)
