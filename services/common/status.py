"""The one place that builds and publishes ``status/<service>/<instance>`` messages.

Every process on the bus reports itself the same way — the service runtime, the supervisor of
`lostcargo up` and the gateway — so the identity fields (host, pid, version, start time, stamp),
the latency percentiles and the rate are filled here, and the key is spelled here. Callers give
only what they know: their counters and their own ``extra``.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from typing import Any, Callable, Iterable

import numpy as np
import zenoh

from proto import messages as m
from proto import streams
from proto.schema import encode
from services import __version__

log = logging.getLogger(__name__)

PERIOD_S = 1.0


def default_instance() -> str:
    host = "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname())
    return f"{host}-{os.getpid()}"


def rate_hz(times: Iterable[float]) -> float:
    """Events per second over monotonic ``times`` (oldest first): (n - 1) / span, 0 when undefined.

    Example:
        >>> rate_hz([0.0, 0.5, 1.0])
        2.0
        >>> rate_hz([3.0])
        0.0
    """
    t = list(times)
    return (len(t) - 1) / (t[-1] - t[0]) if len(t) >= 2 and t[-1] > t[0] else 0.0


def percentile(values: Iterable[float], q: float) -> float:
    """The ``q``-th percentile of ``values``; 0 for none (a status field is never missing)."""
    a = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=np.float64)
    return float(np.percentile(a, q)) if a.size else 0.0


class StatusPublisher:
    """Builds this process's :class:`Status` messages and puts them on its status key.

    ``periodic(source)`` runs a daemon thread publishing ``source()`` every ``PERIOD_S`` for
    processes without a loop of their own; the service runtime calls :meth:`publish` from its loop.
    """

    def __init__(self, session: zenoh.Session, vehicle: str, service: str, instance: str | None = None):
        self.session = session
        self.service = service
        self.instance = instance or default_instance()
        self.started_ns = time.time_ns()
        self.host = socket.gethostname()
        self.key = streams.key(vehicle, "status", service=service, instance=self.instance)
        self.alive_key = streams.key(vehicle, "alive", service=service, instance=self.instance)
        # BLOCK like the data frames: a status lost to a busy link would mark the process down
        self._pub: zenoh.Publisher | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def build(self, *, state: str, frames_in: int = 0, frames_out: int = 0, frames_dropped: int = 0,
              errors: dict[str, int] | None = None, latencies_ms: Iterable[float] = (), fps: float = 0.0,
              config_revision: int = 0, extra: dict[str, Any] | None = None) -> m.Status:
        lat = np.asarray(list(latencies_ms), dtype=np.float64)
        return m.Status(
            service=self.service, instance=self.instance, host=self.host, pid=os.getpid(), version=__version__,
            state=state, stamp_ns=time.time_ns(), started_ns=self.started_ns, frames_in=int(frames_in),
            frames_out=int(frames_out), frames_dropped=int(frames_dropped), errors=dict(errors or {}),
            latency_p50_ms=percentile(lat, 50), latency_p95_ms=percentile(lat, 95), fps=float(fps),
            config_revision=int(config_revision),
            # the process's own CPU time (every thread): benches turn it into CPU ms per frame
            extra={"cpu_s": round(time.process_time(), 4), **dict(extra or {})})

    def publish(self, status: m.Status) -> None:
        if self._pub is None:
            self._pub = self.session.declare_publisher(self.key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._pub.put(encode(status))

    # ---- for processes without a loop of their own ------------------------------------------
    def periodic(self, source: Callable[[], m.Status], period_s: float = PERIOD_S) -> None:
        self._thread = threading.Thread(target=self._loop, args=(source, period_s),
                                        name=f"{self.service}-status", daemon=True)
        self._thread.start()

    def _loop(self, source: Callable[[], m.Status], period_s: float) -> None:
        while not self._stop.wait(period_s):
            try:
                self.publish(source())
            except Exception:  # noqa: BLE001 - a closing session must not end the process
                if self._stop.is_set():
                    return
                log.debug("%s status publish failed", self.service, exc_info=True)

    def close(self, last: m.Status | None = None) -> None:
        """Stop the periodic thread; publish ``last`` (e.g. ``state="stopping"``) if given."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        try:
            if last is not None:
                self.publish(last)
            if self._pub is not None:
                self._pub.undeclare()
        except Exception:  # noqa: BLE001 - the session may already be gone
            pass
        self._pub = None
