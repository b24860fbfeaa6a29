"""The Two Color Map Theorem (paper §3.1, docs/model.md §4): for (alpha1, alpha2), the robust
(alpha3, alpha4) that zero D_x and D_y, their colour (blue: alpha3 = alpha1; red: alpha3 =
alpha1 + pi) and residual sign, the residual-sign curve a continuous gait may not cross, the
colour map of paper Figs. 2-3, and the planes B, C (robust families) and D (refused).

Pure: no I/O, no clocks.  Gaits built on it are :mod:`.gait`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import GaitError
from .model import d_components
from .params import VehicleParams

Colour = Literal["blue", "red"]


def residual_sign_factor(alpha1, alpha2, vehicle: VehicleParams):
    """2 b c1 c2 - a sin(a1 - a2), with a = K_f L, b = K_m: the factor of plane A's residual
    that changes sign on the curve tan a1 - tan a2 = 2 K_m / (K_f L) (docs/model.md §4)."""
    a = vehicle.k_f_N_s2_rad2 * vehicle.arm_length_m
    b = vehicle.k_m_N_m_s2_rad2
    a1, a2 = np.asarray(alpha1, float), np.asarray(alpha2, float)
    return 2.0 * b * np.cos(a1) * np.cos(a2) - a * np.sin(a1 - a2)


def residual_curve_slope(vehicle: VehicleParams) -> float:
    """2 K_m / (K_f L): tan a1 - tan a2 equals this on the residual-sign curve (0.3373)."""
    return 2.0 * vehicle.k_m_N_m_s2_rad2 / (vehicle.k_f_N_s2_rad2 * vehicle.arm_length_m)


@dataclass(frozen=True)
class RobustTilt:
    """One robust (alpha3, alpha4) for a given (alpha1, alpha2)."""

    alpha3_rad: float
    alpha4_rad: float
    colour: Colour
    residual_sign: int  # sign of D_z (0 on the residual-sign curve)
    plane: str  # "A", "A+(pi,0)", "A+(0,pi)", "A+(pi,pi)"


def _wrap(a):
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def robust_tilts(alpha1: float, alpha2: float, vehicle: VehicleParams) -> list[RobustTilt]:
    """Every robust (alpha3, alpha4) on plane A and its pi-shifted copies, wrapped to
    [-pi, pi), with colour and residual sign.  For either residual sign there are two:
    one blue (alpha3 = alpha1) and one red (alpha3 = alpha1 + pi)."""
    out = []
    for k in (0, 1):
        for l in (0, 1):
            a3 = float(_wrap(alpha1 + k * np.pi))
            a4 = float(_wrap(alpha2 + l * np.pi))
            _, _, dz = d_components(np.array([alpha1, alpha2, a3, a4]), vehicle)
            name = "A" if (k, l) == (0, 0) else f"A+({'pi' if k else 0},{'pi' if l else 0})"
            out.append(RobustTilt(a3, a4, "red" if k else "blue", int(np.sign(dz)), name))
    return out


@dataclass(frozen=True)
class RobustFamily:
    """A one-parameter family of robust (alpha3, alpha4) on plane B or C (docs/model.md §4).

    Plane B (alpha2 = alpha4 = -gamma) leaves alpha3 free; plane C (alpha1 = alpha3 = +gamma)
    leaves alpha4 free.  The residual is proportional to sin(a1 + a3 - 2 gamma), resp.
    sin(a2 + a4 + 2 gamma), so it vanishes (and the family is unusable) at isolated values."""

    plane: str
    free: str  # "alpha3" or "alpha4"
    alpha1_rad: float
    alpha2_rad: float
    vehicle: VehicleParams

    def tilts(self, free_rad: float) -> tuple[float, float]:
        return surface_tilts(self.plane, self.alpha1_rad, self.alpha2_rad, self.vehicle, free_rad)

    def residual_sign(self, free_rad: float) -> int:
        a3, a4 = self.tilts(free_rad)
        _, _, dz = d_components(np.array([self.alpha1_rad, self.alpha2_rad, a3, a4]), self.vehicle)
        return int(np.sign(dz))


def robust_families(alpha1: float, alpha2: float, vehicle: VehicleParams, tol_rad: float = 1e-9) -> list[RobustFamily]:
    """The plane-B/C families through (alpha1, alpha2): B when alpha2 = -gamma, C when
    alpha1 = +gamma (each modulo nothing: the planes are as docs/model.md §4 states them).
    Plane D is never returned: its residual is identically zero (see surface_tilts)."""
    g = vehicle.gamma_rad
    out = []
    if abs(alpha2 + g) <= tol_rad:
        out.append(RobustFamily("B", "alpha3", alpha1, -g, vehicle))
    if abs(alpha1 - g) <= tol_rad:
        out.append(RobustFamily("C", "alpha4", g, alpha2, vehicle))
    return out


def colour_map(alpha1, alpha2, vehicle: VehicleParams, residual_sign: int, colour: Colour):
    """(alpha3, alpha4) of one colour for one residual sign, over arrays of (alpha1, alpha2):
    the data of paper Figs. 2 (positive residual) and 3 (negative residual).

    The residual of plane A's shifted copy (k, l) is (-1)^(k+l) times plane A's, so l is
    picked per point from the sign of plane A's residual; where it must flip, alpha4 jumps
    by pi: that is the residual-sign curve a continuous gait may not cross."""
    a1 = np.asarray(alpha1, float)
    a2 = np.asarray(alpha2, float)
    base_sign = np.sign(plane_a_residual(a1, a2, vehicle))
    k = 0 if colour == "blue" else 1
    # sign((-1)^(k+l) base) = residual_sign  <=>  l = 0 when (-1)^k base == residual_sign
    l = np.where(((-1) ** k) * base_sign == residual_sign, 0, 1)
    a3 = _wrap(a1 + k * np.pi)
    a4 = _wrap(a2 + l * np.pi)
    return a3, a4


def plane_a_residual(alpha1, alpha2, vehicle: VehicleParams):
    """D_z on plane A (alpha3 = alpha1, alpha4 = alpha2), vectorised; computed from the
    closed form (a c2 - b s2)(a c1 + b s1)(2 b c1 c2 - a sin(a1 - a2)) times the positive
    constant K_f^2 L (K_f^2 L^2 + K_m^2) / (I_xx I_yy I_zz) ... up to the positive factor
    checked against the determinant in the tests."""
    a = vehicle.k_f_N_s2_rad2 * vehicle.arm_length_m
    b = vehicle.k_m_N_m_s2_rad2
    a1, a2 = np.asarray(alpha1, float), np.asarray(alpha2, float)
    return ((a * np.cos(a2) - b * np.sin(a2)) * (a * np.cos(a1) + b * np.sin(a1))
            * residual_sign_factor(a1, a2, vehicle))


def surface_tilts(plane: str, alpha1: float, alpha2: float, vehicle: VehicleParams,
                  free_rad: float = 0.0) -> tuple[float, float]:
    """(alpha3, alpha4) on a named gait surface (docs/model.md §4).

    * "A": alpha3 = alpha1, alpha4 = alpha2.
    * "B": alpha2 = alpha4 = -gamma; alpha3 is free (``free_rad``).  Needs alpha2 = -gamma.
    * "C": alpha1 = alpha3 = +gamma; alpha4 is free (``free_rad``).  Needs alpha1 = +gamma.
    * "D" is refused: it zeroes D_x and D_y but its residual is identically zero, so
      Delta is singular at every attitude."""
    g = vehicle.gamma_rad
    if plane == "A":
        return alpha1, alpha2
    if plane == "B":
        if not math.isclose(alpha2, -g, abs_tol=1e-9):
            raise GaitError("plane B", f"needs alpha2 = -gamma = {-g:.5f} rad, got {alpha2:.5f}")
        return free_rad, -g
    if plane == "C":
        if not math.isclose(alpha1, g, abs_tol=1e-9):
            raise GaitError("plane C", f"needs alpha1 = +gamma = {g:.5f} rad, got {alpha1:.5f}")
        return g, free_rad
    if plane == "D":
        raise GaitError("plane D", "alpha3 = 2 gamma - alpha1, alpha4 = -2 gamma - alpha2 zeroes D_x and D_y "
                        "but its residual D_z is identically zero: Delta is singular at every attitude")
    raise GaitError(plane, "unknown plane (known: A, B, C; D is refused)")
