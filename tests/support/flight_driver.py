"""Drive the real core and the pure flight logic together the way the service loop does
(service.Service._advance_to), without sockets: advance to the flight logic's next deadline
or ``step_us``, whichever comes first, hand the events over, tick the logic."""

from __future__ import annotations

import dataclasses

from tiltrotor_sitl.flight.logic import GROUND_PUSH_M, FlightLogic
from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.core.gait import check_gait, resolve_gait
from tiltrotor_sitl.core.params import SimConfig
from tiltrotor_sitl.core.sim import Simulation
from tiltrotor_sitl.core.events import SegmentReference


def service_config(gait="gait1", base: SimConfig | None = None) -> SimConfig:
    """What the service flies: the ground plane on, rotors stopped at rest (service_cli)."""
    c = (base or SimConfig()).replace(gait=gait)
    return c.replace(plant=dataclasses.replace(c.plant, ground=True),
                     simulation=dataclasses.replace(c.simulation, initial_rotor_speed_rad_s=0.0))


class Driver:
    """Drives sim + flight the way the service does: advance to the flight's deadline or 10 ms."""

    def __init__(self, gait="gait1", params=None, config: SimConfig | None = None):
        cfg = config or service_config(gait)
        self.sim = Simulation(cfg, reference=SegmentReference((0, 0, -GROUND_PUSH_M)), armed=False)
        self.fl = FlightLogic(params or FlightParams(),
                              gait_predicts_saturation=check_gait(resolve_gait(cfg.gait), cfg).predicts_saturation,
                              gait_name=cfg.gait if isinstance(cfg.gait, str) else cfg.gait.name)
        self.snap = self.sim.snapshot()
        self.events = []
        self.texts = []
        self.modes = []  # (t_us, mode) at every change

    @property
    def t(self):
        return self.sim.t_us

    def _drain(self):
        ev, tx, _ = self.fl.drain()
        self.events += ev
        self.texts += tx

    def run_until(self, t_end_us, step_us=10_000, on_step=None):
        while self.sim.t_us < t_end_us:
            d = self.fl.next_deadline(self.sim.t_us)
            target = min(x for x in (self.sim.t_us + step_us, d, t_end_us) if x is not None)
            target = -(-target // 1000) * 1000
            self.snap = self.sim.advance((target - self.sim.t_us) // 1000, self.events)
            self.events = []
            self.fl.tick(self.sim.t_us, self.snap)
            self._drain()
            if not self.modes or self.modes[-1][1] != self.fl.mode:
                self.modes.append((self.sim.t_us, self.fl.mode))
            if on_step:
                on_step(self)
            if self.snap.exit_reason.failed:
                return

    def do(self, fn, *args):
        res = fn(self.sim.t_us, self.snap, *args)
        self._drain()
        return res
