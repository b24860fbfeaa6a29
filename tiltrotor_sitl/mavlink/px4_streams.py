"""PX4's default stream lists, as data: the one definition every link's profile is derived from.

Source (read from PX4-Autopilot, not recalled):

* ``src/modules/mavlink/mavlink_main.cpp`` at commit 002d0ab4fd6a, the tables
  ``streams_mode_normal`` and ``streams_mode_onboard`` that ``configure_streams_to_default``
  applies: PX4 SITL opens its GCS link in *normal* mode and its API link in *onboard* mode;
* ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`` at commit 18106c5fc68d: SITL's
  ``mavlink stream -r`` overrides on the GCS link, and the data rate ``-r 4000000`` (4 MB/s)
  of both links.

Rates are Hz; :data:`UNLIMITED` is PX4's ``unlimited_rate`` (-1): the message goes out on every
update of its source, so here it runs at its source's rate (:data:`UNLIMITED_SOURCE_HZ`).

A message PX4 lists but this vehicle cannot produce honestly is in :data:`DECLINED` with the
reason (the README's "Streams" table is this dictionary).  PX4 itself sends most of these only
when their source topic is published (no camera, no gimbal, no ESC telemetry: absent), so
leaving them out is also what a PX4 SITL airframe without that hardware does.  :data:`EXTRAS`
are this product's own streams and PX4 messages PX4 sends outside the stream lists.
:mod:`.streams` turns these into the per-link schedules; tests/integration/test_px4_streams.py
holds every running link to them, message by message and rate by rate.
"""

from __future__ import annotations

from ..core.sensors import RATE_HZ, Sensor

#: PX4's ``unlimited_rate``
UNLIMITED = -1.0

#: streams_mode_normal (PX4's GCS link)
PX4_NORMAL: dict[str, float] = {
    "ADSB_VEHICLE": 5.0, "ALTITUDE": 1.0, "ATTITUDE": 15.0, "ATTITUDE_QUATERNION": 10.0, "ATTITUDE_TARGET": 2.0,
    "AVAILABLE_MODES": 0.3, "BATTERY_STATUS": 0.5, "CAMERA_IMAGE_CAPTURED": UNLIMITED, "CURRENT_MODE": 0.5,
    "DISTANCE_SENSOR": 0.5, "EFI_STATUS": 2.0, "ESC_INFO": 1.0, "ESC_STATUS": 1.0, "ESC_EEPROM": UNLIMITED,
    "ESTIMATOR_STATUS": 0.5, "ESTIMATOR_SENSOR_FUSION_STATUS": 0.5, "EXTENDED_SYS_STATE": 1.0,
    "GIMBAL_DEVICE_ATTITUDE_STATUS": 5.0, "GIMBAL_DEVICE_SET_ATTITUDE": 5.0, "GIMBAL_MANAGER_SET_PITCHYAW": 5.0,
    "GIMBAL_MANAGER_STATUS": 0.5, "GLOBAL_POSITION_SENSOR": 5.0, "GLOBAL_POSITION_INT": 5.0, "GNSS_INTEGRITY": 1.0,
    "GPS2_RAW": 1.0, "GPS_GLOBAL_ORIGIN": 1.0, "GPS_RAW_INT": 5.0, "GPS_STATUS": 1.0, "MANUAL_INPUT_STATUS": 1.0,
    "HOME_POSITION": 0.5, "HYGROMETER_SENSOR": 0.1, "LOCAL_POSITION_NED": 1.0, "MOUNT_ORIENTATION": 10.0,
    "NAV_CONTROLLER_OUTPUT": 1.0, "OBSTACLE_DISTANCE": 1.0, "OPEN_DRONE_ID_LOCATION": 1.0,
    "OPEN_DRONE_ID_SYSTEM": 1.0, "OPEN_DRONE_ID_ARM_STATUS": 1.0, "ORBIT_EXECUTION_STATUS": 2.0, "PING": 0.1,
    "POSITION_TARGET_GLOBAL_INT": 1.0, "POSITION_TARGET_LOCAL_NED": 1.5, "RAW_RPM": 2.0, "RC_CHANNELS": 5.0,
    "SCALED_PRESSURE": 1.0, "SERVO_OUTPUT_RAW_0": 1.0, "SYS_STATUS": 1.0, "TIME_ESTIMATE_TO_TARGET": 1.0,
    "VFR_HUD": 4.0, "VIBRATION": 0.1, "WIND_COV": 0.5,
    "DEBUG": 1.0, "DEBUG_FLOAT_ARRAY": 1.0, "DEBUG_VECT": 1.0, "NAMED_VALUE_FLOAT": 1.0, "LINK_NODE_STATUS": 1.0,
    "FIGURE_EIGHT_EXECUTION_STATUS": 5.0, "FUEL_STATUS": 1.0,
}

#: px4-rc.mavlink: ``mavlink stream -r HZ -s NAME`` on SITL's GCS link, over the normal list
PX4_SITL_GCS_OVERRIDES: dict[str, float] = {
    "POSITION_TARGET_LOCAL_NED": 50.0, "LOCAL_POSITION_NED": 50.0, "GLOBAL_POSITION_INT": 50.0, "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0, "ATTITUDE_TARGET": 50.0, "SERVO_OUTPUT_RAW_0": 50.0, "RC_CHANNELS": 20.0,
    "OPTICAL_FLOW_RAD": 10.0,
}

#: streams_mode_onboard (PX4's API / offboard link)
PX4_ONBOARD: dict[str, float] = {
    "TIMESYNC": 10.0, "CAMERA_TRIGGER": UNLIMITED, "HIGHRES_IMU": 50.0, "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE": 100.0, "ALTITUDE": 10.0, "DISTANCE_SENSOR": 10.0, "ESC_INFO": 10.0, "ESC_STATUS": 10.0,
    "ESC_EEPROM": UNLIMITED, "MOUNT_ORIENTATION": 10.0, "OBSTACLE_DISTANCE": 10.0, "ODOMETRY": 30.0,
    "ADSB_VEHICLE": 5.0, "ATTITUDE_QUATERNION": 50.0, "ATTITUDE_TARGET": 10.0, "AVAILABLE_MODES": 0.3,
    "BATTERY_STATUS": 0.5, "CAMERA_IMAGE_CAPTURED": UNLIMITED, "CURRENT_MODE": 0.5, "EFI_STATUS": 2.0,
    "ESTIMATOR_STATUS": 1.0, "ESTIMATOR_SENSOR_FUSION_STATUS": 1.0, "EXTENDED_SYS_STATE": 5.0,
    "GIMBAL_DEVICE_ATTITUDE_STATUS": 5.0, "GIMBAL_DEVICE_SET_ATTITUDE": 5.0, "GIMBAL_MANAGER_SET_PITCHYAW": 5.0,
    "GIMBAL_MANAGER_STATUS": 0.5, "GLOBAL_POSITION_INT": 50.0, "GNSS_INTEGRITY": 1.0, "GPS2_RAW": UNLIMITED,
    "GPS_GLOBAL_ORIGIN": 1.0, "GPS_RAW_INT": UNLIMITED, "GPS_STATUS": 1.0, "MANUAL_INPUT_STATUS": 1.0,
    "HOME_POSITION": 0.5, "HYGROMETER_SENSOR": 1.0, "NAV_CONTROLLER_OUTPUT": 10.0, "OPEN_DRONE_ID_LOCATION": 1.0,
    "OPEN_DRONE_ID_SYSTEM": 1.0, "OPEN_DRONE_ID_ARM_STATUS": 1.0, "OPTICAL_FLOW_RAD": 10.0,
    "ORBIT_EXECUTION_STATUS": 5.0, "PING": 1.0, "POSITION_TARGET_GLOBAL_INT": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0, "RAW_RPM": 5.0, "RC_CHANNELS": 20.0, "SCALED_PRESSURE": 1.0,
    "SERVO_OUTPUT_RAW_0": 10.0, "SYS_STATUS": 5.0, "SYSTEM_TIME": 1.0, "TIME_ESTIMATE_TO_TARGET": 1.0,
    "VFR_HUD": 10.0, "VIBRATION": 0.5, "WIND_COV": 10.0,
    "DEBUG": 10.0, "DEBUG_FLOAT_ARRAY": 10.0, "DEBUG_VECT": 10.0, "NAMED_VALUE_FLOAT": 10.0,
    "LINK_NODE_STATUS": 1.0, "FIGURE_EIGHT_EXECUTION_STATUS": 5.0, "FUEL_STATUS": 1.0,
}

#: PX4's data rate of both SITL links (``-r 4000000``), bytes/s; see streams.DEFAULT_BUDGET_B_S
PX4_SITL_DATARATE_B_S = 4_000_000

#: PX4 stream name -> MAVLink message name, where they differ
STREAM_MESSAGE = {"SERVO_OUTPUT_RAW_0": "SERVO_OUTPUT_RAW"}

#: an ``unlimited`` stream runs at its source's update rate (Hz, simulation time)
UNLIMITED_SOURCE_HZ: dict[str, float] = {"GPS_RAW_INT": RATE_HZ[Sensor.GNSS]}

_NO_SOURCE = "PX4 sends it only when its source is published; this vehicle has no "
_NOT_IN_DIALECT = "not in pymavlink's common dialect, which the service speaks"
#: PX4 lists it, this vehicle does not send it: why, in one line
DECLINED: dict[str, str] = {
    "ADSB_VEHICLE": _NO_SOURCE + "ADS-B receiver (no traffic)",
    "ATTITUDE_TARGET": "the feedback-linearising controller commands rotor speeds and tilts directly: "
                       "it has no attitude setpoint to report",
    "AVAILABLE_MODES": _NOT_IN_DIALECT + " (modes are PX4's custom_mode in HEARTBEAT)",
    "CAMERA_IMAGE_CAPTURED": _NO_SOURCE + "camera",
    "CAMERA_TRIGGER": _NO_SOURCE + "camera",
    "CURRENT_MODE": _NOT_IN_DIALECT + " (the mode is HEARTBEAT's custom_mode)",
    "DEBUG": _NO_SOURCE + "debug topics", "DEBUG_FLOAT_ARRAY": _NO_SOURCE + "debug topics",
    "DEBUG_VECT": _NO_SOURCE + "debug topics",
    "DISTANCE_SENSOR": _NO_SOURCE + "range finder",
    "EFI_STATUS": _NO_SOURCE + "combustion engine",
    "ESC_EEPROM": _NOT_IN_DIALECT, "ESC_INFO": _NOT_IN_DIALECT + " (rotor speeds: ACTUATOR_OUTPUT_STATUS)",
    "ESC_STATUS": _NOT_IN_DIALECT + " (rotor speeds: ACTUATOR_OUTPUT_STATUS)",
    "ESTIMATOR_SENSOR_FUSION_STATUS": _NOT_IN_DIALECT,
    "FIGURE_EIGHT_EXECUTION_STATUS": _NO_SOURCE + "figure-eight mode (fixed-wing only)",
    "FUEL_STATUS": _NO_SOURCE + "fuel tank",
    "GIMBAL_DEVICE_ATTITUDE_STATUS": _NO_SOURCE + "gimbal", "GIMBAL_DEVICE_SET_ATTITUDE": _NO_SOURCE + "gimbal",
    "GIMBAL_MANAGER_SET_PITCHYAW": _NO_SOURCE + "gimbal", "GIMBAL_MANAGER_STATUS": _NO_SOURCE + "gimbal",
    "MOUNT_ORIENTATION": _NO_SOURCE + "gimbal",
    "GLOBAL_POSITION_SENSOR": _NOT_IN_DIALECT, "GNSS_INTEGRITY": _NOT_IN_DIALECT,
    "GPS2_RAW": _NO_SOURCE + "second GNSS receiver",
    "GPS_STATUS": _NO_SOURCE + "satellite list (PX4 SITL's GNSS publishes none either)",
    "HYGROMETER_SENSOR": _NO_SOURCE + "hygrometer",
    "LINK_NODE_STATUS": _NOT_IN_DIALECT,
    "MANUAL_INPUT_STATUS": _NOT_IN_DIALECT,
    "NAV_CONTROLLER_OUTPUT": "PX4 fills it from the fixed-wing position controller's status; a multicopter "
                             "publishes none",
    "OBSTACLE_DISTANCE": _NO_SOURCE + "obstacle sensor",
    "OPEN_DRONE_ID_ARM_STATUS": _NO_SOURCE + "Remote ID module", "OPEN_DRONE_ID_LOCATION": _NO_SOURCE + "Remote ID module",
    "OPEN_DRONE_ID_SYSTEM": _NO_SOURCE + "Remote ID module",
    "OPTICAL_FLOW_RAD": _NO_SOURCE + "optical-flow sensor",
    "RAW_RPM": _NO_SOURCE + "RPM sensor",
    "RC_CHANNELS": _NO_SOURCE + "RC receiver (PX4 SITL without a joystick sends none either)",
    "TIME_ESTIMATE_TO_TARGET": _NOT_IN_DIALECT,
    "VIBRATION": "the IMU model has white noise only (no vibration, no clipping): a metric would be made up",
}

#: streams in the table that go out only while their source exists (PX4 publishes the topic only
#: then): why, in one line.  A link's schedule holds them at the table's rate; idle, nothing is sent
WHILE_ACTIVE: dict[str, str] = {
    "ORBIT_EXECUTION_STATUS": "only while an orbit runs (MAV_CMD_DO_ORBIT), as PX4's orbit_status topic",
}

#: this product's streams outside PX4's lists, Hz, per profile: HEARTBEAT (PX4 sends it at 1 Hz
#: outside the list), MISSION_CURRENT (PX4's mission manager sends it, 1 Hz), the gait's named
#: values (NAMED_VALUE_INT beside NAMED_VALUE_FLOAT, at its rate) and the SI actuator outputs
EXTRAS: dict[str, dict[str, float]] = {
    "gcs": {"HEARTBEAT": 1.0, "MISSION_CURRENT": 1.0, "NAMED_VALUE_INT": 1.0, "ACTUATOR_OUTPUT_STATUS": 10.0},
    "api": {"HEARTBEAT": 1.0, "MISSION_CURRENT": 1.0, "NAMED_VALUE_INT": 10.0},
    # not PX4's minimal mode: a heartbeat, everything else on request (SET_MESSAGE_INTERVAL)
    "minimal": {"HEARTBEAT": 1.0},
}

#: the PX4 list each profile follows (None: the product's own)
PX4_PROFILE_LISTS: dict[str, dict[str, float] | None] = {
    "gcs": {**PX4_NORMAL, **PX4_SITL_GCS_OVERRIDES},
    "api": PX4_ONBOARD,
    "minimal": None,
}


def message_name(stream: str) -> str:
    return STREAM_MESSAGE.get(stream, stream)


def profile_rates_by_name(profile: str) -> dict[str, float]:
    """MAVLink message name -> Hz for a profile: PX4's list minus :data:`DECLINED`, ``unlimited``
    resolved to the source's rate, plus the profile's :data:`EXTRAS`."""
    out: dict[str, float] = {}
    for stream, hz in (PX4_PROFILE_LISTS[profile] or {}).items():
        if stream in DECLINED:
            continue
        out[message_name(stream)] = UNLIMITED_SOURCE_HZ[stream] if hz == UNLIMITED else hz
    out.update(EXTRAS[profile])
    return out
