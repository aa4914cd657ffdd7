"""Progress lines for the long steps of the command lines (building a data-set cache, scoring
the benchmark), written to stderr so that a command's own output stays clean."""

from __future__ import annotations

import sys
import time


class Progress:
    """``update(done, note)`` prints ``label: done/total (P %) note, T s`` at most every
    ``every_s`` seconds, and always for the last item; ``total`` is the number of items."""

    def __init__(self, label: str, total: int, every_s: float = 5.0, stream=None):
        self.label, self.total, self.every_s = label, max(int(total), 1), every_s
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.perf_counter()
        # The first line comes after every_s: a step quicker than that prints only its end.
        self.last = self.start

    def update(self, done: int, note: str = "") -> bool:
        """Report that ``done`` items are finished; returns whether a line was printed."""
        now = time.perf_counter()
        if done < self.total and now - self.last < self.every_s:
            return False
        self.last = now
        tail = f" {note}" if note else ""
        print(f"{self.label}: {done}/{self.total} ({100 * done / self.total:.0f} %){tail}, {now - self.start:.0f} s",
              file=self.stream, flush=True)
        return True

    def __call__(self, done: int, total: int, note: str = "") -> None:
        """The ``progress(done, total, note)`` callback form that the library's loops take."""
        self.total = max(int(total), 1)
        self.update(done, note)
