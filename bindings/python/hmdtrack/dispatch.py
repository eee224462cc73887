# SPDX-License-Identifier: Apache-2.0
"""Results by callback from Python: `LiveTracker.on_result(callback)`.

The C++ tracker can call a function on its pipeline thread, but a Python callback there would need
the GIL on that thread, and every frame would then wait for whatever Python is doing. Instead one
Python thread of its own takes the results in order (`LiveTracker.next`, which waits with the GIL
released) and calls the callback with each: the pipeline never waits for Python, and a slow callback
shows up as results dropped from the tracker's result queue (`stats["results_dropped"]`), as a slow
poller would.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator

from ._core import LiveResult, LiveTracker


def results(tracker: LiveTracker, poll_s: float, stopping: threading.Event | None = None) -> Iterator[LiveResult]:
    """Every result of `tracker`, in order, until it has finished and none is left (or `stopping` is
    set), waiting up to `poll_s` at a time. After `finished` it looks once more: a last result may have
    come between a `next()` that timed out and `finished`."""
    while stopping is None or not stopping.is_set():
        result = tracker.next(poll_s)
        if result is None and tracker.finished:
            result = tracker.next(0.0)
            if result is None:
                return
        if result is not None:
            yield result


class ResultDispatcher:
    """Calls `callback(result)` for every result of `tracker`, in order, on a thread of its own, until
    the tracker finishes or `stop()`. An exception from the callback ends the dispatch; `join()` and
    `stop()` raise it in the caller's thread."""

    def __init__(self, tracker: LiveTracker, callback: Callable[[LiveResult], object], poll_s: float = 0.05):
        self._tracker, self._callback, self._poll_s = tracker, callback, poll_s
        self._stopping = threading.Event()
        self._error: BaseException | None = None
        self.delivered = 0
        self._thread = threading.Thread(target=self._run, name="hmdtrack-results", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            for result in results(self._tracker, self._poll_s, self._stopping):
                self._callback(result)
                self.delivered += 1
        except BaseException as e:  # handed to the caller's thread by join()
            self._error = e

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def join(self, timeout: float | None = None) -> bool:
        """Waits for the dispatch to end (the tracker finished); True if it has. Raises the callback's
        exception, if it raised one."""
        self._thread.join(timeout)
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        return not self._thread.is_alive()

    def stop(self) -> None:
        """Ends the dispatch after the callback in progress (the tracker keeps running)."""
        self._stopping.set()
        if threading.current_thread() is not self._thread:
            self.join()


def on_result(self: LiveTracker, callback: Callable[[LiveResult], object], poll_s: float = 0.05) -> ResultDispatcher:
    """Calls `callback(result)` for every result, in order, on a Python thread of its own (the results
    are taken as `next()` takes them, so do not poll `next()` as well; `latest()` still works).
    Returns the dispatcher: `join()` waits for the end of the stream, `stop()` ends the dispatch."""
    return ResultDispatcher(self, callback, poll_s)
