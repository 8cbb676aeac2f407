"""A bounded buffer of samples spread over the sphere: what the live page draws, so that an hour of streaming costs
the page no more than a minute.

Like ArduPilot's ``CompassCalibrator::accept_sample``, a new sample is kept only if it lies farther from every kept
sample than the spacing of ``capacity`` points spread evenly over a sphere of the current radius (ArduPilot's
formula for a geodesic of 2N - 4 faces). Unlike ArduPilot, which stops at its buffer size, a full buffer keeps
taking samples: each one that is accepted replaces the oldest sample of the most crowded of the ~100 coverage
cells (``compasscal.quality.figures``), so the buffer stays spread out and follows a sensor whose surroundings change.
The refit does not read this buffer: it calibrates the consecutive stream (``stream``), as calibrate reads a
recording -- thinned samples are not consecutive, and calibrate's residual-structure and correlation terms read
neighbouring samples.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from ..quality import figures as quality
from .lines import Samples

#: samples kept by default: ~15 per coverage cell
DEFAULT_CAPACITY = 1500
#: the fewest samples a buffer holds: below this the picture has too few points for the ~100 coverage cells
MIN_CAPACITY = 50
#: the most: the page receives them all twice a second (20,000 x 6 numbers, ~1 MB of JSON); beyond this the page
#: stalls, and a typo (1e9 rows x 80 bytes = 80 GB) would exhaust the memory before the first sample
MAX_CAPACITY = 20_000
#: samples compared with the kept ones at a time
OFFER_CHUNK = 256


def min_spacing(radius: float, capacity: int) -> float:
    """ArduPilot's minimum distance between accepted samples for ``capacity`` samples on a sphere of ``radius``."""
    faces = 2 * capacity - 4
    a = 4.0 * math.pi / (3.0 * faces) + math.pi / 3.0
    theta = 0.5 * math.acos(math.cos(a) / (1.0 - math.cos(a)))
    return radius * 2.0 * math.sin(theta / 2.0)


class ThinnedBuffer:
    """Fixed arrays of ``capacity`` rows: raw magnetometer, accelerometer (m/s^2), gyro (rad/s), arrival number."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if not MIN_CAPACITY <= capacity <= MAX_CAPACITY:
            raise ValueError(f"the live buffer holds {MIN_CAPACITY}-{MAX_CAPACITY} samples, not {capacity}")
        self.capacity = int(capacity)
        self.mag = np.full((capacity, 3), np.nan)
        self.accel = np.full((capacity, 3), np.nan)
        self.gyro = np.full((capacity, 3), np.nan)
        self.order = np.full(capacity, -1, dtype=np.int64)
        self.n = 0
        self.offered = 0
        self.accepted = 0
        self.replaced = 0
        self.version = 0  # changes whenever the kept samples change

    def clear(self) -> None:
        ThinnedBuffer.__init__(self, self.capacity)

    def offer(self, batch: Samples, centre: np.ndarray | None, radius: float | None) -> int:
        """Keep the samples of ``batch`` that are far enough from the kept ones; return how many were kept.

        ``centre``/``radius``: the current estimate of the raw sphere (None before any): they set the spacing and
        the coverage cells of the eviction rule. A large batch (a replay catching up) is taken in chunks, so the
        distance matrices stay small (OFFER_CHUNK x capacity).
        """
        kept = 0
        for start in range(0, len(batch), OFFER_CHUNK):
            rows = slice(start, start + OFFER_CHUNK)
            kept += self._offer(Samples(batch.mag[rows], batch.accel_mps2[rows], batch.gyro_rad_s[rows],
                                        batch.units), centre, radius)
        return kept

    def _offer(self, batch: Samples, centre: np.ndarray | None, radius: float | None) -> int:
        mag = batch.mag
        ok = np.isfinite(mag).all(axis=1)
        index = np.flatnonzero(ok)
        self.offered += int(ok.sum())
        if index.size == 0:
            return 0
        spacing = min_spacing(radius, self.capacity) if radius and np.isfinite(radius) else 0.0
        if self.n and spacing > 0:
            # vectorised: distance of every new sample to its nearest kept one
            nearest, _ = cKDTree(self.mag[:self.n]).query(mag[index], k=1, distance_upper_bound=spacing)
            index = index[~np.isfinite(nearest)]  # nothing kept within the spacing
        if index.size == 0:
            return 0
        chosen = _greedy_spread(mag[index], spacing)  # new samples must also be apart from each other
        index = index[chosen][:self.capacity]
        new = mag[index]
        evict = max(0, self.n + index.size - self.capacity)
        free = list(range(self.n, self.n + index.size - evict))
        if evict:
            free += self._evict(new[index.size - evict:], centre)
        self.n += index.size - evict
        slots = np.asarray(free, dtype=np.int64)
        self.mag[slots] = new
        self.accel[slots] = batch.accel_mps2[index]
        self.gyro[slots] = batch.gyro_rad_s[index]
        self.order[slots] = self.accepted + np.arange(index.size)
        self.accepted += index.size
        self.replaced += evict
        self.version += 1
        return int(index.size)

    def _evict(self, incoming: np.ndarray, centre: np.ndarray | None) -> list[int]:
        """Slots to overwrite: for each incoming sample the oldest one of the most crowded coverage cell (cells
        of the kept samples computed once per batch, then counted as the incoming ones take their places)."""
        middle = np.nanmedian(self.mag, axis=0) if centre is None else centre
        cells = quality.cell_index(self.mag - middle)
        counts = np.bincount(cells[cells >= 0], minlength=quality.COVERAGE_CELLS)
        incoming_cells = quality.cell_index(incoming - middle)
        slots = []
        for cell in incoming_cells:  # only the accepted samples of a full buffer
            for crowded in np.argsort(-counts, kind="stable"):
                members = np.flatnonzero(cells == crowded)
                if members.size:
                    break
            slot = int(members[np.argmin(self.order[members])])
            slots.append(slot)
            cells[slot] = -2  # taken: not chosen twice in one batch
            counts[crowded] -= 1
            if cell >= 0:
                counts[cell] += 1
        return slots

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the kept samples in arrival order: (mag, accel, gyro)."""
        rows = np.argsort(self.order[:self.n], kind="stable")
        return self.mag[rows].copy(), self.accel[rows].copy(), self.gyro[rows].copy()


def _sq_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # cdist, not the |a|^2 + |b|^2 - 2ab expansion: exact, and no BLAS threads spinning up for a tiny product
    return cdist(a, b, "sqeuclidean")


def _greedy_spread(points: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of a subset of ``points`` whose pairwise distances exceed ``spacing``, earliest first."""
    if spacing <= 0 or points.shape[0] < 2:
        return np.arange(points.shape[0])
    close = _sq_distances(points, points) <= spacing * spacing
    keep = np.ones(points.shape[0], dtype=bool)
    for i in range(points.shape[0]):  # over candidates only: already far from the kept ones, so few
        if keep[i]:
            after = close[i].copy()
            after[:i + 1] = False
            keep &= ~after
    return np.flatnonzero(keep)
