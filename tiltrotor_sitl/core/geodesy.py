"""Local ENU/NED <-> geodetic (WGS-84) around the vehicle's home, with pymap3d.

The core's world frame is ENU with its origin at home (docs/model.md §7): X = east,
Y = north, Z = up, exactly pymap3d's (e, n, u).  Home altitude is AMSL; we have no
geoid model, so AMSL is taken as the WGS-84 ellipsoidal height (a constant offset
for a simulator, and what PX4 SITL's simulated GNSS does too).

Speed: one pymap3d ``enu2geodetic`` costs ~125 µs (NumPy on scalars), and telemetry
needs a geodetic fix 50-100 times per simulated second, which would cap the service
far below 100x real time.  :meth:`LocalGeodetic.enu_to_geodetic` therefore evaluates
pymap3d exactly at an *anchor* point and uses the first-order expansion around it
(its Jacobian also computed by pymap3d, by central differences), re-anchoring when
the vehicle moves more than ``ANCHOR_RADIUS_M`` away.  The neglected second-order
term is ~d^2 / (2 R_earth): 3e-5 m at 20 m, far below the 1e-7 deg (~1 cm)
resolution of MAVLink's integer coordinates.  ``tests/unit/test_mavlink_codec.py``
(``test_fast_geodetic_path_agrees_with_pymap3d_to_a_millimetre``) pins the fast path
against pymap3d to < 1 mm over kilometres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymap3d

from . import frames
from ..errors import ConfigError

#: the fast path re-anchors (one exact pymap3d call) when the point is farther than this
ANCHOR_RADIUS_M = 20.0


@dataclass(frozen=True)
class Home:
    """Home (the ENU origin): latitude and longitude in degrees, altitude AMSL in metres."""

    lat_deg: float = 47.397742  # PX4 SITL's default home (Zurich)
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def __post_init__(self) -> None:
        for key, val, lo, hi in (("lat", self.lat_deg, -90.0, 90.0), ("lon", self.lon_deg, -180.0, 180.0),
                                 ("alt", self.alt_m, -500.0, 10000.0)):
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
                raise ConfigError(f"home.{key}", f"must be a finite number, got {val!r}")
            if not lo <= val <= hi:
                raise ConfigError(f"home.{key}", f"must be within [{lo:g}, {hi:g}], got {val!r}")

    @staticmethod
    def parse(text: str) -> "Home":
        """``LAT,LON,ALT`` (degrees, degrees, metres AMSL)."""
        parts = text.split(",")
        if len(parts) != 3:
            raise ConfigError("home", f"expected LAT,LON,ALT, got {text!r}")
        try:
            lat, lon, alt = (float(p) for p in parts)
        except ValueError:
            raise ConfigError("home", f"expected three numbers LAT,LON,ALT, got {text!r}") from None
        return Home(lat, lon, alt)


class LocalGeodetic:
    """Conversions between the local frame (origin at home) and WGS-84 geodetic."""

    def __init__(self, home: Home):
        self.home = home
        self._anchor_enu = (math.inf, math.inf, math.inf)
        self._anchor_geo = (0.0, 0.0, 0.0)
        self._jac = ((0.0,) * 3,) * 3

    # ------------------------------------------------------------------ exact (pymap3d)
    def enu_to_geodetic_exact(self, e_m: float, n_m: float, u_m: float) -> tuple[float, float, float]:
        h = self.home
        lat, lon, alt = pymap3d.enu2geodetic(e_m, n_m, u_m, h.lat_deg, h.lon_deg, h.alt_m)
        return float(lat), float(lon), float(alt)

    def geodetic_to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Exact; used for incoming commands and mission items (rare)."""
        h = self.home
        e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, h.lat_deg, h.lon_deg, h.alt_m)
        return float(e), float(n), float(u)

    # ------------------------------------------------------------------ fast (telemetry)
    def _reanchor(self, e: float, n: float, u: float) -> None:
        self._anchor_enu = (e, n, u)
        self._anchor_geo = self.enu_to_geodetic_exact(e, n, u)
        d = 1.0  # m; central differences of pymap3d itself
        cols = []
        for k in range(3):
            plus = [e, n, u]
            minus = [e, n, u]
            plus[k] += d
            minus[k] -= d
            gp = self.enu_to_geodetic_exact(*plus)
            gm = self.enu_to_geodetic_exact(*minus)
            cols.append(tuple((gp[i] - gm[i]) / (2 * d) for i in range(3)))
        # jac[i][k] = d geo_i / d enu_k
        self._jac = tuple(tuple(cols[k][i] for k in range(3)) for i in range(3))

    def enu_to_geodetic(self, e_m: float, n_m: float, u_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m AMSL) of a local ENU point; < 1 mm from pymap3d (see module doc)."""
        ae, an, au = self._anchor_enu
        de, dn, du = e_m - ae, n_m - an, u_m - au
        if de * de + dn * dn + du * du > ANCHOR_RADIUS_M * ANCHOR_RADIUS_M:
            self._reanchor(e_m, n_m, u_m)
            return self._anchor_geo
        j0, j1, j2 = self._jac
        g = self._anchor_geo
        return (g[0] + j0[0] * de + j0[1] * dn + j0[2] * du,
                g[1] + j1[0] * de + j1[1] * dn + j1[2] * du,
                g[2] + j2[0] * de + j2[1] * dn + j2[2] * du)

    def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        ned = frames.enu_to_ned(self.geodetic_to_enu(lat_deg, lon_deg, alt_m))
        return float(ned[0]), float(ned[1]), float(ned[2])
