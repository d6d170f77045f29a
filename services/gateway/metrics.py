"""A small Prometheus text-format writer: histograms, counters and gauges with labels.

Kept in-house (the format is a few lines) so the gateway needs no client library.

Example:
    >>> h = Histogram((1.0, 10.0))
    >>> h.observe(0.5); h.observe(5.0); h.observe(50.0)
    >>> h.cumulative()
    [1, 2, 3]
"""

from __future__ import annotations

import math
import threading
from typing import Iterable

# milliseconds: fine where the stages are (10-300 ms), coarse beyond a second
LATENCY_BUCKETS_MS = (5.0, 10.0, 25.0, 50.0, 75.0, 100.0, 150.0, 200.0, 300.0, 500.0, 750.0,
                      1000.0, 2000.0, 5000.0)


class Histogram:
    def __init__(self, buckets: Iterable[float] = LATENCY_BUCKETS_MS):
        self.bounds = tuple(sorted(buckets))
        self.counts = [0] * (len(self.bounds) + 1)  # last one is +Inf
        self.sum = 0.0
        self.count = 0
        self._lock = threading.Lock()

    def observe(self, value: float) -> None:
        if not math.isfinite(value):
            return
        with self._lock:
            i = next((k for k, b in enumerate(self.bounds) if value <= b), len(self.bounds))
            self.counts[i] += 1
            self.sum += value
            self.count += 1

    def cumulative(self) -> list[int]:
        out, running = [], 0
        for c in self.counts:
            running += c
            out.append(running)
        return out


def _labels(labels: dict[str, str]) -> str:
    if not labels:
        return ""
    body = ",".join(f'{k}="{_escape(str(v))}"' for k, v in sorted(labels.items()))
    return "{" + body + "}"


def _escape(v: str) -> str:
    return v.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _num(v: float) -> str:
    if math.isinf(v):
        return "+Inf" if v > 0 else "-Inf"
    return repr(float(v)) if isinstance(v, float) else str(v)


class Exposition:
    """Collects metric families and renders them in the text format (version 0.0.4)."""

    def __init__(self) -> None:
        self._families: dict[str, tuple[str, str, list[str]]] = {}

    def _family(self, name: str, kind: str, help_text: str) -> list[str]:
        fam = self._families.get(name)
        if fam is None:
            fam = (kind, help_text, [])
            self._families[name] = fam
        return fam[2]

    def sample(self, name: str, kind: str, help_text: str, value: float, **labels: str) -> None:
        self._family(name, kind, help_text).append(f"{name}{_labels(labels)} {_num(value)}")

    def histogram(self, name: str, help_text: str, hist: Histogram, **labels: str) -> None:
        lines = self._family(name, "histogram", help_text)
        with hist._lock:
            cum = hist.cumulative()
            total, count = hist.sum, hist.count
        for bound, c in zip((*hist.bounds, math.inf), cum, strict=True):
            lines.append(f"{name}_bucket{_labels({**labels, 'le': _num(bound)})} {c}")
        lines.append(f"{name}_sum{_labels(labels)} {_num(float(total))}")
        lines.append(f"{name}_count{_labels(labels)} {count}")

    def render(self) -> str:
        out: list[str] = []
        for name, (kind, help_text, lines) in self._families.items():
            out.append(f"# HELP {name} {help_text}")
            out.append(f"# TYPE {name} {kind}")
            out.extend(lines)
        return "\n".join(out) + "\n"
