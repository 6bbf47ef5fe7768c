"""Cooperative stopping for the planner's long loops outside the NLP solver.

Phase 1 (`rtplan.path`) and the dense check (`rtplan.verify`) take a `should_stop` callable and
ask it between chunks of their work: it returns None to go on, or a reason such as "cancelled"
or "time budget of 60 s exhausted", and `check` then raises `Stopped` naming where it happened.
The runner turns `Stopped` into a "failed" result, so a cancel or an exhausted budget ends a run
in Phase 1 or the dense check as promptly as it does inside a solve.
"""
from __future__ import annotations

from typing import Callable

ShouldStop = Callable[[], "str | None"]


class Stopped(Exception):
    """Raised when `should_stop` gave a reason; str() is e.g. "cancelled in phase 1 (path)"."""


def check(should_stop: ShouldStop | None, where: str) -> None:
    """Raise `Stopped` when `should_stop` (if any) asks to stop."""
    if should_stop is None:
        return
    why = should_stop()
    if why:
        raise Stopped(f"{why} in {where}")
