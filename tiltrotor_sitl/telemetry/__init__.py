"""Telemetry out of the service: the Zenoh sink, the run recorder and the ``log`` recorder."""
