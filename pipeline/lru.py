"""A small thread-safe least-recently-used cache for values that are costly to build."""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any, Callable, Hashable


class LRU:
    """get(key, build, stamp) returns the cached value for key if it was built for the same stamp
    (e.g. the mtime of the file it came from), else build() - outside the lock, so a slow build does
    not hold up other keys - and keeps it, dropping the least recently used beyond `size`."""

    def __init__(self, size: int):
        self.size = int(size)
        self._items: OrderedDict[Hashable, tuple[Any, Any]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, build: Callable[[], Any], stamp: Any = None) -> Any:
        with self._lock:
            hit = self._items.get(key)
            if hit is not None and hit[0] == stamp:
                self._items.move_to_end(key)
                return hit[1]
        value = build()
        with self._lock:
            self._items[key] = (stamp, value)
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value
