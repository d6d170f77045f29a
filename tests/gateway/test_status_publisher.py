"""One status publisher: the runtime, the supervisor and the gateway put the same message on the same keys."""

from __future__ import annotations

import os
import threading

from proto import messages as m
from proto import streams
from proto.schema import decode
from services import __version__
from services.common.status import StatusPublisher, rate_hz
from services.gateway.observer import BusObserver
from services.up.reporter import SupervisorReporter
from tests.common.echo_service import EchoNode
from tests.conftest import wait_for
from tests.gateway.conftest import InProcessService


class _FakeSupervisor:
    def view(self):
        return {"children": {"stereo": {"restarts": 2, "state": "running"}}, "restarts": {"stereo": 2},
                "gave_up": []}


def test_every_publisher_sends_a_full_status_on_its_own_key(bus_session):
    seen: dict[str, m.Status] = {}
    lock = threading.Lock()

    def on_status(sample):
        st = decode(sample.payload.to_bytes(), m.Status)
        with lock:
            seen[str(sample.key_expr)] = st

    sub = bus_session.declare_subscriber(streams.pattern("ego", "status"), on_status)
    reporter = SupervisorReporter(bus_session, "ego", _FakeSupervisor(), period_s=0.1)
    observer = BusObserver(bus_session, "ego")
    try:
        reporter.start()
        observer.start()
        with InProcessService(EchoNode(bus_session, instance="e1")):
            wait_for(lambda: {"supervisor", "gateway", "echo"} <= {s.service for s in seen.values()}, timeout=10,
                     what="a status from each publisher")
    finally:
        reporter.close()
        observer.close()
        sub.undeclare()
    for key, st in seen.items():
        assert key == streams.key("ego", "status", service=st.service, instance=st.instance)
        assert st.pid == os.getpid() and st.version == __version__ and st.host and st.started_ns <= st.stamp_ns
    sup = next(s for s in seen.values() if s.service == "supervisor")
    assert sup.errors == {"crash.stereo": 2} and sup.extra["restarts"] == {"stereo": 2}


def test_percentiles_and_rate_come_from_the_one_builder(bus_session):
    pub = StatusPublisher(bus_session, "ego", "x", instance="i")
    st = pub.build(state="running", latencies_ms=[1.0, 2.0, 3.0, 4.0, 100.0], fps=rate_hz([0.0, 0.25, 0.5]))
    assert st.latency_p50_ms == 3.0 and 4.0 < st.latency_p95_ms < 100.0 and st.fps == 4.0
    empty = pub.build(state="starting")
    assert empty.latency_p50_ms == 0.0 and empty.fps == 0.0 and empty.errors == {}
    assert set(empty.extra) == {"cpu_s"} and empty.extra["cpu_s"] > 0  # the process CPU counter, always there
