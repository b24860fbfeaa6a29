"""The fleet's layout (cli/fleet.py): homes on the --spacing grid and the --count/--spacing refusals."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from tiltrotor_sitl.cli import fleet
from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic
from tiltrotor_sitl.errors import CliError


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 255), spacing=st.floats(0.1, 1000.0))
def test_grid_homes_are_distinct_and_at_least_spacing_apart(n, spacing):
    pts = fleet.grid_offsets_en_m(n, spacing)
    assert len(pts) == n and pts[0] == (0.0, 0.0)
    cols = math.ceil(math.sqrt(n))
    assert all(0 <= e <= (cols - 1) * spacing + 1e-9 and 0 <= nn <= (cols - 1) * spacing + 1e-9 for e, nn in pts)
    if n > 1:
        nearest = min(math.dist(p, q) for i, p in enumerate(pts) for q in pts[i + 1:])
        assert math.isclose(nearest, spacing, rel_tol=1e-12)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 40), spacing=st.floats(0.5, 500.0),
       lat=st.floats(-80.0, 80.0), lon=st.floats(-179.0, 179.0))
def test_geodetic_homes_sit_on_the_grid(n, spacing, lat, lon):
    home = Home(lat, lon, 488.0)
    geo = LocalGeodetic(home)
    for (e, nn), h in zip(fleet.grid_offsets_en_m(n, spacing), fleet.fleet_homes(home, n, spacing)):
        e2, n2, _ = geo.geodetic_to_enu(h.lat_deg, h.lon_deg, 488.0)
        assert math.hypot(e2 - e, n2 - nn) < 1e-3 and h.alt_m == 488.0


@pytest.mark.parametrize("count, spacing", [("0", None), ("256", None), ("x", None), ("2.5", None),
                                            (None, "0"), (None, "-1"), (None, "nan"), (None, "inf"), (None, "1e6"),
                                            (None, "m")])
def test_bad_count_or_spacing_is_refused(count, spacing):
    with pytest.raises(CliError):
        fleet.parse_fleet_size(count, spacing)


def test_defaults_and_good_values():
    assert fleet.parse_fleet_size(None, None) == (1, fleet.DEFAULT_SPACING_M)
    assert fleet.parse_fleet_size("255", "0.5") == (255, 0.5)
