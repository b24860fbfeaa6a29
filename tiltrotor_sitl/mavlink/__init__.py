"""MAVLink edge of the vehicle service (docs/mavlink.md).

* :mod:`.wire`      - fast framing of MAVLink 2 messages (per-link sequence numbers; the
                      place where signing hooks in);
* :mod:`.px4`       - PX4's custom-mode encoding and HEARTBEAT base_mode flags;
* :mod:`.links`     - pymavlink-style endpoints: ``udpout:``, ``udpin:``, ``tcpin:``;
* :mod:`.streams`   - per-link telemetry schedules in simulation time (PX4 SITL's defaults);
* :mod:`.codec`     - snapshot -> message payloads, setpoint messages -> flight setpoints;
* :mod:`.missions`  - the mission upload/download/clear protocol;
* :mod:`.endpoint`  - ties links, streams, parameters, missions and commands together; it
                      is the service's MAVLink TelemetrySink.

Nothing here owns the simulation: the service loop hands snapshots in and takes events out.
"""
