"""docker/: Docker cannot run here, so this runs what the Dockerfile runs (its COPY, its
``pip install``, its warm-up with NUMBA_CACHE_DIR, its ENTRYPOINT and HEALTHCHECK) in a fresh
virtual environment, and checks every reference of docker/compose.yaml (images, build,
commands against the real argument parsers and mission scripts, ports, volumes, health)."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import yaml
from support.net import free_udp_port
from support.service import ROOT

DOCKERFILE = ROOT / "docker" / "Dockerfile"
COMPOSE = ROOT / "docker" / "compose.yaml"


def instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, argument) of the Dockerfile, continuation lines joined."""
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def env_of(instr) -> dict[str, str]:
    env = {}
    for word, rest in instr:
        if word == "ENV":
            for token in shlex.split(rest):
                k, _, v = token.partition("=")
                env[k] = v
    return env


def exec_form(rest: str) -> list[str]:
    return json.loads(rest)


def test_dockerfile_shape():
    instr = instructions()
    words = [w for w, _ in instr]
    base = dict(instr)["FROM"]
    assert re.fullmatch(r"python:3\.11(\.\d+)?-slim", base)
    users = [r for w, r in instr if w == "USER"]
    assert users and users[-1] not in ("root", "0")
    runs = [r for w, r in instr if w == "RUN"]
    assert "pip install ." in runs
    # the warm-up runs as the non-root user, after it is set, into NUMBA_CACHE_DIR
    assert words.index("USER") < max(i for i, (w, r) in enumerate(instr) if w == "RUN" and "warmup" in r)
    assert env_of(instr)["NUMBA_CACHE_DIR"].startswith("/home/")
    assert exec_form(dict(instr)["ENTRYPOINT"]) == ["tiltrotor-sitl", "run"]
    exposed = " ".join(r for w, r in instr if w == "EXPOSE").split()
    assert {"14550/udp", "14540/udp"} <= set(exposed)


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    """The image's file system, approximated: a fresh venv, the COPY'd context, the RUN lines
    (all but the ``useradd``, with /home/sitl and NUMBA_CACHE_DIR mapped into a temp folder).

    The dependencies (numpy, numba, zenoh, ...) come from the project's venv through a .pth
    file, so the install needs no download of them; pip still builds and installs the package
    itself from the copied context exactly as ``pip install .`` does in the image."""
    tmp = tmp_path_factory.mktemp("image")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    # the new venv's python resolves the dependencies from the project's site-packages
    purelib = subprocess.run([str(venv / "bin" / "python"), "-c",
                              "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    Path(purelib, "_project_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    instr = instructions()
    workdir = tmp / "opt"
    workdir.mkdir()
    env = {**os.environ, **env_of(instr), "PATH": f"{venv / 'bin'}:{os.environ['PATH']}",
           "NUMBA_CACHE_DIR": str(tmp / "numba-cache"), "HOME": str(tmp)}
    env.pop("PYTHONPATH", None)
    for word, rest in instr:
        if word == "COPY":
            *sources, dest = rest.split()
            target = workdir / dest
            for src in sources:
                path = ROOT / src
                if path.is_dir():
                    shutil.copytree(path, target, ignore=shutil.ignore_patterns("__pycache__"))
                else:
                    (target if dest.endswith("/") else target.parent).mkdir(parents=True, exist_ok=True)
                    shutil.copy(path, target / path.name if dest.endswith("/") else target)
        elif word == "RUN":
            if rest.startswith("useradd "):
                continue  # creates the image's user: a system change, not run on this machine
            cmd = rest.replace("$NUMBA_CACHE_DIR", env["NUMBA_CACHE_DIR"]).replace('"', "")
            cmd = cmd.replace("/home/sitl", str(tmp / "home"))
            r = subprocess.run(cmd, shell=True, cwd=workdir, env=env, capture_output=True, text=True, timeout=600)
            assert r.returncode == 0, f"RUN {rest}\n{r.stdout}\n{r.stderr}"
    return {"venv": venv, "env": env, "workdir": workdir, "tmp": tmp, "instr": instr}


def test_install_and_entrypoint_in_a_fresh_venv(image):
    env, venv = image["env"], image["venv"]
    # the package is the installed copy, not the source tree
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import tiltrotor_sitl; print(tiltrotor_sitl.__file__)"],
                           capture_output=True, text=True, env=env, cwd=image["tmp"], check=True).stdout
    assert str(venv) in where
    # the warm-up filled the numba cache where NUMBA_CACHE_DIR points
    assert any(p.suffix == ".nbi" for p in Path(env["NUMBA_CACHE_DIR"]).rglob("*"))
    entry = exec_form(dict(image["instr"])["ENTRYPOINT"])
    r = subprocess.run(entry + ["--help"], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0 and "--zenoh-connect" in r.stdout and "--allow-remote" in r.stdout
    for script in ("circle.py", "waypoints.py", "hover_step.py"):
        r = subprocess.run([str(venv / "bin" / "python"), str(image["workdir"] / "mission" / script), "--help"],
                           capture_output=True, text=True, env=env, timeout=60)
        assert r.returncode == 0, r.stderr


def test_entrypoint_flies_and_the_healthcheck_sees_its_heartbeat(image):
    env, venv = image["env"], image["venv"]
    port = free_udp_port()
    entry = exec_form(dict(image["instr"])["ENTRYPOINT"])
    proc = subprocess.Popen(entry + ["--no-default-links", "--mavlink", f"api@udpin:127.0.0.1:{port}", "--no-zenoh",
                                     "--speedup", "5", "--out", str(image["tmp"] / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        health = [h for w, h in image["instr"] if w == "HEALTHCHECK"][0]
        cmd = exec_form(health.split("CMD", 1)[1].strip())
        assert cmd[:2] == ["python", "/opt/tiltrotor-sitl/docker/healthcheck.py"]
        check = [str(venv / "bin" / "python"), str(image["workdir"] / "docker" / "healthcheck.py"),
                 "--port", str(port), "--timeout", "20"]
        r = subprocess.run(check, capture_output=True, text=True, env=env, timeout=60)
        assert r.returncode == 0 and r.stdout.startswith("healthy: HEARTBEAT from system 1"), r.stdout
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    r = subprocess.run(check[:-2] + ["--timeout", "1"], capture_output=True, text=True, env=env, timeout=30)
    assert r.returncode == 1 and "unhealthy" in r.stdout


def test_compose_references():
    compose = yaml.safe_load(COMPOSE.read_text())
    services = compose["services"]
    assert set(services) == {"zenoh", "sitl", "logger", "mission"}
    assert re.fullmatch(r"eclipse/zenoh:\d+\.\d+\.\d+", services["zenoh"]["image"])
    assert "7447:7447/tcp" in services["zenoh"]["ports"]

    sitl = services["sitl"]
    assert sitl["build"]["dockerfile"] == "docker/Dockerfile"
    assert (COMPOSE.parent / sitl["build"]["context"] / sitl["build"]["dockerfile"]).resolve() == DOCKERFILE
    for name in ("logger", "mission"):
        assert services[name]["image"] == sitl["image"]  # the image the sitl service builds

    # every command parses with the real CLI (Dockerfile ENTRYPOINT or the service's own)
    from tiltrotor_sitl.cli.main import build_parser
    parser = build_parser()

    def expand(args):
        return [re.sub(r"\$\{\w+:-([^}]*)\}", r"\1", a) for a in args]

    run_args = parser.parse_args(["run", *expand(sitl["command"])])
    assert run_args.zenoh_connect == ["tcp/zenoh:7447"] and run_args.allow_remote
    assert any("host.docker.internal:14550" in m for m in run_args.mavlink)
    assert "host.docker.internal:host-gateway" in sitl["extra_hosts"]
    for m in run_args.mavlink:  # the host name only resolves inside the container
        assert re.fullmatch(r"(gcs|api|minimal)@(udpout|udpin|tcpin):[\w.-]+:\d+", m)

    logger = services["logger"]
    assert logger["entrypoint"] == ["tiltrotor-sitl", "log"]
    log_args = parser.parse_args(["log", *logger["command"]])
    assert log_args.zenoh_connect == ["tcp/zenoh:7447"] and str(log_args.out).startswith("/home/sitl/runs/")

    mission = services["mission"]
    assert mission["network_mode"] == "service:sitl"
    assert mission["entrypoint"][0] == "python"
    script = mission["entrypoint"][1]
    assert script.startswith("/opt/tiltrotor-sitl/")
    local = ROOT / script.removeprefix("/opt/tiltrotor-sitl/")
    r = subprocess.run([sys.executable, str(local), *mission["command"], "--help"], capture_output=True, text=True)
    assert r.returncode == 0
    # the mission's URL is the API link the vehicle sends to on its loopback (PX4's 14540)
    assert "udpin:127.0.0.1:14540" in mission["command"]

    # the log is on a named volume, shared by the logger and the vehicle's run folder
    assert "runs" in compose["volumes"]
    assert "runs:/home/sitl/runs" in sitl["volumes"] and "runs:/home/sitl/runs" in logger["volumes"]
    # health: the heartbeat check, on the API link's local port the Dockerfile exposes
    hc = sitl["healthcheck"]["test"]
    assert hc[0] == "CMD" and hc[2].endswith("docker/healthcheck.py") and hc[-1] == "14580"
    exposed = " ".join(r for w, r in instructions() if w == "EXPOSE")
    assert "14580/udp" in exposed
    for dep in ("logger", "mission"):
        assert services[dep]["depends_on"]["sitl"]["condition"] == "service_healthy"
