"""A one-line live progress display for long runs (redrawn in place on a terminal)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import TextIO

__all__ = ['ProgressLine']


def _duration(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f'{hours}h{minutes:02d}m' if hours else f'{minutes}m{secs:02d}s'


class ProgressLine:
    """Progress bar with rate, ETA and named figures.

    On a terminal the line is redrawn at most every ``interval`` seconds; elsewhere (logs, CI) a
    full line is printed every ``log_interval`` seconds instead.
    """

    def __init__(
        self,
        total: int,
        stream: TextIO,
        unit: str = 'steps',
        interval: float = 0.5,
        log_interval: float = 30.0,
    ) -> None:
        self.total = total
        self.stream = stream
        self.unit = unit
        self.terminal = stream.isatty()
        self.interval = interval if self.terminal else log_interval
        self._last = 0.0
        self._start_time = time.perf_counter()
        self._start_count = 0

    def restart(self, count: int) -> None:
        """Measure the rate from ``count`` on (after a resume)."""
        self._start_time = time.perf_counter()
        self._start_count = count

    def update(self, count: int, figures: Mapping[str, float], force: bool = False) -> None:
        """Redraw (or log) the line if enough time passed, or if ``force``."""
        now = time.perf_counter()
        if not force and now - self._last < self.interval:
            return
        self._last = now
        elapsed = max(now - self._start_time, 1e-9)
        rate = (count - self._start_count) / elapsed
        fraction = min(count / self.total, 1.0) if self.total else 1.0
        eta = (self.total - count) / rate if rate > 0 else float('inf')
        width = 20
        bar = '#' * int(fraction * width) + '.' * (width - int(fraction * width))
        parts = [
            f'[{bar}] {100 * fraction:5.1f}% {count:,}/{self.total:,} {self.unit}',
            f'{rate:,.0f} {self.unit}/s',
            *(f'{name} {value:.3g}' for name, value in figures.items()),
            f'ETA {_duration(eta) if eta != float("inf") else "?"}',
        ]
        line = ' | '.join(parts)
        if self.terminal:
            self.stream.write('\r\x1b[2K' + line)
        else:
            self.stream.write(line + '\n')
        self.stream.flush()

    def close(self) -> None:
        """End the redrawn line."""
        if self.terminal:
            self.stream.write('\n')
            self.stream.flush()
