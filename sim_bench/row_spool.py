"""Rows of floats appended for as long as a run lasts: the newest in memory, the older ones
in an anonymous temporary file, so that a live twin filmed for minutes keeps its whole
ground truth without its memory growing."""

from __future__ import annotations

import tempfile

import numpy as np


class RowSpool:
    """Rows of ``width`` float64 values, oldest first.

    At most ``in_memory`` rows stay in memory: when the buffer is full and another row
    comes, its older half is written to a temporary file (deleted when the spool is
    cleared or collected), so memory holds the newest ``in_memory / 2`` to ``in_memory``
    rows. :meth:`rows` reads the file back with the rows in memory.
    """

    def __init__(self, width: int, in_memory: int = 1 << 16):
        if in_memory < 2:
            raise ValueError(f"in_memory={in_memory} rows: at least 2")
        self.width, self.in_memory = int(width), int(in_memory)
        self._buffer = np.empty((self.in_memory, self.width))
        self._used = 0
        self._file = None
        self._spilled = 0

    def __len__(self) -> int:
        return self._spilled + self._used

    def extend(self, rows: np.ndarray) -> None:
        """Append ``rows`` (n × width)."""
        rows = np.asarray(rows, dtype=float).reshape(-1, self.width)
        while rows.shape[0]:
            if self._used == self.in_memory:
                self._spill(self.in_memory // 2)
            take = min(rows.shape[0], self.in_memory - self._used)
            self._buffer[self._used:self._used + take] = rows[:take]
            self._used += take
            rows = rows[take:]

    def _spill(self, count: int) -> None:
        if self._file is None:
            self._file = tempfile.TemporaryFile(prefix="capsule-rig-rows-")
        self._file.seek(self._spilled * self.width * 8)
        self._file.write(memoryview(self._buffer[:count]).cast("B"))
        self._buffer[:self._used - count] = self._buffer[count:self._used]
        self._used -= count
        self._spilled += count

    def rows(self) -> np.ndarray:
        """Every row so far (a copy), oldest first."""
        newest = self._buffer[:self._used]
        if not self._spilled:
            return newest.copy()
        rows = np.empty((self._spilled + self._used, self.width))
        self._file.seek(0)
        wanted = self._spilled * self.width * 8
        if self._file.readinto(memoryview(rows[:self._spilled]).cast("B")) != wanted:
            raise OSError(f"the spool's file {self._file.name!r} holds fewer than its {self._spilled} rows")
        rows[self._spilled:] = newest
        return rows

    def clear(self) -> None:
        """Forget every row (the file too)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        self._spilled = 0
        self._used = 0
