"""The real-data benchmark's scoring helpers (benchmarks/real/realdata.py, bench_real.py) on one short recording."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from _support.shared_data import shared_data

HERE = Path(__file__).resolve().parents[2] / "benchmarks" / "real"
sys.path.insert(0, str(HERE))

import realdata as RD  # noqa: E402


def test_plain_ellipsoid_recovers_a_known_ellipsoid():
    """Noise-free points on W^-1 S^2 + o: the algebraic fit must return o and W up to a rotation (|W m| constant)."""
    rng = np.random.default_rng(7)
    u = rng.normal(size=(500, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    D = np.array([[1.10, 0.05, 0.02], [0.05, 0.95, -0.03], [0.02, -0.03, 1.02]]) * 45.0
    o = np.array([12.0, -30.0, 7.0])
    cal = RD.fit_ellipsoid_algebraic(u @ D.T + o, "uT")
    np.testing.assert_allclose(cal.offset, o, atol=1e-8)
    radius = np.linalg.norm(cal.apply(u @ D.T + o), axis=1)
    assert np.ptp(radius) / radius.mean() < 1e-10


def test_binned_means_drop_sparse_bins_and_average_the_rest():
    t = np.arange(0, 3, 0.01)
    r = np.where(t < 1, 1.0, 3.0)
    r[(t > 2.05) & (t < 2.95)] = np.nan     # bin 2 keeps 15 % of its samples: dropped
    np.testing.assert_allclose(RD.binned_means(t, r), [1.0, 3.0])


def test_remove_offset_is_circular():
    r, off = RD.remove_offset(np.array([179.0, -179.0, 181.0]))
    assert abs(abs(off) - 180.0) < 1.0 and np.max(np.abs(r)) < 2.0


def test_broad_frames_give_a_small_heading_error():
    """BROAD trial 02 read with axes flu, optical R_body_to_ned: the maker-calibrated readings' heading follows the
    optical yaw to a few degrees (per-sample magnetometer noise alone is 2.8 deg here; a wrong axis or quaternion
    convention gives tens of degrees)."""
    shared_data("real/broad_02_undisturbed_slow_rotation_B.csv")  # skips (fails under CI) without the data
    import bench_real as B
    import scoring as S
    case = next(c for c in B.load_cases(True) if c.name == "broad_02")
    s = S.score(case, S.identity(case.fit))
    assert s["n"] > 4000
    assert s["realised"] < s["rms"] < 5.0



def test_manifest_puts_every_case_in_one_set():
    """Every recording and log of the benchmark is in exactly one of tuning / judging; a magnet phase goes with its
    trial (both halves of a recording stay together)."""
    import scoring as S
    m = S.load_manifest()
    assert set(m.values()) == {"tuning", "judging"}
    assert S.set_of("broad_33 magnet phase", m) == S.set_of("broad_33", m) == "judging"
    assert S.set_of("vn100 car", m) == "judging"
    import tomllib
    raw = tomllib.loads(S.MANIFEST.read_text())
    for section in raw.values():
        assert not set(section["tuning"]) & set(section["judging"])


def test_same_lag_for_every_method_in_the_second_scoring():
    """A lag is a property of the recording: resampling by it moves a steadily rotating field back to the attitude's
    instant, whatever the calibration (exact for a linear signal)."""
    import scoring as S
    t = np.arange(0, 1, 0.01)
    mag = np.column_stack([t, 2 * t, -t])
    np.testing.assert_allclose(S.delayed(t, mag, -0.02)[:-2], mag[2:], atol=1e-12)


@pytest.mark.parametrize("lot_slope_deg", [0.0, 2.0])
def test_car_peer_is_fitted_in_turn_onlys_level_frame(lot_slope_deg):
    """Target (b) on a car compares models, not level frames: the 2-D ellipse peer is fitted in the frame turn-only
    takes from the fitting part. On a simulated drive with known truth (a tilted mount, circles one way, hardly any
    standing: vn100's pattern), the two then score alike on the town drive, while the peer's former frame (the
    mean gravity of the samples that look still, tilted by braking in a line) costs degrees."""
    import dataclasses
    import scoring as S
    from compasscal.simulation.driving import simulate_drive
    # the drive is simulated at the same place (Boston), two years on: both methods use CAR_SITE's field alike
    sim = simulate_drive(seed=5, mount_deg=(-2.0, 8.0, 30.0), both_directions=False, stand_s=0.5,
                         lot_slope_deg=lot_slope_deg)
    fit = sim.select("standing", "circles")
    Case = dataclasses.make_dataclass("Case", ["fit", "kind"])
    assert S.auto_name(Case(fit, "car")) == "turn-only" and S.auto_name(Case(fit, "optical")) == "auto"
    H, Z = (100.0 * x for x in S.car_field_gauss())       # gauss -> the simulation's uT
    # in gauss, as the car recording is; a calibration's scale does not change its heading
    cals = S.car_calibrations(Case(dataclasses.replace(fit, mag=fit.mag / 100.0, units="gauss"), "car"))
    turn, peer = cals["turn-only"], cals["2-D ellipse"]
    got = {m: sim.heading_rms_deg(100.0 * c.offset, c.matrix) for m, c in (("turn-only", turn), ("peer", peer))}
    still, _, _ = S.still_frame(fit)
    old = S.horizontal_calibration(fit, H, Z, *S.pitch_roll_of(still))[0]
    floor = sim.heading_rms_deg(sim.offset_uT, sim.matrix)
    # same frame: turn-only no worse than the peer by more than a tenth of the magnetometer noise's own floor; on a
    # flat lot the two models are the same (the slope is not applied, vehicle.turn_lot.lot_gate), so they also
    # score alike, both ways; on a sloped lot turn-only may be better (0.32 vs 0.35 deg against a floor of 0.29:
    # the lot's slope, which the peer's ellipse does not model)
    assert got["turn-only"] < got["peer"] + 0.1 * floor, (got, floor)
    if lot_slope_deg == 0.0:
        assert abs(got["turn-only"] - got["peer"]) < 0.1 * floor, (got, floor)
    assert sim.heading_rms_deg(old.offset, old.matrix) > got["peer"] + 1.0, got


def test_default_export_keeps_the_nearest_orientation_and_refuses_a_costly_loss():
    """W = R S: the default export writes E S (E the nearest orientation entry); a residual rotation that costs more
    heading than ExportOptions' limit is the export's refusal, as ``compasscal export`` refuses it."""
    import scoring as S
    from scipy.spatial.transform import Rotation
    from compasscal.data.calibration import Calibration, Frame

    s = np.diag([1.02, 0.98, 1.0])

    def cal_turned(deg: float) -> Calibration:
        r = Rotation.from_euler("z", 90.0 + deg, degrees=True).as_matrix()
        return Calibration(offset=np.zeros(3), matrix=r @ s, field_strength=50.0, units="uT", model="full-accel",
                           frame=Frame.ACCELEROMETER)   # a fitted rotation into the accelerometer's frame

    kept = S.as_default_export(cal_turned(0.3))      # 0.3 deg beyond a 90 deg yaw entry: costs < 1 deg
    assert not isinstance(kept, str)
    np.testing.assert_allclose(kept.matrix, Rotation.from_euler("z", 90.0, degrees=True).as_matrix() @ s,
                               atol=1e-12)
    refused = S.as_default_export(cal_turned(3.0))   # 3 deg of yaw is 3 deg of heading
    assert isinstance(refused, str) and "rotation loss" in refused
    assert "--rotation custom" in refused and "COMPASS_ORIENT" in refused   # the fix is named, as export names it


def test_default_export_of_a_normalised_counts_calibration():
    """Raw-counts recordings (some normalised to a unit field, which no LSB per gauss in the exporter's range
    fits) get the same form, in their own scale: the rotation plan does not depend on the unit."""
    import scoring as S
    from scipy.spatial.transform import Rotation
    from compasscal.data.calibration import Calibration, Frame

    w = Rotation.from_euler("z", 90.2, degrees=True).as_matrix() @ np.diag([1.5, 1.4, 1.6])
    offset = np.array([0.1, -0.2, 0.05])
    cal = Calibration(offset=offset, matrix=w, field_strength=0.31, units="counts", model="full-accel",
                      frame=Frame.ACCELEROMETER)
    kept = S.as_default_export(cal)
    assert not isinstance(kept, str), kept
    assert kept.units == "counts"
    np.testing.assert_allclose(kept.offset, offset, atol=1e-12)
    np.testing.assert_allclose(kept.matrix, Rotation.from_euler("z", 90.0, degrees=True).as_matrix()
                               @ np.diag([1.5, 1.4, 1.6]), atol=1e-3)


def test_target_c_reports_both_sides_of_the_ratio():
    """(c) passes at realised <= 2x predicted; below predicted / 2 it passes too but is marked an over-prediction,
    and the verdict counts those and states what realised is (floor removed, against the per-sample RMS)."""
    import bench_real as B
    assert [B.ratio_cell(x) for x in (0.4, 1.0, 2.5, float("nan"))] == ["pass (over)", "pass", "**FAIL**", "n/a"]
    case = B.Case("x", "optical", None, None)
    results = [{"case": case, "ratio": ratio, "scores": {"auto": {"rms": 2.0 * realised, "realised": realised}}}
               for ratio, realised in ((0.4, 1.0), (1.0, 1.5), (1.9, 0.5))]
    text = B.ratio_sides(results, [r["ratio"] for r in results])
    assert "over-predicted) on 1 of 3 (x)" in text and "ratio 0.40-1.90" in text and "2.0-2.0x" in text


def test_floor_removed_rms_keeps_a_known_slow_error_and_removes_known_white_noise():
    """r = slow + white: a 0.3 Hz sinusoid of amplitude A (RMS A/sqrt 2) and white noise sigma, sampled at 100 Hz
    with gaps. The floor must come out as sigma and realised as A/sqrt 2 within 4 standard errors: the MAD's
    variance for a normal sample is 1/0.37 that of the standard deviation's (its efficiency), var(sigma^2 est.) ~
    4 sigma^2 x 1.35 sigma^2 / n, times ~1.5 for d's lag-1 correlation (-1/2): 8 sigma^4 / n; var(mean(r^2)) ~
    2 sigma^4 / n + 4 sigma^2 A^2/2 / n; the slow part's bias on sigma^2, (2 pi f A / fs)^2 / 4, is below 1e-3
    deg^2 here. A 1-s bin mean would also shrink a 0.6 s error: the floor-removed RMS must keep it (the referee's
    point on issue 20)."""
    rng = np.random.default_rng(20)
    fs, n, sigma, A = 100.0, 40_000, 2.4, 3.0
    t = np.arange(n) / fs
    slow = A * np.sin(2 * np.pi * 0.3 * t)
    r = slow + rng.normal(0.0, sigma, n)
    r[5000:5400] = np.nan                       # a reference gap: no pair across it
    m = int(np.isfinite(r).sum())
    realised, floor = RD.floor_removed_rms(r)
    se_floor2 = sigma ** 2 * np.sqrt(8.0 / m)
    se_real2 = np.sqrt(se_floor2 ** 2 + (2 * sigma ** 4 + 2 * sigma ** 2 * A ** 2) / m)
    assert abs(floor ** 2 - sigma ** 2) < 4 * se_floor2 + 1e-3, floor
    assert abs(realised ** 2 - A ** 2 / 2) < 4 * se_real2 + 1e-3, realised
    # a fast error (1.7 Hz, still 59 samples per period): realised keeps it, 1-s bin means average it away
    fast = A * np.sin(2 * np.pi * 1.7 * t) + rng.normal(0.0, sigma, n)
    kept, _ = RD.floor_removed_rms(fast)
    bins = RD.binned_means(t, fast)
    assert abs(kept ** 2 - A ** 2 / 2) < 4 * se_real2 + (2 * np.pi * 1.7 * A / fs) ** 2 / 4 + 1e-3, kept
    assert np.sqrt(np.mean(bins ** 2)) < 0.5 * kept
    # pure white noise: nothing is left but the estimator's own scatter
    white, _ = RD.floor_removed_rms(rng.normal(0.0, sigma, n))
    assert white ** 2 < 4 * sigma ** 2 * np.sqrt(10.0 / n)
