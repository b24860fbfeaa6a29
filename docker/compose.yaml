# The SITL, a Zenoh router, the circle mission and the telemetry logger.
#
#   docker compose -f docker/compose.yaml up --build
#
# QGroundControl on the host connects by itself: the vehicle sends its GCS link to the
# host's UDP 14550 (host.docker.internal).  The log lands in the volume "runs"
# (flight.parquet, its .meta.json and .events.jsonl, and the vehicle's flight.tlog).
name: tiltrotor-sitl

services:
  zenoh:
    # the upstream router (zenohd); listens on tcp/[::]:7447, REST API on 8000
    image: eclipse/zenoh:1.9.0
    restart: unless-stopped
    ports:
      - "7447:7447/tcp"

  sitl:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: tiltrotor-sitl:latest
    command:
      - "--speedup"
      - "${SPEEDUP:-1}"
      - "--allow-remote"
      # GCS link to QGroundControl on the host (besides the PX4 default links on loopback)
      - "--mavlink"
      - "gcs@udpout:host.docker.internal:14550"
      - "--zenoh-connect"
      - "tcp/zenoh:7447"
      - "--out"
      - "/home/sitl/runs/sitl"
    extra_hosts:
      - "host.docker.internal:host-gateway"
    depends_on:
      zenoh:
        condition: service_started
    volumes:
      - runs:/home/sitl/runs
    healthcheck:
      test: ["CMD", "python", "/opt/tiltrotor-sitl/docker/healthcheck.py", "--port", "14580"]
      interval: 10s
      timeout: 8s
      start_period: 20s
      retries: 3

  logger:
    image: tiltrotor-sitl:latest
    entrypoint: ["tiltrotor-sitl", "log"]
    command:
      - "--zenoh-connect"
      - "tcp/zenoh:7447"
      - "--out"
      - "/home/sitl/runs/flight.parquet"
      - "--until-gone"
      - "--resume"  # a restarted logger container continues its log instead of being refused
    depends_on:
      sitl:
        condition: service_healthy
    volumes:
      - runs:/home/sitl/runs

  mission:
    image: tiltrotor-sitl:latest
    # share the vehicle's network namespace: the API link is on loopback, as on one machine
    network_mode: "service:sitl"
    entrypoint: ["python", "/opt/tiltrotor-sitl/mission/circle.py"]
    command: ["--url", "udpin:127.0.0.1:14540", "--laps", "2", "--altitude", "3"]
    depends_on:
      sitl:
        condition: service_healthy
      logger:
        condition: service_started

volumes:
  runs:
