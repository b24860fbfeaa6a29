"""Property: the core is total (README "The kernel cannot raise").  No configuration (gains including unstable ones,
every built-in gait, random rectangle and circle gaits of both colours, off-surface biases,
limits, plant options), no initial state (any attitude including upside down, high rates,
rotors stopped) and no setpoint sequence (position steps up to 1 km, velocity reversals, yaw
flips, arming and disarming, config changes) makes ``Simulation.step``/``advance``/``run``
raise.  Every run ends COMPLETED (or still RUNNING) or with a named exit reason, and every
number it reports -- snapshots and state-table rows -- is finite.

The runs are short (0.2-1.5 simulated s: a failure of the arithmetic shows in the first steps
after a bad state, and the state space is sampled by the initial condition rather than by
flying long), so the whole file takes well under a minute on the shared 2-core machine.

The number of cases is counted per test and printed at the end of the module (``pytest -s``),
with the exit reasons seen; hypothesis's own statistics (``--hypothesis-show-statistics``)
show the same as events.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.core.gait import BUILTIN_GAITS, CirclePath, GaitError, GaitSpec, RectanglePath
from tiltrotor_sitl.core.params import (ControllerGains, LimitParams, PlantOptions, SimConfig, SimulationParams)
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.events import (Arm, CircleReference, Disarm, ResetState, SegmentReference, SetConfig,
                                        SetReference)
from tiltrotor_sitl.core.snapshot import ExitReason

from support.finite import assert_snapshot_finite

#: cases run per test, and the exit reasons they ended with (printed at module teardown)
CASES: collections.Counter = collections.Counter()
OUTCOMES: collections.Counter = collections.Counter()

#: no explain phase: on a failure it re-runs thousands of variations (minutes); the shrunk
#: example is what one needs
SETTINGS = settings(max_examples=400, deadline=None,
                    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module", autouse=True)
def _report_counts():
    yield
    total = sum(CASES.values())
    per_test = ", ".join(f"{k} {v}" for k, v in sorted(CASES.items()))
    outcomes = ", ".join(f"{k} {v}" for k, v in OUTCOMES.most_common())
    print(f"\nkernel property cases run: {total} ({per_test}); outcomes: {outcomes}")


# ------------------------------------------------------------------ strategies
def log_uniform(lo: float, hi: float):
    return st.floats(math.log(lo), math.log(hi)).map(math.exp)


gains = st.builds(
    ControllerGains,
    kp_attitude_1_s2=st.tuples(*[log_uniform(1e-2, 1e5)] * 3),
    kd_attitude_1_s=st.tuples(*[log_uniform(1e-2, 1e4)] * 3),
    kp_xy_1_s2=log_uniform(1e-3, 1e4),
    kd_xy_1_s=log_uniform(1e-3, 1e3),
    kp_z_1_s2=log_uniform(1e-3, 1e4),
    kd_z_1_s=log_uniform(1e-3, 1e3),
    tilt_ref_max_rad=st.floats(0.01, 1.5),
    feedforward_acceleration=st.booleans(),
    feedforward_velocity=st.booleans(),
    singular_det_ratio=log_uniform(1e-9, 0.5),
    divergence_error_m=log_uniform(0.5, 1e5),
)


@st.composite
def limits(draw):
    lo = draw(st.floats(0.0, 400.0))
    return LimitParams(rotor_speed_min_rad_s=lo, rotor_speed_max_rad_s=lo + draw(log_uniform(1.0, 2000.0)),
                       reversible_motors=draw(st.booleans()))


plant = st.builds(
    PlantOptions,
    gyroscopic=st.booleans(),
    rotor_time_constant_s=st.one_of(st.just(0.0), log_uniform(2.5e-4, 0.2)),
    tilt_time_constant_s=st.one_of(st.just(0.0), log_uniform(2.5e-4, 0.5)),
    tilt_rate_max_rad_s=st.one_of(st.just(math.inf), log_uniform(0.05, 100.0)),
    drag_N_s_m=st.one_of(st.just(0.0), log_uniform(1e-3, 10.0)),
    wind_enu_m_s=st.tuples(*[st.floats(-30.0, 30.0)] * 3),
    ground=st.booleans(),
)


@st.composite
def gaits(draw):
    """A built-in gait, or a random rectangle/circle of either colour and residual sign,
    on or off the surface (bias).  Random ones may be refused by check_gait: that is a
    named refusal (GaitError), and the case then flies the hover gait instead."""
    if draw(st.booleans()):
        return draw(st.sampled_from(sorted(BUILTIN_GAITS)))
    centre = (draw(st.floats(-1.0, 0.4)), draw(st.floats(-0.4, 1.0)))
    size = (draw(st.floats(0.0, 0.5)), draw(st.floats(0.0, 0.5)))
    path = (RectanglePath(centre, size, draw(st.booleans())) if draw(st.booleans())
            else CirclePath(centre, size, draw(st.booleans())))
    return GaitSpec("random", path, draw(log_uniform(0.2, 30.0)), draw(st.sampled_from(["blue", "red"])),
                    draw(st.sampled_from([1, -1])), draw(st.one_of(st.just(1.0), st.floats(0.3, 1.5))))


@st.composite
def configs(draw):
    sim = SimulationParams(physics_rate_hz=draw(st.sampled_from([250.0, 500.0, 1000.0, 2000.0])),
                           initial_rotor_speed_rad_s=draw(st.floats(0.0, 900.0)),
                           initial_position_enu_m=draw(st.tuples(*[st.floats(-100.0, 100.0)] * 3)),
                           initial_yaw_rad=draw(st.floats(-10.0, 10.0)),
                           seed=draw(st.integers(0, 2 ** 32)),
                           accel_noise_m_s2=draw(st.sampled_from([0.0, 0.1, 5.0])),
                           gyro_noise_rad_s=draw(st.sampled_from([0.0, 0.01, 1.0])),
                           gps_noise_m=draw(st.sampled_from([0.0, 0.5, 10.0])),
                           baro_noise_hpa=draw(st.sampled_from([0.0, 0.1, 1.0])),
                           mag_noise_gauss=draw(st.sampled_from([0.0, 0.005, 0.1])))
    return SimConfig(controller=draw(gains), limits=draw(limits()), plant=fit_lags(draw(plant), sim), simulation=sim,
                     gait=draw(gaits()))


def fit_lags(pl: PlantOptions, sim: SimulationParams) -> PlantOptions:
    """A lag under half the step is refused by SimConfig (ConfigError, tested in test_params):
    draw it relative to the step instead, down to that bound."""
    half = 0.5 * sim.dt_us * 1e-6
    return dataclasses.replace(pl, **{k: max(getattr(pl, k), half) for k in ("rotor_time_constant_s",
                                                                          "tilt_time_constant_s")
                                      if getattr(pl, k) > 0.0})


def quat_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """(w, x, y, z) of R = R_z(psi) R_y(theta) R_x(phi), the kernel's convention."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


@st.composite
def initial_states(draw):
    """(quaternion, body rates, velocity, rotor speeds) -- any attitude (Z-Y-X angles over the
    whole sphere, so upside down too), rates up to 50 rad/s, rotors stopped or at any speed."""
    phi, theta, psi = draw(st.floats(-math.pi, math.pi)), draw(st.floats(-math.pi / 2, math.pi / 2)), \
        draw(st.floats(-math.pi, math.pi))
    q = quat_zyx(phi, theta, psi)
    rates = draw(st.tuples(*[st.floats(-50.0, 50.0)] * 3))
    vel = draw(st.tuples(*[st.floats(-30.0, 30.0)] * 3))
    rotors = draw(st.one_of(st.just((0.0,) * 4), st.tuples(*[st.floats(-900.0, 900.0)] * 4)))
    return q, rates, vel, rotors


coord_1km = st.floats(-1000.0, 1000.0)
references = st.one_of(
    st.builds(lambda p, v, a, yaw, rate: SegmentReference(p, v, a, yaw, rate),
              st.tuples(coord_1km, coord_1km, coord_1km),
              st.tuples(*[st.floats(-20.0, 20.0)] * 3),
              st.tuples(*[st.floats(-10.0, 10.0)] * 3),
              st.floats(-4 * math.pi, 4 * math.pi), st.floats(-4.0, 4.0)),
    st.builds(CircleReference, st.floats(0.0, 50.0), st.floats(-2.0, 2.0),
              st.tuples(*[st.floats(-100.0, 100.0)] * 3), st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi)),
)


@st.composite
def event_lists(draw, config: SimConfig):
    """One batch of events: usually a setpoint, sometimes arm/disarm, a respawn or new gains."""
    kind = draw(st.sampled_from(["reference"] * 6 + ["arm", "disarm", "reset", "config"]))
    if kind == "reference":
        return [SetReference(draw(references))]
    if kind == "arm":
        return [Arm()]
    if kind == "disarm":
        return [Disarm()]
    if kind == "reset":
        return [ResetState(draw(st.tuples(coord_1km, coord_1km, st.floats(0.0, 100.0))), draw(st.floats(-7.0, 7.0)))]
    new = dataclasses.replace(config, controller=draw(gains), limits=draw(limits()),
                              plant=fit_lags(draw(plant), config.simulation))
    return [SetConfig(new)]


# ------------------------------------------------------------------ helpers
def make_sim(config: SimConfig, reference) -> Simulation:
    """A Simulation of the config; a refused random gait (a named GaitError) flies hover."""
    try:
        return Simulation(config, reference=reference)
    except GaitError:
        event("random gait refused by check_gait (flies hover)")
        return Simulation(dataclasses.replace(config, gait="hover"), reference=reference)


def put_state(sim: Simulation, state) -> None:
    q, rates, vel, rotors = state
    sim.X[kernel.X_Q:kernel.X_Q + 4] = q
    sim.X[kernel.X_W:kernel.X_W + 3] = rates
    sim.X[kernel.X_V:kernel.X_V + 3] = vel
    sim.X[kernel.X_ROT:kernel.X_ROT + 4] = rotors


def record(test: str, reason: ExitReason) -> None:
    CASES[test] += 1
    OUTCOMES[reason.name] += 1
    event(reason.name)


# ------------------------------------------------------------------ properties
@SETTINGS
@given(data=st.data(), config=configs(), state=initial_states(), first=references,
       armed=st.booleans(), use_step=st.booleans())
def test_advance_and_step_never_raise_and_report_only_finite_numbers(data, config, state, first, armed, use_step):
    sim = make_sim(config, first)
    put_state(sim, state)
    if not armed:
        sim.apply([Disarm()])
    dt = sim.dt_us
    for _ in range(data.draw(st.integers(1, 4), label="batches")):
        events = data.draw(event_lists(sim.config), label="events")
        n = data.draw(st.integers(1, 300_000 // dt), label="steps")
        if use_step:
            snap = sim.step(events)
            snap = sim.advance(n - 1)
        else:
            snap = sim.advance(n, events)
        assert_snapshot_finite(snap)
        assert snap.t_us == sim.t_us and snap.t_us % dt == 0
        if snap.exit_reason.failed:
            # a failed run stays failed and finite, and a respawn clears it
            again = sim.advance(10)
            assert again.exit_reason is snap.exit_reason and again.t_us == snap.t_us
            assert_snapshot_finite(again)
            record("advance", snap.exit_reason)
            snap = sim.advance(5, [ResetState((0.0, 0.0, 10.0), 0.0), Arm()])
            assert_snapshot_finite(snap)
            return
    record("advance", snap.exit_reason)


@SETTINGS
@given(config=configs(), state=initial_states(), reference=references,
       duration_us=st.integers(200_000, 1_500_000), log_every=st.sampled_from([1, 2, 5, 10]))
def test_run_never_raises_and_logs_only_finite_rows(config, state, reference, duration_us, log_every):
    sim = make_sim(config, reference)
    put_state(sim, state)
    interval = sim.dt_us * log_every
    result = sim.run(duration_us, interval, chunk_us=100_000)
    assert isinstance(result.exit_reason, ExitReason)
    assert result.exit_reason is ExitReason.COMPLETED or result.exit_reason.failed
    assert result.table.shape[1] == kernel.N_LOG
    assert np.all(np.isfinite(result.table))
    if result.table.shape[0]:
        assert np.all(np.diff(result.table[:, 0]) > 0)
    if result.exit_reason is ExitReason.COMPLETED:
        assert result.t_end_us >= duration_us - sim.dt_us
    # the failure names: a loss of control follows a saturation, at the instant the run ended
    assert (result.first_saturation_us is not None) == (result.saturated_steps > 0)
    if result.exit_reason in (ExitReason.LOST_CONTROL, ExitReason.SATURATED_SINGULAR):
        assert result.first_saturation_us is not None and result.first_saturation_us <= result.t_end_us
    assert (result.lost_control_us is not None) == (result.exit_reason is ExitReason.LOST_CONTROL)
    assert result.lost_control_us in (None, result.t_end_us)
    assert bool(result.failure_detail) == result.exit_reason.failed
    assert_snapshot_finite(sim.snapshot())
    record("run", result.exit_reason)


def test_quat_zyx_is_the_kernels_convention():
    q = quat_zyx(0.3, -0.2, 1.1)
    assert np.allclose(kernel.euler_zyx(q), (0.3, -0.2, 1.1))
