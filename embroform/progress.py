"""Progress reporting and cancellation for long operations.

Every long loop in the pipeline takes a ``Progress`` callback and a
``CancelToken`` and calls ``token.check()`` between and inside its iterations.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Protocol

from .errors import Cancelled


class Progress(Protocol):
    def __call__(self, stage: str, fraction: float, message: str = "") -> None:
        """Report that ``stage`` is ``fraction`` (0..1) done."""


def no_progress(stage: str, fraction: float, message: str = "") -> None:
    """A progress callback that discards everything."""


class CancelToken:
    """A thread-safe flag that long loops poll.

    Parameters
    ----------
    check_fn : callable, optional
        An extra predicate polled by ``check()`` (for example one that asks the
        job database whether the job was cancelled). It is polled at most every
        ``interval`` calls so that hot loops stay cheap.
    """

    def __init__(self, check_fn: Callable[[], bool] | None = None, interval: int = 64) -> None:
        self._event = threading.Event()
        self._check_fn = check_fn
        self._interval = max(1, interval)
        self._calls = 0
        self.reason = ""

    def cancel(self, reason: str = "") -> None:
        self.reason = reason
        self._event.set()

    @property
    def cancelled(self) -> bool:
        if self._event.is_set():
            return True
        if self._check_fn is not None:
            self._calls += 1
            if self._calls % self._interval == 0 and self._check_fn():
                self._event.set()
        return self._event.is_set()

    def check(self) -> None:
        """Raise :class:`Cancelled` if cancellation was requested."""
        if self.cancelled:
            raise Cancelled(self.reason or "Cancelled by request.")


class _NeverCancelled(CancelToken):
    def cancel(self, reason: str = "") -> None:
        raise RuntimeError("NEVER is shared and cannot be cancelled; make a CancelToken() of your own")


NEVER: CancelToken = _NeverCancelled()
"""The default token of every long operation: never cancelled."""
