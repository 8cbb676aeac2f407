"""The within-sample sums (compasscal_rt.h, cc_buffer.c): what averaging readings into a kept sample hides. Every
merge of a visit (consecutive readings into one sample) into a sample that already held readings adds its mean
difference d from the sample's mean with weight a = n k / (n + k), at the sample's position z = mean - within_ref;
the fit evaluates sum a (y^T M d)^2 / F^4 from sum a s s^T, sum a s d^T and sum a d d^T (s = sym(z d^T)).

Checked against a float64 mirror of the same visits (a stream whose visits the test lays out: 80 directions far
apart, each visited three times, the field's strength changed between the rounds, a few readings a visit jittered
well within the spacing, so no reading can join another sample and the buffer never fills):

* the sums: each is a sum of ``merges`` products; the float32 reading, the running mean it is taken from and the
  visit's sum round d by at most (k + 2) u max|m| / |d| relative (k readings a visit, each difference taken at the
  scale of the readings, |m|), z by u max|m| / |z|; a product of two such factors by twice the sum, the
  accumulation by merges u. Each sum then lies within that relative error of the Cauchy-Schwarz scale
  sqrt(sum a p^2 sum a q^2) of its two factors p, q, which bounds the sum of its terms' magnitudes.
* the fit's figure: within_structure is (sum a (y^T M d)^2 / F^4 - nu merges) / readings, with the device's o, W
  and noise floor, as the mirror computes it per merge; the expansion over z = y + q (|q| <= |y| + |z|) loses at
  most (|z| + |q|)^2 / |y|^2 <= 16 times the sums' error (|z| <= 2 |y| here: within_ref is a reading).
"""

from __future__ import annotations

import numpy as np

from cc_harness import U32, f32
from test_runtime_disturbance import SYM, within_sum
from test_runtime_fit import run_stream

F = 50.0
OFFSET = np.array([5.0, -3.0, 2.0])
ROUND_DELTA_UT = (0.0, 0.6, -0.4)   # the field's strength in each round, added to F: a field that changed in time
SIGMA = 0.2                         # the readings' jitter per axis (uT)


def _directions(n: int) -> np.ndarray:
    t = np.arange(n) + 0.5
    z = 1.0 - 2.0 * t / n
    phi = np.pi * (1.0 + 5 ** 0.5) * t
    r = np.sqrt(1.0 - z ** 2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)


def _stream(seed: int) -> tuple[np.ndarray, list[tuple[int, slice]]]:
    """The readings (float32 values) and the visits: (direction, rows)."""
    rng = np.random.default_rng(seed)
    u = _directions(80)
    rows, visits = [], []
    for delta in ROUND_DELTA_UT:
        for j in range(len(u)):
            k = int(rng.integers(1, 6))
            jitter = rng.normal(0.0, SIGMA, (k, 3))   # 1.5 uT at most in practice, the spacing is 5.5 uT
            visits.append((j, slice(len(rows), len(rows) + k)))
            rows.extend(OFFSET + (F + delta) * u[j] + jitter)
    return f32(rows), visits


def _mirror(mag: np.ndarray, visits: list[tuple[int, slice]]) -> dict:
    """The sums in float64 from the visits as laid out; each merge's (a, position after the merge, d, k, z) and
    (a, the strength's change D between the visit and the sample's mean before it)."""
    ref = mag[0]
    mean: dict[int, np.ndarray] = {}
    count: dict[int, int] = {}
    ss, sd, dd, merges = np.zeros((6, 6)), np.zeros((6, 3)), np.zeros(6), []
    strength: dict[int, float] = {}
    changes = []
    for i, (j, rows) in enumerate(visits):
        m = mag[rows]
        k, v = len(m), m.mean(0)
        n = count.get(j, 0)
        delta = ROUND_DELTA_UT[i // 80]
        if n == 0:
            mean[j], count[j], strength[j] = v, k, delta
            continue
        d = v - mean[j]
        a = n * k / (n + k)
        changes.append((a, delta - strength[j]))
        strength[j] = (n * strength[j] + k * delta) / (n + k)
        mean[j] = (n * mean[j] + k * v) / (n + k)
        count[j] = n + k
        z = mean[j] - ref
        s = np.array([z[r] * d[l] + (z[l] * d[r] if r != l else 0.0) for r, l in SYM])
        ss += a * np.outer(s, s)
        sd += a * np.outer(s, d)
        dd += a * np.array([d[r] * d[l] for r, l in SYM])
        merges.append((a, mean[j], d, k, z))
    return {"ref": ref, "ss": ss[np.triu_indices(6)], "ss_full": ss, "sd": sd, "dd": dd, "merges": merges,
            "strength_changes": changes}


def test_within_sums_and_figure_as_the_mirror_of_the_visits(runner):
    for seed in range(2):
        mag, visits = _stream(seed)
        res = run_stream(runner, mag)
        mirror = _mirror(mag, visits)
        assert res["count"] == 80 and res["seen"] == len(mag) and res["state"] in ("good", "refused"), res["status"]
        assert res["within_merges"] == len(mirror["merges"])
        np.testing.assert_array_equal(res["within_ref"], mirror["ref"])
        top = float(np.max(np.abs(mag)))
        k_max = max(k for _, _, _, k, _ in mirror["merges"])
        d_min = min(float(np.linalg.norm(d)) for _, _, d, _, _ in mirror["merges"])
        z_min = min(float(np.linalg.norm(z)) for *_, z in mirror["merges"])
        err_d, err_z = (k_max + 2) * U32 * top / d_min, U32 * top / z_min
        eps = 2.0 * (err_d + err_z + 2.0 * U32) + len(mirror["merges"]) * U32
        ss_diag = np.diag(mirror["ss_full"])
        dd_diag = np.array([mirror["dd"][i] for i in range(3)])
        scale_ss = np.sqrt(np.outer(ss_diag, ss_diag))[np.triu_indices(6)]
        scale_sd = np.sqrt(np.outer(ss_diag, dd_diag))
        scale_dd = np.sqrt(np.array([dd_diag[r] * dd_diag[l] for r, l in SYM]))
        assert np.all(np.abs(res["within_ss"] - mirror["ss"]) <= eps * scale_ss)
        assert np.all(np.abs(res["within_sd"] - mirror["sd"]) <= eps * scale_sd)
        assert np.all(np.abs(res["within_dd"] - mirror["dd"]) <= eps * scale_dd)
        # the fit's figure, per merge with the device's own o, W and noise floor
        M = res["matrix"].T @ res["matrix"] / F ** 2
        per_merge = sum(a * float((pos - res["offset"]) @ M @ d) ** 2 for a, pos, d, _, _ in mirror["merges"])
        nu = (res["noise_floor"] / F) ** 2
        expected = (per_merge - nu * len(mirror["merges"])) / float(np.sum(res["weights"]))
        assert abs(within_sum(res, F) - per_merge) <= 16.0 * eps * per_merge, (within_sum(res, F), per_merge)
        assert abs(res["within_structure"] - expected) <= 16.0 * eps * per_merge / np.sum(res["weights"]), (
            res["within_structure"], expected)
        # what the rounds changed is what the sums hold: each merge's term is a (D + e)^2 / F^2, D the strength's
        # change between the visit and the sample's mean before it, e the jitter's radial part of their difference
        # (variance SIGMA^2 / a): mean a D^2 / F^2 + SIGMA^2 / F^2, variance (4 a D^2 SIGMA^2 + 2 SIGMA^4) / F^4;
        # within 4 standard deviations of the sum, plus the first-order form's |W y| = F (1 + rho) taken as F
        # (2 max|delta| / F relative)
        mean_terms = sum(a * D ** 2 for a, D in mirror["strength_changes"]) / F ** 2
        mean_sum = mean_terms + len(mirror["merges"]) * SIGMA ** 2 / F ** 2
        var_sum = sum(4 * a * D ** 2 * SIGMA ** 2 + 2 * SIGMA ** 4 for a, D in mirror["strength_changes"]) / F ** 4
        tolerance = 4.0 * var_sum ** 0.5 + 2.0 * max(map(abs, ROUND_DELTA_UT)) / F * mean_sum
        assert abs(per_merge - mean_sum) <= tolerance, (per_merge, mean_sum, tolerance)
        assert mean_terms > 10 * len(mirror["merges"]) * SIGMA ** 2 / F ** 2   # the rounds, not the jitter
