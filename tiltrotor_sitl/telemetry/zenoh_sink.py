"""Zenoh telemetry: a :class:`~tiltrotor_sitl.service.sinks.TelemetrySink` that publishes the
vehicle's state over eclipse-zenoh.

Key expressions (``<prefix>`` defaults to ``tiltrotor``, ``<sysid>`` is the MAVLink system id):

* ``<prefix>/<sysid>/state``  : the full state, at ``--zenoh-state-hz`` (default 50 Hz) of
  *simulation* time (``snapshot.t_us``), so the rate holds at any ``--speedup``;
* ``<prefix>/<sysid>/status`` : events: mode / arming / landed-state / failsafe changes,
  STATUSTEXT, and a failed run;
* ``<prefix>/<sysid>/gait``   : tilt angles alpha, gait phase, gait name and colour, at
  ``--zenoh-gait-hz`` (default 10 Hz);
* ``<prefix>/<sysid>/params/<NAME>`` : queryable, one reply per parameter (``params/**`` = all);
* ``<prefix>/<sysid>/state`` is also queryable: the latest state sample;
* ``<prefix>/<sysid>/alive``  : a liveliness token, present while the service runs.

While no subscriber matches ``state`` or ``gait`` (zenoh's matching status), their samples
are counted but neither built nor sent (:func:`_matched`); a ``state`` query then gets the
latest sample encoded on demand.

Every payload is one JSON object (encoding ``application/json;<schema>``, e.g.
``application/json;tiltrotor.state/1``) carrying ``schema`` (name/version), ``seq`` (a
per-topic counter from 0, so a subscriber can count gaps) and ``t_us`` (simulation time).
Field names carry frame and unit; the state's numeric fields are the SAMPLE columns of the
core's one state-row definition (``layout.STATE_ROW``: world ENU, body FLU), taken from the
Snapshot by name, so a log of the stream is analysed like a headless run.  The payloads and
their machine-readable schema are in :mod:`tiltrotor_sitl.telemetry.schema`; the README
(section zenoh-missions-logs) documents them.

Session defaults follow the project rule "loopback unless told otherwise": peer mode,
listening on ``tcp/127.0.0.1:(7447 + instance)``, multicast scouting off.
``--zenoh-connect ENDPOINT`` joins a router instead (client mode: all traffic goes through
the router, which works across machines and containers); ``--zenoh-config FILE`` uses
Zenoh's own JSON5 configuration as given.
"""

from __future__ import annotations

import threading
from typing import Any, Mapping

import zenoh

from ..service import console as con
from ..flight.severity import severity_name
from ..service.sinks import VehicleStatus
from ..core.snapshot import Snapshot
from .zenoh_config import DEFAULT_PREFIX, endpoints_of, open_session
from .schema import (  # noqa: F401  (re-exported: the sink's payloads and their schema)
    GAIT_SCHEMA, PARAM_SCHEMA, SCHEMA_VERSION, STATE_FIELDS, STATE_INT_FIELDS, STATE_META_FIELDS,
    STATE_META_TYPES, STATE_SCHEMA, STATUS_SCHEMA, encode_json, gait_sample, state_sample)

DEFAULT_STATE_HZ = 50.0
DEFAULT_GAIT_HZ = 10.0


def encoding_for(schema: str) -> zenoh.Encoding:
    """``application/json`` with the payload's schema id, so a subscriber can check the version."""
    return zenoh.Encoding.APPLICATION_JSON.with_schema(schema)


def _gait_colour(name: str) -> str:
    from ..core.gait import get_gait  # the core; imported lazily so the CLI starts quickly
    try:
        return get_gait(name).colour
    except Exception:
        return ""


def _matched(publisher) -> bool:
    """Whether a subscriber matches ``publisher`` (zenoh's matching status, ~0.5 us).

    Zenoh's matching status is there so a publisher need not compute what nobody receives:
    with no subscriber the state and gait samples are counted (``seq`` goes on, so a
    subscriber that arrives later sees the sequence of the vehicle's samples) but not built,
    encoded or put; building and encoding them was about a tenth of the service's CPU at
    --speedup 1 (issue 14).  A subscription counts once its declaration reached the
    publisher, as a put before that would not reach it either."""
    return publisher.matching_status.matching


# ------------------------------------------------------------------ the sink
def _period_us(rate_hz: float) -> int:
    return max(1, int(round(1e6 / rate_hz)))


class ZenohTelemetrySink:
    """Publishes snapshots over one Zenoh session (see the module docstring for the keys).

    Rates are counted in simulation time: a topic is due when ``snapshot.t_us`` reaches the
    next multiple of its period, so a 50 Hz topic gives 50 samples per simulated second at
    any speed-up (fewer only if the service loop itself runs coarser than the period).
    Nothing here raises into the service loop: a failure is reported once on stderr (the console) and
    counted in :attr:`errors`."""

    def __init__(self, config: zenoh.Config, system_id: int, *, prefix: str = DEFAULT_PREFIX,
                 state_hz: float = DEFAULT_STATE_HZ, gait_hz: float = DEFAULT_GAIT_HZ,
                 session: zenoh.Session | None = None):
        self.system_id = int(system_id)
        self.prefix = prefix
        self.base = f"{prefix}/{self.system_id}"
        self.state_period_us = _period_us(state_hz)
        self.gait_period_us = _period_us(gait_hz)
        self.errors = 0
        self._closed = False
        self._lock = threading.Lock()
        self._next_state_us = 0
        self._next_gait_us = 0
        self._seq = {"state": 0, "status": 0, "gait": 0}
        self._last_status: tuple | None = None
        self._last_failed = False
        self._colour_cache: dict[str, str] = {}
        self._latest_state: bytes | None = None
        #: the latest state sample not encoded (nobody subscribed): (seq, snapshot, status)
        self._latest_unsent: tuple | None = None
        self._params: Mapping[str, float] = {}
        self._config = config
        # a fleet's vehicles may share one session (README "Fleets"): its owner closes it, not the sink
        self._owns_session = session is None
        self.session = open_session(config, "telemetry") if session is None else session
        try:
            s = self.session
            self._pub_state = s.declare_publisher(f"{self.base}/state", encoding=encoding_for(STATE_SCHEMA))
            self._pub_status = s.declare_publisher(f"{self.base}/status", encoding=encoding_for(STATUS_SCHEMA))
            self._pub_gait = s.declare_publisher(f"{self.base}/gait", encoding=encoding_for(GAIT_SCHEMA))
            self._q_params = s.declare_queryable(f"{self.base}/params/**", self._answer_params)
            self._q_state = s.declare_queryable(f"{self.base}/state", self._answer_state)
            self._token = s.liveliness().declare_token(f"{self.base}/alive")
        except Exception:
            if self._owns_session:
                self.session.close()
            raise

    def describe(self) -> str:
        if not self._owns_session:
            return (f"on the fleet's shared session; publishing {self.base}/{{state,status,gait}} "
                    f"(state {1e6 / self.state_period_us:g} Hz, gait {1e6 / self.gait_period_us:g} Hz of simulation time)")
        listen = ", ".join(endpoints_of(self._config, "listen")) or "no listener"
        connect = ", ".join(endpoints_of(self._config, "connect"))
        where = f"listening on {listen}" + (f", connecting to {connect}" if connect else "")
        return (f"{where}; publishing {self.base}/{{state,status,gait}} "
                f"(state {1e6 / self.state_period_us:g} Hz, gait {1e6 / self.gait_period_us:g} Hz of simulation time)")

    # -------------------------------------------------------------- TelemetrySink
    def publish(self, snapshot: Snapshot, status: VehicleStatus) -> None:
        if self._closed:
            return
        try:
            self._params = status.params
            t_us = snapshot.t_us
            key = (status.mode, status.armed, status.landed_state, status.failsafe)
            if key != self._last_status:
                self._status_change(t_us, key)
            if snapshot.exit_reason.failed != self._last_failed:
                self._last_failed = snapshot.exit_reason.failed
                self._put_status({"event": "exit_reason", "t_us": t_us, "exit_reason": snapshot.exit_reason.name,
                                  "text": snapshot.exit_reason.value})
            if t_us >= self._next_state_us:
                self._next_state_us = (t_us // self.state_period_us + 1) * self.state_period_us
                seq = self._seq["state"]
                self._seq["state"] = seq + 1
                if _matched(self._pub_state):
                    payload = encode_json(state_sample(seq, snapshot, status, self.system_id))
                    self._latest_state, self._latest_unsent = payload, None
                    self._pub_state.put(payload)
                else:  # nobody subscribed: encoded only if a query asks for it (_answer_state)
                    self._latest_unsent = (seq, snapshot, status)
            if t_us >= self._next_gait_us and _matched(self._pub_gait):
                colour = self._colour_cache.get(status.gait)
                if colour is None:
                    colour = self._colour_cache[status.gait] = _gait_colour(status.gait)
                payload = encode_json(gait_sample(self._seq["gait"], snapshot, status, colour, self.system_id))
                self._pub_gait.put(payload)
            if t_us >= self._next_gait_us:
                self._next_gait_us = (t_us // self.gait_period_us + 1) * self.gait_period_us
                self._seq["gait"] += 1
        except Exception as exc:  # never into the service loop
            self._report(exc)

    def status_text(self, t_us: int, severity: int, text: str) -> None:
        if self._closed:
            return
        try:
            sev = int(severity)
            self._put_status({"event": "statustext", "t_us": int(t_us), "severity": sev,
                              "severity_name": severity_name(sev),
                              "text": str(text)})
        except Exception as exc:
            self._report(exc)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for entity in ("_token", "_q_params", "_q_state", "_pub_state", "_pub_status", "_pub_gait"):
            try:
                getattr(self, entity).undeclare()
            except Exception:
                pass
        if self._owns_session:
            try:
                self.session.close()
            except Exception:
                pass

    # -------------------------------------------------------------- internals
    def _status_change(self, t_us: int, key: tuple) -> None:
        mode, armed, landed, failsafe = key
        old = self._last_status
        self._last_status = key
        changes = [name for name, i in (("mode", 0), ("armed", 1), ("landed_state", 2), ("failsafe", 3))
                   if old is None or old[i] != key[i]]
        self._put_status({"event": "state_change" if old is not None else "initial", "t_us": t_us,
                          "changed": changes, "mode": mode, "armed": armed, "landed_state": landed,
                          "failsafe": failsafe,
                          "previous": None if old is None else {"mode": old[0], "armed": old[1],
                                                                 "landed_state": old[2], "failsafe": old[3]}})

    def _put_status(self, body: dict[str, Any]) -> None:
        with self._lock:
            seq = self._seq["status"]
            self._seq["status"] += 1
        sample = {"schema": STATUS_SCHEMA, "seq": seq, "sysid": self.system_id, **body}
        self._pub_status.put(encode_json(sample))

    def _answer_params(self, query: zenoh.Query) -> None:
        try:
            wanted = query.key_expr
            params = dict(self._params)
            for name, value in params.items():
                key = f"{self.base}/params/{name}"
                try:
                    if not zenoh.KeyExpr(key).intersects(wanted):
                        continue
                except Exception:
                    continue  # a name that is not a valid key chunk cannot be asked for
                query.reply(key, encode_json({"schema": PARAM_SCHEMA, "name": name, "value": value,
                                              "sysid": self.system_id}),
                            encoding=encoding_for(PARAM_SCHEMA))
        except Exception as exc:
            self._report(exc)

    def _answer_state(self, query: zenoh.Query) -> None:
        try:
            unsent = self._latest_unsent
            latest = encode_json(state_sample(*unsent, self.system_id)) if unsent is not None else self._latest_state
            if latest is None:
                query.reply_err(b"no state published yet")
            else:
                query.reply(f"{self.base}/state", latest, encoding=encoding_for(STATE_SCHEMA))
        except Exception as exc:
            self._report(exc)

    def _report(self, exc: Exception) -> None:
        self.errors += 1
        if self.errors == 1:
            con.err(f"zenoh: telemetry error (further ones are counted, not printed): {exc}")
