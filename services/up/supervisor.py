"""Supervision of child processes: start in order, forward their logs, restart with backoff, stop cleanly.

Each child is a separate OS process in its own session (so a Ctrl-C reaches only the supervisor,
which then stops the children in reverse order: SIGTERM to the process group, wait, SIGKILL).
A child that exits while the supervisor is running is restarted after a backoff that doubles with
each quick crash; after ``max_crashes`` crashes within ``crash_window_s`` it is given up.
"""

from __future__ import annotations

import collections
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import IO, Callable

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ChildSpec:
    name: str
    argv: list[str]
    env: dict[str, str] = field(default_factory=dict)
    ready: Callable[[], bool] | None = None  # start_all waits for it before starting the next child
    ready_timeout_s: float = 30.0


@dataclass
class RestartPolicy:
    backoff_s: float = 0.5
    backoff_max_s: float = 10.0
    max_crashes: int = 5
    crash_window_s: float = 60.0
    stable_s: float = 30.0  # a child that ran this long starts its backoff from scratch
    stop_timeout_s: float = 4.0  # per wave (services, then the hub): the whole stop stays under 10 s

    def backoff(self, quick_crashes: int) -> float:
        """Delay before restart number ``quick_crashes`` (1, 2, ...) of a child that keeps crashing.

        Example:
            >>> [RestartPolicy().backoff(n) for n in (1, 2, 3, 10)]
            [0.5, 1.0, 2.0, 10.0]
        """
        return min(self.backoff_max_s, self.backoff_s * 2 ** max(0, quick_crashes - 1))


@dataclass
class _Child:
    spec: ChildSpec
    proc: subprocess.Popen | None = None
    state: str = "pending"  # pending | running | backoff | gave_up | stopped
    started_at: float = 0.0
    restarts: int = 0
    quick_crashes: int = 0
    crashes: collections.deque = field(default_factory=lambda: collections.deque(maxlen=64))
    next_start_at: float = 0.0
    last_exit: int | None = None
    reader: threading.Thread | None = None


class Supervisor:
    def __init__(self, specs: list[ChildSpec], policy: RestartPolicy | None = None, out: IO[str] | None = None):
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"child names must be unique, got {names}")
        self.policy = policy or RestartPolicy()
        self.out = out or sys.stdout
        self._children = {s.name: _Child(s) for s in specs}
        self._order = names
        self._lock = threading.RLock()
        self._out_lock = threading.Lock()
        self._stopping = False
        self._width = max((len(n) for n in names), default=6)

    # ---- starting ---------------------------------------------------------------------------------
    def start_all(self) -> None:
        """Start every child in order, waiting for each one's ``ready`` check when it has one."""
        for name in self._order:
            if self._stopping:
                return
            child = self._children[name]
            self._spawn(child)
            if child.spec.ready is not None:
                deadline = time.monotonic() + child.spec.ready_timeout_s
                while not child.spec.ready():
                    if child.proc is not None and child.proc.poll() is not None:
                        raise RuntimeError(f"{name} exited with {child.proc.returncode} before it was ready")
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"{name} was not ready within {child.spec.ready_timeout_s} s")
                    time.sleep(0.1)

    def _spawn(self, child: _Child) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **child.spec.env}
        proc = subprocess.Popen(child.spec.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        with self._lock:
            child.proc = proc
            child.state = "running"
            child.started_at = time.monotonic()
        child.reader = threading.Thread(target=self._forward, args=(child.spec.name, proc), daemon=True,
                                        name=f"log-{child.spec.name}")
        child.reader.start()
        self._say(child.spec.name, f"started pid {proc.pid}: {' '.join(child.spec.argv)}")

    def _forward(self, name: str, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for raw in iter(proc.stdout.readline, b""):
            self._say(name, raw.decode(errors="replace").rstrip("\n"))
        proc.stdout.close()

    def _say(self, name: str, line: str) -> None:
        with self._out_lock:
            try:
                self.out.write(f"{name:>{self._width}} | {line}\n")
                self.out.flush()
            except (ValueError, OSError):  # our own stdout went away; the children keep running
                pass

    # ---- watching -------------------------------------------------------------------------------
    def poll(self) -> None:
        """Notice exits, schedule restarts, start the ones whose backoff is over."""
        now = time.monotonic()
        with self._lock:
            if self._stopping:
                return
            for name in self._order:
                child = self._children[name]
                if child.state == "running" and child.proc is not None and child.proc.poll() is not None:
                    self._on_exit(child, now)
                if child.state == "backoff" and now >= child.next_start_at:
                    child.restarts += 1
                    self._spawn(child)

    def _on_exit(self, child: _Child, now: float) -> None:
        p, name = self.policy, child.spec.name
        child.last_exit = child.proc.returncode if child.proc else None
        ran = now - child.started_at
        child.crashes.append(now)
        recent = [t for t in child.crashes if now - t <= p.crash_window_s]
        child.quick_crashes = 1 if ran >= p.stable_s else child.quick_crashes + 1
        if len(recent) >= p.max_crashes:
            child.state = "gave_up"
            self._say(name, f"exited with {child.last_exit}; {len(recent)} crashes within {p.crash_window_s:.0f} s: "
                            "giving up on it")
            return
        delay = p.backoff(child.quick_crashes)
        child.state = "backoff"
        child.next_start_at = now + delay
        self._say(name, f"exited with {child.last_exit} after {ran:.1f} s; restarting in {delay:.1f} s")

    def run(self, stop: threading.Event, period_s: float = 0.1) -> None:
        """Poll until ``stop`` is set (the caller then calls :meth:`stop_all`)."""
        while not stop.wait(period_s):
            self.poll()

    # ---- stopping --------------------------------------------------------------------------------
    def stop_all(self) -> None:
        """SIGTERM every child's process group in reverse start order, wait, SIGKILL what is left."""
        with self._lock:
            self._stopping = True
            running = [self._children[n] for n in reversed(self._order)
                       if self._children[n].proc is not None and self._children[n].proc.poll() is None]
        # everything but the first child (the hub the others talk through) at once, then the hub
        hub = [c for c in running if c.spec.name == self._order[0]]
        for wave in ([c for c in running if c not in hub], hub):
            for child in wave:
                _signal_group(child.proc, signal.SIGTERM)
            deadline = time.monotonic() + self.policy.stop_timeout_s
            for child in wave:
                try:
                    child.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    self._say(child.spec.name, f"did not stop within {self.policy.stop_timeout_s:.0f} s: SIGKILL")
                    _signal_group(child.proc, signal.SIGKILL)
                    child.proc.wait()
        for child in self._children.values():
            if child.reader is not None:
                child.reader.join(timeout=2)
            if child.state != "gave_up":
                child.state = "stopped"
        for child in running:
            self._say(child.spec.name, f"stopped ({child.proc.returncode})")

    # ---- reporting ------------------------------------------------------------------------------
    def view(self) -> dict:
        """Restarts per child, the children given up, and each one's pid and state."""
        with self._lock:
            children = {
                name: {"pid": c.proc.pid if c.proc else None, "state": c.state, "restarts": c.restarts,
                       "last_exit": c.last_exit}
                for name, c in self._children.items()
            }
        return {
            "restarts": {n: c["restarts"] for n, c in children.items()},
            "gave_up": [n for n, c in children.items() if c["state"] == "gave_up"],
            "children": children,
        }

    def pid(self, name: str) -> int | None:
        with self._lock:
            c = self._children[name]
            return c.proc.pid if c.proc is not None and c.proc.poll() is None else None


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
