"""The within-sample sums (compasscal_rt.h, cc_buffer.c): what averaging readings into a kept sample hides. Every
merge of a visit (consecutive readings into one sample) into a sample that already held readings, and of a sample
into another when the spacing widens, adds its mean difference d from the sample's mean with weight
a = n k / (n + k), at the midpoint z of the two means (- within_ref), where the difference of the squared radii
is exactly 2 (z - q)^T M d; the fit evaluates sum a (y^T M d)^2 / F^4 from sum a s s^T, sum a s d^T and
sum a d d^T (s = sym(z d^T)).

Checked against a float64 mirror of the same visits (a stream whose visits the test lays out: 80 directions far
apart, each visited three times, the field's strength changed between the rounds, 6-10 readings a visit jittered
well within the spacing, so no reading can join another sample and the buffer never fills):

* the sums: each is a sum of ``merges`` products; the float32 reading, the running mean it is taken from and the
  visit's sum round d by at most (k + 2) u max|m| / |d| relative (k readings a visit, each difference taken at the
  scale of the readings, |m|); z, the running mean of up to w readings plus (1/2 - t) d, by (w + 2) u max|m| / |z|
  and d's error times |d| / (2 |z|); a product of two such factors by twice the sum, the accumulation by merges u.
  Each sum then lies within that relative error eps of the Cauchy-Schwarz scale sqrt(sum a p^2 sum a q^2) of its
  two factors p, q, which bounds the sum of its terms' magnitudes.
* the fit's figure: within_structure is (sum a (y^T M d)^2 / F^4 - white merges) / readings, with the device's o,
  W and white noise (the floor, or the samples' sum w rho^2 / (n - 9) where lower), as the mirror computes it per
  merge. The expansion c^T SS c - 2 c^T SD g + g^T DD g (c = M's entries, g = M q) loses at most
  eps (sum_i |c_i| sqrt(SS_ii) + sum_m |g_m| sqrt(DD_mm))^2 to the sums' error. That is a bound relative to
  sum a (|y| |M d|)^2, not to the figure: only where d is radial (this stream: the strength changed) is the figure
  itself that large; for tangential d (samples merged when the spacing widens: neighbours on the sphere) the terms
  cancel to the small radial part and float32 resolves it only above eps times the scale (the second test).
"""

from __future__ import annotations

import math

import numpy as np

from cc_harness import U32, f32
from compasscal.simulation import simulate
from test_runtime_disturbance import SYM, sums_as_matrices, within_sum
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
            # 6-10 readings: most second differences within a visit, so the noise floor is the jitter's and the
            # samples' own residual (their means' strengths differ) the larger: white noise = the floor
            k = int(rng.integers(6, 11))
            jitter = rng.normal(0.0, SIGMA, (k, 3))   # 1.5 uT at most in practice, the spacing is 5.5 uT
            visits.append((j, slice(len(rows), len(rows) + k)))
            rows.extend(OFFSET + (F + delta) * u[j] + jitter)
    return f32(rows), visits


def _mirror(mag: np.ndarray, visits: list[tuple[int, slice]]) -> dict:
    """The sums in float64 from the visits as laid out; each merge's (a, the midpoint of the two means, d, k, z) and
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
        z = mean[j] + 0.5 * d - ref     # the midpoint of the two means
        mean[j] = (n * mean[j] + k * v) / (n + k)
        count[j] = n + k
        s = np.array([z[r] * d[l] + (z[l] * d[r] if r != l else 0.0) for r, l in SYM])
        ss += a * np.outer(s, s)
        sd += a * np.outer(s, d)
        dd += a * np.array([d[r] * d[l] for r, l in SYM])
        merges.append((a, z + ref, d, k, z))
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
        d_max = max(float(np.linalg.norm(d)) for _, _, d, _, _ in mirror["merges"])
        w_max = float(np.max(res["weights"]))
        err_d = (k_max + 2) * U32 * top / d_min
        err_z = ((w_max + 2) * U32 * top + err_d * d_max / 2) / z_min
        eps = 2.0 * (err_d + err_z + 2.0 * U32) + len(mirror["merges"]) * U32
        ss_diag = np.diag(mirror["ss_full"])
        dd_diag = np.array([mirror["dd"][i] for i in range(3)])
        scale_ss = np.sqrt(np.outer(ss_diag, ss_diag))[np.triu_indices(6)]
        scale_sd = np.sqrt(np.outer(ss_diag, dd_diag))
        scale_dd = np.sqrt(np.array([dd_diag[r] * dd_diag[l] for r, l in SYM]))
        assert np.all(np.abs(res["within_ss"] - mirror["ss"]) <= eps * scale_ss)
        assert np.all(np.abs(res["within_sd"] - mirror["sd"]) <= eps * scale_sd)
        assert np.all(np.abs(res["within_dd"] - mirror["dd"]) <= eps * scale_dd)
        # the fit's figure, per merge with the device's own o, W and white noise
        M = res["matrix"].T @ res["matrix"] / F ** 2
        per_merge = sum(a * float((pos - res["offset"]) @ M @ d) ** 2 for a, pos, d, _, _ in mirror["merges"])
        nu = (res["noise_floor"] / F) ** 2
        b = (res["buffer"] - res["offset"]) @ res["matrix"].T
        wr2 = float(res["weights"] @ (np.linalg.norm(b, axis=1) / F - 1.0) ** 2)
        readings, merges = float(np.sum(res["weights"])), len(mirror["merges"])
        # the device's float32 sum w rho^2: rho to 8 u (|b| / F near 1), so w rho^2 to 16 u w |rho|, summed
        # <= 16 u sqrt(readings wr2), plus the accumulation's count u wr2
        err_wr2 = 16 * U32 * (readings * wr2) ** 0.5 + res["count"] * U32 * wr2
        white = min(nu, wr2 / (res["count"] - 9))
        err_white = err_wr2 / (res["count"] - 9) if white < nu else 0.0
        assert abs(wr2 / (res["count"] - 9) - nu) > 2 * err_white + 1e-3 * nu   # which one the device took is clear
        expected = (per_merge - white * merges) / readings
        g = M @ (res["offset"] - res["within_ref"])
        scale = (sum(abs(M[r, l]) * ss_diag[i] ** 0.5 for i, (r, l) in enumerate(SYM))
                 + float(np.abs(g) @ dd_diag ** 0.5)) ** 2
        assert abs(within_sum(res, F) - per_merge) <= eps * scale, (within_sum(res, F), per_merge, eps * scale)
        # the device's own float32 evaluation: M, c, g to a few u each, 45 terms of at most the scale
        assert abs(res["within_structure"] - expected) <= ((eps + 64 * U32) * scale + err_white * merges) / readings, (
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


def test_merges_of_a_widened_spacing_see_only_the_noise_in_a_steady_field(runner):
    """400 directions 10 deg apart, each visited once (1 or 12 readings, so merged samples' weights differ), jitter
    SIGMA_COARSE: the buffer (300) fills and the spacing widens until neighbours merge, each a tangential d of a
    chord near 0.17 F between means on the sphere; visits merge into nothing (one visit a direction), so every
    merge is a coarsening. The field is steady: each term a (y^T M d)^2 / F^4 is the radial part of the two means'
    noise, mean SIGMA^2 / F^2 (a var = a SIGMA^2 (1/n + 1/k)), variance 2 (SIGMA^2 / F^2)^2; the sum within 4 of
    its standard deviations, plus what float32 leaves of the terms' cancellation (eps of the scale, the first test:
    2 u of the sums' two factors, merges u of the accumulation, 64 u of the evaluation) and the cap a mean of
    jittered readings sits inside the sphere by (about SIGMA^2 / F^2 in rho, whose differences squared are
    below 1e-3 of a term: allowed as 1e-3 of the mean). At the merged mean instead of the midpoint the form's
    error was (t - 1/2) |d|^2 / F^2: on this stream (seed 0) 1.26e-2 against the truth 5.83e-3 (now 5.39e-3), and
    18x the exact scatter on a 4-h recording at 100 Hz (the review's)."""
    sigma = 0.3
    for seed in range(2):
        rng = np.random.default_rng(seed)
        u = _directions(400)
        rows = []
        for j in rng.permutation(len(u)):
            k = 12 if rng.random() < 0.5 else 1
            rows.extend(OFFSET + F * u[j] + rng.normal(0.0, sigma, (k, 3)))
        # the fit once every reading was offered (the default fits when the buffer first fills)
        res = run_stream(runner, f32(rows), extra=f"10 2.5 {np.degrees(0.1):.9g} nan {len(rows)} 9.80665")
        # the spacing widened (from 2 F sin(6.3 deg / 2), compasscal_rt.h)
        assert res["spacing"] > 1.2 * 2 * F * np.sin(np.radians(6.3) / 2) and res["state"] == "good", res["status"]
        merges = res["within_merges"]
        assert merges >= 50, merges
        truth, sd = merges * (sigma / F) ** 2, (2.0 * merges) ** 0.5 * (sigma / F) ** 2
        M = res["matrix"].T @ res["matrix"] / F ** 2
        g = M @ (res["offset"] - res["within_ref"])
        ss_diag = np.diag(sums_as_matrices(res["within_ss"], res["within_dd"])[0])
        dd_diag = np.array(res["within_dd"][:3])
        scale = (sum(abs(M[r, l]) * ss_diag[i] ** 0.5 for i, (r, l) in enumerate(SYM))
                 + float(np.abs(g) @ dd_diag ** 0.5)) ** 2
        rounding = (4.0 + merges + 64.0) * U32 * scale
        got = within_sum(res, F)
        print(f"seed {seed}: merges {merges}, spacing {res['spacing']:.2f}, within sum {got:.3e}, truth {truth:.3e} "
              f"+- {sd:.1e}, rounding bound {rounding:.1e}")
        assert abs(got - truth) <= 4.0 * sd + rounding + 1e-3 * truth, (got, truth, sd, rounding)


def _replay(mag: np.ndarray, spacing: float, capacity: int = 300) -> dict:
    """cc_cal_add's buffer in float64 (the nearest kept sample within the spacing, else a new one, else widen by
    1.25 and merge each sample into the nearest earlier kept one within it): the within-sample sums of its visits
    and merges, and per sum an absolute bound on the device's float32 error, term by term. A group of k readings
    into a sample of n: d = the group's mean - the sample's before, z = their midpoint - within_ref. The device's d
    errs by at most (k + n + 2) u |m| per axis (a visit's sum of k differences taken at the readings' scale |m|
    against a running mean; a merged sample's mean minus the other's, each a running mean of its readings); z, a
    running mean of up to n + k readings plus (1/2 - t) d, by (n + k + 2) u |m| + |delta d| / 2; a product p q of
    two such entries (s = z d) by |delta p| |q| + |p| |delta q| + 2 u |p q|, times a; the sum of the merges by
    merges u sum a |p q|."""
    ref = mag[0]
    top = float(np.max(np.abs(mag)))
    means: list[np.ndarray] = []
    weights: list[int] = []
    sums = {key: np.zeros(shape) for key, shape in (("ss", (6, 6)), ("sd", (6, 3)), ("dd", 6), ("ess", (6, 6)),
                                                    ("esd", (6, 3)), ("edd", 6), ("ass", (6, 6)), ("asd", (6, 3)),
                                                    ("add", 6))}
    visit = [-1, 0, np.zeros(3)]   # sample, count, sum of (reading - the sample's mean before the visit)
    merges = 0

    def add(j: int, d: np.ndarray, n: float, c: float) -> None:
        """as cc_within_add, the sample's mean already updated"""
        nonlocal merges
        a, t = n * c / (n + c), c / (n + c)
        z = means[j] + (0.5 - t) * d - ref
        ed = np.full(3, (n + c + 2) * U32 * top)
        ez = (n + c + 2) * U32 * top + ed / 2
        s = np.array([z[r] * d[l] + (z[l] * d[r] if r != l else 0.0) for r, l in SYM])
        es = np.array([ez[r] * abs(d[l]) + abs(z[r]) * ed[l] + (ez[l] * abs(d[r]) + abs(z[l]) * ed[r]
                                                                  if r != l else 0.0) for r, l in SYM])
        es += 2 * U32 * np.abs(s)
        dd = np.array([d[r] * d[l] for r, l in SYM])
        sums["ss"] += a * np.outer(s, s)
        sums["sd"] += a * np.outer(s, d)
        sums["dd"] += a * dd
        sums["ess"] += a * (np.outer(es, np.abs(s)) + np.outer(np.abs(s), es) + 2 * U32 * np.abs(np.outer(s, s)))
        sums["esd"] += a * (np.outer(es, np.abs(d)) + np.outer(np.abs(s), ed) + 2 * U32 * np.abs(np.outer(s, d)))
        sums["edd"] += a * (np.array([ed[r] * abs(d[l]) + abs(d[r]) * ed[l] for r, l in SYM]) + 2 * U32 * np.abs(dd))
        sums["ass"] += a * np.abs(np.outer(s, s))
        sums["asd"] += a * np.abs(np.outer(s, d))
        sums["add"] += a * np.abs(dd)
        merges += 1

    def close() -> None:
        j, c, total = visit
        if j >= 0 and weights[j] > c:
            add(j, total / c, weights[j] - c, c)
        visit[:] = [-1, 0, np.zeros(3)]

    def coarsen() -> None:
        nonlocal spacing
        close()
        spacing *= 1.25
        kept: list[int] = []
        for i in range(len(means)):
            d2 = [float((means[j] - means[i]) @ (means[j] - means[i])) for j in kept]
            target = int(np.argmin(d2)) if kept else -1
            if target >= 0 and d2[target] < spacing ** 2:
                j = kept[target]
                n, c, d = weights[j], weights[i], means[i] - means[j]
                means[j] = means[j] + d * c / (n + c)
                weights[j] = n + c
                add(j, d, n, c)
            else:
                kept.append(i)
        means[:] = [means[i] for i in kept]
        weights[:] = [weights[i] for i in kept]

    for m in mag:
        while True:
            d2 = [float((x - m) @ (x - m)) for x in means]
            j = int(np.argmin(d2)) if means else -1
            if j >= 0 and d2[j] < spacing ** 2:
                if j != visit[0]:
                    close()
                    visit[0] = j
                visit[1] += 1
                visit[2] = visit[2] + (m - means[j]) + visit[2] / weights[j]   # = sum of (m - mean before)
                means[j] = means[j] + (m - means[j]) / (weights[j] + 1)
                weights[j] += 1
                break
            if len(means) < capacity:
                close()
                means.append(m.copy())
                weights.append(1)
                visit[:] = [len(means) - 1, 1, np.zeros(3)]
                break
            coarsen()
    close()
    err = {"ss": (sums["ess"] + merges * U32 * sums["ass"])[np.triu_indices(6)],
           "sd": sums["esd"] + merges * U32 * sums["asd"], "dd": sums["edd"] + merges * U32 * sums["add"]}
    return {"ss": sums["ss"], "sd": sums["sd"], "dd": sums["dd"], "err": err, "merges": merges,
            "weights": np.array(weights), "spacing": spacing}


def test_within_sums_as_a_float64_replay_of_a_sphere_stream(runner):
    """A simulated sphere (1200 readings, noise 0.3 uT, steady field; the buffer fills before 900 and widens once):
    its visits are the motion's and its merges neighbours', so d is mostly tangential (along the sphere), where
    y^T M d cancels to a small radial part.
    The device's sums against the float64 replay of its buffer (same kept samples: weights equal), each entry within
    the replay's per-term bound of its float32 error; the figure within_sum within that error carried through
    c^T SS c - 2 c^T SD g + g^T DD g in absolute values (not relative to the figure: tangential d)."""
    for seed in range(2):
        sim = simulate(1200, motion="sphere", noise_std=0.3, seed=seed)
        mag = f32(sim.recording.mag)
        res = run_stream(runner, mag)
        # cc_min_distance: 2 F sin(theta / 2), theta from the 2 x 300 - 4 faces of a sphere of 300 samples
        faces = 2.0 * 300 - 4.0
        angle = 4.0 * np.pi / (3.0 * faces) + np.pi / 3.0
        initial = F * 2.0 * np.sin(0.25 * np.arccos(np.cos(angle) / (1.0 - np.cos(angle))))
        replay = _replay(mag[:res["seen"]], initial)
        # float32 cosf / acosf near 1 leave the device's spacing within 1e-4 of it; replayed at the device's own
        widened = round(math.log(replay["spacing"] / initial) / math.log(1.25))
        assert res["state"] == "good" and widened >= 1 and abs(res["spacing"] / replay["spacing"] - 1) < 1e-4
        replay = _replay(mag[:res["seen"]], res["spacing"] / 1.25 ** widened)
        np.testing.assert_array_equal(res["weights"], replay["weights"])
        assert res["within_merges"] == replay["merges"] > 100
        err = replay["err"]
        assert np.all(np.abs(res["within_ss"] - replay["ss"][np.triu_indices(6)]) <= err["ss"])
        assert np.all(np.abs(res["within_sd"] - replay["sd"]) <= err["sd"])
        assert np.all(np.abs(res["within_dd"] - replay["dd"]) <= err["dd"])
        # the errors carried through c^T SS c - 2 c^T SD g + g^T DD g in absolute values
        M = res["matrix"].T @ res["matrix"] / F ** 2
        c = np.abs([M[r, l] for r, l in SYM])
        g = np.abs(M @ (res["offset"] - res["within_ref"]))
        ess, edd = sums_as_matrices(err["ss"], err["dd"])
        bound = float(c @ ess @ c + 2 * c @ err["sd"] @ g + g @ edd @ g)
        exact = within_sum({**res, "within_ss": replay["ss"][np.triu_indices(6)], "within_sd": replay["sd"],
                            "within_dd": replay["dd"]}, F)
        print(f"seed {seed}: merges {replay['merges']}, within sum {within_sum(res, F):.4e}, replay {exact:.4e}, "
              f"float32 bound {bound:.1e}")
        assert abs(within_sum(res, F) - exact) <= bound, (within_sum(res, F), exact, bound)
