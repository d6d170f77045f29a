"""The supervisor's own presence on the bus: a liveliness token and a 1 Hz status with its view."""

from __future__ import annotations

import zenoh

from proto import messages as m
from services.common.status import PERIOD_S, StatusPublisher
from services.up.supervisor import Supervisor

SERVICE = "supervisor"


class SupervisorReporter:
    """Publishes ``status/supervisor/<instance>`` with ``extra = {restarts, gave_up, children}``."""

    def __init__(self, session: zenoh.Session, vehicle: str, supervisor: Supervisor, period_s: float = PERIOD_S):
        self.session = session
        self.supervisor = supervisor
        self.period_s = period_s
        self.state = "starting"
        self._status = StatusPublisher(session, vehicle, SERVICE)
        self.instance = self._status.instance
        self._token = None

    def status(self) -> m.Status:
        view = self.supervisor.view()
        crashes = {f"crash.{n}": c["restarts"] + (c["state"] == "gave_up")
                   for n, c in view["children"].items() if c["restarts"] or c["state"] == "gave_up"}
        state = "degraded" if view["gave_up"] and self.state == "running" else self.state
        return self._status.build(state=state, errors=crashes, extra=view)

    def publish(self) -> None:
        self._status.publish(self.status())

    def start(self) -> None:
        self._token = self.session.liveliness().declare_token(self._status.alive_key)
        self._status.periodic(self.status, self.period_s)

    def close(self) -> None:
        self.state = "stopping"
        self._status.close(last=self.status())
        try:
            if self._token is not None:
                self._token.undeclare()
        except Exception:  # noqa: BLE001 - the session may already be gone
            pass
