"""The Zenoh sink on real sessions over tcp/127.0.0.1 (multicast scouting off), fed with
snapshots of a real Simulation: topics, schema, encodings, rates in simulation time,
sequence numbers, queryables, liveliness, a router in between, and config errors."""

from __future__ import annotations

import argparse
import json
import socket
import time

import pytest
import zenoh

from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.telemetry import zenoh_sink as zp
from tiltrotor_sitl.cli import zenoh_args as za
from tiltrotor_sitl.telemetry import zenoh_config as zc
from tiltrotor_sitl.service.sinks import VehicleStatus
from tiltrotor_sitl.errors import CliError
from tiltrotor_sitl.core.sim import Simulation
from support.net import free_port
from support.service import STARTUP_TIMEOUT_S


def drain(sub, settle_s: float = 0.3, want: int | None = None, limit_s: float | None = None) -> list:
    """Everything a subscriber received until nothing came for settle_s (or ``want`` arrived).
    ``limit_s`` only bounds a hang: 5 s, or STARTUP_TIMEOUT_S when ``want`` says what to wait for."""
    if limit_s is None:
        limit_s = 5.0 if want is None else STARTUP_TIMEOUT_S
    out, quiet_since, t_end = [], time.monotonic(), time.monotonic() + limit_s
    while time.monotonic() < t_end:
        s = sub.try_recv()
        if s is None:
            if time.monotonic() - quiet_since > settle_s or (want is not None and len(out) >= want):
                break
            time.sleep(0.005)
            continue
        out.append(s)
        quiet_since = time.monotonic()
    return out


def wait_matched(*publishers) -> None:
    """Until every publisher has a matching subscriber (zenoh's matching status), bounded: a
    subscription declared on a loaded machine takes its time to reach the publisher, and a
    sample published before that is not delivered (so no fixed sleep)."""
    assert wait_until(lambda: all(p.matching_status.matching for p in publishers), STARTUP_TIMEOUT_S), \
        "the subscription never reached the publisher"


def wait_until(pred, timeout_s: float = 5.0) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


PARAMS = {"MPC_XY_P": 0.95, "COM_OF_LOSS_T": 1.0, "TR_GAIT_PERIOD": 5.0}


def status(mode="AUTO.LOITER", armed=False, landed="ON_GROUND", failsafe="") -> VehicleStatus:
    return VehicleStatus(system_id=3, mode=mode, armed=armed, landed_state=landed, failsafe=failsafe,
                         gait="gait1", params=PARAMS)


@pytest.fixture()
def pair():
    """A sink listening on a free loopback port and a client session connected to it."""
    port = free_port()
    sink = zp.ZenohTelemetrySink(zc.build_config(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]), 3,
                                 prefix="tt", state_hz=50, gait_hz=10)
    client = zenoh.open(zc.build_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
    yield sink, client
    sink.close()
    client.close()


def test_topics_schema_rates_and_sequence(pair):
    sink, client = pair
    subs = {t: client.declare_subscriber(f"tt/3/{t}", zenoh.handlers.FifoChannel(10000))
            for t in ("state", "status", "gait")}
    wait_matched(sink._pub_state, sink._pub_status, sink._pub_gait)
    sim = Simulation()
    # 2 simulated seconds, one publish per 1 ms physics step, as the service loop does
    for _ in range(2000):
        sink.publish(sim.advance(1), status(mode="OFFBOARD", armed=True, landed="IN_AIR"))
    sink.status_text(sim.t_us, 4, "Decoupling margin low")
    state = drain(subs["state"], want=101)
    gait = drain(subs["gait"], want=21)
    events = drain(subs["status"], want=2)

    # 50 Hz and 10 Hz of simulation time: t = 1, 20, 40, ..., 2000 ms -> 101 and 21 samples
    assert len(state) == 101 and len(gait) == 21
    docs = [json.loads(s.payload.to_bytes()) for s in state]
    assert [d["seq"] for d in docs] == list(range(101))
    assert [d["t_us"] for d in docs] == [1000] + [20_000 * k for k in range(1, 101)]
    assert all(str(s.encoding) == "application/json;tiltrotor.state/1" for s in state)
    assert str(gait[0].encoding) == "application/json;tiltrotor.gait/1"

    last = docs[-1]
    assert last["schema"] == "tiltrotor.state/1" and last["sysid"] == 3
    assert last["mode"] == "OFFBOARD" and last["armed"] is True
    # every state-table quantity the stream carries has the core's column name
    shared = set(kernel.LOG_COLUMNS) & set(zp.STATE_FIELDS)
    assert {"t_s", "x_m", "ref_x_m", "err_m", "rotor1_rad_s", "tilt4_rad", "det_ratio"} <= shared
    assert set(zp.STATE_FIELDS) <= set(last)
    snap = sim.snapshot()
    assert last["x_m"] == snap.position_enu_m[0] and last["tilt4_rad"] == snap.tilt_rad[3]
    assert last["err_m"] == pytest.approx(
        sum((last[f"ref_{a}_m"] - last[f"{a}_m"]) ** 2 for a in "xyz") ** 0.5, rel=1e-9)

    g = json.loads(gait[-1].payload.to_bytes())
    assert g["gait"] == "gait1" and g["colour"] == "blue" and 0.0 <= g["gait_phase"] < 1.0
    assert {f"alpha{i}_rad" for i in range(1, 5)} <= set(g)

    ev = [json.loads(s.payload.to_bytes()) for s in events]
    assert [e["seq"] for e in ev] == [0, 1]
    assert ev[0]["event"] == "initial" and ev[0]["mode"] == "OFFBOARD"
    assert ev[1] == {**ev[1], "event": "statustext", "severity": 4, "severity_name": "WARNING",
                     "text": "Decoupling margin low"}


def test_status_events_on_mode_and_failsafe_changes(pair):
    sink, client = pair
    sub = client.declare_subscriber("tt/3/status", zenoh.handlers.FifoChannel(100))
    wait_matched(sink._pub_status)
    sim = Simulation()
    sink.publish(sim.advance(1), status())
    sink.publish(sim.advance(1), status())  # unchanged: no event
    sink.publish(sim.advance(1), status(mode="OFFBOARD", armed=True))
    sink.publish(sim.advance(1), status(mode="AUTO.LOITER", armed=True, failsafe="offboard setpoint loss: hold"))
    ev = [json.loads(s.payload.to_bytes()) for s in drain(sub, want=3)]
    assert [e["event"] for e in ev] == ["initial", "state_change", "state_change"]
    assert ev[1]["changed"] == ["mode", "armed"] and ev[1]["previous"]["mode"] == "AUTO.LOITER"
    assert ev[2]["failsafe"] == "offboard setpoint loss: hold" and "failsafe" in ev[2]["changed"]


def test_queryables_params_and_latest_state(pair):
    sink, client = pair
    # before any state: an error reply, not silence
    replies = list(client.get("tt/3/state", timeout=3))
    assert replies and replies[0].err is not None
    sim = Simulation()
    for _ in range(30):
        sink.publish(sim.advance(1), status())
    got = {str(r.ok.key_expr): json.loads(r.ok.payload.to_bytes()) for r in client.get("tt/3/params/**", timeout=3)}
    assert got == {f"tt/3/params/{k}": {"schema": "tiltrotor.param/1", "name": k, "value": v, "sysid": 3}
                   for k, v in PARAMS.items()}
    one = [r.ok for r in client.get("tt/3/params/MPC_XY_P", timeout=3)]
    assert len(one) == 1 and json.loads(one[0].payload.to_bytes())["value"] == 0.95
    state = [r.ok for r in client.get("tt/3/state", timeout=3)]
    assert len(state) == 1 and str(state[0].encoding) == "application/json;tiltrotor.state/1"
    assert json.loads(state[0].payload.to_bytes())["t_us"] == 20_000  # the last 50 Hz sample (t = 20 ms)


def test_samples_nobody_subscribed_to_are_counted_not_sent(pair):
    """With no subscriber the state and gait samples are counted, not built or sent (zenoh's
    matching status); a subscriber that arrives later gets the vehicle's sequence numbers, and a
    state query meanwhile the latest sample."""
    sink, client = pair
    built = []
    real = zp.state_sample
    zp.state_sample = lambda *a: built.append(a[0]) or real(*a)
    try:
        sim = Simulation()
        for _ in range(1000):  # 1 simulated s, nobody subscribed: state at t = 1, 20, ..., 1000 ms
            sink.publish(sim.advance(1), status())
        assert built == []
        state = [r.ok for r in client.get("tt/3/state", timeout=3)]
        assert [json.loads(s.payload.to_bytes())["seq"] for s in state] == [50] and built == [50]
        subs = {t: client.declare_subscriber(f"tt/3/{t}", zenoh.handlers.FifoChannel(1000)) for t in ("state", "gait")}
        wait_matched(sink._pub_state, sink._pub_gait)
        for _ in range(1000):  # t = 1.001 .. 2 s: state at 1020, ..., 2000 ms; gait at 1100, ..., 2000
            sink.publish(sim.advance(1), status())
        docs = [json.loads(s.payload.to_bytes()) for s in drain(subs["state"], want=50)]
        assert [(d["seq"], d["t_us"]) for d in docs] == [(51 + k, 1_020_000 + 20_000 * k) for k in range(50)]
        gait = [json.loads(s.payload.to_bytes()) for s in drain(subs["gait"], want=10)]
        assert [(g["seq"], g["t_us"]) for g in gait] == [(11 + k, 1_100_000 + 100_000 * k) for k in range(10)]
    finally:
        zp.state_sample = real


def test_liveliness_token_comes_and_goes():
    port = free_port()
    watcher = zenoh.open(zc.build_config(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]))
    changes = watcher.liveliness().declare_subscriber("tt/*/alive", zenoh.handlers.FifoChannel(100), history=True)
    sink = zp.ZenohTelemetrySink(zc.build_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"]), 7, prefix="tt")
    try:
        assert wait_until(lambda: [str(r.ok.key_expr) for r in watcher.liveliness().get("tt/*/alive", timeout=2)
                                   if r.ok] == ["tt/7/alive"])
        sink.close()
        assert wait_until(lambda: not [r for r in watcher.liveliness().get("tt/*/alive", timeout=2) if r.ok])
        kinds = [s.kind for s in drain(changes, want=2)]
        assert kinds == [zenoh.SampleKind.PUT, zenoh.SampleKind.DELETE]
    finally:
        sink.close()
        watcher.close()


def test_through_a_router():
    """Publisher and subscriber both join a router session (mode "router") on loopback."""
    port = free_port()
    router = zenoh.open(zc.build_config(mode="router", listen=[f"tcp/127.0.0.1:{port}"]))
    ns = argparse.Namespace(no_zenoh=False, zenoh_config=None, zenoh_connect=[f"tcp/127.0.0.1:{port}"],
                            zenoh_listen=[], zenoh_prefix="fleet/a", zenoh_state_hz=100.0, zenoh_gait_hz=1.0)
    sink = za.sink_from_args(ns, 2, 1)
    sub_session = zenoh.open(zc.build_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        sub = sub_session.declare_subscriber("fleet/a/*/state", zenoh.handlers.FifoChannel(1000))
        wait_matched(sink._pub_state)
        sim = Simulation()
        for _ in range(1000):
            sink.publish(sim.advance(1), status())
        # 100 Hz of simulation time over 1 s: t = 1, 10, 20, ..., 1000 ms
        docs = [json.loads(s.payload.to_bytes()) for s in drain(sub, want=101)]
        assert [d["seq"] for d in docs] == list(range(101)) and docs[0]["sysid"] == 2
        params = list(sub_session.get("fleet/a/2/params/**", timeout=3))
        assert len([r for r in params if r.ok]) == len(PARAMS)
    finally:
        sink.close()
        sub_session.close()
        router.close()


def test_no_zenoh_and_default_endpoint():
    assert za.sink_from_args(argparse.Namespace(no_zenoh=True), 1, 0) is None
    parser = argparse.ArgumentParser()
    za.add_zenoh_arguments(parser)
    args = parser.parse_args([])
    cfg = zc.service_config(args, instance=3)
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7450"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("mode")) == "peer"
    joined = zc.service_config(parser.parse_args(["--zenoh-connect", "tcp/10.1.2.3:7447"]), instance=0)
    assert json.loads(joined.get_json("mode")) == "client"
    with pytest.raises(SystemExit):
        parser.parse_args(["--zenoh-state-hz", "0"])


def test_port_in_use_is_a_cli_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(CliError, match=f"tcp/127.0.0.1:{port}.*in use"):
            zp.ZenohTelemetrySink(zc.build_config(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]), 1)


@pytest.mark.parametrize("text, where, what", [
    ('{\n  mode: "peer",\n  scouting: { multicast: { enabled: flase } },\n}\n', ":3:37:", "syntax"),
    ('{\n  mode: "peer",\n  scouting: { multicast: { enabled: 3 } },\n}\n', ":3:37:", "expected a boolean"),
    ('{\n  mode: "peer",\n  bogus_key: 1,\n}\n', ":3:3:", "unknown field `bogus_key`"),
    ('{\n  mode: "pier",\n}\n', ":2:10:", "unknown variant `pier`"),
    ('{\n  mode: "peer",\n  listen: { endpoints: ["tcp/127.0.0.1:x"] },\n}\n', ":3:26:", "PROTOCOL/HOST:PORT"),
    ('{\n  connect: { endpoints: ["foo/127.0.0.1:7"] },\n}\n', ":2:27:", "unknown protocol 'foo'"),
])
def test_bad_config_file_names_problem_and_position(tmp_path, text, where, what):
    path = tmp_path / "z.json5"
    path.write_text(text)
    with pytest.raises(CliError) as err:
        zc.load_config_file(path)
    msg = str(err.value)
    assert f"{path}{where}" in msg and what in msg and "\n" not in msg and ".rs:" not in msg


def test_missing_config_file_and_bad_prefix(tmp_path):
    with pytest.raises(CliError, match="cannot read"):
        zc.load_config_file(tmp_path / "nope.json5")
    for bad in ("", "a/*", "a//b", "/a", "a$b"):
        with pytest.raises(CliError, match="--zenoh-prefix"):
            zc.check_prefix(bad)


def test_a_good_config_file_is_used_as_given(tmp_path):
    port = free_port()
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:%d"] },'
                    ' scouting: { multicast: { enabled: false } } }' % port)
    parser = argparse.ArgumentParser()
    za.add_zenoh_arguments(parser)
    sink = za.sink_from_args(parser.parse_args(["--zenoh-config", str(path)]), 1, 0)
    try:
        client = zenoh.open(zc.build_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
        assert [str(r.ok.key_expr) for r in client.liveliness().get("tiltrotor/1/alive", timeout=2) if r.ok] \
            == ["tiltrotor/1/alive"]
        client.close()
    finally:
        sink.close()


def test_publish_never_raises_after_close_or_on_bad_values(pair):
    sink, _ = pair
    sim = Simulation()
    snap = sim.advance(1)
    bad = VehicleStatus(system_id=3, mode="X", armed=True, landed_state="IN_AIR", params=None)  # type: ignore[arg-type]
    sink.publish(snap, bad)  # a broken status is reported, not raised
    sink.close()
    sink.publish(sim.advance(1), status())
    sink.status_text(0, 99, "after close")
    sink.close()
