"""A stand-in for a module's ``time``: ``perf_counter`` moves only when the test moves it, so a
budget in seconds becomes a number of checks or candidates and no test races the machine."""

from __future__ import annotations

import time


class FakeClock:
    """``now`` is what ``perf_counter`` says; ``tick`` adds ``step`` (set it per check or per
    candidate, or move ``now`` by hand); every other attribute is the real ``time`` module's."""

    def __init__(self, step: float = 0.0) -> None:
        self.now = 0.0
        self.step = step

    def tick(self) -> None:
        self.now += self.step

    def perf_counter(self) -> float:
        return self.now

    def __getattr__(self, name):
        return getattr(time, name)
