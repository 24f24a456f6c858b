"""A worker thread that processes only the newest submitted item (newest pair wins).

A node whose work per message takes longer than the message period (the tracker per stereo
pair) hands each item to :class:`LatestWorker` and returns at once, so its other subscriptions
(joint states, camera_info) keep being served. An item submitted while another one still waits
replaces it and counts as dropped: the work never queues up and never lags the input.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class LatestWorker(Generic[T]):
    """Runs ``handle(item)`` in one daemon thread for the newest item submitted."""

    def __init__(self, handle: Callable[[T], None], name: str) -> None:
        self._handle = handle
        self._cond = threading.Condition()
        self._item: T | None = None
        self._has_item = False
        self._stop = False
        self._busy = False
        #: items replaced before they were processed
        self.dropped = 0
        #: items handled
        self.processed = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, item: T) -> bool:
        """Queue ``item`` as the next one to handle; True if it replaced a waiting item."""
        with self._cond:
            replaced = self._has_item
            self.dropped += replaced
            self._item, self._has_item = item, True
            self._cond.notify()
        return replaced

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._has_item and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                item, self._item, self._has_item = self._item, None, False
                self._busy = True
                self._cond.notify_all()
            try:
                self._handle(item)  # type: ignore[arg-type]
            finally:
                with self._cond:
                    self._busy = False
                    self.processed += 1
                    self._cond.notify_all()

    def wait_taken(self, timeout_s: float) -> bool:
        """Block until no item waits (the last one is being or has been handled)."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._has_item, timeout_s)

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until no item waits and none is being handled; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._has_item and not self._busy, timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop after the item being handled (a waiting one is dropped); join the thread."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout_s)
