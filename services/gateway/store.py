"""Accepted configs with their history, in one embedded SQLite file.

Only configs that every running instance acknowledged are written; the newest row per service
is what a (re)joining service gets re-applied and what a restarted gateway serves.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_SCHEMA = """
CREATE TABLE IF NOT EXISTS config_history (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    service TEXT NOT NULL,
    revision INTEGER NOT NULL,
    config TEXT NOT NULL,
    patch TEXT NOT NULL,
    acked_by TEXT NOT NULL,
    stamp_ns INTEGER NOT NULL,
    request_id TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS config_history_service ON config_history (service, revision);
"""


@dataclass(frozen=True)
class ConfigRecord:
    service: str
    revision: int
    config: dict[str, Any]
    patch: dict[str, Any]
    acked_by: list[str]
    stamp_ns: int
    request_id: str

    def public(self) -> dict[str, Any]:
        return {"service": self.service, "revision": self.revision, "config": self.config, "patch": self.patch,
                "acked_by": self.acked_by, "stamp_ns": self.stamp_ns, "request_id": self.request_id}


class ConfigStore:
    """Thread-safe access to the config history (one connection, serialised by a lock)."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def add(self, service: str, revision: int, config: dict[str, Any], patch: dict[str, Any],
            acked_by: list[str], request_id: str) -> ConfigRecord:
        rec = ConfigRecord(service, revision, config, patch, sorted(acked_by), time.time_ns(), request_id)
        with self._lock:
            self._db.execute(
                "INSERT INTO config_history (service, revision, config, patch, acked_by, stamp_ns, request_id) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                (service, revision, json.dumps(config), json.dumps(patch), json.dumps(rec.acked_by),
                 rec.stamp_ns, request_id))
        return rec

    def latest(self, service: str) -> ConfigRecord | None:
        with self._lock:
            row = self._db.execute(
                "SELECT service, revision, config, patch, acked_by, stamp_ns, request_id FROM config_history "
                "WHERE service = ? ORDER BY id DESC LIMIT 1", (service,)).fetchone()
        return _record(row) if row else None

    def next_revision(self, service: str) -> int:
        with self._lock:
            (top,) = self._db.execute("SELECT MAX(revision) FROM config_history WHERE service = ?",
                                      (service,)).fetchone()
        return (top or 0) + 1

    def history(self, service: str | None = None, limit: int = 100) -> list[ConfigRecord]:
        """Newest first."""
        query = "SELECT service, revision, config, patch, acked_by, stamp_ns, request_id FROM config_history"
        args: tuple = ()
        if service is not None:
            query += " WHERE service = ?"
            args = (service,)
        query += " ORDER BY id DESC LIMIT ?"
        with self._lock:
            rows = self._db.execute(query, (*args, limit)).fetchall()
        return [_record(r) for r in rows]


def _record(row: tuple) -> ConfigRecord:
    service, revision, config, patch, acked_by, stamp_ns, request_id = row
    return ConfigRecord(service, int(revision), json.loads(config), json.loads(patch), json.loads(acked_by),
                        int(stamp_ns), request_id)
