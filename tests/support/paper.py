"""The paper's scenario as the tests use it: the circle of eqs. 5-7 (r = 5 m, omega = 0.1 rad/s)."""

from __future__ import annotations

import math

#: one lap of the circle, s (2 pi / omega)
LAP_S = 2 * math.pi / 0.1
#: two laps in whole milliseconds (the service clock's resolution), us
TWO_LAPS_US = int(2 * LAP_S * 1e6) // 1000 * 1000
