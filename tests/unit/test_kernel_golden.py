"""The compiled core flies today's trajectories, on every backend this installation has (the C
extension and the numba kernel, core/backend.py; in CI both): every golden case of tests/support/kernel_golden.py
(every built-in gait, the paper preset, the plant options, the ground) over a lap, against the
recording in tests/data/kernel_golden.npz made by the kernel before its scalar rewrite (issue 14).

Tolerances, per state-table column (a rewrite for speed may reorder floating-point sums, which
moves results by a few ulps per step; anything beyond these is a change of behaviour):

* position, velocity, reference, error: 1e-12 m, m/s (the issue's bound);
* attitude (quaternion, Euler angles, compared as angles modulo 2 pi), tilts, det ratio,
  attitude references and the gait phase: 1e-12 (rad or unitless);
* body rates: 1e-10 rad/s and rotor speeds (hundreds of rad/s, commanded through det Delta's
  inverse): 1e-9 rad/s;
* the saturation flag, the exit reason, the end time and the step counts: exactly.

Beyond the tolerances, the two backends must agree with each other to the bit on every case
(test_the_backends_fly_the_same_bits): the physics exists twice (docs/architecture.md "The
compiled core, twice") and this is what holds the copies together.
"""

from __future__ import annotations

import numpy as np
import pytest

from tiltrotor_sitl.core import backend, layout

from support.kernel_golden import GOLDEN_PATH, cases, run_case

GOLDEN = np.load(GOLDEN_PATH)
CASE_NAMES = sorted({k.split("/")[0] for k in GOLDEN.files if "/" in k})
ANGLES = ("roll_rad", "pitch_rad", "yaw_rad", "roll_ref_rad", "pitch_ref_rad")
TOLERANCE = {**{c: 1e-12 for c in layout.LOG_COLUMNS},
             "p_rad_s": 1e-10, "q_rad_s": 1e-10, "r_rad_s": 1e-10,
             **{f"rotor{i}_rad_s": 1e-9 for i in range(1, 5)}, "saturated": 0.0, "t_s": 0.0}


def test_the_golden_file_covers_every_case_and_column():
    assert CASE_NAMES == sorted(cases())
    assert tuple(GOLDEN["columns"]) == layout.LOG_COLUMNS


BACKENDS = backend.available()


def run_on(which: backend.Backend, name: str) -> dict[str, np.ndarray]:
    """The golden case ``name`` flown from t = 0 on the backend ``which``."""
    before = backend.BACKEND
    backend.select(which)
    try:
        return run_case(cases()[name])
    finally:
        backend.select(before)


@pytest.fixture(scope="module")
def flown():
    """(backend, case) -> its run, flown once per module."""
    cache = {}

    def get(which, name):
        if (which, name) not in cache:
            cache[which, name] = run_on(which, name)
        return cache[which, name]
    return get


@pytest.mark.parametrize("which", BACKENDS, ids=[b.value for b in BACKENDS])
@pytest.mark.parametrize("name", CASE_NAMES)
def test_kernel_flies_the_golden_lap(name, which, flown):
    got = flown(which, name)
    assert str(got["exit"]) == str(GOLDEN[f"{name}/exit"])
    assert int(got["t_end_us"]) == int(GOLDEN[f"{name}/t_end_us"])
    assert int(got["saturated_steps"]) == int(GOLDEN[f"{name}/saturated_steps"])
    assert int(got["clamped_steps"]) == int(GOLDEN[f"{name}/clamped_steps"])
    table, want = got["table"], GOLDEN[f"{name}/table"]
    assert table.shape == want.shape
    p = [layout.LOG_INDEX[c] for c in ("x_m", "y_m", "z_m")]
    assert np.max(np.abs(table[:, p] - want[:, p])) <= 1e-12, "position left the golden lap"
    worst = {}
    for j, col in enumerate(layout.LOG_COLUMNS):
        d = table[:, j] - want[:, j]
        if col in ANGLES:
            d = (d + np.pi) % (2 * np.pi) - np.pi
        err = float(np.max(np.abs(d)))
        if not err <= TOLERANCE[col]:
            worst[col] = err
    assert not worst, f"{name}: columns beyond tolerance {worst}"
    for key, tol in (("X", 1e-9), ("D", 1e-9), ("C", 0.0)):
        err = float(np.max(np.abs(got[key] - GOLDEN[f"{name}/{key}"])))
        assert err <= tol, f"{name}: final {key} differs by {err}"


@pytest.mark.skipif(len(BACKENDS) < 2, reason="one backend here (the C extension is not built)")
@pytest.mark.parametrize("name", CASE_NAMES)
def test_the_backends_fly_the_same_bits(name, flown):
    c, nb = flown(backend.Backend.C, name), flown(backend.Backend.NUMBA, name)
    for key in ("table", "X", "D", "C"):
        assert c[key].shape == nb[key].shape
        assert np.array_equal(c[key].view(np.int64), nb[key].view(np.int64)), f"{name}: {key} differs in its bits"
    for key in ("exit", "t_end_us", "saturated_steps", "clamped_steps"):
        assert str(c[key]) == str(nb[key])
