"""What a listener on a link receives: a :class:`Match` to wait for, and the
per-listener inbox of one vehicle's messages (used by :mod:`.transport`)."""

from __future__ import annotations

import copy
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

from ..errors import LinkError

__all__ = ["fresh", "Match"]


def fresh(error: BaseException) -> BaseException:
    """A copy of ``error`` to raise in one more thread (an exception instance
    raised in several threads would share and grow one traceback)."""
    try:
        new = copy.copy(error)
    except Exception:  # pragma: no cover - an exception that cannot be copied
        return LinkError(str(error))
    new.__traceback__ = None
    return new


@dataclass(frozen=True)
class Match:
    """What :meth:`Vehicle.recv` waits for: a message of one of ``types``
    for which ``where`` (if given) is true; ``what`` describes it in errors."""

    types: tuple[str, ...]
    where: Callable[[Any], bool] | None = None
    what: str = ""

    def __call__(self, msg) -> bool:
        return msg.get_type() in self.types and (self.where is None or bool(self.where(msg)))

    def describe(self) -> str:
        return self.what or " or ".join(self.types)


class _Inbox:
    """Messages from one vehicle, in arrival order, for one listener."""

    def __init__(self, sysid: int, compid: int | None, maxlen: int = 2000):
        self.sysid = sysid
        self.compid = compid
        self._q: deque = deque(maxlen=maxlen)
        self._cv = threading.Condition()
        self.error: LinkError | None = None

    def offer(self, msg) -> None:
        with self._cv:
            self._q.append((time.monotonic(), msg))
            self._cv.notify_all()

    def fail(self, error: LinkError) -> None:
        with self._cv:
            self.error = error
            self._cv.notify_all()

    def drain(self) -> int:
        with self._cv:
            n = len(self._q)
            self._q.clear()
            return n

    def wait_failure(self, deadline: float) -> None:
        """Sleep until ``deadline`` (monotonic), or raise at once if the link fails."""
        with self._cv:
            while self.error is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                self._cv.wait(left)
            raise fresh(self.error)

    def get(self, match: Match, deadline: float):
        """The first matching message before ``deadline`` (monotonic) with
        its arrival time, or None; earlier messages that do not match are
        dropped."""
        with self._cv:
            while True:
                while self._q:
                    t, msg = self._q.popleft()
                    if match(msg):
                        return t, msg
                if self.error is not None:
                    raise fresh(self.error)
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)
