"""JSON bodies of the hot read endpoints, encoded once per change of what they show, not per request.

A :class:`Prepared` holds the encoded bytes of one endpoint together with the version of its source
it was built from. A read gets the bytes as they are while the version is unchanged; after a bus
update it is rebuilt once (by the first reader), however many clients ask. ``min_age_s`` coalesces
bursts of updates (five stage streams at 8 Hz each); ``max_age_s`` bounds how old time-derived
fields (an instance turns *down* when its status stops coming) may get with no update at all.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Hashable

import orjson

# NaN and infinity become null (JSON has neither); numpy scalars and arrays are encoded as numbers
_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def dumps(obj: Any) -> bytes:
    """``obj`` as compact JSON bytes (orjson), ``default=str`` for anything else.

    Example:
        >>> dumps({"d": float("inf"), "n": 3})
        b'{"d":null,"n":3}'
    """
    return orjson.dumps(obj, default=str, option=_OPTIONS)


class Prepared:
    def __init__(self, build: Callable[[], Any], version: Callable[[], Hashable], *, max_age_s: float,
                 min_age_s: float = 0.0, clock: Callable[[], float] = time.monotonic):
        self._build = build
        self._version = version
        self.max_age_s = max_age_s
        self.min_age_s = min_age_s
        self._clock = clock
        self._lock = threading.Lock()
        self._body: bytes | None = None
        self._built_version: Hashable = None
        self._built_at = 0.0
        self.builds = 0  # how often the body was encoded (the bench and tests read it)

    def fresh(self) -> bool:
        """Whether :meth:`get` would answer without building (cheap; no lock)."""
        if self._body is None:
            return False
        age = self._clock() - self._built_at
        if age >= self.max_age_s:
            return False
        return age < self.min_age_s or self._version() == self._built_version

    def get(self) -> bytes:
        if self.fresh():
            return self._body  # type: ignore[return-value]
        with self._lock:
            if self.fresh():  # another reader built it while this one waited
                return self._body  # type: ignore[return-value]
            version = self._version()  # read before building: an update during the build is not lost
            body = dumps(self._build())
            self._body, self._built_version, self._built_at = body, version, self._clock()
            self.builds += 1
            return body

    def invalidate(self) -> None:
        with self._lock:
            self._body = None
