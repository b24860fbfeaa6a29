"""Analysis: tracking metrics, the Two Color Map, unacceptable attitudes, acceptable fractions.

Pure, vectorised NumPy: no I/O, no clocks, no printing.  The figures (figures.py) and
the ``simulate`` / ``analyze`` commands are built on these functions.

* :func:`lap_rms`, :func:`tracking_summary`: metrics of a state table given as columns
  named as ``layout.LOG_COLUMNS`` (any subset that carries time and error).
* :func:`colour_map_grid`: the data of paper Figs. 2-3.
* :func:`unacceptable_attitudes`: the singular set of a gait in the (phi, theta) plane,
  docs/model.md §5 (paper Figs. 5-7).
* :func:`acceptable_fraction`: the share of the (phi, theta) square where det Delta
  keeps one sign and stays away from zero over a whole gait period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..core.colour_map import colour_map, plane_a_residual, residual_curve_slope
from ..core.gait import GaitSpec, alpha_at
from ..core.model import d_components, hover_det
from ..core.params import VehicleParams

# --------------------------------------------------------------------- tracking metrics


def finite_median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array of finite numbers, to the bit (np.median's own path:
    the mean of the middle value or two of the partitioned array), without its NaN check, which
    imports ``numpy.ma`` (~20 ms of ``simulate``'s start-up, issue 14)."""
    n = x.size
    k = n // 2
    if n % 2:
        return float(np.mean(np.partition(x, k)[k:k + 1]))
    return float(np.mean(np.partition(x, (k - 1, k))[k - 1:k + 1]))


def lap_rms(t_s, err_m, lap_s: float) -> list[float]:
    """RMS of ``err_m`` over each complete lap [k lap_s, (k+1) lap_s), k = 0, 1, ..., from t = 0.

    A lap counts as complete when the samples reach to within one sampling interval of its
    end (a table logged every 10 ms over 2 laps of 62.83 s ends at 125.66 s, which
    completes the second lap).  Samples before t = 0 are ignored.  Laps with no sample
    (a gap in a log) are skipped."""
    t = np.asarray(t_s, dtype=float).ravel()
    e = np.asarray(err_m, dtype=float).ravel()
    if t.shape != e.shape:
        raise ValueError(f"t_s and err_m differ in length ({t.size} vs {e.size})")
    if not (math.isfinite(lap_s) and lap_s > 0):
        raise ValueError(f"lap_s must be a finite number > 0, got {lap_s!r}")
    keep = (t >= 0.0) & np.isfinite(t) & np.isfinite(e)
    t, e = t[keep], e[keep]
    if t.size == 0:
        return []
    dt = finite_median(np.diff(t)) if t.size > 1 else 0.0  # the typical sampling interval
    n_complete = int(math.floor((t.max() + dt) / lap_s + 1e-9))
    if n_complete <= 0:
        return []
    lap = np.floor(t / lap_s).astype(np.int64)
    sel = lap < n_complete
    counts = np.bincount(lap[sel], minlength=n_complete)
    sums = np.bincount(lap[sel], weights=e[sel] ** 2, minlength=n_complete)
    return [float(math.sqrt(s / c)) for s, c in zip(sums, counts) if c > 0]


def _error_column(cols: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """err_m, or its norm from err_x/y/z_m, or from the positions and references."""
    if "err_m" in cols:
        return np.asarray(cols["err_m"], float)
    axes = ("x", "y", "z")
    if all(f"err_{a}_m" in cols for a in axes):
        return np.sqrt(sum(np.asarray(cols[f"err_{a}_m"], float) ** 2 for a in axes))
    if all(f"{a}_m" in cols and f"ref_{a}_m" in cols for a in axes):
        return np.sqrt(sum((np.asarray(cols[f"ref_{a}_m"], float) - np.asarray(cols[f"{a}_m"], float)) ** 2
                           for a in axes))
    return None


#: the keys of :func:`tracking_summary`, in its order
SUMMARY_KEYS = ("rows", "t_start_s", "t_end_s", "duration_s", "final_error_m", "lap_s", "lap_rms_m",
                "laps_complete", "last_lap_rms_m", "max_error_m", "max_error_after_first_lap_m", "rms_error_m",
                "last_lap_max_error_m", "saturated_rows", "saturated_rows_after_10s", "last_saturated_t_s",
                "min_det_ratio", "max_rotor_speed_rad_s", "min_rotor_speed_abs_rad_s", "max_rotor_step_rad_s",
                "lowest_z_m", "lowest_z_t_s")


def tracking_summary(table_columns: Mapping[str, Any], lap_s: float | None) -> dict[str, Any]:
    """The numbers a reader checks in a tracking run, from a state table by column name.

    Keys (None where the table lacks the columns, or the run is shorter than a lap):

    * ``rows``, ``t_start_s``, ``t_end_s``, ``duration_s``
    * ``final_error_m``: err_m of the last row
    * ``lap_s``, ``lap_rms_m`` (list, complete laps from t = 0), ``laps_complete``,
      ``last_lap_rms_m``: RMS error over the last complete lap, ``last_lap_max_error_m`` its largest
    * ``rms_error_m``: RMS error over the whole table
    * ``max_error_m``; ``max_error_after_first_lap_m``: the largest error from t = lap_s on
    * ``saturated_rows``: rows in which any rotor was clipped; ``last_saturated_t_s``;
      ``saturated_rows_after_10s``
    * ``min_det_ratio``: the smallest |det Delta| / |det Delta_hover| seen
    * ``max_rotor_speed_rad_s``, ``min_rotor_speed_abs_rad_s`` over all rotors;
      ``max_rotor_step_rad_s``: the largest change of one rotor's speed between consecutive rows
      (a jump in an input shows here; it scales with the row interval)
    * ``lowest_z_m``, ``lowest_z_t_s``: the lowest altitude and when (the start's dip)

    Plain floats and ints, so the result is JSON-ready."""
    cols = {k: np.asarray(v) for k, v in table_columns.items()}
    out: dict[str, Any] = {**dict.fromkeys(SUMMARY_KEYS), "rows": 0, "lap_rms_m": [], "laps_complete": 0,
                           "lap_s": None if lap_s is None else float(lap_s)}
    t = np.asarray(cols["t_s"], float) if "t_s" in cols else None
    n = len(t) if t is not None else (len(next(iter(cols.values()))) if cols else 0)
    out["rows"] = int(n)
    if n == 0:
        return out
    if t is not None:
        out["t_start_s"], out["t_end_s"] = float(t[0]), float(t[-1])
        out["duration_s"] = float(t[-1] - t[0])
    err = _error_column(cols)
    if err is not None:
        out["final_error_m"] = float(err[-1])
        out["max_error_m"] = float(np.nanmax(err))
        out["rms_error_m"] = float(np.sqrt(np.nanmean(np.square(err))))
        if t is not None and lap_s is not None:
            laps = lap_rms(t, err, lap_s)
            out["lap_rms_m"] = laps
            out["laps_complete"] = len(laps)
            out["last_lap_rms_m"] = laps[-1] if laps else None
            if laps:
                last = (t >= (len(laps) - 1) * lap_s) & (t < len(laps) * lap_s)
                out["last_lap_max_error_m"] = float(np.nanmax(err[last])) if np.any(last) else None
            late = t >= lap_s
            if np.any(late):
                out["max_error_after_first_lap_m"] = float(np.nanmax(err[late]))
    if "saturated" in cols:
        sat = np.asarray(cols["saturated"], float) > 0.5
        out["saturated_rows"] = int(np.count_nonzero(sat))
        if t is not None:
            out["saturated_rows_after_10s"] = int(np.count_nonzero(sat & (t >= 10.0)))
            out["last_saturated_t_s"] = float(t[sat][-1]) if np.any(sat) else None
    if "det_ratio" in cols:
        out["min_det_ratio"] = float(np.nanmin(np.asarray(cols["det_ratio"], float)))
    rotors = [np.asarray(cols[f"rotor{i}_rad_s"], float) for i in range(1, 5) if f"rotor{i}_rad_s" in cols]
    if rotors:
        signed = np.stack(rotors)
        out["max_rotor_speed_rad_s"] = float(np.nanmax(np.abs(signed)))
        out["min_rotor_speed_abs_rad_s"] = float(np.nanmin(np.abs(signed)))
        if n > 1:
            out["max_rotor_step_rad_s"] = float(np.nanmax(np.abs(np.diff(signed, axis=1))))
    if "z_m" in cols and t is not None:
        z = np.asarray(cols["z_m"], float)
        k = int(np.nanargmin(z))
        out["lowest_z_m"], out["lowest_z_t_s"] = float(z[k]), float(t[k])
    return out


def columns_of(table: np.ndarray, names) -> dict[str, np.ndarray]:
    """A (rows, n) table as a dict of named columns (``names`` as layout.LOG_COLUMNS)."""
    table = np.asarray(table)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ValueError(f"table of shape {table.shape} does not match {len(names)} column names")
    return {name: table[:, i] for i, name in enumerate(names)}


# --------------------------------------------------------------------- the Two Color Map (Figs. 2-3)

COLOURS = ("blue", "red")
RESIDUAL_SIGNS = (1, -1)


@dataclass(frozen=True)
class ColourMapGrid:
    """paper Figs. 2-3 on an n x n grid.  Grids are indexed [i2, i1]: rows follow alpha2,
    columns alpha1 (as ``imshow(origin="lower")`` draws them).

    ``alpha3_rad[(sign, colour)]`` and ``alpha4_rad[(sign, colour)]`` are (n, n) arrays,
    wrapped to [-pi, pi); ``residual_positive`` is True where plane A's residual D_z > 0.
    ``curve_alpha1_rad``/``curve_alpha2_rad`` trace the residual-sign curve
    tan a1 - tan a2 = 2 K_m / (K_f L) inside the square (NaN separates its branches);
    ``tilt_lines_alpha1_rad``/``tilt_lines_alpha2_rad`` are the straight lines
    alpha1 = gamma - pi/2 (+ pi) and alpha2 = pi/2 - gamma (- pi) where the other two factors of
    plane A's residual vanish (a rotor tilted so far that its thrust and drag torque cancel
    in the yaw/roll balance): the residual changes sign there too."""

    alpha1_rad: np.ndarray
    alpha2_rad: np.ndarray
    alpha3_rad: dict
    alpha4_rad: dict
    residual_positive: np.ndarray
    curve_alpha1_rad: np.ndarray
    curve_alpha2_rad: np.ndarray
    tilt_lines_alpha1_rad: tuple[float, ...]
    tilt_lines_alpha2_rad: tuple[float, ...]
    curve_slope: float


def residual_sign_curve(vehicle: VehicleParams, lim_rad: float = math.pi, n: int = 2001):
    """Points (alpha1, alpha2) of tan a1 - tan a2 = 2 K_m / (K_f L) inside [-lim, lim]^2:
    alpha2 = atan(tan a1 - c) + k pi.  Branches are separated by NaN (for plotting)."""
    c = residual_curve_slope(vehicle)
    a1 = np.linspace(-lim_rad, lim_rad, n)
    base = np.arctan(np.tan(a1) - c)
    xs, ys = [], []
    for k in (-2, -1, 0, 1, 2):
        a2 = base + k * np.pi
        inside = np.abs(a2) <= lim_rad
        # break where the branch leaves the square or jumps (tan a1 through +-inf)
        jump = np.r_[False, np.abs(np.diff(a2)) > 1.0]
        a2 = np.where(inside & ~jump, a2, np.nan)
        xs.append(np.r_[a1, np.nan])
        ys.append(np.r_[a2, np.nan])
    return np.concatenate(xs), np.concatenate(ys)


def colour_map_grid(vehicle: VehicleParams, n: int = 1000, lim_rad: float = math.pi) -> ColourMapGrid:
    """alpha3 and alpha4 of both colours for both residual signs over an n x n grid of
    (alpha1, alpha2) in [-lim, lim]^2 (core.colour_map.colour_map), plus the residual-sign curve.

    Vectorised by broadcasting alpha1 as a row and alpha2 as a column: the trigonometry is
    done on n values, only the products on n^2."""
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    g = np.linspace(-lim_rad, lim_rad, n)
    a1 = g[None, :]
    a2 = g[:, None]
    a3, a4 = {}, {}
    for sign in RESIDUAL_SIGNS:
        for colour in COLOURS:
            x3, x4 = colour_map(a1, a2, vehicle, sign, colour)
            a3[(sign, colour)] = np.broadcast_to(x3, (n, n))
            a4[(sign, colour)] = np.broadcast_to(x4, (n, n))
    pos = plane_a_residual(a1, a2, vehicle) > 0
    cx, cy = residual_sign_curve(vehicle, lim_rad)
    gamma = vehicle.gamma_rad
    lines1 = tuple(x for x in (gamma - math.pi / 2, gamma + math.pi / 2) if abs(x) <= lim_rad)
    lines2 = tuple(x for x in (math.pi / 2 - gamma, -math.pi / 2 - gamma) if abs(x) <= lim_rad)
    return ColourMapGrid(g, g.copy(), a3, a4, pos, cx, cy, lines1, lines2, residual_curve_slope(vehicle))


# --------------------------------------------------------------------- unacceptable attitudes (Figs. 5-7)
#: D_x or D_y counts as zero below this fraction of the hover residual |D_z(0)|: on the
#: gait surface they are ~1e-17 of it (round-off), off it (a biased gait) >= 1e-3.
D_ZERO_RTOL = 1e-9


@dataclass(frozen=True)
class UnacceptableSet:
    """The singular attitudes of a gait over one period (docs/model.md §5), roll over
    [-roll_limit, roll_limit] and pitch over the Euler chart's (-pi/2, pi/2).

    ``phi_rad``/``theta_rad`` (n_instants, n_roll): the curve theta_s(phi) of each instant,
    NaN where |theta_s| >= pi/2 or where that instant has D_x = 0.  ``line_phi_rad``
    (n_instants, 2): the rolls phi = const at which an instant with D_x = 0 is singular at every
    pitch (NaN where there is none, or it lies outside the roll window):

    * D_x = 0, D_y != 0: the two roots of D_y sin phi + D_z cos phi = 0, pi apart;
    * D_x = D_y = 0 (on the gait surface): phi = +-pi/2, where det Delta = cos phi D_z / m
      vanishes.  Within |phi| < pi/2 an on-surface gait has no unacceptable attitude
      (``empty``); over the full roll range it has exactly these two lines."""

    t_s: np.ndarray
    phi_rad: np.ndarray
    theta_rad: np.ndarray
    line_phi_rad: np.ndarray

    @property
    def empty(self) -> bool:
        return not (np.any(np.isfinite(self.theta_rad)) or np.any(np.isfinite(self.line_phi_rad)))

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """The curve points as flat (phi, theta) arrays (lines excluded)."""
        ok = np.isfinite(self.theta_rad)
        return self.phi_rad[ok], self.theta_rad[ok]

    def line_rolls(self) -> np.ndarray:
        """The distinct rolls of the lines phi = const (those within 1e-9 rad of another counted once), sorted."""
        r = np.sort(self.line_phi_rad[np.isfinite(self.line_phi_rad)])
        return r[np.r_[True, np.diff(r) > 1e-9]] if r.size else r


def _gait_d(spec: GaitSpec, vehicle: VehicleParams, n_instants: int):
    t = np.linspace(0.0, spec.period_s, n_instants, endpoint=False)
    alpha, _ = alpha_at(spec, t, vehicle)
    dx, dy, dz = d_components(alpha, vehicle)
    return t, dx, dy, dz


def unacceptable_attitudes(spec: GaitSpec, vehicle: VehicleParams, n_instants: int = 200,
                           n_roll: int = 1441, roll_limit_rad: float = math.pi) -> UnacceptableSet:
    """det Delta = 0 in the (phi, theta) plane at each of ``n_instants`` instants of a gait
    period (docs/model.md §5; paper Figs. 5-7), for |phi| <= ``roll_limit_rad`` (default pi: the
    full roll range, upside down included) and |theta| < pi/2 (the ZYX Euler chart):

    * D_x != 0: theta_s(phi) = atan((D_y sin phi + D_z cos phi) / D_x) over ``n_roll`` values
      of phi, kept where |theta_s| < pi/2;
    * only D_x = 0: the lines phi = atan(-D_z / D_y) and that +- pi (docs/model.md's atan2(-D_z, D_y)
      is one of them), the roots of D_y sin phi + D_z cos phi = 0;
    * D_x = D_y = 0 (on the gait surface): the lines phi = +-pi/2, as long as D_z != 0.

    "Zero" means below D_ZERO_RTOL x |D_z| at hover.  A roll window below pi/2 gives the open
    interval (-roll_limit, roll_limit), so an on-surface gait then has no unacceptable attitude."""
    if not (0.0 < roll_limit_rad <= math.pi):
        raise ValueError(f"roll_limit_rad must be in (0, pi], got {roll_limit_rad!r}")
    t, dx, dy, dz = _gait_d(spec, vehicle, n_instants)
    tol = D_ZERO_RTOL * hover_det(vehicle) * vehicle.mass_kg
    if roll_limit_rad < math.pi / 2:
        phi = np.linspace(-roll_limit_rad, roll_limit_rad, n_roll + 2)[1:-1]
    else:
        phi = np.linspace(-roll_limit_rad, roll_limit_rad, n_roll)
    sp, cp = np.sin(phi)[None, :], np.cos(phi)[None, :]
    x_zero = np.abs(dx) <= tol
    y_zero = np.abs(dy) <= tol
    with np.errstate(divide="ignore", invalid="ignore"):
        theta = np.arctan((dy[:, None] * sp + dz[:, None] * cp) / dx[:, None])
        root = np.where(y_zero, math.pi / 2, np.arctan(-dz / dy))  # in (-pi/2, pi/2]
    theta = np.where(x_zero[:, None] | ~(np.abs(theta) < math.pi / 2), np.nan, theta)
    # the two roots, pi apart, written in (-pi, pi]
    lines = np.stack([root, np.where(root > 0, root - math.pi, root + math.pi)], axis=1)
    plane_d = x_zero & y_zero & (np.abs(dz) <= tol)  # singular everywhere: check_gait refuses it
    inside = np.abs(lines) < roll_limit_rad if roll_limit_rad < math.pi / 2 else np.abs(lines) <= roll_limit_rad + 1e-12
    keep = (x_zero & ~plane_d)[:, None] & inside
    lines = np.where(keep, lines, np.nan)
    return UnacceptableSet(t, np.broadcast_to(phi, theta.shape), theta, lines)


# --------------------------------------------------------------------- acceptable fraction
#: the default margin below which det Delta counts as zero: the controller's own
#: singular threshold (ControllerGains.singular_det_ratio), |det| / |det_hover| = 1e-3
DEFAULT_DET_TOL = 1e-3


def det_ratio_range(spec: GaitSpec, vehicle: VehicleParams, phi_rad, theta_rad,
                    n_instants: int = 200, chunk: int = 8192) -> tuple[np.ndarray, np.ndarray]:
    """min and max over a gait period of det Delta / |det Delta_hover| at each attitude
    (phi_rad, theta_rad broadcast together).  det Delta is linear in (D_x, D_y, D_z):
    det = (-tan theta D_x + sin phi D_y + cos phi D_z) / m, so it is one matrix product."""
    _, dx, dy, dz = _gait_d(spec, vehicle, n_instants)
    phi, theta = np.broadcast_arrays(np.asarray(phi_rad, float), np.asarray(theta_rad, float))
    shape = phi.shape
    u = np.stack([-np.tan(theta).ravel(), np.sin(phi).ravel(), np.cos(phi).ravel()])
    d = np.stack([dx, dy, dz], axis=1) / (vehicle.mass_kg * hover_det(vehicle))
    lo = np.empty(u.shape[1])
    hi = np.empty(u.shape[1])
    for s in range(0, u.shape[1], chunk):
        r = d @ u[:, s:s + chunk]
        lo[s:s + chunk] = r.min(axis=0)
        hi[s:s + chunk] = r.max(axis=0)
    return lo.reshape(shape), hi.reshape(shape)


@dataclass(frozen=True)
class AttitudeWindow:
    """A (roll, pitch) window and its 1-degree grid for the acceptable fraction.

    ``n_roll``/``n_pitch`` points span [-limit, limit] with both ends included."""

    name: str
    roll_limit_deg: float
    pitch_limit_deg: float
    n_roll: int
    n_pitch: int

    def grid_rad(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.radians(np.linspace(-self.roll_limit_deg, self.roll_limit_deg, self.n_roll)),
                np.radians(np.linspace(-self.pitch_limit_deg, self.pitch_limit_deg, self.n_pitch)))


#: |phi|, |theta| <= 80 deg: the window the acceptable fraction was first given for
WINDOW_80 = AttitudeWindow("80deg", 80.0, 80.0, 161, 161)
#: every attitude: roll over the full turn (upside down included) and pitch over the ZYX Euler
#: chart.  Pitch +-90 deg itself is the chart's own singularity (T(eta) has 1/cos theta, so
#: det Delta is undefined there, and the kernel stops beyond 85 deg), so the grid stops at
#: +-89 deg.  The roll grid contains phi = +-90 deg, where an on-surface gait is singular at every
#: pitch (det Delta = cos phi D_z / m): those two 1-deg columns are its unacceptable share.
WINDOW_FULL = AttitudeWindow("full", 180.0, 89.0, 361, 179)
WINDOWS = (WINDOW_80, WINDOW_FULL)


def acceptable_mask(spec: GaitSpec, vehicle: VehicleParams, limit_deg: float = 80.0, n_grid: int = 161,
                    n_instants: int = 200, det_tol: float = DEFAULT_DET_TOL, *,
                    window: AttitudeWindow | None = None):
    """(phi grid, theta grid, acceptable (n_theta, n_phi) indexed [i_theta, i_phi]).

    The grid is ``window``'s, or else the square |phi|, |theta| <= limit_deg of n_grid x n_grid.
    An attitude is **acceptable** when, at every sampled instant of the gait period,
    det Delta has one and the same sign and |det Delta| / |det Delta_hover| > det_tol.  It
    is unacceptable when det Delta vanishes at some instant (min <= 0 <= max over the
    period) or comes within det_tol of zero (where the controller would stop the run)."""
    if window is None:
        if not (0 < limit_deg < 90):
            raise ValueError(f"limit_deg must be in (0, 90), got {limit_deg!r}")
        window = AttitudeWindow(f"{limit_deg:g}deg", limit_deg, limit_deg, n_grid, n_grid)
    if not (0 < window.pitch_limit_deg < 90 and 0 < window.roll_limit_deg <= 180):
        raise ValueError(f"window {window.name}: roll limit must be in (0, 180] and pitch limit in (0, 90) deg")
    phi, theta = window.grid_rad()
    lo, hi = det_ratio_range(spec, vehicle, phi[None, :], theta[:, None], n_instants)
    ok = (lo > det_tol) | (hi < -det_tol)
    return phi, theta, ok


def acceptable_fraction(spec: GaitSpec, vehicle: VehicleParams, limit_deg: float = 80.0, n_grid: int = 161,
                        n_instants: int = 200, det_tol: float = DEFAULT_DET_TOL, *,
                        window: AttitudeWindow | None = None) -> float:
    """The fraction of an attitude window (``window``, or the square |phi|, |theta| <= limit_deg
    on an n_grid x n_grid grid, 1 deg spacing by default) whose attitudes are acceptable over the
    whole gait period (see :func:`acceptable_mask`).  An on-surface gait scores 1.0 within
    +-80 deg and loses only the columns phi = +-90 deg of WINDOW_FULL."""
    return float(np.mean(acceptable_mask(spec, vehicle, limit_deg, n_grid, n_instants, det_tol, window=window)[2]))
