"""A bus that never leaves the process: a service object built on it runs its real callbacks and publishes into a
list. For benchmarks of a service's own work (``humanav bench chain``) and in-process tests.

:class:`LocalBus` has the parts of :class:`shared.bus.session.Bus` a service's ``setup`` uses: ``publisher``
(each ``put`` recorded in order as (key, message)), ``subscribe`` (the callback kept; :meth:`LocalBus.deliver`
calls it), ``queryable`` and ``watch_liveliness`` (accepted, never called).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class _LocalPublisher:
    def __init__(self, bus: LocalBus, key: str) -> None:
        self._bus, self._key = bus, key

    def put(self, msg: Any) -> None:
        with self._bus.lock:
            self._bus.out.append((self._key, msg))

    def undeclare(self) -> None:
        return None


class LocalBus:
    def __init__(self) -> None:
        self.out: list[tuple[str, Any]] = []
        self.subs: dict[str, Callable[[Any], None]] = {}
        self.lock = threading.Lock()

    def publisher(self, key: str, model: Any, **kw: Any) -> _LocalPublisher:
        return _LocalPublisher(self, key)

    def subscribe(self, key: str, model: Any, callback: Callable[[Any], None], **kw: Any) -> None:
        self.subs[key] = callback

    def deliver(self, key: str, msg: Any) -> None:
        """Hand ``msg`` to the callback subscribed to ``key`` (KeyError: nothing subscribed it)."""
        self.subs[key](msg)

    def queryable(self, *a: Any, **kw: Any) -> None:
        return None

    def watch_liveliness(self, *a: Any, **kw: Any) -> None:
        return None

    def keys_out(self) -> list[str]:
        with self.lock:
            return [k for k, _ in self.out]

    def last(self, key: str) -> Any:
        """The last message put on ``key`` (LookupError: none)."""
        with self.lock:
            for k, m in reversed(self.out):
                if k == key:
                    return m
        raise LookupError(f"nothing published on {key}")

    def clear(self) -> None:
        with self.lock:
            self.out.clear()
