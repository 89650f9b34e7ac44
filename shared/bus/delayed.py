"""A publisher that puts each message a fixed time after it is handed over, from its own thread.

The control chain's processes publish what the next hop needs first and what everyone else reads a little
later, so the other subscribers' work (decoding, their own processing) does not compete for the CPU while
the chain is still running: the localiser's public ``pose`` goes out ``localiser.public_pose_delay_s`` after
the controller's ``pose/control`` copy (:class:`DelayedPublisher`). Messages keep their order; ``delay_s`` 0
puts at once, on the caller's thread.

The thread never blocks a zenoh callback (callbacks only enqueue); a put that raises is counted (``errors``) and
logged, and the next message goes out as usual; the thread stops with :meth:`DelayedPublisher.undeclare` (the
service's teardown), dropping what is still queued.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any, Generic, TypeVar

M = TypeVar("M")

log = logging.getLogger(__name__)

_STOP = object()


class DelayedPublisher(Generic[M]):
    """``put(msg)`` publishes ``msg`` on ``publisher`` ``delay_s`` seconds later (monotonic), in order."""

    def __init__(self, publisher: Any, delay_s: float, *, name: str = "delayed-publisher") -> None:
        if not delay_s >= 0.0:
            raise ValueError(f"delay_s must be ≥ 0, got {delay_s!r}")
        self.publisher = publisher
        self.delay_s = float(delay_s)
        self.name = name
        self.sent = 0
        self.errors = 0  # puts that raised (logged, the thread goes on)
        self._q: queue.SimpleQueue[tuple[float, Any]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.delay_s > 0.0:
            self._thread = threading.Thread(target=self._run, name=name, daemon=True)
            self._thread.start()

    def put(self, msg: M) -> None:
        if self._thread is None:
            self.publisher.put(msg)
            self.sent += 1
            return
        self._q.put((time.monotonic() + self.delay_s, msg))

    def _run(self) -> None:
        while True:
            due, msg = self._q.get()
            if msg is _STOP or self._stop.is_set():
                return
            left = due - time.monotonic()
            if left > 0.0 and self._stop.wait(left):
                return
            try:
                self.publisher.put(msg)
                self.sent += 1
            except Exception as exc:  # noqa: BLE001 - one failed put must not end the stream
                if self._stop.is_set():
                    return  # the session is closing
                self.errors += 1
                if self.errors == 1 or self.errors % 1000 == 0:
                    log.warning("%s: put failed (%d so far): %s: %s", self.name, self.errors, type(exc).__name__, exc)

    def undeclare(self) -> None:
        """Stop the thread (what is still queued is dropped) and undeclare the publisher."""
        if self._thread is not None:
            self._stop.set()
            self._q.put((0.0, _STOP))
            self._thread.join(1.0)
            self._thread = None
        undeclare = getattr(self.publisher, "undeclare", None)
        if undeclare is not None:
            undeclare()
