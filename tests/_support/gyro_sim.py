"""Simulated recordings for the gyro-against-magnetometer tests, with the field as the true calibration gives it
(tests/heading/test_conventions.py, tests/pipeline/test_gyro_refusal_frames.py, test_kinematic_agreement.py)."""

from __future__ import annotations

import numpy as np

from compasscal.simulation import simulate

#: mx and my swapped: a mirror (det -1), which no calibration undoes
SWAP_XY = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def hand_held(n: int = 3000, seed: int = 0, **kw):
    """(simulation, recording, true body field): a hand-held recording (a full sphere unless ``motion`` says
    otherwise) with noise, and its readings with the true offset and distortion removed."""
    kw.setdefault("motion", "sphere")
    sim = simulate(n, seed=seed, **kw)
    rec, truth = sim.recording, sim.truth
    return sim, rec, (rec.mag - truth.offset) @ np.linalg.inv(truth.distortion).T
