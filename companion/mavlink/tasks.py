"""asyncio helpers shared by the companion's MAVLink tasks: cancel-and-reap, error counts by kind."""
from __future__ import annotations

import asyncio
from collections import Counter


async def cancel_and_reap(*tasks: asyncio.Task | None) -> None:
    """Cancel ``tasks`` and wait until every one has finished, retrieving its exception.

    A task is cancelled again while it still runs: Python 3.11's ``asyncio.wait_for`` can
    swallow a cancellation that coincides with its inner wait finishing (CPython gh-86296),
    which would otherwise leave a ``while True`` task (a control loop) running for ever.
    """
    pending = {t for t in tasks if t is not None}
    while pending:
        for t in pending:
            t.cancel()
        done, pending = await asyncio.wait(pending, timeout=0.05)
        for t in done:
            if not t.cancelled():
                t.exception()           # retrieved: no "exception was never retrieved" warning


class ErrorCounts:
    """Errors a task survived, counted by where and what: ``{"telemetry:ValueError": 2}``.

    Every ``except Exception`` that carries on records here, so a bug shows up in the
    status line and in ``metrics.json`` (``errors_*`` keys) instead of only as a later
    symptom ("link lost").
    """

    def __init__(self, counts: dict[str, int] | None = None) -> None:
        #: ``counts`` may be another object's table (the transport shares its ``LinkStats.errors``)
        self.counts: dict[str, int] = Counter() if counts is None else counts
        self.last: dict[str, str] = {}

    def record(self, where: str, exc: BaseException) -> None:
        key = f"{where}:{type(exc).__name__}"
        self.counts[key] = self.counts.get(key, 0) + 1
        self.last[key] = str(exc)[:200]

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_metrics(self) -> dict[str, int]:
        """``errors_total`` and one ``errors_WHERE_KIND`` per kind seen."""
        out = {"errors_total": self.total}
        out.update({f"errors_{k.replace(':', '_')}": v for k, v in sorted(self.counts.items())})
        return out

    def summary(self) -> str:
        """For the status line: ``"err 3"`` (empty when there were none)."""
        return f"err {self.total}" if self.counts else ""
