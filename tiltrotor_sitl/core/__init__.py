"""The pure core: parameters, frames, model, gait, compiled kernel, simulation, sensors.

numpy/numba only: no sockets, no clocks, no printing; one integer-microsecond clock.
Everything above (flight, service, MAVLink, telemetry, CLI) imports down into this layer,
never the other way (``tests/unit/test_architecture.py``; ``docs/architecture.md``).
"""
