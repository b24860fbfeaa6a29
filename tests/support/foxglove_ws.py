"""A Foxglove WebSocket client for the tests (``websockets``, sync): it subscribes to the
channels the server advertises and yields the Message Data frames.  One client serves the
live-view test (which decodes what it receives) and the ``run --foxglove`` CPU benchmark
(which only counts it); the protocol is ws-protocol v1 framing, written by neither."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Iterator

from websockets.sync.client import connect

#: the subprotocol name the SDK's server accepts since it renamed it (foxglove-sdk 0.30
#: refuses foxglove.websocket.v1)
SUBPROTOCOL = "foxglove.sdk.v1"
#: opcode of a binary Message Data frame: opcode, subscription id (u32), log time (u64 ns), payload
MESSAGE_DATA = 0x01


def open_client(port: int, open_timeout_s: float):
    """A connection to the Foxglove server on 127.0.0.1:port (a context manager)."""
    return connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=open_timeout_s,
                   proxy=None, max_size=1 << 24)


def messages(ws, wanted: Callable[[dict], bool] = lambda ch: True, *, recv_timeout_s: float = 0.5,
             stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[dict | None, int, bytes]]:
    """Subscribe to every advertised channel ``wanted`` accepts and yield (channel, log t_us,
    payload) per Message Data frame, until ``stop()``.  While nothing arrives within
    ``recv_timeout_s`` it yields (None, 0, b"") so the caller can check its own bounds."""
    subs: dict[int, dict] = {}
    while not stop():
        try:
            frame = ws.recv(timeout=recv_timeout_s)
        except TimeoutError:
            yield None, 0, b""
            continue
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "advertise":
                new = [ch for ch in msg["channels"] if wanted(ch)]
                first = len(subs)
                for i, ch in enumerate(new):
                    subs[first + i] = ch
                if new:
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": first + i, "channelId": ch["id"]} for i, ch in enumerate(new)]}))
            continue
        assert frame[0] == MESSAGE_DATA, frame[:1]
        sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
        yield subs[sub_id], log_ns // 1000, frame[13:]
