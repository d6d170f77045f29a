"""What every request passes before routing (a pure ASGI middleware, so nothing runs ahead of it).

In this order: a cap on requests in flight (503 with Retry-After), then for writes (any method but
GET, HEAD, OPTIONS) the failed-auth throttle of the client (429 with Retry-After) and the bearer
token (401) — both before one byte of the body is read — then the body limit (413: a declared
Content-Length over the limit at once, a chunked body as soon as it grows past it). The body of an
authorised write is read here, at most ``max_body_bytes``, and handed on to the app.

The hot reads (``Limits.prepared``: path -> prepared JSON bytes) are answered here too, without
routing or dependency injection: on a 2-core node beside the pipeline those are most of what a
request costs. Their FastAPI routes stay, for the schema and for when no body is ready (404).
"""

from __future__ import annotations

import collections
import hmac
import math
import threading
import time
from typing import Any, Awaitable, Callable

Scope = dict[str, Any]
Message = dict[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


class AuthThrottle:
    """At most ``max_failures`` failed authentications per client within ``window_s``.

    A client over the limit is refused (429) until its oldest failure in the window expires, even
    with the right token, so guessing gains nothing from being fast. Clients are kept LRU, at most
    ``max_clients``.

    Example:
        >>> t = AuthThrottle(max_failures=2, window_s=10.0, clock=lambda: 0.0)
        >>> t.fail("a"); t.fail("a"); t.retry_after("a"), t.retry_after("b")
        (10.0, 0.0)
    """

    def __init__(self, max_failures: int = 5, window_s: float = 60.0, max_clients: int = 4096,
                 clock: Callable[[], float] = time.monotonic):
        self.max_failures = max_failures
        self.window_s = window_s
        self.max_clients = max_clients
        self._clock = clock
        self._failures: collections.OrderedDict[str, collections.deque[float]] = collections.OrderedDict()
        self._lock = threading.Lock()

    def retry_after(self, client: str) -> float:
        """Seconds until ``client`` may try again; 0 when it may now."""
        now = self._clock()
        with self._lock:
            times = self._failures.get(client)
            if times is None:
                return 0.0
            while times and now - times[0] >= self.window_s:
                times.popleft()
            if len(times) < self.max_failures:
                return 0.0
            return self.window_s - (now - times[0])

    def fail(self, client: str) -> None:
        with self._lock:
            times = self._failures.pop(client, None) or collections.deque(maxlen=self.max_failures)
            times.append(self._clock())
            self._failures[client] = times
            while len(self._failures) > self.max_clients:
                self._failures.popitem(last=False)


class GuardStats:
    """Counters of what the guard refused, for /metrics."""

    def __init__(self) -> None:
        self.refused: collections.Counter[str] = collections.Counter()  # reason -> count
        self.in_flight = 0


class Limits:
    """The guard's limits and token, read from the gateway's state at each request."""

    def __init__(self, token: str, max_body_bytes: int, max_in_flight: int, throttle: AuthThrottle,
                 stats: GuardStats, prepared: dict[str, Callable[[], bytes | None]] | None = None):
        self.token = token.encode()
        self.prepared = prepared or {}
        self.max_body_bytes = max_body_bytes
        self.max_in_flight = max_in_flight
        self.throttle = throttle
        self.stats = stats


class Guard:
    def __init__(self, app: Callable, limits: Callable[[Scope], Limits | None]):
        self.app = app
        self.limits = limits

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        lim = self.limits(scope)
        if lim is None:
            await _reply(send, 503, b"the gateway is starting", [(b"retry-after", b"1")])
            return
        if lim.stats.in_flight >= lim.max_in_flight:
            lim.stats.refused["connection_cap"] += 1
            await _reply(send, 503, b"too many requests in flight", [(b"retry-after", b"1")])
            return
        lim.stats.in_flight += 1
        try:
            await self._guarded(lim, scope, receive, send)
        finally:
            lim.stats.in_flight -= 1

    async def _guarded(self, lim: Limits, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["method"] == "GET" and (read := lim.prepared.get(scope["path"])) is not None:
            body = read()
            if body is not None:
                await _send(send, 200, body, [(b"cache-control", b"no-store")])
                return
        headers = dict(scope["headers"])  # HTTP header names arrive lower-case
        write = scope["method"] not in SAFE_METHODS
        if write and not await _authorised(lim, scope, headers, send):
            return
        declared = _content_length(headers)
        if declared is not None and declared > lim.max_body_bytes:
            await _too_large(lim, send)
            return
        if write:
            body = await _read_body(receive, lim.max_body_bytes)
            if body is None:
                await _too_large(lim, send)
                return
            receive = _replay(body, receive)
        await self.app(scope, receive, send)


async def _authorised(lim: Limits, scope: Scope, headers: dict[bytes, bytes], send: Send) -> bool:
    client = (scope.get("client") or ("unknown", 0))[0]
    wait = lim.throttle.retry_after(client)
    if wait > 0:
        lim.stats.refused["auth_throttled"] += 1
        await _reply(send, 429, b"too many failed authentications; retry later",
                     [(b"retry-after", str(math.ceil(wait)).encode())])
        return False
    scheme, _, given = headers.get(b"authorization", b"").partition(b" ")
    if scheme.lower() == b"bearer" and hmac.compare_digest(given.strip(), lim.token):
        return True
    lim.throttle.fail(client)
    lim.stats.refused["auth_failed"] += 1
    await _reply(send, 401, b"missing or invalid bearer token", [(b"www-authenticate", b"Bearer")])
    return False


def _content_length(headers: dict[bytes, bytes]) -> int | None:
    raw = headers.get(b"content-length")
    try:
        return int(raw) if raw is not None else None
    except ValueError:
        return None  # the server refuses a malformed length itself


async def _read_body(receive: Receive, limit: int) -> bytes | None:
    """The whole body, or None as soon as it grows past ``limit`` (the rest is never read)."""
    parts, size = [], 0
    while True:
        message = await receive()
        if message["type"] != "http.request":  # the client went away
            return b"".join(parts)
        chunk = message.get("body", b"")
        size += len(chunk)
        if size > limit:
            return None
        parts.append(chunk)
        if not message.get("more_body", False):
            return b"".join(parts)


def _replay(body: bytes, receive: Receive) -> Receive:
    sent = False

    async def replay() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()  # after the body: wait for the disconnect like the server would

    return replay


async def _too_large(lim: Limits, send: Send) -> None:
    lim.stats.refused["body_too_large"] += 1
    await _reply(send, 413, f"request body larger than {lim.max_body_bytes} bytes".encode(),
                 [(b"connection", b"close")])


async def _reply(send: Send, status: int, detail: bytes, headers: list[tuple[bytes, bytes]]) -> None:
    # details are our own ASCII text, no escaping needed
    await _send(send, status, b'{"detail":"' + detail + b'"}', headers)


async def _send(send: Send, status: int, body: bytes, headers: list[tuple[bytes, bytes]]) -> None:
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            *headers]})
    await send({"type": "http.response.body", "body": body})
