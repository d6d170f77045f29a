"""The service runtime every lostcargo process runs on.

A service is a subclass of :class:`Service` naming its inputs, its config model and a ``handle``
method. The runtime owns everything around it:

- one newest-wins queue per input (fed from the zenoh callback; an overwritten message is counted
  as skipped — zenoh's own RingChannel drops silently, so we keep its semantics and count);
- decoding and validation of every payload (a bad one is counted by kind and logged, rate-limited);
- a liveliness token ``alive/<service>/<instance>`` and a status message at 1 Hz;
- the config queryable ``config/<service>``: a query without payload returns the running config, a
  query carrying a :class:`ConfigUpdate` is validated, applied whole or not at all, and acknowledged;
- clean shutdown on SIGINT / SIGTERM, closing the zenoh session explicitly.

``Service`` takes its session injected, so tests can drive one in-process.
"""

from __future__ import annotations

import collections
import itertools
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

import zenoh
from pydantic import BaseModel, ValidationError

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.codec import decode_obj
from proto.schema import decode, encode, from_obj
from services.common.status import StatusPublisher, default_instance, rate_hz

log = logging.getLogger(__name__)

STATUS_PERIOD_S = 1.0
_LATENCY_WINDOW = 256
_LOG_EVERY_S = 5.0


@dataclass
class Input:
    """One subscribed stream. ``depth`` messages are kept; older ones are skipped (newest wins)."""

    stream: str
    depth: int = 1
    parts: dict[str, str] = field(default_factory=dict)  # fills key placeholders, others are '*'
    # False for inputs that only keep books on frames finished elsewhere (e.g. the fusion's outcomes
    # heard by stereo): an overwritten one is counted, not reported as a frame this process gave up
    frames: bool = True


class _Inbox:
    """Newest-wins queues of all inputs, served in arrival order across inputs."""

    def __init__(self, inputs: list[Input]):
        self._queues = {i.stream: collections.deque() for i in inputs}
        self._depth = {i.stream: i.depth for i in inputs}
        self._frames = {i.stream: i.frames for i in inputs}
        self._cond = threading.Condition()
        self._seq = itertools.count()
        self.skipped = collections.Counter()
        # headers of overwritten frames wait here until the loop reports them as FrameDropped
        # (only the header is kept: holding the payloads could pin hundreds of MB)
        self.overwritten: collections.deque[tuple[str, m.Header | None]] = collections.deque(maxlen=1024)

    def put(self, stream: str, payload: bytes, key: str) -> None:
        with self._cond:
            q = self._queues[stream]
            if len(q) >= self._depth[stream]:
                _, old, _ = q.popleft()
                self.skipped[stream] += 1
                if self._frames[stream]:
                    self.overwritten.append((stream, _peek_header(old)))
            q.append((next(self._seq), payload, key))
            self._cond.notify()

    def queued(self, stream: str) -> int:
        with self._cond:
            return len(self._queues[stream])

    def get(self, timeout: float) -> tuple[str, bytes, str] | None:
        with self._cond:
            if not any(self._queues.values()):
                self._cond.wait(timeout)
            best = None
            for stream, q in self._queues.items():
                if q and (best is None or q[0][0] < self._queues[best][0][0]):
                    best = stream
            if best is None:
                return None
            _, payload, key = self._queues[best].popleft()
            return best, payload, key


class _RateLimitedLog:
    def __init__(self) -> None:
        self._last: dict[str, float] = {}
        self._suppressed = collections.Counter()

    def warning(self, kind: str, msg: str, *args: Any) -> None:
        now = time.monotonic()
        if now - self._last.get(kind, -1e9) >= _LOG_EVERY_S:
            extra = f" ({self._suppressed[kind]} more since last report)" if self._suppressed[kind] else ""
            log.warning(msg + extra, *args)
            self._last[kind] = now
            self._suppressed[kind] = 0
        else:
            self._suppressed[kind] += 1


class Service:
    """Base class of a lostcargo process. Subclasses set the class attributes and ``handle``."""

    name: ClassVar[str]
    config_model: ClassVar[type[BaseModel]]
    inputs: ClassVar[list[Input]] = []
    idle_wait_s: ClassVar[float] = 0.05  # how long the loop waits for a message before calling tick()
    # the clock of the nodes' deadlines (joins, pacing); tests set a fake one on the instance
    clock: Callable[[], float] = staticmethod(time.monotonic)

    def __init__(self, session: zenoh.Session, *, vehicle: str = streams.DEFAULT_VEHICLE,
                 instance: str | None = None, config: BaseModel | dict | None = None):
        self.session = session
        self.vehicle = vehicle
        self.instance = instance or default_instance()
        if isinstance(config, BaseModel):
            self.config = config
        else:
            self.config = self.config_model.model_validate(config or {})
        self.config_revision = 0
        self.state = "starting"
        self._status = StatusPublisher(session, vehicle, self.name, self.instance)
        self.started_ns = self._status.started_ns
        self.frames_in = 0
        self.frames_out = 0
        self.frames_given_up = 0
        self.errors: collections.Counter[str] = collections.Counter()
        self._latency_ms: collections.deque[float] = collections.deque(maxlen=_LATENCY_WINDOW)
        self._handled_at: collections.deque[float] = collections.deque(maxlen=_LATENCY_WINDOW)
        self._inbox = _Inbox(list(self.inputs))
        self.payload = b""  # while handle() runs: the encoded message it handles (publish_encoded)
        self._stop = threading.Event()
        self._lock = threading.RLock()  # guards config swaps against handle()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._bytes_out: collections.Counter[str] = collections.Counter()
        self._entities: list[Any] = []
        self._warn = _RateLimitedLog()

    # ---- hooks for subclasses -------------------------------------------------------------
    def setup(self) -> None:
        """Build the core objects from ``self.config`` (called once, before the first message)."""

    def on_config(self, new: BaseModel) -> None:
        """Apply a validated config; raise ``ValueError`` to refuse it (nothing is changed then)."""

    def handle(self, stream: str, msg: Any) -> None:
        raise NotImplementedError

    def tick(self) -> None:
        """Called at least every ``idle_wait_s`` (deadlines, sources that produce on a timer)."""

    def status_extra(self) -> dict[str, Any]:
        return {}

    def teardown(self) -> None:
        """Release what ``setup`` built."""

    # ---- what handle() may call ---------------------------------------------------------------
    def _publisher(self, stream: str, **parts: str) -> zenoh.Publisher:
        key = streams.key(self.vehicle, stream, **parts)
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[key] = pub
        return pub

    def publish(self, stream: str, msg: Any, counted: bool = True, **parts: str) -> None:
        """Encode and publish ``msg`` on ``stream`` (data frames block rather than drop).

        ``counted=False``: a companion of a frame already counted (it is no frame of its own in
        ``frames_out`` or the rate). Bytes are counted per stream either way (status ``bytes_out``).
        """
        payload = encode(msg)
        self._publisher(stream, **parts).put(payload)
        self._bytes_out[stream] += len(payload)
        if counted and streams.stream(stream).producer == self.name:
            self.frames_out += 1
            if not self.inputs:  # a source's fps is its output rate
                self._handled_at.append(time.monotonic())

    def publish_encoded(self, stream: str, payload: bytes, received_on: str, **parts: str) -> None:
        """Hand on a payload as it was received on ``received_on`` (see ``self.payload``) on
        ``stream``, which carries the same message type: no decode-encode round trip, the very bytes
        (stereo hands its camera frames to UON and FPHT so). Counted like ``counted=False``."""
        if streams.stream(stream).message is not streams.stream(received_on).message:
            raise ValueError(f"{stream} does not carry the messages of {received_on}")
        self._publisher(stream, **parts).put(payload)
        self._bytes_out[stream] += len(payload)

    def has_subscribers(self, stream: str, **parts: str) -> bool:
        """Whether anything on the bus subscribes to ``stream`` now (zenoh's matching status), so a
        node can skip building a message nobody would receive."""
        try:
            return bool(self._publisher(stream, **parts).matching_status.matching)
        except zenoh.ZError:  # a session that cannot say: build it, as without the check
            return True

    def queued(self, stream: str) -> int:
        """Messages of input ``stream`` waiting behind the one being handled (a node with a deep
        queue uses it to let the newest win where it must)."""
        return self._inbox.queued(stream)

    def drop(self, header: m.Header, reason: str) -> None:
        """Give up a frame, publishing why (nothing vanishes silently)."""
        self.frames_given_up += 1
        self.publish("dropped", m.FrameDropped(header=header, stage=self.name, reason=reason), stage=self.name)

    def count_error(self, kind: str, detail: str) -> None:
        self.errors[kind] += 1
        self._warn.warning(kind, "%s: %s: %s", self.name, kind, detail)

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def stop(self) -> None:
        self._stop.set()

    # ---- the loop -------------------------------------------------------------------------------
    def run(self) -> None:
        """Serve until :meth:`stop` (or a signal, when run through :func:`run_service`)."""
        try:
            self._declare()
            self.setup()
            self.state = "running"
            self._publish_status()
            next_status = time.monotonic() + STATUS_PERIOD_S
            while not self._stop.is_set():
                item = self._inbox.get(timeout=self.idle_wait_s)
                if item is not None:
                    self._dispatch(*item)
                self._report_skipped()
                self._safe_tick()
                if time.monotonic() >= next_status:
                    self._publish_status()
                    next_status = time.monotonic() + STATUS_PERIOD_S
        finally:
            self.state = "stopping"
            try:
                self._publish_status()
            except Exception:  # noqa: BLE001 - the session may already be gone
                pass
            self.teardown()
            for entity in reversed(self._entities):
                try:
                    entity.undeclare()
                except Exception:  # noqa: BLE001
                    pass
            self._entities.clear()

    def _declare(self) -> None:
        for inp in self.inputs:
            s = streams.stream(inp.stream)
            if s.message is None:
                raise ValueError(f"input {inp.stream} is not a data stream")
            expr = streams.pattern(self.vehicle, inp.stream, **inp.parts)

            def callback(sample: zenoh.Sample, _name: str = inp.stream) -> None:
                self._inbox.put(_name, sample.payload.to_bytes(), str(sample.key_expr))

            self._entities.append(self.session.declare_subscriber(expr, callback))
        alive = streams.key(self.vehicle, "alive", service=self.name, instance=self.instance)
        self._entities.append(self.session.liveliness().declare_token(alive))
        cfg_key = streams.key(self.vehicle, "config", service=self.name)
        self._entities.append(self.session.declare_queryable(cfg_key, self._on_config_query))

    def _dispatch(self, stream: str, payload: bytes, key: str) -> None:
        cls = streams.stream(stream).message
        try:
            msg = decode(payload, cls)
        except ProtoError as exc:
            self.count_error(f"bad_message.{exc.kind}", f"on {key}: {exc}")
            return
        self.frames_in += 1
        t0 = time.perf_counter()
        try:
            with self._lock:
                self.payload = payload
                self.handle(stream, msg)
        except Exception as exc:  # noqa: BLE001 - a bad frame must never take the process down
            self.count_error(f"handler.{type(exc).__name__}", f"{stream}: {exc}")
            log.debug("handler failure", exc_info=True)
            return
        self._latency_ms.append((time.perf_counter() - t0) * 1e3)
        self._handled_at.append(time.monotonic())

    def _report_skipped(self) -> None:
        """A frame a newer one overwrote in the inbox is given up with a reason, never silently."""
        while self._inbox.overwritten:
            stream, header = self._inbox.overwritten.popleft()
            if header is None:  # garbage: counted as skipped; it never had a frame identity
                continue
            self.publish("dropped", m.FrameDropped(header=header, stage=self.name,
                                                   reason=f"skipped: a newer message arrived on {stream}"),
                         stage=self.name)

    def _safe_tick(self) -> None:
        try:
            with self._lock:
                self.tick()
        except Exception as exc:  # noqa: BLE001
            self.count_error(f"tick.{type(exc).__name__}", str(exc))

    # ---- config -------------------------------------------------------------------------------
    def _on_config_query(self, query: zenoh.Query) -> None:
        try:
            if query.payload is None:
                ack = self._ack(True, revision=self.config_revision)
            else:
                ack = self.apply_update(decode(query.payload.to_bytes(), m.ConfigUpdate))
        except ProtoError as exc:
            self.count_error(f"bad_message.{exc.kind}", f"config query: {exc}")
            ack = self._ack(False, revision=self.config_revision, error=str(exc))
        query.reply(query.key_expr, encode(ack))

    def apply_update(self, update: m.ConfigUpdate) -> m.ConfigAck:
        """Validate and apply a whole config; the old one stays on any failure."""
        if update.service != self.name:
            return self._ack(False, update.revision, f"update for {update.service!r} sent to {self.name!r}", update.request_id)
        try:
            new = self.config_model.model_validate(update.config)
        except ValidationError as exc:
            return self._ack(False, update.revision, _validation_text(exc), update.request_id)
        try:
            with self._lock:
                self.on_config(new)
                self.config = new
                self.config_revision = update.revision
        except Exception as exc:  # noqa: BLE001 - refusal of any kind keeps the old config
            self.count_error("config_refused", str(exc))
            return self._ack(False, update.revision, str(exc), update.request_id)
        log.info("%s: config revision %d applied", self.name, update.revision)
        return self._ack(True, update.revision, "", update.request_id)

    def _ack(self, accepted: bool, revision: int, error: str = "", request_id: str = "") -> m.ConfigAck:
        return m.ConfigAck(service=self.name, instance=self.instance, revision=revision, accepted=accepted,
                           config=self.config.model_dump(mode="json"), error=error, request_id=request_id)

    # ---- status -------------------------------------------------------------------------------
    def status(self) -> m.Status:
        now = time.monotonic()
        skipped = sum(self._inbox.skipped.values())
        extra = {"skipped": dict(self._inbox.skipped), "given_up": self.frames_given_up,
                 "bytes_out": dict(self._bytes_out)}
        extra.update(self.status_extra())
        return self._status.build(
            state=self.state, frames_in=self.frames_in, frames_out=self.frames_out,
            frames_dropped=skipped + self.frames_given_up, errors=self.errors, latencies_ms=self._latency_ms,
            fps=rate_hz(t for t in self._handled_at if now - t <= 5.0), config_revision=self.config_revision,
            extra=extra)

    def _publish_status(self) -> None:
        self._status.publish(self.status())


def _peek_header(payload: bytes) -> m.Header | None:
    """The header of a payload without validating its arrays (cheap: they stay views)."""
    try:
        obj = decode_obj(payload)
        return from_obj(obj["header"], m.Header, "header")
    except (ProtoError, KeyError, TypeError):
        return None


def _validation_text(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in exc.errors())


# ---- threads per process ------------------------------------------------------------------------
# Every lostcargo process runs its libraries' thread pools at this size unless $LOSTCARGO_THREADS says
# otherwise (0: each library's own default, i.e. one thread per core in every process). Five busy
# processes on a two-core node oversubscribe the cores with their own pools otherwise.
THREADS_ENV = "LOSTCARGO_THREADS"
DEFAULT_THREADS = 1
# what the native libraries read when they load (OpenMP of onnxruntime / OpenCV builds, BLAS, numba)
_LIBRARY_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                        "NUMBA_NUM_THREADS")


def process_threads() -> int:
    """Threads per library pool of this process: ``$LOSTCARGO_THREADS`` or :data:`DEFAULT_THREADS`."""
    text = os.environ.get(THREADS_ENV, "")
    if not text:
        return DEFAULT_THREADS
    try:
        n = int(text)
    except ValueError:
        raise ValueError(f"${THREADS_ENV} must be a whole number of threads (0 = library defaults), got {text!r}") from None
    if n < 0:
        raise ValueError(f"${THREADS_ENV} must be >= 0, got {n}")
    return n


def thread_env(n: int | None = None) -> dict[str, str]:
    """Environment for a child process so its libraries start with ``n`` threads (empty for 0)."""
    n = process_threads() if n is None else n
    return {} if n == 0 else {THREADS_ENV: str(n), **{v: str(n) for v in _LIBRARY_THREAD_VARS}}


def pin_threads(n: int | None = None) -> int:
    """Set this process's thread pools (OpenCV now; numba now if loaded; the environment of the
    libraries still to load) to ``n`` (default :func:`process_threads`); returns ``n``. onnxruntime's
    pools follow the uon config's ``intra_op_threads`` / ``inter_op_threads``."""
    n = process_threads() if n is None else n
    if n == 0:
        return 0
    numba = sys.modules.get("numba")
    for var in _LIBRARY_THREAD_VARS:
        # numba, once loaded, has read its variable and refuses another value for it at its next
        # compile after its pool started: its count is set below instead
        if not (numba is not None and var == "NUMBA_NUM_THREADS"):
            os.environ[var] = str(n)
    import cv2

    cv2.setNumThreads(n)
    if numba is not None:
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    return n


def run_service(service: Service) -> int:
    """Run a service in the foreground until SIGINT / SIGTERM, then close its session."""
    threads = pin_threads()
    log.info("%s: %s threads per library pool", service.name, threads or "default")

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("%s: signal %d, stopping", service.name, signum)
        service.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        service.run()
    finally:
        service.session.close()
    return 0


__all__ = ["Input", "Service", "run_service", "default_instance", "pin_threads", "thread_env", "process_threads"]
