"""Noisy telemetry is a function of simulated time only.

The real service runs twice, at --speedup 1 and at --speedup max, with the same seed, the
same sensor noise and the same scripted client: a GCS that, every 20 ms of its own (wall)
time, sends a HEARTBEAT, a parameter read, a REQUEST_MESSAGE, and SET_MESSAGE_INTERVAL
requests that reshape the stream schedule (GPS_RAW_INT at 10 Hz, ATTITUDE at 333 Hz).
Every such input makes the service loop stop at an instant that depends on wall time, and
the old design drew noise once per stop.  Both .tlogs must hold identical HIGHRES_IMU and
GPS_RAW_INT payloads at every sample time they share (time_usec is the sample's instant).

The vehicle stays landed: any input that moves it (arm, takeoff) takes effect at the sim
time it arrives, which at --speedup 1 depends on wall time, so the two true flights would
differ.  That the samples of a *moving* vehicle are taken at their own instants however the
advances are split is tests/unit/test_sensors.py's property test.
"""

from __future__ import annotations

import time

from pymavlink import mavutil

from support.service import ServiceProc

M = mavutil.mavlink
DURATION_S = 8
CONFIG = """
[simulation]
seed = 11
accel_noise_m_s2 = 0.2
gyro_noise_rad_s = 0.02
gps_noise_m = 0.5
baro_noise_hpa = 0.05
mag_noise_gauss = 0.005
"""
IMU_FIELDS = ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag", "abs_pressure",
              "pressure_alt", "temperature")
GPS_FIELDS = ("lat", "lon", "alt", "vel", "cog")


def scripted_run(tmp, speedup: str) -> ServiceProc:
    cfg = tmp / "noisy.toml"
    cfg.write_text(CONFIG)
    svc = ServiceProc(tmp / speedup, "--config", str(cfg), "--duration", str(DURATION_S), speedup=speedup)
    c = svc.client
    k = 0
    next_send = 0.0
    end = time.time() + 120
    while svc.alive() and time.time() < end:
        c.recv(0.01)
        if "HEARTBEAT" in c.last and time.time() >= next_send:  # the vehicle's address is known
            next_send = time.time() + 0.02
            step = k % 5
            if step == 0:
                c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                        100_000, 0, 0, 0, 0, 0)
            elif step == 1:
                c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            elif step == 2:
                c.mav.param_request_read_send(1, 1, b"TR_ACC_NOISE", -1)
            elif step == 3:
                c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                        0, 0, 0, 0, 0, 0)
            else:
                c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                        3000 if k % 2 else 10_000, 0, 0, 0, 0, 0)
            k += 1
    assert not svc.alive(), "the service did not stop at --duration"
    assert svc.proc.returncode == 0, svc.log()[-2000:]
    svc.client.close()
    return svc


def samples(tlog) -> tuple[dict, dict, int]:
    """HIGHRES_IMU and GPS_RAW_INT by time_usec (the vehicle's), and how many frames came in."""
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    imu: dict[int, set] = {}
    gps: dict[int, set] = {}
    received = 0
    while True:
        m = log.recv_match(blocking=False)
        if m is None:
            break
        if m.get_srcSystem() != 1:
            received += 1
            continue
        if m.get_type() == "HIGHRES_IMU":
            imu.setdefault(m.time_usec, set()).add(tuple(getattr(m, f) for f in IMU_FIELDS))
        elif m.get_type() == "GPS_RAW_INT":
            gps.setdefault(m.time_usec, set()).add(tuple(getattr(m, f) for f in GPS_FIELDS))
    log.close()
    return imu, gps, received


def test_speedup_1_and_max_give_identical_noisy_telemetry(tmp_path):
    runs = {s: samples(scripted_run(tmp_path, s).out / "flight.tlog") for s in ("1", "max")}
    (imu1, gps1, in1), (imu2, gps2, in2) = runs["1"], runs["max"]
    assert in1 > 50 and in2 > 0, (in1, in2)  # the script's input reached both runs
    # every sample time appears with one payload only (a message repeats its latest sample)
    assert all(len(v) == 1 for v in (*imu1.values(), *imu2.values(), *gps1.values(), *gps2.values()))
    shared_imu = imu1.keys() & imu2.keys()
    shared_gps = gps1.keys() & gps2.keys()
    # HIGHRES_IMU streams from t = 0 (50 Hz); GPS_RAW_INT from whenever the request arrived
    assert len(shared_imu) >= DURATION_S * 50 * 0.9 and len(shared_gps) >= 5, (len(shared_imu), len(shared_gps))
    assert [t for t in sorted(shared_imu) if imu1[t] != imu2[t]] == []
    assert [t for t in sorted(shared_gps) if gps1[t] != gps2[t]] == []
    # and it is noisy: the landed vehicle's true accelerometer reads (0, 0, -g) FRD
    zacc = [next(iter(imu1[t]))[2] for t in sorted(shared_imu)]
    mean = sum(zacc) / len(zacc)
    std = (sum((z - mean) ** 2 for z in zacc) / len(zacc)) ** 0.5
    assert 0.15 < std < 0.25 and abs(mean + 9.8) < 0.05, (mean, std)
    lats = {next(iter(gps1[t]))[0] for t in shared_gps}
    assert len(lats) > len(shared_gps) // 2  # 0.5 m of noise moves the fix by ~45e-7 deg
