"""The consecutive stream the live refit calibrates: every sample received, in arrival order, with its time stamp.

The refit hands these rows to ``run_calibration`` as one Recording, so that live's verdict and stated error are
``calibrate``'s on the same samples: its residual-structure term averages 1-s windows of consecutive samples (100
rows where there are no time stamps), its correlation term reads neighbouring residuals and its lag measurement the
gyro between consecutive samples, none of which a buffer thinned over the sphere keeps (a referee's replay of the
tuning recording broad_01, --axes flu: the refit of the 1,500 thinned samples, without time stamps, accepted a full
fit at 0.76 deg where calibrate refuses it at 2.67 deg). The thinned buffer (``buffer``) is what the page draws.

Bounded: the newest STREAM_KEEP samples (a ring); a longer stream is calibrated on those, which is calibrate's verdict
on those samples, and the session says so.
"""

from __future__ import annotations

import numpy as np

from .lines import Samples

#: consecutive samples the refit calibrates at most (33 min at 100 Hz; 16 MB): every recording of
#: ../shared/data (under 25,000 rows) is calibrated whole. A refit of 200,000 rows is calibrate's on a recording
#: above ``pipeline.represent.REPRESENTATIVE_ABOVE`` (judged on a 25,000-row sample, the chosen model on all rows)
STREAM_KEEP = 200_000


class Stream:
    """A ring of the newest ``keep`` samples: magnetometer (input units), accelerometer (m/s^2), gyro (rad/s) and
    time (s; NaN where the source gave none), with the count of samples received."""

    def __init__(self, keep: int = STREAM_KEEP) -> None:
        if keep < 1:
            raise ValueError(f"the live stream keeps at least 1 sample, not {keep}")
        self.keep = int(keep)
        self._table = np.empty((0, 10))
        self._start = 0      # ring position of the oldest kept row
        self.n = 0           # rows kept
        self.received = 0    # rows received since the last clear
        self.version = 0     # changes whenever a row arrives

    def clear(self) -> None:
        Stream.__init__(self, self.keep)

    def append(self, batch: Samples) -> None:
        k = len(batch)
        if k == 0:
            return
        rows = np.empty((k, 10))
        rows[:, 0:3], rows[:, 3:6], rows[:, 6:9] = batch.mag, batch.accel_mps2, batch.gyro_rad_s
        rows[:, 9] = np.nan if batch.t_s is None else batch.t_s
        rows = rows[-self.keep:]
        m = rows.shape[0]
        self.received += k
        self.version += 1
        cap = self._table.shape[0]
        if cap < self.keep and self.n + m > cap:   # not yet at its final size (never wrapped): grow, doubling
            grown = np.empty((min(self.keep, max(2 * cap, self.n + m, 1024)), 10))
            grown[:self.n] = self._table[:self.n]
            self._table, cap = grown, grown.shape[0]
        self._put((self._start + self.n) % cap, rows)
        overflow = max(0, self.n + m - cap)    # the oldest rows overwritten (only once the ring is full)
        self.n = min(cap, self.n + m)
        self._start = (self._start + overflow) % cap

    def _put(self, at: int, rows: np.ndarray) -> None:
        first = min(rows.shape[0], self._table.shape[0] - at)
        self._table[at:at + first] = rows[:first]
        if first < rows.shape[0]:
            self._table[:rows.shape[0] - first] = rows[first:]

    def rows(self) -> np.ndarray:
        """A copy of the kept rows, oldest first (N, 10)."""
        idx = (self._start + np.arange(self.n)) % max(self._table.shape[0], 1)
        return self._table[idx] if self.n else np.empty((0, 10))

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """(mag, accel, gyro, t_s) of the kept rows in arrival order; t_s None where no row carries a time."""
        table = self.rows()   # already a copy: each column block is copied once more, contiguous
        t = np.ascontiguousarray(table[:, 9])
        return (np.ascontiguousarray(table[:, 0:3]), np.ascontiguousarray(table[:, 3:6]),
                np.ascontiguousarray(table[:, 6:9]), t if np.isfinite(t).any() else None)


__all__ = ["STREAM_KEEP", "Stream"]
