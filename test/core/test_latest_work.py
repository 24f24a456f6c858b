"""LatestWorker: the newest item wins, the rest are dropped and counted, nothing queues."""

import threading

from rcm_control.latest_work import LatestWorker


def test_a_busy_worker_handles_the_newest_item_and_counts_the_rest_dropped():
    gate = threading.Event()
    handled: list[int] = []

    def handle(i: int) -> None:
        gate.wait(5.0)  # the first item blocks until every other one has been submitted
        handled.append(i)

    w: LatestWorker[int] = LatestWorker(handle, "test")
    w.submit(0)
    assert w.wait_taken(5.0)  # item 0 taken, now blocked in handle
    replaced = [w.submit(i) for i in range(1, 51)]
    gate.set()
    assert w.wait_idle(5.0)
    w.close()
    assert handled == [0, 50]  # never a backlog: only the newest waited
    assert replaced == [False] + [True] * 49
    assert w.dropped == 49 and w.processed == 2


def test_close_stops_the_thread_and_later_items_are_not_handled():
    handled: list[int] = []
    w: LatestWorker[int] = LatestWorker(handled.append, "test")
    w.submit(1)
    assert w.wait_idle(5.0)
    w.close()
    w.submit(2)
    assert handled == [1] and not w._thread.is_alive()
