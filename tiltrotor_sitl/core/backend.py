"""The compiled 1 kHz step, from one of two backends with the same entry points and the same bits.

* ``c``: the C extension ``_ckernel`` (tiltrotor_sitl/core/_ckernel.c), built by pip from source
  (setup.py).  It loads in a millisecond and never imports numba, so ``simulate`` starts in about
  a third of the time (issue 14; README "Speed").
* ``numba``: the numba kernel (kernel.py), the fallback: used when the extension is not
  importable (no compiler at install time, a build from another layout.py) or when
  ``TILTROTOR_KERNEL=numba`` asks for it, and whenever numba's JIT is switched off
  (``NUMBA_DISABLE_JIT=1``: the kernel then runs as plain Python, for a debugger).

``TILTROTOR_KERNEL`` is ``c``, ``numba`` or unset (``auto``: the extension when it loads, else
numba).  ``c`` with an extension that does not load is a failure at import (ImportError), never a
silent fallback.  A fallback from ``auto`` says why, once per process, as a
:class:`KernelFallbackWarning` (Python shows it on stderr).  The choice is
made once, at import; :data:`BACKEND` names it.  Why the physics exists twice, and how the
golden laps hold the two together: docs/architecture.md "The compiled core, twice".

The entry points keep kernel.py's signatures, so every caller (sim.py, gait.py, tests) is the
same on both.
"""

from __future__ import annotations

import enum
import os  # os.environ only: the process's choice of backend (tests/unit/test_architecture.py ENV_READERS)
import warnings

import numpy as np

from . import layout


class Backend(str, enum.Enum):
    C = "c"
    NUMBA = "numba"


#: the environment variable that picks the backend (module doc)
ENV = "TILTROTOR_KERNEL"


class KernelFallbackWarning(RuntimeWarning):
    """The C kernel is not available: this process runs the numba kernel (same results, slower start)."""


def _numba_jit_disabled() -> bool:
    value = os.environ.get("NUMBA_DISABLE_JIT", "0").strip()
    try:
        return int(value or 0) != 0  # numba reads it as an int
    except ValueError:
        return False


def load_c():
    """The C extension module, or ImportError saying why it cannot serve this layout.py."""
    try:
        from . import _ckernel  # noqa: PLC0415 - the import is the probe
    except ImportError as exc:
        raise ImportError(f"the extension tiltrotor_sitl.core._ckernel does not load ({exc}); pip builds it "
                          "from source when a C compiler is there (make setup, or pip install -e .)") from exc

    if _ckernel.LAYOUT_SHA256 != layout.fingerprint():
        raise ImportError("the C kernel was built from another tiltrotor_sitl/core/layout.py "
                          "(rebuild it: make setup, or pip install -e .)")
    return _ckernel


#: the entry points every backend provides, with kernel.py's signatures
ENTRY_POINTS = ("advance", "write_log_row", "report_reference", "euler_zyx", "gait_alpha_many", "snapshot_values",
                "body_wrench")


def _c_entry_points(c) -> dict:
    """The extension's functions, wrapped where kernel.py's signature returns a new array."""

    def gait_alpha_many(t_s: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """alpha(t) for an array of instants: shape (n, 4), and the phases (n,)."""
        t = np.ascontiguousarray(t_s, dtype=np.float64)
        out, phase = np.empty((t.shape[0], 4)), np.empty(t.shape[0])
        c.gait_alpha_many(t, G, out, phase)
        return out, phase

    def snapshot_values(t_s: float, X: np.ndarray, D: np.ndarray, C: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Every number of a snapshot in one array (layout.SNAPSHOT_COLUMNS)."""
        out = np.empty(layout.N_SNAPSHOT)
        c.snapshot_values(out, t_s, X, D, C, P)
        return out

    def body_wrench(X: np.ndarray, P: np.ndarray, w: np.ndarray, f_out: np.ndarray, tau_out: np.ndarray) -> None:
        """f_B and tau_B of the state X (``w``: unused, kernel.py's signature)."""
        c.body_wrench(X, P, f_out, tau_out)

    return {"advance": c.advance, "write_log_row": c.write_log_row, "report_reference": c.report_reference,
            "euler_zyx": c.euler_zyx, "gait_alpha_many": gait_alpha_many, "snapshot_values": snapshot_values,
            "body_wrench": body_wrench}


def entry_points(which: Backend) -> dict:
    """name -> function of one backend (ImportError when it cannot load)."""
    if Backend(which) is Backend.C:
        return _c_entry_points(load_c())
    from . import kernel
    return {name: getattr(kernel, name) for name in ENTRY_POINTS}


def available() -> tuple[Backend, ...]:
    """The backends this installation can run (numba always; C when the extension loads)."""
    try:
        load_c()
    except ImportError:
        return (Backend.NUMBA,)
    return (Backend.C, Backend.NUMBA)


def select(which: Backend) -> None:
    """Make ``which`` the backend of this process from now on (tests and benchmarks that compare
    the two in one process; a run picks its backend once, at import: module doc)."""
    global BACKEND
    globals().update(entry_points(which))
    BACKEND = Backend(which)


def _choose() -> tuple[Backend, str]:
    """(the backend of this process, why the fallback was taken or '')."""
    wanted = os.environ.get(ENV, "auto").strip().lower() or "auto"
    if wanted not in ("auto", Backend.C.value, Backend.NUMBA.value):
        raise ImportError(f"{ENV}={wanted!r}: expected 'c', 'numba' or unset (auto)")
    if wanted == Backend.C.value:
        return Backend.C, ""
    if wanted == Backend.NUMBA.value or _numba_jit_disabled():
        return Backend.NUMBA, ""
    try:
        load_c()
    except ImportError as exc:
        return Backend.NUMBA, str(exc)
    return Backend.C, ""


BACKEND, FALLBACK_REASON = _choose()
select(BACKEND)  # binds the ENTRY_POINTS as this module's functions: backend.advance(...) and so on
if FALLBACK_REASON:
    warnings.warn(f"tiltrotor-sitl: the C kernel is not available ({FALLBACK_REASON}); running the numba kernel",
                  KernelFallbackWarning, stacklevel=2)
