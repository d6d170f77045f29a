"""An in-memory stand-in for a zenoh session: nodes publish into a list the test reads back."""

from __future__ import annotations

from proto.schema import decode


class _Publisher:
    def __init__(self, key, sink):
        self.key, self.sink = key, sink

    def put(self, payload):
        self.sink.append((self.key, payload))


class RecordingSession:
    def __init__(self):
        self.sent = []

    def declare_publisher(self, key, **_):
        return _Publisher(key, self.sent)

    def of(self, suffix, cls):
        return [decode(p, cls) for k, p in self.sent if k.endswith(suffix)]
