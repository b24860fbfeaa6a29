"""The simulated battery behind SYS_STATUS and BATTERY_STATUS (codec.py's module doc): a 3S
5000 mAh LiPo drained by the rotors' shaft power sum K_m |w|^3 / 0.7 (an efficiency assumption
of ours), integrated over simulation time at every loop iteration; it never triggers a failsafe."""

from __future__ import annotations

from ..core.snapshot import Snapshot

BATTERY_CELLS = 3
BATTERY_CAPACITY_MAH = 5000.0
BATTERY_EFFICIENCY = 0.7
CELL_FULL_V, CELL_EMPTY_V = 4.2, 3.5


class Battery:
    """Energy drawn by the rotors, integrated at each loop iteration (simulation time)."""

    def __init__(self) -> None:
        self.energy_j = 0.0
        self.power_w = 0.0
        self._t_us: int | None = None

    def update(self, t_us: int, snap: Snapshot, k_m: float) -> None:
        if snap.armed:
            w0, w1, w2, w3 = snap.rotor_speed_rad_s
            self.power_w = k_m * (abs(w0) ** 3 + abs(w1) ** 3 + abs(w2) ** 3 + abs(w3) ** 3) / BATTERY_EFFICIENCY
        else:
            self.power_w = 0.0
        last = self._t_us
        if last is not None and t_us > last:
            self.energy_j += self.power_w * (t_us - last) * 1e-6
        self._t_us = t_us

    @property
    def remaining(self) -> float:
        # capacity in joules at the mean cell voltage
        cap_j = BATTERY_CAPACITY_MAH * 3.6 * BATTERY_CELLS * 0.5 * (CELL_FULL_V + CELL_EMPTY_V)
        return max(0.0, 1.0 - self.energy_j / cap_j)

    @property
    def cell_voltage(self) -> float:
        return CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.remaining

    @property
    def current_a(self) -> float:
        return self.power_w / (self.cell_voltage * BATTERY_CELLS)

    @property
    def consumed_mah(self) -> float:
        return (1.0 - self.remaining) * BATTERY_CAPACITY_MAH
