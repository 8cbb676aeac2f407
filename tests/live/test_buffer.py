"""The thinned buffer: bounded, spread over the sphere (ArduPilot's spacing), kept in arrival order."""

from __future__ import annotations

import math

import numpy as np

from compasscal.quality import figures as quality
from compasscal.live.buffer import ThinnedBuffer, min_spacing
from compasscal.live.lines import Samples


def batch(mag):
    nan = np.full_like(mag, np.nan)
    return Samples(mag, nan, nan.copy(), "uT")


def test_spacing_is_ardupilots():
    # ArduPilot CompassCalibrator, 300 samples: theta from a geodesic of 2N - 4 faces
    faces = 2 * 300 - 4
    a = 4 * math.pi / (3 * faces) + math.pi / 3
    theta = 0.5 * math.acos(math.cos(a) / (1 - math.cos(a)))
    assert math.isclose(min_spacing(50.0, 300), 50.0 * 2 * math.sin(theta / 2))
    assert 0.10 < min_spacing(1.0, 300) < 0.12  # about a tenth of the radius for 300 samples


def test_an_hour_of_samples_stays_bounded_and_spread(rng):
    buf = ThinnedBuffer(300)
    centre, radius = np.array([10.0, -5.0, 3.0]), 50.0
    # an hour at 100 Hz, most of it in one orientation (the sensor lying on the bench)
    for k in range(360):
        n = 1000
        d = rng.normal(size=(n, 3))
        if k % 10:
            d = d * 0.02 + np.array([0, 0, 1.0])  # one direction, noisy
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        buf.offer(batch(centre + radius * d + rng.normal(scale=0.3, size=(n, 3))), centre, radius)
    assert buf.n == 300 and buf.mag.shape == (300, 3)
    counts = quality.cell_counts(buf.mag[:buf.n] - centre)
    assert np.mean(counts > 0) > 0.95  # the whole sphere, not the bench direction
    assert counts.max() <= 3 * 300 / 100  # no cell hoards the buffer
    mag, _, _ = buf.snapshot()
    assert np.isfinite(mag).all() and buf.replaced > 0
    order = np.sort(buf.order[:buf.n])
    assert np.all(np.diff(order) > 0)


def test_close_samples_are_not_kept():
    buf = ThinnedBuffer(100)
    spacing = min_spacing(50.0, 100)
    first = np.array([[50.0, 0, 0]])
    assert buf.offer(batch(first), np.zeros(3), 50.0) == 1
    near = first + [[0, spacing * 0.5, 0]]
    far = first + [[0, spacing * 1.5, 0]]
    assert buf.offer(batch(near), np.zeros(3), 50.0) == 0
    assert buf.offer(batch(np.vstack([far, far + 1e-3])), np.zeros(3), 50.0) == 1  # also apart from each other
    assert buf.offer(batch(np.array([[np.nan, 0, 0]])), np.zeros(3), 50.0) == 0
