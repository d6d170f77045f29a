"""Config changes: JSON merge, validation by the service's own model, delivery over zenoh, the acks.

A change is applied whole or not at all, across instances too: it is stored only when every live
instance of the service acknowledged it; if one refuses or stays silent, those that accepted are
put back on the previous config.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from dataclasses import dataclass
from typing import Any

import zenoh
from pydantic import BaseModel, ValidationError

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.schema import decode, encode
from services import registry
from services.gateway.confine import check_paths
from services.gateway.observer import BusObserver
from services.gateway.store import ConfigRecord, ConfigStore

log = logging.getLogger(__name__)

REAPPLY_TRIES_S = 15.0  # a joining service declares its config queryable just after its token


class UnknownService(KeyError):
    pass


class NotAcknowledged(RuntimeError):
    """No (or not every) live instance answered in time."""

    def __init__(self, message: str, missing: list[str]):
        super().__init__(message)
        self.missing = missing


class Refused(RuntimeError):
    """An instance refused the change (its ``on_config`` raised, or its model disagreed)."""

    def __init__(self, message: str, errors: dict[str, str]):
        super().__init__(message)
        self.errors = errors


@dataclass
class Applied:
    record: ConfigRecord
    acks: list[m.ConfigAck]


def merge_patch(target: Any, patch: Any) -> Any:
    """RFC 7386 JSON merge patch: objects merge key by key, ``null`` removes a key.

    Example:
        >>> merge_patch({"a": 1, "b": {"c": 2, "d": 3}}, {"a": None, "b": {"c": 5}})
        {'b': {'c': 5, 'd': 3}}
    """
    if not isinstance(patch, dict):
        return patch
    out = dict(target) if isinstance(target, dict) else {}
    for k, v in patch.items():
        if v is None:
            out.pop(k, None)
        else:
            out[k] = merge_patch(out.get(k), v)
    return out


def validation_details(exc: ValidationError, prefix: tuple[str, ...] = ("body",)) -> list[dict[str, Any]]:
    """Pydantic errors in FastAPI's 422 shape, each naming the field (``loc``)."""
    return [{"loc": [*prefix, *(str(p) for p in e["loc"])], "msg": e["msg"], "type": e["type"]}
            for e in exc.errors(include_url=False)]


class ConfigManager:
    def __init__(self, session: zenoh.Session, vehicle: str, store: ConfigStore, observer: BusObserver,
                 *, ack_timeout_s: float = 3.0, extra_services: dict[str, str] | None = None,
                 model_dirs: list | None = None):
        self.session = session
        self.vehicle = vehicle
        self.store = store
        self.observer = observer
        self.ack_timeout_s = ack_timeout_s
        self.model_dirs = list(model_dirs) if model_dirs is not None else []
        self.epoch = 0  # bumped by every accepted change (the prepared /config body follows it)
        self._targets = {name: spec.target for name, spec in registry.PROCESSES.items()}
        self._targets.update(extra_services or {})
        self._models: dict[str, type[BaseModel]] = {}
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()
        self._rejoin: queue.Queue[tuple[str, str] | None] = queue.Queue()
        self._worker: threading.Thread | None = None

    # ---- services and their models ------------------------------------------------------------
    def services(self) -> list[str]:
        """Configurable services of this build (their node module exists)."""
        out = []
        for name in self._targets:
            try:
                self.model(name)
                out.append(name)
            except UnknownService:
                pass
        return out

    def model(self, service: str) -> type[BaseModel]:
        with self._guard:
            cached = self._models.get(service)
        if cached is not None:
            return cached
        target = self._targets.get(service)
        if target is None:
            raise UnknownService(f"unknown service {service!r}; configurable: {', '.join(self._targets)}")
        module, _, cls = target.partition(":")
        import importlib

        node = getattr(importlib.import_module(module), cls)  # every registered node exists: a failure is a bug
        with self._guard:
            self._models[service] = node.config_model
        return node.config_model

    def _lock(self, service: str) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(service, threading.Lock())

    # ---- reads ---------------------------------------------------------------------------------
    def current(self, service: str) -> dict[str, Any]:
        """The service's config: the last accepted one, else what a running instance runs (it may have
        been started with flags), else the model's defaults."""
        model = self.model(service)
        rec = self.store.latest(service)
        if rec is not None:
            return {"service": service, "revision": rec.revision, "config": rec.config, "source": "stored",
                    "stamp_ns": rec.stamp_ns}
        running = self._running(service)
        if running is not None:
            return {"service": service, "revision": running.revision, "config": running.config,
                    "source": f"running:{running.instance}", "stamp_ns": None}
        return {"service": service, "revision": 0, "config": model().model_dump(mode="json"), "source": "default",
                "stamp_ns": None}

    def _running(self, service: str) -> m.ConfigAck | None:
        """The config one live instance reports (a query without payload), if any answers soon."""
        if not self.observer.alive_instances(service):
            return None
        key = streams.key(self.vehicle, "config", service=service)
        replies = self.session.get(key, target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE,
                                   timeout=min(1.0, self.ack_timeout_s))
        acks = []
        for reply in replies:
            if reply.ok is not None:
                try:
                    acks.append(decode(reply.ok.payload.to_bytes(), m.ConfigAck))
                except ProtoError:
                    continue
        return min(acks, key=lambda a: a.instance) if acks else None

    def schema(self, service: str) -> dict[str, Any]:
        return self.model(service).model_json_schema()

    # ---- writes --------------------------------------------------------------------------------
    def prepare(self, service: str, patch: dict[str, Any]) -> BaseModel:
        """Merge ``patch`` onto the current config and validate it; raises ``ValidationError``, or
        ``PathRefused`` for a file path outside the allowed directories."""
        model = self.model(service)
        check_paths(patch, self.model_dirs)
        base = self.current(service)["config"]
        return model.model_validate(merge_patch(base, patch))

    def apply(self, service: str, patch: dict[str, Any]) -> Applied:
        """Validate, deliver, wait for every live instance, store. Serialised per service."""
        with self._lock(service):
            new = self.prepare(service, patch)
            previous = self.store.latest(service)
            revision = self.store.next_revision(service)
            request_id = uuid.uuid4().hex
            config = new.model_dump(mode="json")
            expected = set(self.observer.alive_instances(service))
            acks = self._send(m.ConfigUpdate(service, revision, config, request_id))
            accepted = [a for a in acks if a.accepted]
            refused = {a.instance: a.error for a in acks if not a.accepted}
            missing = sorted(expected - {a.instance for a in acks})
            if not acks:
                raise NotAcknowledged(f"no instance of {service!r} acknowledged within {self.ack_timeout_s} s",
                                      sorted(expected))
            if refused or missing:
                self._restore(service, previous, accepted)
                if refused:
                    raise Refused(f"{service!r} refused the change: " + "; ".join(f"{i}: {e}" for i, e in refused.items()),
                                  refused)
                raise NotAcknowledged(f"instances {missing} of {service!r} did not acknowledge within "
                                      f"{self.ack_timeout_s} s", missing)
            record = self.store.add(service, revision, config, patch, [a.instance for a in accepted], request_id)
            self.epoch += 1
            log.info("config %s revision %d accepted by %s", service, revision, record.acked_by)
            return Applied(record, acks)

    def _restore(self, service: str, previous: ConfigRecord | None, accepted: list[m.ConfigAck]) -> None:
        if not accepted:
            return
        if previous is not None:
            cfg, rev = previous.config, previous.revision
        else:
            cfg, rev = self.model(service)().model_dump(mode="json"), 0
        log.warning("config %s: putting %s back on revision %d", service, [a.instance for a in accepted], rev)
        self._send(m.ConfigUpdate(service, rev, cfg, uuid.uuid4().hex))

    def _send(self, update: m.ConfigUpdate, timeout_s: float | None = None) -> list[m.ConfigAck]:
        key = streams.key(self.vehicle, "config", service=update.service)
        replies = self.session.get(key, payload=encode(update), target=zenoh.QueryTarget.ALL,
                                   consolidation=zenoh.ConsolidationMode.NONE,
                                   timeout=timeout_s or self.ack_timeout_s)
        acks = []
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                ack = decode(reply.ok.payload.to_bytes(), m.ConfigAck)
            except ProtoError as exc:
                log.warning("config %s: unreadable ack: %s", update.service, exc)
                continue
            if ack.request_id == update.request_id:
                acks.append(ack)
        return acks

    # ---- re-apply to services that (re)join ------------------------------------------------------
    def start(self) -> None:
        self.observer.on_join(lambda service, instance: self._rejoin.put((service, instance)))
        self._worker = threading.Thread(target=self._rejoin_loop, name="config-reapply", daemon=True)
        self._worker.start()

    def close(self) -> None:
        self._rejoin.put(None)
        if self._worker is not None:
            self._worker.join(timeout=5)

    def _rejoin_loop(self) -> None:
        while True:
            item = self._rejoin.get()
            if item is None:
                return
            try:
                self.reapply(*item)
            except Exception:  # noqa: BLE001 - one failed re-apply must not end the worker
                log.exception("re-applying config to %s/%s failed", *item)

    def reapply(self, service: str, instance: str) -> bool:
        """Send the stored config to a joining instance until it acknowledges (True) or time runs out."""
        if service not in self._targets:
            return False
        rec = self.store.latest(service)
        if rec is None:
            return False
        deadline = time.monotonic() + REAPPLY_TRIES_S
        while time.monotonic() < deadline:
            with self._lock(service):
                acks = self._send(m.ConfigUpdate(service, rec.revision, rec.config, uuid.uuid4().hex), timeout_s=1.0)
            mine = [a for a in acks if a.instance == instance]
            if mine:
                if mine[0].accepted:
                    log.info("config %s revision %d re-applied to %s", service, rec.revision, instance)
                    return True
                log.warning("%s/%s refused its stored config revision %d: %s", service, instance, rec.revision,
                            mine[0].error)
                return False
            if instance not in self.observer.alive_instances(service):
                return False  # it left again
            time.sleep(0.3)
        log.warning("%s/%s never acknowledged its stored config", service, instance)
        return False
