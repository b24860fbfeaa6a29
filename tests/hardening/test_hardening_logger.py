"""Issue 11, class 5: a logger that trusts no publisher (signals, class 12, are in
test_hardening_logger_signals.py).

A real ``tiltrotor-sitl log`` subprocess records a real Zenoh sink (a real Simulation) over
tcp/127.0.0.1, scouting off; hostile samples are put on the same key, by the vehicle's own
session (so their order with the real stream is known) or by a second session (another
process on the machine, as an attacker would be).  Counts are checked against the sidecar.
"""

from __future__ import annotations

import json
import time

import orjson
import pyarrow.parquet as pq
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from support.logger_harness import BLOCK, meta_of, read_table, ROOT, start_logger, stop_line, stop_logger, Vehicle, wait_meta
from support.net import free_port
from tiltrotor_sitl.telemetry import zenoh_sink as zp
from tiltrotor_sitl.telemetry import zenoh_config as zc
from tiltrotor_sitl.telemetry.log_schema import MAX_PAYLOAD_BYTES, MAX_TEXT_CHARS

REPORT: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\n".join(["", "logger vs hostile publishers:", *REPORT]))


# ------------------------------------------------------------------ the found instances
def test_one_mistyped_field_is_counted_and_the_recording_goes_on(vehicle, tmp_path):
    out = tmp_path / "t.parquet"
    proc = start_logger(vehicle, out, "--flush-s", "0.1")
    vehicle.publish(200)
    vehicle.put(orjson.dumps(vehicle.sample(200, x_m="oops")))  # the found attack: killed it at the next flush
    vehicle.publish(200)
    wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 400 and m["bad_samples"] == 1, proc=proc)
    rc, stdout, stderr = stop_logger(proc)
    assert rc == 0 and "Traceback" not in stderr, stderr
    m = meta_of(out)
    assert m["bad_samples"] == 1 and m["bad_sample_reasons"] == {"x_m: not a number (str)": 1}
    t = read_table(out)
    assert m["samples_written"] == len(t["seq"]) and len(t["seq"]) + m["missing_by_sequence"] == 400
    assert "oops" not in json.dumps(t["x_m"]) and "1 bad samples not written" in stop_line(stdout)
    REPORT.append(f"  one mistyped field between 400 real samples: rc 0, bad_samples 1, {len(t['seq'])} rows")


def test_forged_reused_seqs_are_conflicts_not_duplicates(vehicle, tmp_path):
    """The found attack: 150 forged samples re-using seqs made the logger drop real ones as
    duplicates and report 0-1 missing.  Here: a second session re-uses 150 seqs the real
    stream already sent (table keeps the real ones), then claims 150 seqs ahead of the real
    stream (those forged rows win the race: first received; the real ones are conflicts)."""
    out = tmp_path / "t.parquet"
    proc = start_logger(vehicle, out, "--flush-s", "0.1")
    attacker = zenoh.open(zc.build_config(mode="client", connect=[vehicle.endpoint]))
    try:
        vehicle.publish(300)
        m = wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 300, proc=proc)
        for seq in range(100, 250):  # behind the stream
            vehicle.put(orjson.dumps(vehicle.sample(seq, x_m=1e6)), session=attacker)
        m = wait_meta(out, lambda m: m["seq_conflicts"] >= 150 - m["missing_by_sequence"], proc=proc)
        ahead = range(vehicle.sink._seq["state"] + 50, vehicle.sink._seq["state"] + 200)
        for seq in ahead:
            vehicle.put(orjson.dumps(vehicle.sample(seq, x_m=2e6)), session=attacker)
        wait_meta(out, lambda m: m["state"]["1"]["last_seq"] == ahead[-1], proc=proc)
        vehicle.publish(300)  # through the claimed range and beyond
        wait_meta(out, lambda m: m["state"]["1"]["last_seq"] >= 599, proc=proc)
    finally:
        attacker.close()
    rc, stdout, _ = stop_logger(proc)
    m = meta_of(out)
    s = m["state"]["1"]
    t = read_table(out)
    lost = s["missing"]  # real samples the publisher's DROP policy may shed on a busy machine
    assert rc == 0 and m["duplicates"] == 0
    forged_behind = sum(1 for seq, x in zip(t["seq"], t["x_m"]) if 100 <= seq < 250 and x == 1e6)
    forged_ahead = sum(1 for seq, x in zip(t["seq"], t["x_m"]) if seq in ahead and x == 2e6)
    assert forged_behind <= lost and forged_ahead == 150  # first received is written
    assert 300 - lost <= m["seq_conflicts"] <= 300 and len(set(t["seq"])) == len(t["seq"])
    lines = (out.with_name(out.name + ".conflicts.jsonl")).read_text().splitlines()
    assert len(lines) == m["seq_conflicts"]
    assert "seq conflicts (the first sample of each seq is in the table" in stop_line(stdout)
    REPORT.append(f"  150 forged re-used seqs behind + 150 ahead of a real stream of 600: seq_conflicts "
                  f"{m['seq_conflicts']}, duplicates 0, missing {lost}; table: real behind, forged ahead (first wins), "
                  f"all {len(lines)} conflicting samples kept in .conflicts.jsonl")


# ------------------------------------------------------------------ malformed samples (hypothesis)
_FLOAT_FIELDS = [f for f in zp.STATE_FIELDS if f not in zp.STATE_INT_FIELDS]
_WRONG = {
    float: st.one_of(st.text(max_size=5), st.booleans(), st.lists(st.integers(), max_size=2),
                     st.dictionaries(st.text(max_size=3), st.integers(), max_size=2)),
    int: st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=5), st.booleans(), st.none(),
                   st.integers(min_value=1 << 63, max_value=1 << 64), st.integers(max_value=-1)),
    bool: st.one_of(st.integers(), st.text(max_size=5), st.none(), st.floats(allow_nan=False)),
    str: st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans(), st.none(), st.lists(st.text(), max_size=2),
                   st.text(min_size=MAX_TEXT_CHARS + 1, max_size=MAX_TEXT_CHARS + 50)),
}


def _type_of(field: str) -> type:
    return zp.STATE_META_TYPES.get(field, int if field in zp.STATE_INT_FIELDS else float)


def _dumps(obj) -> bytes:
    return json.dumps(obj).encode()  # Python's json: also integers beyond 64 bits


@st.composite
def malformed(draw, base: dict) -> bytes:
    """One payload that is not a valid v1 state sample."""
    kind = draw(st.sampled_from(["wrong type", "missing key", "NaN", "Infinity", "huge number", "huge integer", "huge payload",
                                 "nested object", "deep nesting", "not JSON", "not UTF-8", "UTF-16", "array",
                                 "scalar", "wrong schema", "wrong sysid", "out of range"]))
    d = dict(base)
    if kind == "wrong type":
        field = draw(st.sampled_from([*zp.STATE_META_TYPES, *zp.STATE_FIELDS]))
        want = _type_of(field)
        value = draw(_WRONG[want])
        if field == "schema":
            value = draw(st.one_of(st.integers(), st.none()))
        if field == "sysid" and isinstance(value, int) and not isinstance(value, bool):
            value = 1000
        d[field] = value
    elif kind == "missing key":
        del d[draw(st.sampled_from([*zp.STATE_META_TYPES, *zp.STATE_FIELDS]))]
    elif kind in ("NaN", "Infinity", "huge number"):
        field = draw(st.sampled_from(_FLOAT_FIELDS))
        d[field] = 12345.678
        token = {"NaN": "NaN", "Infinity": draw(st.sampled_from(["Infinity", "-Infinity"])), "huge number": "1e999"}[kind]
        return _dumps(d).replace(b"12345.678", token.encode(), 1)
    elif kind == "huge integer":  # valid JSON, beyond any float
        d[draw(st.sampled_from(_FLOAT_FIELDS))] = draw(st.sampled_from([10**400, -(10**309)]))
    elif kind == "huge payload":
        d["padding"] = "x" * draw(st.integers(MAX_PAYLOAD_BYTES, 3 * MAX_PAYLOAD_BYTES))  # < Zenoh's 64 KiB batch
    elif kind == "nested object":
        d[draw(st.sampled_from(_FLOAT_FIELDS))] = {"value": 1.0, "unit": "m"}
    elif kind == "deep nesting":
        depth = draw(st.integers(1100, 3000))
        return b'{"schema": "tiltrotor.state/1", "x_m": ' + b"[" * depth + b"]" * depth + b"}"
    elif kind == "not JSON":
        return draw(st.binary(min_size=0, max_size=200).filter(lambda b: not b.strip().startswith(b"{")))
    elif kind == "not UTF-8":
        return _dumps({**d, "mode": "OFFBOARD_"}).replace(b"OFFBOARD_", b"OFF\xff\xfeBOARD", 1)
    elif kind == "UTF-16":
        return json.dumps(d).encode("utf-16")
    elif kind == "array":
        return _dumps([d])
    elif kind == "scalar":
        return _dumps(draw(st.one_of(st.integers(), st.text(max_size=10), st.none(), st.booleans())))
    elif kind == "wrong schema":
        d["schema"] = draw(st.sampled_from(["tiltrotor.state/2", "tiltrotor.status/1", "", "tiltrotor.state/1 "]))
    elif kind == "wrong sysid":
        d["sysid"] = draw(st.integers(2, 255))
    else:
        field, value = draw(st.sampled_from([("seq", -1), ("t_us", -5), ("sysid", 0), ("sysid", 256),
                                             ("saturated_steps", -1), ("t_us", 1 << 63)]))
        d[field] = value
    return _dumps(d)


def test_malformed_samples_interleaved_with_real_ones_are_all_refused(vehicle, tmp_path):
    out = tmp_path / "fuzz.csv"
    proc = start_logger(vehicle, out, "--flush-s", "0.05")
    sent = {"bad": 0, "examples": 0}
    base = vehicle.sample(10**9)  # malformed ones carry seqs no real sample has

    bad_status = st.one_of(st.binary(max_size=50).filter(lambda b: not b.strip().startswith(b"{")),
                           st.builds(lambda v: _dumps({"event": "statustext", "sysid": 1, "seq": v}),
                                     st.one_of(st.text(max_size=4), st.none(), st.floats(allow_nan=False), st.booleans())),
                           st.builds(lambda v: _dumps({"event": "statustext", "sysid": v, "seq": 5}),
                                     st.one_of(st.text(max_size=4), st.none(), st.lists(st.integers(), max_size=2))),
                           st.builds(_dumps, st.lists(st.integers(), max_size=3)))

    @settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(st.lists(malformed(base), min_size=1, max_size=6), st.integers(1, 15), bad_status)
    def campaign(payloads, n_real, status_payload):
        vehicle.publish(n_real)
        for p in payloads:
            vehicle.put(p)
            vehicle.publish(1)
        vehicle.session.put("tiltrotor/1/status", status_payload, congestion_control=BLOCK)
        sent["bad"] += len(payloads)
        sent["examples"] += 1
        assert proc.poll() is None, proc.communicate()  # still alive after every example

    campaign()
    m = wait_meta(out, lambda m: m["bad_samples"] >= sent["bad"] and m["bad_status_samples"] >= sent["examples"]
                  and m["samples_written"] + m["missing_by_sequence"] >= vehicle.published, proc=proc)
    rc, stdout, stderr = stop_logger(proc)
    m = meta_of(out)
    t = read_table(out)
    assert rc == 0 and "Traceback" not in stderr
    assert m["bad_samples"] == sent["bad"]  # every malformed one refused, none twice
    assert m["bad_status_samples"] == sent["examples"]
    events = [json.loads(l) for l in out.with_name(out.name + ".events.jsonl").read_text().splitlines()]
    assert all(isinstance(e, dict) and (e.get("event") == "liveliness" or isinstance(e.get("seq"), int)) for e in events)
    assert len(t["seq"]) == m["samples_written"] == m["samples_received"]
    assert len(t["seq"]) + m["missing_by_sequence"] == vehicle.published  # only real samples in the table
    assert set(t["seq"]) <= set(range(vehicle.published)) and m["seq_conflicts"] == 0
    REPORT.append(f"  {sent['bad']} malformed payloads ({sent['examples']} hypothesis examples, "
                  f"{len(m['bad_sample_reasons'])} distinct reasons) among {vehicle.published} real: rc 0, "
                  f"bad_samples {m['bad_samples']}, {len(t['seq'])} rows, {m['missing_by_sequence']} real lost by DROP; "
                  f"{sent['examples']} malformed status events: bad_status_samples {m['bad_status_samples']}")


def test_fields_added_within_the_version_are_accepted(vehicle, tmp_path):
    """The schema says fields are only added within a version: such a sample is still v1."""
    out = tmp_path / "t.csv"
    proc = start_logger(vehicle, out, "--flush-s", "0.05")
    vehicle.put(orjson.dumps(vehicle.sample(0, battery_v=11.1, extra={"nested": [1, 2]})))
    vehicle.put(orjson.dumps(vehicle.sample(1, det_ratio=None)))  # null: a non-finite number at the publisher
    wait_meta(out, lambda m: m["samples_written"] == 2, proc=proc)
    rc, _, _ = stop_logger(proc)
    t = read_table(out)
    assert rc == 0 and t["seq"] == [0, 1] and meta_of(out)["bad_samples"] == 0 and t["det_ratio"][1] is None


# ------------------------------------------------------------------ forged orderings (hypothesis)
@st.composite
def ordering(draw) -> list[tuple[int, int]]:
    """(seq, content) pairs in send order: a stream with gaps, reorders, replays and conflicts."""
    seqs = draw(st.lists(st.integers(0, 60), min_size=1, max_size=40))
    ops = []
    for s in seqs:
        kind = draw(st.sampled_from(["new", "new", "replay", "conflict"]))
        if kind != "new" and ops:
            prev_seq, prev_content = draw(st.sampled_from(ops))
            ops.append((prev_seq, prev_content if kind == "replay" else prev_content + 1 + draw(st.integers(0, 3))))
        else:
            ops.append((s, 0))
    return ops


def _model(ops: list[tuple[int, int]]) -> dict:
    """What the sidecar must say, from sets: first content per seq wins."""
    first: dict[int, int] = {}
    dup = conflict = late = 0
    highest = None
    for seq, content in ops:
        if seq in first:
            dup += first[seq] == content
            conflict += first[seq] != content
            continue
        late += highest is not None and seq < highest
        highest = seq if highest is None else max(highest, seq)
        first[seq] = content
    missing = max(first) - min(first) + 1 - len(first)
    return {"first": first, "duplicates": dup, "seq_conflicts": conflict, "late": late, "missing": missing}


def test_forged_seq_orderings_are_counted_exactly(vehicle, tmp_path):
    """Replays, reorders, gaps and conflicts, one hypothesis example per vehicle id (--sysid '*')."""
    out = tmp_path / "seq.parquet"
    proc = start_logger(vehicle, out, "--flush-s", "0.05", "--sysid", "*")
    expected: dict[int, dict] = {}
    sent = 0

    @settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(ordering())
    def campaign(ops):
        nonlocal sent
        sysid = len(expected) + 2
        expected[sysid] = _model(ops)
        for seq, content in ops:
            vehicle.put(orjson.dumps(vehicle.sample(seq, sysid=sysid, x_m=float(content), t_us=seq)), sysid=sysid)
        sent += len(ops)

    campaign()
    total_rows = sum(len(e["first"]) for e in expected.values())
    wait_meta(out, lambda m: sum(v["received"] + v["duplicates"] + v["seq_conflicts"]
                                 for v in m["state"].values()) >= sent, proc=proc)
    rc, _, _ = stop_logger(proc)
    m = meta_of(out)
    assert rc == 0
    t = read_table(out)
    rows = {(s, q): x for s, q, x in zip(t["sysid"], t["seq"], t["x_m"])}
    assert len(rows) == len(t["seq"]) == total_rows
    for sysid, e in expected.items():
        got = m["state"][str(sysid)]
        assert {k: got[k] for k in ("duplicates", "seq_conflicts", "late", "missing")} == \
            {k: e[k] for k in ("duplicates", "seq_conflicts", "late", "missing")}, (sysid, got, e)
        assert {q: x for (s, q), x in rows.items() if s == sysid} == {q: float(c) for q, c in e["first"].items()}
    REPORT.append(f"  {len(expected)} forged orderings ({sent} samples: replays, reorders, gaps, conflicts): "
                  f"every count equal to the set model, table = first sample of each seq")


# ------------------------------------------------------------------ Zenoh access control (docs/)
def _docs_config(name: str, **inserts) -> zenoh.Config:
    """One of the repo's example configs, loaded as the CLI loads it, with test endpoints."""
    config = zc.load_config_file(ROOT / "docs" / name)
    for key, value in inserts.items():
        config.insert_json5(key, json.dumps(value))
    return config


@pytest.mark.parametrize("acl", [True, False], ids=["ACL on", "ACL off (control)"])
def test_the_documented_router_acl_keeps_forged_samples_out(tmp_path, acl):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(_docs_config("zenoh-acl-router.json5", **{
        "listen/endpoints": [endpoint], "access_control/enabled": acl,
        "transport/auth/usrpwd/dictionary_file": str(ROOT / "docs" / "zenoh-credentials.example.txt")}))
    vehicle = attacker = None
    try:
        vehicle = Vehicle(config=_docs_config("zenoh-acl-vehicle.json5", **{"connect/endpoints": [endpoint]}),
                          endpoint=endpoint)
        out = tmp_path / "acl.parquet"
        proc = start_logger(vehicle, out, "--flush-s", "0.05", "--zenoh-config", str(ROOT / "docs" / "zenoh-acl-logger.json5"))
        # someone holding a reader's credentials, in another process-like session
        attacker = zenoh.open(_docs_config("zenoh-acl-logger.json5", **{"connect/endpoints": [endpoint]}))
        with pytest.raises(Exception):  # and someone without credentials cannot even connect
            zenoh.open(_docs_config("zenoh-acl-logger.json5", **{
                "connect/endpoints": [endpoint], "transport/auth/usrpwd/password": "guessed"})).close()
        vehicle.publish(300)
        for seq in range(100, 175):
            vehicle.put(orjson.dumps(vehicle.sample(seq, x_m=1e6)), session=attacker)  # re-used seqs
            vehicle.put(orjson.dumps(vehicle.sample(seq, x_m="oops")), session=attacker)  # mistyped
        vehicle.publish(300)
        wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 600
                  and (acl or m["bad_samples"] + m["seq_conflicts"] >= 150), proc=proc)
        rc, _, _ = stop_logger(proc)
    finally:
        for s in (attacker, router):
            if s is not None:
                s.close()
        if vehicle is not None:
            vehicle.close()
    m = meta_of(out)
    assert rc == 0
    if acl:
        assert m["bad_samples"] == 0 and m["seq_conflicts"] == 0 and 1e6 not in pq.read_table(out).column("x_m").to_pylist()
    else:
        assert m["bad_samples"] == 75 and m["seq_conflicts"] == 75  # what the ACL stopped
    REPORT.append(f"  docs/zenoh-acl-router.json5, {'ACL on' if acl else 'ACL off'}: 150 forged puts by a reader's "
                  f"credentials -> bad_samples {m['bad_samples']}, seq_conflicts {m['seq_conflicts']}; "
                  f"wrong password: cannot connect")


def test_a_service_restart_is_a_new_epoch_not_duplicates(tmp_path):
    """The vehicle restarts under a running logger: its liveliness token goes and comes back
    and its seq starts again at 0 (identical payloads, as the simulation is deterministic):
    that is a new epoch, written, not duplicates or conflicts."""
    first = Vehicle()
    out = tmp_path / "restart.csv"
    proc = start_logger(first, out, "--flush-s", "0.05")
    try:
        first.publish(200)
        wait_meta(out, lambda m: m["samples_written"] + m["missing_by_sequence"] >= 200, proc=proc)
    finally:
        first.close()
    second = Vehicle(config=zc.build_config(mode="peer", listen=[first.endpoint]), endpoint=first.endpoint)
    try:
        deadline = time.monotonic() + 60  # the logger's client session reconnects by itself
        while not second.sink._pub_state.matching_status.matching:
            assert time.monotonic() < deadline and proc.poll() is None, "the logger never came back"
            time.sleep(0.05)
        second.publish(200)
        wait_meta(out, lambda m: m["state"]["1"]["restarts"] == 1
                  and m["samples_written"] + m["missing_by_sequence"] >= 400, proc=proc)
        rc, _, _ = stop_logger(proc)
    finally:
        second.close()
    m = meta_of(out)
    s = m["state"]["1"]
    assert rc == 0 and s["duplicates"] == 0 and s["seq_conflicts"] == 0 and s["restarts"] == 1
    assert len(read_table(out)["seq"]) == m["samples_written"] == 400 - s["missing"]
    REPORT.append(f"  the vehicle restarted under the logger: restarts 1, duplicates 0, conflicts 0, "
                  f"{m['samples_written']} rows")
