# tiltrotor-sitl: the simulated tilt-rotor vehicle service (MAVLink + Zenoh).
#
# Build from the repository root:   docker build -f docker/Dockerfile -t tiltrotor-sitl .
# Run (QGroundControl on the host):  see docker/compose.yaml and the README section "docker".
FROM python:3.11-slim

# The slim image has no C compiler, so `pip install .` skips the C kernel (setup.py: optional) and
# the image runs the numba kernel (the same results; core/backend.py says so once at start).
# numba compiles the 1 kHz kernel once and caches it here (the package folder is read-only
# for the non-root user); MAVLink 2 for pymavlink clients in the same image (missions).
ENV PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MAVLINK20=1 \
    NUMBA_CACHE_DIR=/home/sitl/.cache/numba

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin sitl

WORKDIR /opt/tiltrotor-sitl
COPY pyproject.toml setup.py README.md ./
COPY tiltrotor_sitl ./tiltrotor_sitl
COPY mission ./mission
COPY docker/healthcheck.py ./docker/healthcheck.py
RUN pip install .

USER sitl
WORKDIR /home/sitl
# warm the numba cache at build time, so a container flies from its first second
RUN mkdir -p "$NUMBA_CACHE_DIR" /home/sitl/runs && tiltrotor-sitl warmup

# MAVLink over UDP as PX4 SITL: GCS link to 14550, API link to 14540 (+instance);
# the vehicle's local ports of those links, which answer any peer that sends a valid frame: 18570 and 14580.
EXPOSE 14550/udp 14540/udp 18570/udp 14580/udp
# the embedded Zenoh peer (loopback unless --zenoh-connect / --zenoh-config)
EXPOSE 7447/tcp

# healthy = the vehicle answers a ground station's HEARTBEAT on its API link
HEALTHCHECK --interval=10s --timeout=8s --start-period=20s --retries=3 \
    CMD ["python", "/opt/tiltrotor-sitl/docker/healthcheck.py", "--port", "14580"]

ENTRYPOINT ["tiltrotor-sitl", "run"]
CMD []
