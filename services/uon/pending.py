"""Pairing of UON heat maps with disparities by frame, with a deadline (no bus, no clock).

A frame's heat map waits at most ``wait_s`` for its disparity; a disparity that comes first waits
in a small cache for its heat map. Every heat map leaves exactly once: paired with its disparity,
or alone when its deadline passes or the cache overflows (its stixels then carry no distance).

Example:
    >>> p = PendingPairs(wait_s=0.1, capacity=4)
    >>> p.add_heatmap(("cam", 1), "H1", now=0.0)
    []
    >>> p.add_disparity(("cam", 1), "D1", now=0.02)
    [(('cam', 1), 'H1', 'D1')]
    >>> p.add_heatmap(("cam", 2), "H2", now=0.03)
    []
    >>> p.expire(now=0.5)
    [(('cam', 2), 'H2', None)]
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Hashable


class PendingPairs:
    def __init__(self, wait_s: float, capacity: int = 8) -> None:
        if wait_s < 0 or capacity < 1:
            raise ValueError(f"wait_s must be >= 0 and capacity >= 1, got {wait_s}, {capacity}")
        self.wait_s = wait_s
        self.capacity = capacity
        self._heat: OrderedDict[Hashable, tuple[float, Any]] = OrderedDict()
        self._disp: OrderedDict[Hashable, Any] = OrderedDict()
        self.unpaired = 0  # heat maps that left without a disparity

    def __len__(self) -> int:
        return len(self._heat)

    def add_heatmap(self, key: Hashable, item: Any, now: float) -> list[tuple[Hashable, Any, Any]]:
        if key in self._disp:
            return [(key, item, self._disp.pop(key))]
        if self.wait_s == 0:
            self.unpaired += 1
            return [(key, item, None)]
        self._heat[key] = (now, item)
        out = []
        while len(self._heat) > self.capacity:
            k, (_, old) = self._heat.popitem(last=False)
            self.unpaired += 1
            out.append((k, old, None))
        return out

    def add_disparity(self, key: Hashable, item: Any, now: float) -> list[tuple[Hashable, Any, Any]]:
        if key in self._heat:
            _, heat = self._heat.pop(key)
            return [(key, heat, item)]
        self._disp[key] = item
        while len(self._disp) > self.capacity:
            self._disp.popitem(last=False)
        return []

    def expire(self, now: float) -> list[tuple[Hashable, Any, Any]]:
        out = []
        while self._heat:
            k, (t, item) = next(iter(self._heat.items()))
            if now - t < self.wait_s:
                break
            del self._heat[k]
            self.unpaired += 1
            out.append((k, item, None))
        return out
