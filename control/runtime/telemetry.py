"""The telemetry ring: a preallocated, single-writer buffer readers copy from.

The loop writes one row per tick and then advances ``count``; a reader copies the
rows it wants and then checks that the writer has not overwritten them meanwhile
(a sequence-lock in spirit: under the GIL an int assignment is atomic, so ``count``
is never seen half-written). Readers never block the writer.
"""

from __future__ import annotations

import numpy as np

from control.runtime.api import TELEMETRY_COLUMNS

__all__ = ["COLUMN_SLICES", "ROW_WIDTH", "TelemetryRing"]


def _slices(columns: dict[str, int]) -> dict[str, slice]:
    out: dict[str, slice] = {}
    start = 0
    for name, width in columns.items():
        out[name] = slice(start, start + width)
        start += width
    return out


#: Where each telemetry column sits in a row.
COLUMN_SLICES: dict[str, slice] = _slices(TELEMETRY_COLUMNS)
#: Floats per row.
ROW_WIDTH: int = sum(TELEMETRY_COLUMNS.values())


class TelemetryRing:
    """A ring of ``capacity`` rows of ``ROW_WIDTH`` float64, written once per tick.

    Parameters
    ----------
    capacity
        Rows kept; at 1 kHz the default holds 20 s.
    """

    def __init__(self, capacity: int = 20_000, buffer=None) -> None:
        if capacity < 2:
            raise ValueError("capacity must be at least 2 rows")
        self.capacity = capacity
        if buffer is None:
            buffer = bytearray(self.nbytes(capacity))
            fresh = True
        else:
            fresh = False
        # One block: the writer's position (int64), then the rows. In shared memory the
        # loop's process writes and another process reads: on x86 stores become visible
        # in order, so a reader that sees the new count sees the row written before it.
        self._count = np.frombuffer(buffer, dtype=np.int64, count=1)
        self._rows = np.frombuffer(buffer, dtype=np.float64, offset=8,
                                   count=capacity * ROW_WIDTH).reshape(capacity, ROW_WIDTH)
        if fresh:
            self._rows[:] = np.nan
            self._count[0] = 0

    @staticmethod
    def nbytes(capacity: int) -> int:
        """Bytes a ring of ``capacity`` rows needs (for a shared-memory block)."""
        return 8 + 8 * capacity * ROW_WIDTH

    @property
    def count(self) -> int:
        """Rows ever written (the writer's position)."""
        return int(self._count[0])

    def row(self) -> np.ndarray:
        """The row the writer fills next (a view; call :meth:`commit` when done)."""
        return self._rows[self._count[0] % self.capacity]

    def commit(self) -> None:
        """Publish the row filled through :meth:`row`."""
        self._count[0] += 1

    def latest(self, n: int) -> np.ndarray:
        """A copy of the newest ``n`` rows (fewer if fewer were written), oldest first."""
        end = self.count
        n = min(n, end, self.capacity)
        start = end - n
        idx = np.arange(start, end) % self.capacity
        rows = self._rows[idx]  # fancy indexing copies
        # Re-read the writer's position: rows it reached while we copied are not ours, and
        # the slot it is filling now (the oldest once the ring has wrapped) never was.
        overwritten = self.count + 1 - self.capacity - start
        if overwritten > 0:  # the writer lapped us while we copied
            rows = rows[overwritten:]
        return rows

    def since(self, t_s: float) -> dict[str, np.ndarray]:
        """Rows with time greater than ``t_s``, as columns (see ``TELEMETRY_COLUMNS``)."""
        rows = self.latest(self.capacity)
        t = rows[:, COLUMN_SLICES["t_s"].start]
        rows = rows[t > t_s]
        return self.columns(rows)

    @staticmethod
    def columns(rows: np.ndarray) -> dict[str, np.ndarray]:
        """Split rows into named columns; width-1 columns come out flat."""
        out: dict[str, np.ndarray] = {}
        for name, sl in COLUMN_SLICES.items():
            col = rows[:, sl]
            out[name] = col[:, 0].copy() if col.shape[1] == 1 else col.copy()
        return out
