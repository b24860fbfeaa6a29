"""The pure autopilot: modes, failsafes, missions, setpoint handling (decisions, no I/O)."""
