"""A validity function that records every state it is asked about, for tests that count checks."""

from __future__ import annotations


class Recorder:
    """Wraps ``is_valid``; ``seen`` lists the states checked, in order."""

    def __init__(self, is_valid):
        self.is_valid, self.seen = is_valid, []

    def __call__(self, q):
        self.seen.append(tuple(q))
        return self.is_valid(q)
