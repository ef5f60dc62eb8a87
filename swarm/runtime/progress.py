"""A minimal progress bar on stderr, shown only once a run has lasted more than a second."""

from __future__ import annotations

import sys
import time


class Progress:
    """Context manager; call :meth:`update` with (done, total). ``eta``: also show the count
    done and the time left, from the mean rate so far (a sweep's runs)."""

    def __init__(
        self, total: int, *, enabled: bool = True, delay_s: float = 1.0, eta: bool = False
    ) -> None:
        self.total = max(int(total), 1)
        self.enabled = enabled
        self.eta = eta
        self.delay_s = delay_s
        self._t0 = time.monotonic()
        self._last = 0.0
        self._shown = False

    def __enter__(self) -> Progress:
        self._t0 = time.monotonic()
        return self

    def update(self, done: int, total: int | None = None) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._t0 < self.delay_s or (now - self._last < 0.1 and done < self.total):
            return
        self._last = now
        total = total or self.total
        frac = min(done / total, 1.0)
        bar = "#" * int(30 * frac)
        line = f"\r[{bar:<30}] {100 * frac:5.1f}%  {now - self._t0:6.1f} s"
        if self.eta:
            line += f"  {done}/{total}"
            if done:
                line += f"  ETA {(now - self._t0) * (total - done) / done:6.0f} s"
        sys.stderr.write(line)
        sys.stderr.flush()
        self._shown = True

    def __exit__(self, *exc: object) -> None:
        if self._shown:
            sys.stderr.write("\n")
            sys.stderr.flush()
