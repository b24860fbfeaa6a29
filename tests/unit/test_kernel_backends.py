"""The two backends of the compiled step (core/backend.py: the C extension and the numba kernel)
are one kernel: random states, parameters, gaits, references, counters and log grids give the
same result on both to the bit, exit codes and rows included; the extension refuses a bad array
at its boundary with a Python error naming it; both are built from the one layout.py.

The property runs the raw entry points (``advance`` and the small ones) on copies of the same
arrays, so every guard is reached: states handed in non-finite or beyond STATE_LIMIT, pitched
past the Euler chart, quaternions of norm 0, disarmed and armed, with and without the lags,
loss of control, divergence.  Parameters stay in the domain params.py validates (mass, inertia,
K_f, K_m, arm, det Delta at hover and the gait period > 0: kernel.py, Totality); anything else
is drawn freely.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tiltrotor_sitl.core import backend, kernel, layout
from tiltrotor_sitl.core.gait import BUILTIN_GAITS, gait_array
from tiltrotor_sitl.core.params import SimConfig
from tiltrotor_sitl.core.sim import pack_params

HAVE_C = backend.Backend.C in backend.available()
needs_c = pytest.mark.skipif(not HAVE_C, reason="the C extension is not built here")
SETTINGS = settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _bits(a) -> np.ndarray:
    """The float64 bits of ``a``, every NaN as one pattern: a NaN's sign and payload are not part of
    IEEE 754's results (x86 propagates one operand's NaN, and which operand is the compiler's
    choice once the operation commutes), and no kernel output a user sees is NaN (kernel.py,
    Totality); everything else compares to the bit, signed zeros included."""
    a = np.array(a, dtype=np.float64)
    a[np.isnan(a)] = np.nan
    return a.view(np.int64)


def test_the_numba_cache_key_covers_layout_py():
    """kernel.py's LAYOUT_SHA256 is layout.fingerprint(): numba keys its cache on kernel.py only, so a
    change of layout.py's constants must come with an edit of this line (kernel.py: else the cache is off)."""
    assert kernel.LAYOUT_SHA256 == layout.fingerprint()


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler here")
def test_with_a_compiler_the_extension_is_built_from_this_layout():
    """pip builds the extension wherever a compiler is (CI: gcc); a missing or stale build would
    otherwise leave only the numba half of the golden test running, silently."""
    assert HAVE_C, "the C kernel does not load: rebuild it (make setup, or pip install -e .)"
    assert backend.load_c().LAYOUT_SHA256 == layout.fingerprint()


# ------------------------------------------------------------------ strategies
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
anything = st.one_of(finite, st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e13, -1e13, 1e300]))
positive = st.floats(1e-3, 1e3).map(float)


@st.composite
def params(draw):
    """P of a default vehicle with a random subset of entries redrawn: positive where params.py
    requires it (module doc), free elsewhere; the option flags on or off."""
    P = pack_params(SimConfig(), armed=draw(st.booleans()))
    must_be_positive = {layout.P_M, layout.P_L, layout.P_IXX, layout.P_IYY, layout.P_IZZ, layout.P_KF, layout.P_KM,
                        layout.P_DET_HOVER}
    flags = {layout.P_GYRO, layout.P_GROUND, layout.P_REVERSIBLE, layout.P_ARMED, layout.P_FF_ACC, layout.P_FF_VEL}
    for i in draw(st.lists(st.integers(0, layout.N_P - 1), max_size=12)):
        if i in must_be_positive:
            P[i] *= draw(positive)
        elif i in flags:
            P[i] = float(draw(st.booleans()))
        elif i in (layout.P_TAU_ROTOR, layout.P_TAU_TILT):
            P[i] = draw(st.sampled_from([0.0, 1e-4, 0.005, 0.03, 0.2]))
        else:
            P[i] = draw(st.floats(-1e4, 1e4))
    # the exits the default vehicle rarely reaches from a random state: singular, diverged
    P[layout.P_SINGULAR] = draw(st.sampled_from([P[layout.P_SINGULAR], 0.3, 0.9, 2.0]))
    P[layout.P_DIVERGE] = draw(st.sampled_from([P[layout.P_DIVERGE], 0.01, 1.0]))
    return P


@st.composite
def gaits(draw):
    G = gait_array(BUILTIN_GAITS[draw(st.sampled_from(sorted(BUILTIN_GAITS)))], SimConfig().vehicle)
    if draw(st.booleans()):  # a random gait of any kind
        G[layout.G_KIND] = float(draw(st.sampled_from([layout.GAIT_CONSTANT, layout.GAIT_RECTANGLE,
                                                       layout.GAIT_CIRCLE])))
        for i in (layout.G_C1, layout.G_C2, layout.G_H1, layout.G_H2, layout.G_PHASE0, layout.G_BIAS):
            G[i] = draw(st.floats(-4.0, 4.0))
        G[layout.G_PERIOD] = draw(st.sampled_from([0.0, 0.05, 1.0, 7.3]))
        G[layout.G_DIR] = draw(st.sampled_from([-1.0, 1.0]))
        G[layout.G_K3], G[layout.G_L4] = float(draw(st.integers(0, 1))), float(draw(st.integers(0, 1)))
    return G


@st.composite
def references(draw):
    R = np.zeros(layout.N_R)
    R[layout.R_KIND] = float(draw(st.sampled_from([layout.REF_SEGMENT, layout.REF_CIRCLE])))
    for i in range(1, layout.N_R):
        R[i] = draw(st.floats(-50.0, 50.0))
    return R


@st.composite
def states(draw):
    """X near hover, or anywhere (a random attitude, rates, rotors), or with a few wild entries."""
    X = np.zeros(layout.N_X)
    X[layout.X_P + 2] = draw(st.floats(-1.0, 5.0))
    q = np.array(draw(st.tuples(*[st.floats(-1.0, 1.0)] * 4)))
    X[layout.X_Q:layout.X_Q + 4] = q if draw(st.booleans()) else (1.0, 0.0, 0.0, 0.0)
    for i in list(range(layout.X_V, layout.X_V + 3)) + list(range(layout.X_W, layout.X_W + 3)):
        X[i] = draw(st.floats(-20.0, 20.0))
    signs = SimConfig().vehicle.spin_signs
    for i in range(4):
        X[layout.X_ROT + i] = signs[i] * draw(st.floats(0.0, 1500.0))
        X[layout.X_TILT + i] = draw(st.floats(-3.2, 3.2))
    for i in draw(st.lists(st.integers(0, layout.N_X - 1), max_size=3)):
        X[i] = draw(anything)
    return X


@st.composite
def counters(draw):
    C = np.zeros(layout.N_C)
    C[layout.C_LAST_CLIP_US], C[layout.C_FIRST_CLIP_US] = -1e18, -1.0
    if draw(st.booleans()):  # a rotor clipped recently: the blame window is open
        C[layout.C_SAT_STEPS] = float(draw(st.integers(1, 100)))
        C[layout.C_LAST_CLIP_US] = C[layout.C_FIRST_CLIP_US] = 0.0
        C[layout.C_PREV_DET] = draw(st.floats(-1.0, 1.0))
    return C


def _run(entry, X, t_us, dt_us, n, P, G, R, D, C, rows, interval):
    X, D, C = X.copy(), D.copy(), C.copy()
    log = np.full((rows, layout.N_LOG), -7.0)
    out = entry["advance"](X, t_us, dt_us, n, P.copy(), G.copy(), R.copy(), D, C, log, interval)
    return tuple(int(v) for v in out), X, D, C, log


@needs_c
@SETTINGS
@given(X=states(), P=params(), G=gaits(), R=references(), C=counters(),
       D=st.lists(finite, min_size=layout.N_D, max_size=layout.N_D).map(np.array),
       t_us=st.integers(0, 10**9), dt_us=st.sampled_from([250, 1000, 2000, 4000]), n=st.integers(-2, 400),
       rows=st.integers(0, 50), interval=st.sampled_from([-1000, 0, 1000, 3000, 10000]))
def test_both_backends_give_the_same_bits(X, P, G, R, C, D, t_us, dt_us, n, rows, interval):
    c, nb = backend.entry_points(backend.Backend.C), backend.entry_points(backend.Backend.NUMBA)
    got, want = _run(c, X, t_us, dt_us, n, P, G, R, D, C, rows, interval), _run(nb, X, t_us, dt_us, n, P, G, R, D, C,
                                                                                 rows, interval)
    assert got[0] == want[0]  # (t_us, exit code, rows)
    event(f"exit code {got[0][1]}")
    for a, b, name in zip(got[1:], want[1:], ("X", "D", "C", "log"), strict=True):
        assert np.array_equal(_bits(a), _bits(b)), f"{name} differs"
    # and the small entry points on the final state
    t_s = got[0][0] * 1e-6
    assert np.array_equal(_bits(c["snapshot_values"](t_s, got[1], got[2], got[3], P)),
                          _bits(nb["snapshot_values"](t_s, got[1], got[2], got[3], P)))
    row_c, row_n = np.zeros(layout.N_LOG), np.zeros(layout.N_LOG)
    c["write_log_row"](row_c, t_s, got[1], got[2])
    nb["write_log_row"](row_n, t_s, got[1], got[2])
    assert np.array_equal(_bits(row_c), _bits(row_n))
    assert np.array_equal(_bits(c["euler_zyx"](X[layout.X_Q:layout.X_Q + 4])),
                          _bits(nb["euler_zyx"](X[layout.X_Q:layout.X_Q + 4])))
    w = [(np.zeros(3), np.zeros(3)) for _ in range(2)]
    c["body_wrench"](X, P, np.zeros(4), *w[0])
    nb["body_wrench"](X, P, np.zeros(4), *w[1])
    assert np.array_equal(_bits(np.concatenate(w[0])), _bits(np.concatenate(w[1])))
    t = np.array([t_s, t_s + 0.0005, -1.0, 1e7])
    for a, b in zip(c["gait_alpha_many"](t, G), nb["gait_alpha_many"](t, G), strict=True):
        assert np.array_equal(_bits(a), _bits(b))
    refs = [(np.zeros(11), D.copy()) for _ in range(2)]
    c["report_reference"](t_s, R, *refs[0])
    nb["report_reference"](t_s, R, *refs[1])
    assert np.array_equal(_bits(np.concatenate(refs[0])), _bits(np.concatenate(refs[1])))


# ------------------------------------------------------------------ the boundary
def _arrays():
    sim_P = pack_params(SimConfig(), armed=True)
    X = np.zeros(layout.N_X)
    X[layout.X_Q] = 1.0
    return {"X": X, "P": sim_P, "G": gait_array(BUILTIN_GAITS["gait1"], SimConfig().vehicle), "R": np.zeros(layout.N_R),
            "D": np.zeros(layout.N_D), "C": np.zeros(layout.N_C), "log": np.zeros((4, layout.N_LOG))}


def _advance(a):
    c = backend.load_c()
    return c.advance(a["X"], 0, 1000, 10, a["P"], a["G"], a["R"], a["D"], a["C"], a["log"], 1000)


@needs_c
def test_good_arrays_fly():
    assert _advance(_arrays()) == (10_000, layout.EXIT_RUNNING, 4)


@needs_c
@pytest.mark.parametrize(("name", "bad", "error", "words"), [
    ("X", lambda a: a.astype(np.float32), TypeError, "X: a float64 array"),
    ("X", lambda a: np.zeros(layout.N_X + 1), ValueError, f"X: length {layout.N_X}"),
    ("X", lambda a: np.zeros(2 * layout.N_X)[::2], TypeError, "X: a writable C-contiguous float64 array"),
    ("X", lambda a: list(a), TypeError, "X: a writable C-contiguous float64 array is needed, got list"),
    ("P", lambda a: a[:-1], ValueError, f"P: length {layout.N_P}"),
    ("G", lambda a: a.reshape(1, -1), ValueError, "G: a 1-D array"),
    ("R", lambda a: a.astype(np.int64), TypeError, "R: a float64 array"),
    ("D", lambda a: np.frombuffer(a.tobytes()), TypeError, "D: a writable"),
    ("C", lambda a: None, TypeError, "C: a writable"),
    ("log", lambda a: np.zeros((4, layout.N_LOG - 1)), ValueError, f"log: shape (-1, {layout.N_LOG})"),
    ("log", lambda a: np.zeros((layout.N_LOG, 4)).T, TypeError, "log: a writable C-contiguous"),
])
def test_a_bad_array_is_refused_with_its_name(name, bad, error, words):
    a = _arrays()
    a[name] = bad(a[name])
    with pytest.raises(error, match=words.replace("(", r"\(").replace(")", r"\)")):
        _advance(a)


@needs_c
def test_arrays_sharing_memory_are_refused():
    a = _arrays()
    a["D"] = a["X"][:layout.N_D]
    with pytest.raises(ValueError, match="share memory"):
        _advance(a)


@needs_c
def test_bad_scalars_and_argument_counts_are_refused():
    c, a = backend.load_c(), _arrays()
    with pytest.raises(TypeError):
        c.advance(a["X"], 0.5, 1000, 10, a["P"], a["G"], a["R"], a["D"], a["C"], a["log"], 1000)
    with pytest.raises(OverflowError):
        c.advance(a["X"], 2**70, 1000, 10, a["P"], a["G"], a["R"], a["D"], a["C"], a["log"], 1000)
    with pytest.raises(TypeError, match="takes 11 arguments"):
        c.advance(a["X"])
    with pytest.raises(ValueError, match="q: length 4"):
        c.euler_zyx(np.zeros(3))
    with pytest.raises(ValueError, match="row: length"):
        c.write_log_row(np.zeros(3), 0.0, a["X"], a["D"])


@needs_c
def test_the_singular_exit_is_the_same_on_both():
    """EXIT_SINGULAR (det Delta below the margin with no rotor clipped), which random states
    rarely reach because they clip first: the default vehicle at hover with a margin no det ratio reaches."""
    a = _arrays()
    a["X"][layout.X_ROT:layout.X_ROT + 4] = np.asarray(SimConfig().vehicle.spin_signs) * 400.0
    a["P"][layout.P_SINGULAR] = 1e6  # above any det ratio
    results = [_run(backend.entry_points(b), a["X"], 0, 1000, 10, a["P"], a["G"], a["R"], a["D"], a["C"], 4, 1000)
               for b in (backend.Backend.C, backend.Backend.NUMBA)]
    assert results[0][0][1] == layout.EXIT_SINGULAR
    assert results[0][0] == results[1][0]
    for x, y in zip(results[0][1:], results[1][1:], strict=True):
        assert np.array_equal(_bits(x), _bits(y))
