"""Decoding what a Foxglove channel carries, from the schema the channel itself advertises
(an MCAP Schema record or a Foxglove WebSocket ``advertise``): protobuf messages through a
FileDescriptorSet (google.protobuf builds the classes), JSON as JSON.  Nothing about the
Foxglove schemas is written here: the descriptors come from the producer."""

from __future__ import annotations

import json

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


class Decoder:
    def __init__(self):
        self._pool = descriptor_pool.DescriptorPool()
        self._classes: dict[str, type] = {}

    def register(self, schema_name: str, encoding: str, data: bytes) -> None:
        if encoding != "protobuf" or schema_name in self._classes:
            return
        fds = descriptor_pb2.FileDescriptorSet.FromString(data)
        for fd in fds.file:
            try:
                self._pool.Add(fd)
            except Exception:  # already added (a dependency shared by two schemas)
                pass
        self._classes[schema_name] = message_factory.GetMessageClass(self._pool.FindMessageTypeByName(schema_name))

    def decode(self, schema_name: str, encoding: str, data: bytes):
        if encoding == "json":
            return json.loads(data)
        return self._classes[schema_name].FromString(data)
