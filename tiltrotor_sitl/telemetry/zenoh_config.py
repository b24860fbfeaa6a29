"""Zenoh session configuration: the loopback defaults, ``--zenoh-config`` files (read safely,
refused with ``file:line:column: reason``), endpoints and key prefixes checked before a session
opens, and the session's failure as one CLI line.  Used by the service's sink
(:mod:`.zenoh_sink`) and the logger (:mod:`.log_sources`).

Session defaults follow the project rule "loopback unless told otherwise": peer mode,
listening on ``tcp/127.0.0.1:(7447 + instance)``, multicast scouting off.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Iterable

import zenoh

from ..core.safe_files import bracket_nesting, read_small_regular_file
from ..errors import CliError

DEFAULT_PREFIX = "tiltrotor"
DEFAULT_PORT = 7447
#: how long a client session (``--zenoh-connect``) keeps trying to reach its router
CONNECT_TIMEOUT_MS = 5000
#: a --zenoh-config file is at most this big, and nests at most this deep (Zenoh's own
#: default config nests 6 deep); resource bounds, README
ZENOH_CONFIG_MAX_BYTES = 1 << 20
ZENOH_CONFIG_MAX_DEPTH = 32


# ------------------------------------------------------------------ configuration
_RUST_LOCATION = re.compile(r"\s+at /\S+\.rs:\d+\.?")
_ARROW_POS = re.compile(r"-->\s*(\d+):(\d+)")
_SERDE_POS = re.compile(r"line:\s*(\d+),\s*column:\s*(\d+)")
_SERDE_MSG = re.compile(r'msg:\s*"((?:[^"\\]|\\.)*)"')
_BACKTICK = re.compile(r"`([^`]+)`")
_ENDPOINT = re.compile(r"^(?P<proto>[a-z0-9-]+)/(?P<addr>.+):(?P<port>\d{1,5})(?P<rest>[?#].*)?$")
_KNOWN_PROTOCOLS = {"tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "vsock", "serial"}


def _clean_zenoh_error(text: str) -> str:
    text = _RUST_LOCATION.sub("", str(text)).strip()
    return " ".join(text.split())


def _position_in(text: str, token: str) -> tuple[int, int] | None:
    i = text.find(token)
    if i < 0:
        return None
    line = text.count("\n", 0, i) + 1
    col = i - (text.rfind("\n", 0, i) + 1) + 1
    return line, col


def describe_config_error(path: str, text: str, exc: Exception) -> str:
    """One line naming the problem in a Zenoh config file and where it is (line, column)."""
    raw = str(exc)
    m = _SERDE_POS.search(raw)
    if m:
        msg = _SERDE_MSG.search(raw)
        reason = msg.group(1) if msg else _clean_zenoh_error(raw)
        return f"{path}:{m.group(1)}:{m.group(2)}: {reason}"
    m = _ARROW_POS.search(raw)
    if m:
        reason = raw.split("= ", 1)[1] if "= " in raw else raw
        return f"{path}:{m.group(1)}:{m.group(2)}: JSON5 syntax error: {_clean_zenoh_error(reason)}"
    reason = _clean_zenoh_error(raw)
    # semantic errors (unknown field or variant) carry no position: find the named token
    for token in _BACKTICK.findall(reason):
        pos = _position_in(text, token)
        if pos:
            return f"{path}:{pos[0]}:{pos[1]}: {reason}"
    return f"{path}: {reason}"


def check_endpoint(endpoint: str) -> str | None:
    """Why a Zenoh endpoint (``proto/host:port``) is malformed, or None."""
    m = _ENDPOINT.match(endpoint)
    if not m:
        return f"endpoint {endpoint!r} is not of the form PROTOCOL/HOST:PORT (e.g. tcp/127.0.0.1:7447)"
    if m.group("proto") not in _KNOWN_PROTOCOLS:
        return f"endpoint {endpoint!r}: unknown protocol {m.group('proto')!r}"
    if not 0 <= int(m.group("port")) <= 65535:
        return f"endpoint {endpoint!r}: port out of range"
    return None


def endpoints_of(config: zenoh.Config, key: str) -> list[str]:
    """The endpoints under ``listen``/``connect`` (a list, or a per-mode mapping)."""
    try:
        value = json.loads(config.get_json(f"{key}/endpoints"))
    except Exception:
        return []
    if isinstance(value, dict):
        return [e for v in value.values() if isinstance(v, list) for e in v]
    return list(value) if isinstance(value, list) else []


def load_config_file(path: str | Path) -> zenoh.Config:
    """Zenoh's own JSON5 config, refused with ``file:line:column: reason`` when bad.  Read
    safely (safe_files: a regular file of at most ZENOH_CONFIG_MAX_BYTES), and nested at most
    ZENOH_CONFIG_MAX_DEPTH deep before Zenoh's parser sees it."""
    path = str(path)
    raw = read_small_regular_file(path, ZENOH_CONFIG_MAX_BYTES, "--zenoh-config")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CliError(f"--zenoh-config {path}: not UTF-8 text (byte {exc.start})") from None
    depth = bracket_nesting(text, ZENOH_CONFIG_MAX_DEPTH)
    if depth > ZENOH_CONFIG_MAX_DEPTH:
        raise CliError(f"--zenoh-config {path}: objects or arrays nested more than {ZENOH_CONFIG_MAX_DEPTH} "
                       f"levels deep")
    try:
        config = zenoh.Config.from_json5(text)
    except Exception as exc:  # zenoh.ZError
        raise CliError(f"--zenoh-config {describe_config_error(path, text, exc)}") from None
    # endpoints are only parsed when the session opens; check them now, with a position
    for key in ("listen", "connect"):
        for endpoint in endpoints_of(config, key):
            problem = check_endpoint(str(endpoint))
            if problem:
                pos = _position_in(text, str(endpoint))
                where = f"{path}:{pos[0]}:{pos[1]}" if pos else path
                raise CliError(f"--zenoh-config {where}: {key}: {problem}")
    return config


def build_config(*, mode: str = "peer", listen: Iterable[str] = (), connect: Iterable[str] = (),
                 config_file: str | None = None) -> zenoh.Config:
    """A session config.  Without a file: ``mode``, the given endpoints, multicast scouting off.

    With ``config_file``: that file as given; ``connect`` endpoints (if any) replace its own."""
    listen, connect = list(listen), list(connect)
    for endpoint in listen + connect:
        problem = check_endpoint(endpoint)
        if problem:
            raise CliError(problem)
    if config_file is not None:
        config = load_config_file(config_file)
        if connect:
            config.insert_json5("connect/endpoints", json.dumps(connect))
        if listen:
            config.insert_json5("listen/endpoints", json.dumps(listen))
        return config
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    # room for bursts (a service at --speedup max, a logger start-up) before DROP applies
    config.insert_json5("transport/link/tx/queue/size/data", "16")
    if mode == "client":
        config.insert_json5("connect/timeout_ms", json.dumps({"router": -1, "peer": -1, "client": CONNECT_TIMEOUT_MS}))
    return config


def open_session(config: zenoh.Config, what: str) -> zenoh.Session:
    """``zenoh.open`` with its failure (port in use, nobody to connect to) as one CLI line."""
    try:
        return zenoh.open(config)
    except Exception as exc:  # zenoh.ZError
        listen = ", ".join(endpoints_of(config, "listen")) or "-"
        connect = ", ".join(endpoints_of(config, "connect")) or "-"
        raise CliError(f"zenoh: cannot open the {what} session (listen {listen}; connect {connect}): "
                       f"{_clean_zenoh_error(str(exc))}") from None


def check_prefix(prefix: str) -> str:
    """A key-expression prefix: non-empty chunks, no wildcards or selector characters."""
    if (not prefix or prefix.startswith("/") or prefix.endswith("/") or "//" in prefix
            or any(c in prefix for c in "*$?#")):
        raise CliError(f"--zenoh-prefix {prefix!r}: must be a key expression without wildcards, "
                       "e.g. 'tiltrotor' or 'fleet/a'")
    try:
        zenoh.KeyExpr(prefix)
    except Exception as exc:
        raise CliError(f"--zenoh-prefix {prefix!r}: {_clean_zenoh_error(str(exc))}") from None
    return prefix


def service_config(args: argparse.Namespace, instance: int) -> zenoh.Config:
    """The service's session config from the ``run`` options."""
    connect = list(getattr(args, "zenoh_connect", []) or [])
    listen = list(getattr(args, "zenoh_listen", []) or [])
    config_file = getattr(args, "zenoh_config", None)
    if config_file is not None:
        return build_config(config_file=config_file, connect=connect, listen=listen)
    if connect and not listen:
        return build_config(mode="client", connect=connect)
    if not listen:
        listen = [f"tcp/127.0.0.1:{DEFAULT_PORT + int(instance)}"]
    return build_config(mode="peer", listen=listen, connect=connect)
