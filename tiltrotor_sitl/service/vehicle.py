"""The vehicle: simulation + flight logic + parameters + identity, what the adapters talk to.

The service loop (:mod:`.loop`) steps it; a crash respawns it landed and disarmed at home
(``Vehicle.respawn``, the one crash path).  Operator messages pass a
:class:`~tiltrotor_sitl.service.textlimit.TextLimiter` (repeats collapsed, a rate limit per
severity class) before they become STATUSTEXT and console lines.
"""

from __future__ import annotations

from typing import Callable

from . import console as con
from .param_table import ParamStore, Settings
from .sinks import TelemetrySink, VehicleStatus
from .textlimit import TextLimiter
from ..core.gait import check_gait, get_gait
from ..core.geodesy import Home, LocalGeodetic
from ..errors import ConfigError
from ..core.sim import Simulation
from ..core.events import ResetState, SegmentReference, SetConfig, SetReference
from ..flight.logic import GROUND_PUSH_M, FlightLogic
from ..flight.severity import SEVERITY_NAMES, Severity


class Vehicle:
    """Simulation + flight logic + parameters + identity: what the adapters talk to."""

    def __init__(self, settings: Settings, home: Home, system_id: int, *, console: Callable[[str], None] | None = None):
        cfg = settings.sim
        self.system_id = system_id
        self.home = home
        self.geo = LocalGeodetic(home)
        self.params = ParamStore(settings, system_id)
        self.sim = Simulation(cfg, reference=SegmentReference((0.0, 0.0, -GROUND_PUSH_M)), armed=False,
                              origin_alt_m=home.alt_m)
        gc = self.sim.gait_check
        self.flight = FlightLogic(settings.flight, home_yaw_enu_rad=cfg.simulation.initial_yaw_rad,
                                  gait_predicts_saturation=gc.predicts_saturation, gait_name=cfg.gait)
        self.snapshot = self.sim.snapshot()
        self.sinks: list[TelemetrySink] = []
        self.events: list = []
        self.console = console or con.out
        self.texts = TextLimiter()
        self.load_permille = 0
        self.errors_comm = 0
        self.crashes = 0
        self._params_dict = self.params.as_dict()
        self._status_key = None
        self._status: VehicleStatus | None = None
        self.on_param_change: Callable[[str], None] | None = None
        self.on_mission_change: Callable[[], None] | None = None

    # ---------------------------------------------------------------- views
    @property
    def t_us(self) -> int:
        return self.sim.t_us

    @property
    def config(self):
        return self.params.settings.sim

    @property
    def prearm_ok(self) -> bool:
        """SYS_STATUS' PREARM_CHECK health bit: armed, or every pre-arm check passes now."""
        return self.flight.armed or not self.flight.preflight_failures(t_us=self.t_us)

    @property
    def mission_seq(self) -> int:
        return self.flight.mission.current

    @property
    def mission_total(self) -> int:
        return len(self.flight.mission.items)

    @property
    def mission_state(self) -> int:
        return self.flight.mission_state

    def status(self) -> VehicleStatus:
        fl = self.flight
        key = (fl.mode, fl.armed, fl.landed_state, fl.failsafe, self.config.gait, id(self._params_dict))
        if key != self._status_key:
            self._status_key = key
            self._status = VehicleStatus(self.system_id, fl.mode, fl.armed, fl.landed_state, fl.failsafe,
                                         self.config.gait, self._params_dict)
        return self._status

    # ---------------------------------------------------------------- actions
    def say(self, severity: int, text: str) -> bool:
        """An operator message: every sink (STATUSTEXT on MAVLink) and the console, after the
        limiter (repeats collapsed, rate-limited); False if it was held back."""
        t = self.sim.t_us
        out = self.texts.offer(t, severity, text)
        self._send_texts(t, out)
        return any(m == (severity, text) for m in out)

    def tick_texts(self, t_us: int) -> None:
        """Send the limiter's summaries that are due ("…repeated N times", "N suppressed")."""
        if self.texts.pending:
            self._send_texts(t_us, self.texts.tick(t_us))

    def _send_texts(self, t: int, msgs) -> None:
        for severity, text in msgs:
            self.console(f"[{t / 1e6:9.3f} s] {SEVERITY_NAMES[max(0, min(7, severity))]}: {text}")
            for sink in self.sinks:
                try:
                    sink.status_text(t, severity, text)
                except Exception as exc:  # a sink must not take the loop down
                    self.console(f"sink {type(sink).__name__}.status_text failed: {exc}")

    def report_exception(self, where: str, exc: BaseException) -> None:
        """STATUSTEXT ERROR, and the traceback on stderr when that text was not held back."""
        if self.say(Severity.ERROR, f"Internal error in {where}: {type(exc).__name__}: {exc}"[:200]):
            con.err(f"Internal error in {where}:", exc)

    def set_param(self, name: str, value: float) -> bool:
        """Validate and apply one parameter at the next control step; False (and a STATUSTEXT) if refused."""
        try:
            if name == "TR_GAIT" and self.flight.armed:
                raise ConfigError(name, "the gait can only change while disarmed")
            new = self.params.with_value(name, value)
        except ConfigError as exc:
            self.say(Severity.ERROR, f"Parameter {name} = {value:g} refused: {exc.reason}")
            return False
        old = self.params.settings
        if new.sim != old.sim:
            self.events.append(SetConfig(new.sim))
            if new.sim.gait != old.sim.gait:
                gc = check_gait(get_gait(new.sim.gait), new.sim)
                self.flight.gait_predicts_saturation = gc.predicts_saturation
                self.flight.gait_name = new.sim.gait
                for w in gc.warnings:
                    self.say(Severity.WARNING, f"Gait {new.sim.gait}: {w}"[:200])
        if new.flight != old.flight:
            self.flight.set_params(new.flight)
        self.params.settings = new
        self._params_dict = self.params.as_dict()
        return True

    def set_mission(self, items) -> None:
        self.flight.set_mission(items)

    def respawn(self, reason: str) -> None:
        """A failed run or a step that raised (a crash): report it and reset the vehicle
        landed and disarmed at home, on the same simulation clock."""
        self.crashes += 1
        self.say(Severity.CRITICAL, f"Crash: {reason}. Respawning landed and disarmed at home"[:200])
        t_us = self.sim.t_us
        try:
            self._reset_sim(self.sim, t_us)
        except Exception as exc:  # the old simulation cannot even be reset: a fresh one, same clock
            self.report_exception("the respawn (a fresh simulation replaces the old one)", exc)
            sim = Simulation(self.config, reference=SegmentReference((0.0, 0.0, -GROUND_PUSH_M)), armed=False,
                             origin_alt_m=self.home.alt_m)
            sim.t_us = t_us
            self._reset_sim(sim, t_us)
            self.sim = sim
        self.snapshot = self.sim.snapshot()
        self.flight.reset(self.snapshot)
        self.events = []

    def _reset_sim(self, sim: Simulation, t_us: int) -> None:
        yaw = self.config.simulation.initial_yaw_rad
        sim.apply([ResetState((0.0, 0.0, 0.0), yaw),
                   SetReference(SegmentReference((0.0, 0.0, -GROUND_PUSH_M), yaw_rad=yaw, t0_us=t_us))])
