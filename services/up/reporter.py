"""The supervisor's own presence on the bus: a liveliness token and a 1 Hz status with its view."""

from __future__ import annotations

import os
import socket
import threading
import time

import zenoh

from proto import messages as m
from proto import streams
from proto.schema import encode
from services import __version__
from services.common.runtime import default_instance
from services.up.supervisor import Supervisor

SERVICE = "supervisor"


class SupervisorReporter:
    """Publishes ``status/supervisor/<instance>`` with ``extra = {restarts, gave_up, children}``."""

    def __init__(self, session: zenoh.Session, vehicle: str, supervisor: Supervisor, period_s: float = 1.0):
        self.session = session
        self.vehicle = vehicle
        self.supervisor = supervisor
        self.period_s = period_s
        self.instance = default_instance()
        self.started_ns = time.time_ns()
        self.state = "starting"
        self._key = streams.key(vehicle, "status", service=SERVICE, instance=self.instance)
        self._token = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def status(self) -> m.Status:
        view = self.supervisor.view()
        crashes = {f"crash.{n}": c["restarts"] + (c["state"] == "gave_up")
                   for n, c in view["children"].items() if c["restarts"] or c["state"] == "gave_up"}
        state = "degraded" if view["gave_up"] and self.state == "running" else self.state
        return m.Status(service=SERVICE, instance=self.instance, host=socket.gethostname(), pid=os.getpid(),
                        version=__version__, state=state, stamp_ns=time.time_ns(), started_ns=self.started_ns,
                        frames_in=0, frames_out=0, frames_dropped=0, errors=crashes, latency_p50_ms=0.0,
                        latency_p95_ms=0.0, fps=0.0, config_revision=0, extra=view)

    def publish(self) -> None:
        self.session.put(self._key, encode(self.status()))

    def start(self) -> None:
        self._token = self.session.liveliness().declare_token(
            streams.key(self.vehicle, "alive", service=SERVICE, instance=self.instance))
        self._thread = threading.Thread(target=self._loop, name="supervisor-status", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.publish()
            except Exception:  # noqa: BLE001 - a closing session must not kill the supervisor
                if self._stop.is_set():
                    return

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self.state = "stopping"
        try:
            self.publish()
            if self._token is not None:
                self._token.undeclare()
        except Exception:  # noqa: BLE001
            pass
