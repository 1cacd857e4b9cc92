"""The most recent samples of the bus in contiguous arrays: the estimator's window, taken
at every change test without rebuilding it sample by sample. ROS-free.
"""
from __future__ import annotations

import numpy as np


class SampleWindow:
    """The last ``size`` samples (stamp, residual, columns, offsets) in arrays of twice that
    many rows, shifted down when full: appending costs a copy of one sample, amortised."""

    def __init__(self, size: int, n_channels: int, n_columns: int, n_offsets: int):
        self.size = size
        capacity = 2 * size
        self._stamps = np.empty(capacity)
        self._residuals = np.empty((capacity, n_channels))
        self._columns = np.empty((capacity, n_channels, n_columns))
        self._offsets = np.empty((capacity, n_channels, n_offsets))
        self._has_offsets = np.empty(capacity, dtype=bool)
        self._end = 0
        self._count = 0

    def __len__(self) -> int:
        return self._count

    @property
    def last_stamp(self) -> float | None:
        return float(self._stamps[self._end - 1]) if self._count else None

    def append(self, stamp_s: float, residual: np.ndarray, columns: np.ndarray,
               offsets: np.ndarray | None) -> None:
        if self._end == len(self._stamps):
            keep = slice(self._end - self.size + 1, self._end)
            for array in (self._stamps, self._residuals, self._columns, self._offsets,
                          self._has_offsets):
                array[:self.size - 1] = array[keep]
            self._end = self.size - 1
        k = self._end
        self._stamps[k], self._residuals[k], self._columns[k] = stamp_s, residual, columns
        self._has_offsets[k] = offsets is not None
        if offsets is not None:
            self._offsets[k] = offsets
        self._end += 1
        self._count = min(self._count + 1, self.size)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Copies of the window's stamps (N,), residuals (N, channels), columns
        (N, channels, columns) and offsets (N, channels, offsets), None unless every
        sample has them."""
        rows = slice(self._end - self._count, self._end)
        offsets = self._offsets[rows].copy() if self._has_offsets[rows].all() else None
        return (self._stamps[rows].copy(), self._residuals[rows].copy(),
                self._columns[rows].copy(), offsets)
