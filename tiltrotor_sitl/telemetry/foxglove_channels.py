"""The Foxglove channels of a vehicle view, shared by the live view and the MCAP logger.

Channels (topic: schema, encoding):

* ``/tf``: ``foxglove.FrameTransform`` (protobuf): world -> ``vehicle<sysid>``, one per row;
* ``/scene``: ``foxglove.SceneUpdate`` (protobuf): airframe, rotor discs, thrust arrows,
  reference point; each second of vehicle time also the trail, reference path and grid;
* ``/vehicle/<sysid>/state``: ``tiltrotor.log/1`` (JSON, JSON Schema): the logger's row,
  every column (position, reference, error, rotor speeds, tilts, det ratio, mode, armed...),
  for the plots of Foxglove and PlotJuggler;
* ``/status``: ``foxglove.Log`` (protobuf): the vehicle's status events.

The entities come from ``scene.py`` as plain dicts; this module only turns them into the
SDK's message objects (the SDK encodes them; no wire format is written here).  Message log
times are the vehicle's ``t_us`` in nanoseconds (the SITL boot clock, as PX4 logs use).
"""

from __future__ import annotations

from typing import Any, Mapping

from .log_schema import LOG_COLUMN_NAMES, LOG_COLUMNS_TYPED, LOG_SCHEMA
from .scene import SceneBuilder, status_log

TF_TOPIC, SCENE_TOPIC, STATUS_TOPIC = "/tf", "/scene", "/status"


def state_topic(sysid: int) -> str:
    return f"/vehicle/{int(sysid)}/state"


_JSON_TYPES = {"int64": "integer", "int32": "integer", "float64": ["number", "null"], "string": "string",
               "bool": "boolean"}
#: the JSON Schema of the state channel, from the logger's column definition
STATE_JSON_SCHEMA = {"title": LOG_SCHEMA, "type": "object",
                     "properties": {n: {"type": _JSON_TYPES[t]} for n, t in LOG_COLUMNS_TYPED}}


def _messages():
    from foxglove import messages as m
    return m


def _ns(m, ns: int):
    return m.Timestamp(sec=int(ns) // 1_000_000_000, nsec=int(ns) % 1_000_000_000)


def _v3(m, d):
    return m.Vector3(x=d["x"], y=d["y"], z=d["z"])


def _q(m, d):
    return m.Quaternion(x=d["x"], y=d["y"], z=d["z"], w=d["w"])


def _pose(m, d):
    return m.Pose(position=_v3(m, d["position"]), orientation=_q(m, d["orientation"]))


def _rgba(m, d):
    return m.Color(r=d["r"], g=d["g"], b=d["b"], a=d["a"])


def to_frame_transform(d: Mapping[str, Any]):
    m = _messages()
    return m.FrameTransform(timestamp=_ns(m, d["timestamp"]), parent_frame_id=d["parent_frame_id"],
                            child_frame_id=d["child_frame_id"], translation=_v3(m, d["translation"]),
                            rotation=_q(m, d["rotation"]))


def _entity(m, e: Mapping[str, Any]):
    line_type = {0: m.LinePrimitiveLineType.LineStrip, 1: m.LinePrimitiveLineType.LineLoop,
                 2: m.LinePrimitiveLineType.LineList}
    return m.SceneEntity(
        timestamp=_ns(m, e["timestamp"]), frame_id=e["frame_id"], id=e["id"],
        lifetime=m.Duration(sec=0, nsec=0), frame_locked=e["frame_locked"],
        metadata=[m.KeyValuePair(key=kv["key"], value=kv["value"]) for kv in e.get("metadata", ())],
        arrows=[m.ArrowPrimitive(pose=_pose(m, a["pose"]), shaft_length=a["shaft_length"],
                                 shaft_diameter=a["shaft_diameter"], head_length=a["head_length"],
                                 head_diameter=a["head_diameter"], color=_rgba(m, a["color"]))
                for a in e.get("arrows", ())],
        cylinders=[m.CylinderPrimitive(pose=_pose(m, c["pose"]), size=_v3(m, c["size"]),
                                       bottom_scale=c["bottom_scale"], top_scale=c["top_scale"],
                                       color=_rgba(m, c["color"])) for c in e.get("cylinders", ())],
        spheres=[m.SpherePrimitive(pose=_pose(m, s["pose"]), size=_v3(m, s["size"]), color=_rgba(m, s["color"]))
                 for s in e.get("spheres", ())],
        lines=[m.LinePrimitive(type=line_type[ln["type"]], pose=_pose(m, ln["pose"]), thickness=ln["thickness"],
                               scale_invariant=ln["scale_invariant"],
                               points=[m.Point3(x=p["x"], y=p["y"], z=p["z"]) for p in ln["points"]],
                               color=_rgba(m, ln["color"])) for ln in e.get("lines", ())])


def to_scene_update(d: Mapping[str, Any]):
    m = _messages()
    return m.SceneUpdate(deletions=[], entities=[_entity(m, e) for e in d["entities"]])


def to_log(d: Mapping[str, Any]):
    m = _messages()
    return m.Log(timestamp=_ns(m, d["timestamp"]), level=(m.LogLevel.Unknown, m.LogLevel.Debug, m.LogLevel.Info, m.LogLevel.Warning, m.LogLevel.Error,
                                                            m.LogLevel.Fatal)[d["level"]], message=d["message"],
                 name=d["name"], file=d["file"], line=d["line"])


class VehicleChannels:
    """The channels above on one Foxglove context (an MCAP writer's or a server's).
    ``rows`` and ``events`` are what the logger and the view receive."""

    def __init__(self, context, builder: SceneBuilder | None = None):
        from foxglove import Channel
        from foxglove.channels import FrameTransformChannel, LogChannel, SceneUpdateChannel
        self._context = context
        self._Channel = Channel
        self.builder = builder or SceneBuilder()
        self.tf = FrameTransformChannel(TF_TOPIC, context=context)
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=context)
        self.status = LogChannel(STATUS_TOPIC, context=context)
        self._state: dict[int, Any] = {}
        self.messages = 0

    def _state_channel(self, sysid: int):
        ch = self._state.get(sysid)
        if ch is None:
            ch = self._state[sysid] = self._Channel(state_topic(sysid), schema=STATE_JSON_SCHEMA,
                                                    context=self._context)
        return ch

    def row(self, row: Mapping[str, Any]) -> None:
        """One state row on /tf, /scene and its state channel; a column the source did not
        fill (a MAVLink source before its first ATTITUDE) is null, so every message has
        every column."""
        row = {name: row.get(name) for name in LOG_COLUMN_NAMES}
        t_ns = int(row["t_us"]) * 1000
        tf, scene = self.builder.update(row)
        self.tf.log(to_frame_transform(tf), log_time=t_ns)
        self.scene.log(to_scene_update(scene), log_time=t_ns)
        self._state_channel(int(row["sysid"])).log(row, log_time=t_ns)
        self.messages += 3

    def event(self, event: Mapping[str, Any]) -> None:
        log = status_log(event)
        if log is not None:
            self.status.log(to_log(log), log_time=log["timestamp"])
            self.messages += 1

    def close(self) -> None:
        for ch in (self.tf, self.scene, self.status, *self._state.values()):
            try:
                ch.close()
            except Exception:
                pass
