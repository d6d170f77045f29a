"""The wire contract of lostcargo: message types, their msgpack codec and the table of streams.

Everything that crosses the zenoh bus is defined here and nowhere else.
"""

from proto.errors import ProtoError
from proto.version import SCHEMA_VERSION

__all__ = ["ProtoError", "SCHEMA_VERSION"]
