"""Analysis: the Two Color Map, unacceptable attitudes, acceptable fractions; and (from
tracking.py, named here as before) the tracking metrics of a state table.

Pure, vectorised NumPy: no I/O, no clocks, no printing.  The figures (figures.py) and
the ``simulate`` / ``analyze`` commands are built on these functions.

* :func:`lap_rms`, :func:`tracking_summary`: metrics of a state table given as columns
  named as ``layout.LOG_COLUMNS`` (any subset that carries time and error): tracking.py.
* :func:`colour_map_grid`: the data of paper Figs. 2-3.
* :func:`unacceptable_attitudes`: the singular set of a gait in the (phi, theta) plane,
  docs/model.md §5 (paper Figs. 5-7).
* :func:`acceptable_fraction`: the share of the (phi, theta) square where det Delta
  keeps one sign and stays away from zero over a whole gait period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.colour_map import colour_map, plane_a_residual, residual_curve_slope
from ..core.gait import GaitSpec, alpha_at
from ..core.model import d_components, hover_det
from ..core.params import VehicleParams
from .tracking import (SUMMARY_KEYS, _error_column, columns_of, finite_median, lap_rms,  # noqa: F401
                       tracking_summary)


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
