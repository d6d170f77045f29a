"""The supervisor with real child processes: log forwarding, restart with backoff, give-up, clean stop."""

from __future__ import annotations

import io
import os
import signal
import sys
import threading
import time

import pytest

from services.up.supervisor import ChildSpec, RestartPolicy, Supervisor
from tests.conftest import wait_for
from tests.system.up import process_gone

pytestmark = pytest.mark.integration

TALKER = "import time\nfor i in range(10**6):\n    print('tick', i, flush=True)\n    time.sleep(0.1)\n"
STUBBORN = ("import signal, time\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)\nprint('ignoring TERM', flush=True)\n"
            "time.sleep(600)\n")


class Captured(io.StringIO):
    def __init__(self):
        super().__init__()
        self.lock = threading.Lock()

    def write(self, s):
        with self.lock:
            return super().write(s)

    def text(self) -> str:
        with self.lock:
            return self.getvalue()


def _running(sup: Supervisor) -> threading.Event:
    stop = threading.Event()
    threading.Thread(target=sup.run, args=(stop, 0.02), daemon=True).start()
    return stop


def test_logs_are_forwarded_and_a_killed_child_is_restarted():
    out = Captured()
    sup = Supervisor([ChildSpec("talker", [sys.executable, "-c", TALKER])],
                     RestartPolicy(backoff_s=0.1, max_crashes=5), out=out)
    sup.start_all()
    stop = _running(sup)
    try:
        wait_for(lambda: "talker | tick 2" in out.text(), timeout=15, what="forwarded log lines")
        first = sup.pid("talker")
        os.kill(first, signal.SIGKILL)
        wait_for(lambda: sup.view()["restarts"]["talker"] == 1 and sup.pid("talker") not in (None, first),
                 timeout=10, what="restart")
        assert "exited with -9" in out.text()
        assert sup.view()["children"]["talker"]["state"] == "running"
        assert sup.view()["gave_up"] == []
    finally:
        stop.set()
        sup.stop_all()
    assert process_gone(sup.view()["children"]["talker"]["pid"])
    assert sup.view()["children"]["talker"]["state"] == "stopped"


def test_a_child_that_keeps_crashing_is_given_up_with_growing_backoff():
    out = Captured()
    policy = RestartPolicy(backoff_s=0.1, backoff_max_s=1.0, max_crashes=4, crash_window_s=60.0)
    sup = Supervisor([ChildSpec("crasher", [sys.executable, "-c", "raise SystemExit(3)"])], policy, out=out)
    sup.start_all()
    stop = _running(sup)
    try:
        wait_for(lambda: sup.view()["gave_up"] == ["crasher"], timeout=30, what="give-up")
    finally:
        stop.set()
        sup.stop_all()
    view = sup.view()
    assert view["restarts"]["crasher"] == 3 and view["children"]["crasher"]["last_exit"] == 3
    text = out.text()
    assert "restarting in 0.1 s" in text and "restarting in 0.2 s" in text and "restarting in 0.4 s" in text
    assert "4 crashes within 60 s: giving up on it" in text


def test_stop_terms_then_kills_what_ignores_it():
    out = Captured()
    sup = Supervisor([ChildSpec("hub", [sys.executable, "-c", TALKER]),
                      ChildSpec("stubborn", [sys.executable, "-c", STUBBORN])],
                     RestartPolicy(stop_timeout_s=1.0), out=out)
    sup.start_all()
    wait_for(lambda: "stubborn | ignoring TERM" in out.text(), timeout=15, what="stubborn child up")
    pids = [sup.pid("hub"), sup.pid("stubborn")]
    t0 = time.monotonic()
    sup.stop_all()
    assert time.monotonic() - t0 < 8
    assert all(process_gone(p) for p in pids)
    assert "stubborn | did not stop within 1 s: SIGKILL" in out.text()
    assert "hub | stopped (-15)" in out.text()


def test_ready_check_failing_is_reported():
    sup = Supervisor([ChildSpec("never", [sys.executable, "-c", "import time; time.sleep(30)"],
                                ready=lambda: False, ready_timeout_s=0.5)], out=Captured())
    with pytest.raises(RuntimeError, match="not ready within 0.5 s"):
        sup.start_all()
    sup.stop_all()
