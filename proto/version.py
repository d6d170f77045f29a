"""Schema version carried by every message. Bump on any incompatible change."""

SCHEMA_VERSION = 1
