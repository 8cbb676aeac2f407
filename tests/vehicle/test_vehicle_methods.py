"""The vehicle workflow: every method against known truth, refusals that name the step, the TOML plan, the CLI.

Tolerances come from the noise: 1.5 counts per axis over ~2000 turn samples gives a statistical offset error of
~1.5 * sqrt(2 / 2000) ~ 0.05 counts; the spec's bar for the tilt-aware method is 1.5 counts per component (the paper
reports 2.5 counts of agreement). Systematic terms (tilt of "level" poses, the isotropy assumption of turn-only) are
checked against each method's own stated uncertainty.
"""

import dataclasses
import json
import math

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.cli.main import main
from compasscal.core.errors import FitRefused, InputError
from compasscal.vehicle import load_plan, run_vehicle, simulate_vehicle, worst_heading_error_deg
from compasscal.estimators import gravity
from compasscal.vehicle import methods, steps
from compasscal.vehicle.workflow import judge
from compasscal.simulation.vehicle import SIM_SITE
from _support.shared_data import shared_data

NOISE = 1.5
SITE = methods.Site(SIM_SITE["lat"], SIM_SITE["lon"], SIM_SITE["alt_km"], SIM_SITE["date"])


def prepared(sim):
    return {k: steps.prepare(k, r) for k, r in sim.recordings.items()}


@pytest.fixture(scope="module")
def sim():
    return simulate_vehicle(seed=3)


@pytest.fixture(scope="module")
def preps(sim):
    return prepared(sim)


@pytest.fixture(scope="module")
def bench(preps):
    return steps.bench_step(preps["bench"])


# ------------------------------------------------------------------------------------------------ simulation
def test_simulation_truth_adds_up(sim):
    t = sim.truth
    assert np.allclose(np.add(t["sensor_offset"], t["vehicle_hard_iron"]), t["total_offset"])
    assert np.allclose(t["total_offset"], (18.5, 18.0, -43.5))  # Table 1
    assert abs(t["dip_deg"] - (59 + 31 / 60)) < 0.01  # the paper's dip at the simulated site (WMM2025)
    assert set(sim.recordings) == {"bench", "bench_level", "turn", "vehicle_level", "reference"}


def test_bench_step_recovers_scales_offset_and_dip(sim, bench):
    scales = bench.field_strength * np.linalg.norm(np.linalg.inv(bench.matrix), axis=1)
    assert np.allclose(scales, (471.5, 504.0, 504.5), atol=1.0)
    n = len(sim.recordings["bench"])
    tol = 6 * NOISE * math.sqrt(3.0 / n)  # CRLB-like hard-iron error ~ 3 sigma / sqrt(N) overall
    assert np.all(np.abs(bench.offset - sim.truth["sensor_offset"]) < tol)
    assert abs(bench.dip_deg - sim.truth["dip_deg"]) < 0.1
    assert abs(bench.noise_std_raw - NOISE) < 0.15


# ------------------------------------------------------------------------------------------------ methods
def _normal_quantile_bound(count: int, false_alarm: float = 0.01) -> float:
    """k with P(max of ``count`` |N(0, 1)| > k) <= ``false_alarm`` (Bonferroni): the per-value bound of a
    many-seed check whose stated sigmas are honest."""
    from scipy.stats import norm
    return float(norm.isf(false_alarm / (2 * count)))


def _chi2_band(dof: int, false_alarm: float = 0.01) -> tuple[float, float]:
    """The two-sided (1 - false_alarm) band of a chi-square with ``dof`` degrees of freedom: sum z^2 of honest
    sigmas lies in it; a sigma stated 1.7x too large or too small (18 values) leaves it."""
    from scipy.stats import chi2
    return float(chi2.ppf(false_alarm / 2, dof)), float(chi2.isf(false_alarm / 2, dof))


#: the tilt-aware seeds: the two this test always had (3, 11) and four more (0, 1, 2, 4) for the coverage check
TILT_AWARE_SEEDS = (3, 11, 0, 1, 2, 4)


def test_tilt_aware_within_1p5_counts_with_3deg_tilt():
    z = []
    for seed in TILT_AWARE_SEEDS:
        s = simulate_vehicle(seed=seed, tilt_deg=3.0)
        p = prepared(s)
        b = steps.bench_step(p["bench"])
        r = methods.tilt_aware(b, p["turn"], p["vehicle_level"], p["bench_level"])
        err = r.offset - s.total_offset
        assert np.all(np.abs(err) < 1.5), err           # the spec's bar
        # the stated uncertainty cannot beat the circle centre's Cramer-Rao bound, NOISE sqrt(2 / n_turn) per
        # horizontal axis (the turn alone fixes X/Y); measured 0.085-0.093 against 0.047
        assert np.all(r.offset_std[:2] >= NOISE * math.sqrt(2.0 / len(s.recordings["turn"]))), r.offset_std
        z.extend(err / r.offset_std)
        assert np.allclose(r.vehicle_hard_iron, s.truth["vehicle_hard_iron"], atol=1.5)
        assert worst_heading_error_deg(r.offset, r.matrix, s.truth, tilt_deg=10) < 0.2
    # the stated uncertainty is honest: every error within k sigma (k for 18 values at 1 % family-wise: 3.45;
    # measured max 1.9) and sum z^2 within the chi-square(18) band [6.3, 37.2] (measured 18.7), which a sigma
    # 1.7x too large or too small leaves
    z = np.asarray(z)
    assert np.all(np.abs(z) <= _normal_quantile_bound(z.size)), z
    lo, hi = _chi2_band(z.size)
    assert lo <= float(np.sum(z * z)) <= hi, (np.sum(z * z), lo, hi)


def test_paper_method_biased_by_tilt_and_says_so(sim, preps, bench):
    r = methods.paper(bench, preps["bench_level"], preps["turn"], preps["vehicle_level"])
    ta = methods.tilt_aware(bench, preps["turn"], preps["vehicle_level"])
    err_p = np.abs(r.offset - sim.total_offset)
    err_t = np.abs(ta.offset - sim.total_offset)
    assert np.all(err_p[:2] < 1.5)           # X/Y from the turn survive the wobble
    assert err_p[2] > 3 * err_t[2]           # Z from tilted "level" poses does not
    assert err_p[2] < 3 * r.offset_std[2]    # ... and the stated uncertainty covers it
    assert any("assumes level" in w for w in r.warnings)


def test_paper_method_exact_when_level(sim):
    s = simulate_vehicle(seed=5, tilt_deg=0.0)
    p = prepared(s)
    b = steps.bench_step(p["bench"])
    r = methods.paper(b, p["bench_level"], p["turn"], p["vehicle_level"])
    err = r.offset - s.total_offset
    # level poses of 200 samples: the Z means carry ~1.5 / sqrt(200) ~ 0.1 counts each
    assert np.all(np.abs(err) < 0.6), err


def test_paper_sign_erratum_hz2_minus_hz1():
    """Additive offsets: the vehicle's Z hard iron is Hz2 - Hz1 (the paper's 788 - 747 = +41, printed -41)."""
    s = simulate_vehicle(seed=7, tilt_deg=0.0, sensor_offset=(0.0, 0.0, -2.5), total_offset=(18.5, 18.0, 38.5))
    p = prepared(s)
    b = steps.bench_step(p["bench"])
    r = methods.paper(b, p["bench_level"], p["turn"], p["vehicle_level"])
    dz = r.quality["hz2"] - r.quality["hz1"]
    assert dz == pytest.approx(41.0, abs=0.6)
    assert r.vehicle_hard_iron[2] == pytest.approx(41.0, abs=0.6)
    # the sensor's own bias from step (1) belongs to the total Z offset
    assert r.offset[2] == pytest.approx(b.offset[2] + dz, abs=0.05)
    assert r.offset[2] == pytest.approx(38.5, abs=0.6)


def test_turn_only_anisotropic_sensor_honest_uncertainty(sim, preps):
    # the paper's sensor is not isotropic (z scale 504.5 vs horizontal 471.5/504): the stated uncertainty says so
    r = methods.turn_only(preps["turn"], SITE)
    err = r.offset - sim.total_offset
    assert np.all(np.abs(err[:2]) < 0.5)
    assert abs(err[2]) < 3 * r.offset_std[2] and r.offset_std[2] > 5
    assert any("isotropic" in a for a in r.assumptions)


def test_turn_only_isotropic_sensor_z_to_the_noise_level_and_the_assumed_terms_by_design():
    """An isotropic sensor at the model's own site and date: the WMM inclination then gives Z to the noise level.

    The stated Z std (~9.3 counts) is ~100x the error here by design: it is the statistical part plus terms the
    recording cannot measure, each assumed at its 1-sigma and added (the z scale equal to the horizontal one,
    +-ISOTROPY_MIN_REL = 2 %; the WMM inclination, +-0.2 deg; the site and date). This simulation has none of them
    (isotropic, truth from the same model), so the error is judged against the statistical part alone, and each
    assumed term against its analytic effect: in the isotropic case Z = mean(m_z) - R_h tan(I), R_h the horizontal
    radius (490 cos I counts), so a z-scale error moves Z by R_h tan(I) * rel and an inclination error by
    R_h sec^2(I) * dI."""
    from compasscal.vehicle.turn_only import ISOTROPY_MIN_REL

    seeds = (4, 5, 6)   # 4: the seed this check always had, and the two after it
    k = _normal_quantile_bound(3 * len(seeds))   # 3.26 for 9 values at 1 % family-wise
    z = []
    for seed in seeds:
        # level turn: on simulate_vehicle's sloped one (a plane since its slope sign was fixed) the joint fit's
        # inclination lever is 1.4 % off the level closed form's R_h sec^2(I) (seed 4)
        s = simulate_vehicle(seed=seed, distortion=np.diag([490.0, 490.0, 490.0]), tilt_deg=0.0)
        r2 = methods.turn_only(prepared(s)["turn"], SITE)
        assert r2.units == "counts" and r2.field_strength == pytest.approx(490.0, rel=0.01)
        assumed = sum(np.outer(t["delta"][:3], t["delta"][:3]) for t in r2.terms.values())
        stat = np.sqrt(np.diag(r2.offset_cov - assumed))
        err = r2.offset - s.total_offset
        # statistical Z: mean(m_z) over 2000 samples and R_h tan(I) from the circle, ~0.08 counts (measured
        # 0.078-0.082); errors measured -0.22..0.08 counts
        assert np.all(stat < 0.15) and np.all(np.abs(err) <= k * stat), (err, stat)
        z.extend(err / stat)
        incl = math.radians(r2.dip_deg)
        R_h = 490.0 * math.cos(incl)
        assert r2.quality["isotropy_rel_std"] == ISOTROPY_MIN_REL     # the horizontal scales agree to < 2 %
        # the re-solves at +-1 sigma are not exactly linear: 1 %; a wrong lever (F for R_h: 2x, sec^2 for tan: 3.4x)
        # fails it
        assert abs(r2.terms["z_scale"]["delta"][2]) == pytest.approx(R_h * math.tan(incl) * ISOTROPY_MIN_REL, rel=0.01)
        d_incl = math.radians(r2.terms["inclination"]["size"])
        assert abs(r2.terms["inclination"]["delta"][2]) == pytest.approx(R_h / math.cos(incl) ** 2 * d_incl, rel=0.01)
        # and the stated Z std is those terms and the statistical part in quadrature, nothing else
        assert r2.offset_std[2] == pytest.approx(math.sqrt(stat[2] ** 2 + assumed[2, 2]), rel=1e-9)
    z = np.asarray(z)
    lo, hi = _chi2_band(z.size)
    assert lo <= float(np.sum(z * z)) <= hi, (np.sum(z * z), lo, hi)   # [2.1, 23.6]; measured 12.2


def test_turn_only_with_gain(sim, preps):
    F_uT = methods.wmm(SITE)["total_nT"] / 1000
    gain = 504.5 / F_uT  # the true z gain in counts per uT
    r = methods.turn_only(preps["turn"], SITE, gain=gain)
    assert np.all(np.abs(r.offset - sim.total_offset) < 1.5)


def test_known_heading(sim, preps, bench):
    r = methods.known_heading(preps["vehicle_level"], SITE, sim.truth["heading_deg"], heading_std_deg=0.2,
                              bench=bench)
    err = r.offset - sim.total_offset
    assert np.all(np.abs(err) < 1.5), err
    assert np.all(np.abs(err) < 4 * r.offset_std + 0.1)
    assert any("cannot see soft iron" in w for w in r.warnings)
    # a wrong heading moves the offset by about H * error (rad): 2 deg ~ 250 * 0.035 ~ 9 counts
    wrong = methods.known_heading(preps["vehicle_level"], SITE, sim.truth["heading_deg"] + 2.0, bench=bench)
    assert np.linalg.norm(wrong.offset - sim.total_offset) > 5


def test_known_heading_without_bench_needs_scale(sim, preps):
    with pytest.raises(InputError, match="--gain"):
        methods.known_heading(preps["vehicle_level"], SITE, sim.truth["heading_deg"])
    s = simulate_vehicle(seed=8, distortion=np.diag([490.0, 490.0, 490.0]))
    F_uT = methods.wmm(SITE)["total_nT"] / 1000
    r = methods.known_heading(prepared(s)["vehicle_level"], SITE, s.truth["heading_deg"], gain=490.0 / F_uT)
    assert np.all(np.abs(r.offset - s.total_offset) < 1.5)


def test_vehicle_soft_iron_is_reported(preps, bench):
    s = simulate_vehicle(seed=3, vehicle_soft_iron=0.05)
    p = prepared(s)
    for r in (methods.tilt_aware(bench, p["turn"], p["vehicle_level"], vehicle_soft_iron="off"),
              methods.paper(bench, p["bench_level"], p["turn"], p["vehicle_level"])):
        assert any("soft iron" in w and "cannot see" in w for w in r.warnings), r.warnings
        assert r.quality["scatter_ratio"] > steps.SOFT_IRON_SCATTER_RATIO
        assert worst_heading_error_deg(r.offset, r.matrix, s.truth) > 2.0
    # tilt-aware (auto) fits the horizontal part of the vehicle's soft iron from the turn, and says what it cannot see
    r = methods.tilt_aware(bench, p["turn"], p["vehicle_level"])
    assert r.quality["scatter_ratio_before"] > steps.SOFT_IRON_SCATTER_RATIO > r.quality["scatter_ratio"]
    assert any("coupling with the vertical cannot be seen" in w for w in r.warnings)
    assert np.all(np.abs(r.offset - s.total_offset) < 1.5), r.offset - s.total_offset
    assert worst_heading_error_deg(r.offset, r.matrix, s.truth) < 0.3
    clean = methods.tilt_aware(bench, preps["turn"], preps["vehicle_level"])
    assert not any("soft iron" in w for w in clean.warnings)
    assert clean.quality["scatter_ratio"] < 1.3


# ------------------------------------------------------------------------------------------------ refusals
def test_short_turn_refused(bench):
    s = simulate_vehicle(seed=3, turn_deg=90.0)
    p = prepared(s)
    with pytest.raises(FitRefused, match=r"step 3 \(--turn\): the turn covers only 9\d deg of heading.*need >= 360"):
        methods.tilt_aware(bench, p["turn"], p["vehicle_level"])
    with pytest.raises(FitRefused, match="covers only"):
        methods.turn_only(p["turn"], SITE)


def test_short_turn_refused_without_gyro(bench):
    s = simulate_vehicle(seed=3, turn_deg=210.0)
    turn = dataclasses.replace(s.recordings["turn"], gyro_rad_s=None)
    with pytest.raises(FitRefused, match=r"covers only 2\d\d deg.*magnetometer"):
        methods.paper(bench, *[steps.prepare(k, r) for k, r in (("bench_level", s.recordings["bench_level"]),
                                                              ("turn", turn),
                                                              ("vehicle_level", s.recordings["vehicle_level"]))])


def test_tilted_level_refused(bench):
    s = simulate_vehicle(seed=3, vehicle_level_tilt_deg=20.0)
    p = prepared(s)
    with pytest.raises(FitRefused, match=r"step 4 \(--vehicle-level\).*tilted (19\.[89]|20\.[01]) deg"):
        methods.paper(bench, p["bench_level"], p["turn"], p["vehicle_level"])
    s = simulate_vehicle(seed=3, bench_level_tilt_deg=20.0)
    p = prepared(s)
    with pytest.raises(FitRefused, match=r"step 2 \(--bench-level\).*tilted (19\.[89]|20\.[01]) deg"):
        methods.paper(bench, p["bench_level"], p["turn"], p["vehicle_level"])


def test_bench_with_poor_coverage_refused():
    s = simulate_vehicle(seed=3, bench_motion="turn")
    with pytest.raises(FitRefused, match=r"step 1 \(--bench\)"):
        steps.bench_step(steps.prepare("bench", s.recordings["bench"]))


def test_missing_step_named(sim):
    with pytest.raises(InputError, match=r"step 4 \(--vehicle-level\) is missing"):
        run_vehicle({"bench": sim.recordings["bench"], "bench_level": sim.recordings["bench_level"],
                     "turn": sim.recordings["turn"]}, method="paper")
    with pytest.raises(InputError, match="location and date"):
        run_vehicle({"turn": sim.recordings["turn"]}, method="turn-only")


# ------------------------------------------------------------------------------------------------ workflow
def test_default_method_and_reference_check(sim):
    vr = run_vehicle(dict(sim.recordings))
    assert vr.method == "tilt-aware"
    assert vr.calibration.model == "vehicle-tilt-aware"
    c = vr.comparison["tilt-aware"]
    assert np.all(np.abs(c["difference"]) < 1.5) and c["z_difference_pct"] < 0.31  # the paper's check, beaten
    no_accel = {k: dataclasses.replace(r, accel_mps2=None) for k, r in sim.recordings.items() if k != "reference"}
    vr2 = run_vehicle(no_accel)
    assert vr2.method == "paper"
    cov = vr.calibration.covariance
    assert cov.shape == (12, 12) and np.all(np.linalg.eigvalsh((cov + cov.T) / 2) > -1e-9)


def test_compare_runs_every_method(sim):
    vr = run_vehicle(dict(sim.recordings), lat=SITE.lat_deg, lon=SITE.lon_deg, date=SITE.date,
                     heading_deg=sim.truth["heading_deg"], compare=True)
    assert set(vr.alternatives) == set(methods.METHODS)
    for name, r in vr.alternatives.items():
        assert isinstance(r, methods.MethodResult), (name, r)
        assert name in vr.comparison
    assert "other methods" in vr.text()


def test_plan_toml_paths_and_errors(tmp_path):
    from compasscal.vehicle import write_vehicle_simulation

    sub = tmp_path / "run"
    paths = write_vehicle_simulation(sub / "sim.csv", seed=2)
    names = {p.name for p in paths}
    assert {"sim_bench.csv", "sim_bench_level.csv", "sim_turn.csv", "sim_vehicle_level.csv", "sim_reference.csv",
            "sim.truth.json", "sim.plan.toml"} <= names
    header = (sub / "sim_turn.csv").read_text().splitlines()[0]
    assert header == "t,mx,my,mz,ax,ay,az,gx,gy,gz"
    plan = load_plan(sub / "sim.plan.toml")
    assert plan["bench"] == str((sub / "sim_bench.csv").resolve())
    bad = tmp_path / "bad.toml"
    bad.write_text('bench = "x.csv"\nturning = "t.csv"\n')
    with pytest.raises(InputError, match="unknown key.*turning"):
        load_plan(bad)
    bad.write_text('bench = "x.csv"\nmethod = "magic"\n')
    with pytest.raises(InputError, match="magic"):
        load_plan(bad)
    # an empty path would resolve to the plan's folder (the report written into it): refused in one line
    for key in ("report", "output", "turn"):
        bad.write_text(f'bench = "x.csv"\n{key} = " "\n')
        with pytest.raises(InputError, match=f"{key} is an empty path") as exc:
            load_plan(bad)
        assert "\n" not in str(exc.value)


# ------------------------------------------------------------------------------------------------ CLI
@pytest.fixture(scope="module")
def sim_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("vehicle")
    assert main(["simulate", "--scenario", "vehicle", "-o", str(d / "sim.csv")]) == 0
    return d


def test_cli_plan_end_to_end(sim_files, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the plan's relative paths are resolved against its own folder, not the cwd
    out = tmp_path / "cal.json"
    rc = main(["vehicle", str(sim_files / "sim.plan.toml"), "-o", str(out), "--report", str(tmp_path / "rep")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "method tilt-aware" in text and "step 1 bench" in text and "check against the full rotation" in text
    cal = Calibration.load(out)
    truth = json.loads((sim_files / "sim.truth.json").read_text())
    assert np.all(np.abs(cal.offset - truth["total_offset"]) < 1.5)
    assert cal.model == "vehicle-tilt-aware" and cal.units == "counts"
    assert np.allclose(cal.quality.sensor_offset + cal.quality.vehicle_hard_iron, cal.offset)
    assert (tmp_path / "rep" / "index.html").is_file() and (tmp_path / "rep" / "bench" / "index.html").is_file()
    # the page opens with the verdict box calibrate's has: key figures and the export commands for the saved file
    page = (tmp_path / "rep" / "index.html").read_text()
    box = page[page.index('data-key="verdict"'):page.index("<nav>")]
    assert "offsets (" in box and "predicted heading error" in box
    assert f"compasscal export {out} --format ardupilot --counts-per-gauss LSB_PER_GAUSS" in box


def test_cli_flags_paper_method(sim_files, tmp_path, capsys):
    f = {k: str(sim_files / f"sim_{k}.csv") for k in ("bench", "bench_level", "turn", "vehicle_level")}
    out = tmp_path / "cal.json"
    rc = main(["vehicle", "--bench", f["bench"], "--bench-level", f["bench_level"], "--turn", f["turn"],
               "--vehicle-level", f["vehicle_level"], "--method", "paper", "--units", "counts", "-o", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "Hz2 - Hz1" in text and "step 4 vehicle level" in text
    assert Calibration.load(out).model == "vehicle-paper"


def test_cli_refusals_exit_codes(sim_files, tmp_path, capsys):
    rc = main(["vehicle", "--bench", str(sim_files / "sim_bench.csv"), "--turn", str(sim_files / "sim_turn.csv"),
               "--method", "paper", "-o", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "step 2 (--bench-level) is missing" in err
    assert not (tmp_path / "x.json").exists()
    from compasscal.io import write_table
    s = simulate_vehicle(seed=1, turn_deg=90.0)
    t = s.recordings["turn"]
    short = tmp_path / "short_turn.csv"
    write_table(short, {"t": t.t_s, "mx": t.mag[:, 0], "my": t.mag[:, 1], "mz": t.mag[:, 2],
                        "ax": t.accel_mps2[:, 0], "ay": t.accel_mps2[:, 1], "az": t.accel_mps2[:, 2]})
    rc = main(["vehicle", str(sim_files / "sim.plan.toml"), "--turn", str(short)])
    err = capsys.readouterr().err
    assert rc == 3 and "covers only" in err and "need >= 360" in err
    rc = main(["vehicle"])
    assert rc == 2 and "no recordings" in capsys.readouterr().err


def test_cli_known_heading_and_turn_only(sim_files, capsys):
    plan = str(sim_files / "sim.plan.toml")
    assert main(["vehicle", plan, "--method", "known-heading", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["model"] == "vehicle-known-heading"
    assert np.all(np.abs(np.subtract(data["offset"], (18.5, 18.0, -43.5))) < 1.5)
    assert main(["vehicle", plan, "--method", "turn-only"]) == 0
    assert "isotropic" in capsys.readouterr().out


# ------------------------------------------------------------------------------------------------ refusal of weak fits
def test_refused_when_predicted_heading_error_too_large(sim, sim_files, tmp_path, capsys):
    site = dict(lat=SITE.lat_deg, lon=SITE.lon_deg, date=SITE.date)
    vr = run_vehicle({"turn": sim.recordings["turn"]}, method="turn-only", **site)
    level = vr.calibration.quality.prediction.level
    assert 0 < level < 1.0
    with pytest.raises(FitRefused, match=r"method turn-only: predicted 1-sigma heading error [\d.]+ deg \(level\) > "
                                         r"--max-heading-error 0\.001 deg.*drive slow"):
        run_vehicle({"turn": sim.recordings["turn"]}, method="turn-only", max_heading_error_deg=0.001, **site)
    # every method is judged, also as an alternative (--compare): a refusal there is reported, not raised
    vr = run_vehicle(dict(sim.recordings), heading_deg=sim.truth["heading_deg"], compare=True,
                     max_heading_error_deg=0.05, **site)
    assert vr.method == "tilt-aware"
    assert "predicted 1-sigma heading error" in vr.alternatives["paper"]
    # known-heading's field model is assumed, stated apart and not judged (as calibrate's rule); its given heading
    # (--heading-std, 0.5 deg by default) is the measurement it calibrates from: judged, so refused at 0.05 deg
    assert "predicted 1-sigma heading error" in vr.alternatives["known-heading"]
    # CLI: exit 3, no file; the plan key max_heading_error does the same
    out = tmp_path / "x.json"
    rc = main(["vehicle", str(sim_files / "sim.plan.toml"), "--method", "turn-only", "--max-heading-error", "0.001",
               "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 3 and "method turn-only: predicted 1-sigma heading error" in err and not out.exists()
    plan = tmp_path / "p.toml"
    plan.write_text((sim_files / "sim.plan.toml").read_text().replace(
        'bench = "', f'max_heading_error = 0.001\nbench = "{sim_files}/').replace('_level = "', f'_level = "{sim_files}/')
        .replace('turn = "', f'turn = "{sim_files}/').replace('reference = "', f'reference = "{sim_files}/'))
    assert load_plan(plan)["max_heading_error"] == 0.001
    assert main(["vehicle", str(plan), "-o", str(out)]) == 3 and not out.exists()


def test_implausible_fits_refused(sim):
    from compasscal.vehicle.workflow import judge

    site = dict(lat=SITE.lat_deg, lon=SITE.lon_deg, date=SITE.date)
    r = run_vehicle({"turn": sim.recordings["turn"]}, method="turn-only", **site).result
    judge(r)
    with pytest.raises(FitRefused, match=r"method turn-only: implausible fit: its scales differ [34]\.\dx "
                                         r"\(more than 3x"):
        judge(dataclasses.replace(r, matrix=r.matrix @ np.diag([1.0, 4.0, 1.0])))
    with pytest.raises(FitRefused, match="non-positive determinant"):
        judge(dataclasses.replace(r, matrix=-r.matrix))
    with pytest.raises(FitRefused, match=r"implausible field strength 5\.0 uT"):
        judge(dataclasses.replace(r, units="uT", field_strength=5.0, matrix=np.eye(3)))


# ------------------------------------------------------------------------------------------------ car-like turn
def test_car_like_turn_uses_mean_level_frame():
    """A car circling with 1 m/s^2 of centripetal acceleration (a = v^2/r toward the centre, body +y): |f| stays
    within 0.5 % of g, so the quasi-static test keeps those samples, but their gravity is tilted ~5.8 deg in roll.
    Per-sample tilt then shifts the offset by ~Z sin(5.8 deg) ~ 40 counts; the mean level frame of the quasi-static
    samples (the car standing before and after) does not, nor does the gyro's rotation axis, which turn-only then
    takes: the turn's readings lie in the plane normal to it."""
    s = simulate_vehicle(seed=4, distortion=np.diag([490.0, 490.0, 490.0]), centripetal_mps2=1.0, tilt_deg=1.0)
    turn = steps.prepare("turn", s.recordings["turn"])
    g = gravity.turn_gravity(turn)
    assert g.mode == "mean level frame" and any("centripetal" in r for r in g.reasons)
    assert g.n_frame >= gravity.LEVEL_FRAME_MIN_SAMPLES and "level_frame_note" not in g.info
    r = methods.turn_only(turn, SITE)
    assert r.quality["gravity_mode"] == "mean level frame"
    assert any("mean level frame" in st for st in r.steps)
    # the car stood long enough for a level frame at rest; the rotation axis is still preferred (see
    # tests/vehicle/test_level_frame.py for a car that brakes and speeds up, which fakes tilt at rest)
    assert r.quality["gravity_info"]["level_frame_source"] == "gyro rotation axis"
    err = r.offset - s.total_offset
    # the vehicle's 0.5 deg bumps leak the vertical field (~420 counts) into the horizontal: ~4 counts, stated
    assert np.all(np.abs(err) < 3 * r.offset_std), (err, r.offset_std)
    assert np.all(np.abs(err[:2]) < 6)
    worst = worst_heading_error_deg(r.offset, r.matrix, s.truth)
    forced = methods.turn_only(turn, SITE, gravity="per-sample")
    worst_forced = worst_heading_error_deg(forced.offset, forced.matrix, s.truth)
    assert worst < 2.5 and worst_forced > 3 * worst, (worst, worst_forced)
    assert np.linalg.norm(forced.offset[:2] - s.total_offset[:2]) > 20
    # tilt-aware (bench W and dip) with the same turn: the mean frame keeps it within the spec's 1.5 counts
    p = prepared(s)
    ta = methods.tilt_aware(steps.bench_step(p["bench"]), p["turn"], p["vehicle_level"])
    assert ta.quality["gravity_mode"] == "mean level frame"
    assert np.all(np.abs(ta.offset - s.total_offset) < 1.5), ta.offset - s.total_offset


def test_static_turn_keeps_per_sample_gravity(preps):
    assert gravity.turn_gravity(preps["turn"]).mode == "per-sample"


# ------------------------------------------------------------------------------------------------ real data
#: ASSUMED site/date of the VN-100 recording (not in the log; see benchmarks/results_vn100.md)
VN_SITE = dict(lat=42.339, lon=-71.089, date="2024-03-01", field_model="igrf14")
#: horizontal centre of the benchmark-local ellipse fit (level-projected, calibration window), gauss
VN_SIMPLE_CENTRE = (-0.1459, -0.0624)


@pytest.fixture(scope="module")
def vn100():
    from compasscal.io import read_recording

    return read_recording(shared_data("real/vn100_car_circles_aryaman.csv"), units="gauss")


def test_vn100_turn_only(vn100):
    """Regression check on the real car, not the justification of a rule: vn100 is the only ground-vehicle recording
    and a judging recording (benchmarks/real/manifest.toml), so no threshold or choice may rest on it. Turn-only's
    level-frame rule is set on simulated drives with known truth (tests/vehicle/test_level_frame.py); this test pins
    what the product gives here today, so that a change to it shows.

    Per-sample tilt is unreliable (centripetal acceleration), the mean level frame is used.

    The data do not support a 1-deg calibration: the car's field changes between circles (the benchmark finds the
    circle centre 10.9 mgauss apart between the calibration window and the later circles, ~11 % of the in-car
    horizontal field of ~0.1 gauss, i.e. ~6 deg of heading), so at the default threshold the fit is refused, naming
    the predicted error. With the threshold raised it is accepted, and its horizontal offset agrees with the simple
    horizontal ellipse fit within 15 mgauss: that between-circle change (10.9 mgauss) plus the different samples
    (whole log vs calibration window), and within twice the fit's own stated 1-sigma."""
    with pytest.raises(FitRefused, match=r"method turn-only: predicted 1-sigma heading error \d+(\.\d+)? deg"):
        run_vehicle({"turn": vn100}, method="turn-only", **VN_SITE)
    vr = run_vehicle({"turn": vn100}, method="turn-only", max_heading_error_deg=10.0, **VN_SITE)
    r = vr.result
    q = r.quality
    assert q["gravity_mode"] == "mean level frame"
    assert any("centripetal" in x for x in q["gravity_reasons"])
    assert q["horizontal_scale_ratio"] < 1.5 and 15 < q["field_seen_uT"] < 100
    d = r.offset[:2] - np.array(VN_SIMPLE_CENTRE)
    assert np.all(np.abs(d) < 0.015), d
    assert np.all(np.abs(d) < 2 * r.offset_std[:2]), (d, r.offset_std)
    level = vr.calibration.quality.prediction.level
    assert 1.0 < level < 10.0


# ------------------------------------------------------------------------------------------------ QA: options
def _turn_only_args(sim_files):
    return ["vehicle", "--turn", str(sim_files / "sim_turn.csv"), "--vehicle-level",
            str(sim_files / "sim_vehicle_level.csv"), "--method", "turn-only", "--lat", str(SIM_SITE["lat"]),
            "--lon", str(SIM_SITE["lon"]), "--alt-km", str(SIM_SITE["alt_km"]), "--date", SIM_SITE["date"]]


def test_turn_only_gain_checked_against_the_turns_horizontal_scale(sim, preps, sim_files, tmp_path, capsys):
    F_uT = methods.wmm(SITE)["total_nT"] / 1000
    h_gain = math.sqrt(471.5 * 504.0) / F_uT   # ~9.0 counts/uT: what the simulated turn's ellipse shows
    # 2.2x (a range setting or unit mix-up) moved Z by ~500 counts with rc 0: now refused with both numbers
    with pytest.raises(FitRefused, match=r"--gain 20 counts/uT against the turn's horizontal scale 9\.0\d"):
        methods.turn_only(preps["turn"], SITE, gain=20.0)
    out = tmp_path / "cal.json"
    rc = main(_turn_only_args(sim_files) + ["--gain", "20", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 3 and not out.exists() and "2.22x" in err and "Z offset" in err
    # within the tolerance but well off (14 %): accepted, warned with both numbers and the Z shift
    r = methods.turn_only(preps["turn"], SITE, gain=1.14 * h_gain)
    w = [x for x in r.warnings if "horizontal scale" in x]
    assert len(w) == 1 and f"--gain {1.14 * h_gain:g}" in w[0] and "9.0" in w[0]
    shift = r.quality["gain_check"]["z_offset_shift"]
    assert shift == pytest.approx(-0.14 * h_gain * methods.wmm(SITE)["down_nT"] / 1000, rel=0.05)
    # the true z gain (7 % above the horizontal mean): no gain warning
    r = methods.turn_only(preps["turn"], SITE, gain=504.5 / F_uT)
    assert not [x for x in r.warnings if "horizontal scale" in x]
    assert abs(r.quality["gain_check"]["ratio"] - 504.5 / math.sqrt(471.5 * 504.0)) < 0.02
    # too small by the same factor is refused too
    with pytest.raises(FitRefused, match="0.45x"):
        methods.turn_only(preps["turn"], SITE, gain=h_gain / 2.22)


@pytest.mark.parametrize("extra, message", [
    (["--method", "known-heading", "--heading", "63", "--gain", "9", "--heading-std", "-1"], "--heading-std"),
    (["--method", "known-heading", "--heading", "63", "--gain", "9", "--heading-std", "0"], "--heading-std"),
    (["--method", "known-heading", "--heading", "400", "--gain", "9"], "--heading 400 is outside -180..360"),
    (["--method", "known-heading", "--heading", "nan", "--gain", "9"], "--heading nan"),
    (["--max-heading-error", "0"], "--max-heading-error"),
    (["--max-heading-error", "inf"], "--max-heading-error"),
    (["--max-heading-error", "nan"], "--max-heading-error"),
    (["--gain", "-1"], "--gain must be a positive finite"),
    (["--gain", "0"], "--gain must be a positive finite"),
    (["--gain", "inf"], "--gain must be a positive finite"),
    (["--lat", "95"], "--lat 95 is outside -90..90"),
    (["--lat", "nan"], "--lat nan"),
    (["--lon", "500"], "--lon 500 is outside"),
    (["--alt-km", "inf"], "--alt-km"),
    (["--date", "1800-01-01"], "outside IGRF-14's validity 1900.0-2030.0"),   # auto: IGRF-14 before 2025
    (["--date", "2015-06-01", "--field-model", "wmm2025"], "--field-model igrf14"),
])
def test_vehicle_options_validated(sim_files, capsys, extra, message):
    rc = main(_turn_only_args(sim_files) + extra)
    err = capsys.readouterr().err
    assert rc == 2 and message in err, err
    assert "--allow-extrapolation" not in err and "--model " not in err  # options vehicle does not have


def test_heading_wrapped_from_minus_180_with_a_note():
    from compasscal.vehicle.workflow import check_heading
    assert check_heading(63.0) == (63.0, None)
    h, note = check_heading(-30.0)
    assert h == 330.0 and "taken as 330" in note
    assert check_heading(360.0)[0] == 0.0 and check_heading(-180.0)[0] == 180.0
    assert check_heading(-1e-13)[0] < 360.0
    for bad in (400.0, -181.0, float("inf")):
        with pytest.raises(InputError, match="--heading"):
            check_heading(bad)


def test_known_heading_negative_heading_same_result(sim):
    recs = {"vehicle_level": sim.recordings["vehicle_level"]}
    kw = dict(method="known-heading", lat=SITE.lat_deg, lon=SITE.lon_deg, alt_km=SITE.alt_km, date=SITE.date,
              gain=9.3, max_heading_error_deg=100.0)
    a = run_vehicle(recs, heading_deg=350.0, **kw)
    b = run_vehicle(recs, heading_deg=-10.0, **kw)
    assert np.allclose(a.calibration.offset, b.calibration.offset)
    assert any("taken as 350" in n for n in b.notes) and "note: --heading -10" in b.text()


def test_vehicle_date_as_decimal_year(sim_files, capsys):
    args = _turn_only_args(sim_files)
    args[args.index("--date") + 1] = "2026.5"
    assert main(args + ["--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["vehicle"]["site"]["date"] == "2026.5"
    ref = args.copy()
    ref[ref.index("--date") + 1] = "2026-07-02"  # 2026.5 is 2 July
    assert main(ref + ["--json"]) == 0
    other = json.loads(capsys.readouterr().out)
    assert np.allclose(data["offset"], other["offset"], atol=0.05)


def test_report_links_to_the_bench_report(sim_files, tmp_path, capsys):
    import re
    from urllib.parse import urlsplit
    rep = tmp_path / "rep"
    assert main(["vehicle", str(sim_files / "sim.plan.toml"), "--report", str(rep)]) == 0
    html = (rep / "index.html").read_text(encoding="utf-8")
    links = re.findall(r'<a\s[^>]*href="([^"]*)"', html)
    assert "bench/index.html" in links
    for href in links:   # every link is an anchor of the page or a relative file that exists
        parts = urlsplit(href)
        assert not parts.scheme and not parts.netloc and not href.startswith("/"), href
        if not href.startswith("#"):
            assert (rep / parts.path).is_file(), href
    # otherwise self-contained: images embedded, nothing fetched
    assert not re.search(r"https?://", html)
    assert all(src.startswith("data:") for src in re.findall(r'\ssrc="([^"]*)"', html))
    assert "<script" not in html.lower() and "<link" not in html.lower()
    # without a bench there is no bench report and no link to one
    rep2 = tmp_path / "rep2"
    assert main(_turn_only_args(sim_files) + ["--report", str(rep2)]) == 0
    assert "bench/index.html" not in (rep2 / "index.html").read_text(encoding="utf-8")
    assert not (rep2 / "bench").exists()


def test_write_vehicle_simulation_sample_counts(tmp_path):
    from compasscal.io import read_csv
    from compasscal.vehicle import write_vehicle_simulation
    write_vehicle_simulation(tmp_path / "a.csv", samples=600)
    truth = json.loads((tmp_path / "a.truth.json").read_text())
    assert truth["samples"] == {"bench": 600, "bench_level": 60, "turn": 600, "vehicle_level": 60, "reference": 600}
    assert len(read_csv(tmp_path / "a_turn.csv", units="counts")) == 600
    assert "600 turn" in (tmp_path / "a.plan.toml").read_text()
    write_vehicle_simulation(tmp_path / "b.csv", n_turn=300, n_level=40)
    assert json.loads((tmp_path / "b.truth.json").read_text())["samples"] == {
        "bench": 2000, "bench_level": 40, "turn": 300, "vehicle_level": 40, "reference": 2000}
    write_vehicle_simulation(tmp_path / "c.csv")   # the defaults are unchanged
    assert json.loads((tmp_path / "c.truth.json").read_text())["samples"]["turn"] == 2000
    for bad in (dict(samples=1), dict(samples=0), dict(n_turn=2.5), dict(n_level=True)):
        with pytest.raises(InputError, match="whole number of samples"):
            write_vehicle_simulation(tmp_path / "d.csv", **bad)


def test_wrong_known_heading_refused_by_the_reference_check(sim):
    with pytest.raises(FitRefused, match=r"differs from the full rotation \(--reference\)"):
        run_vehicle(dict(sim.recordings), method="known-heading", lat=SITE.lat_deg, lon=SITE.lon_deg,
                    date=SITE.date, heading_deg=sim.truth["heading_deg"] + 30.0)


# ------------------------------------------------------------------------------------------------ QA: field mismatch
def test_vn100_turn_only_warns_field_far_from_model(vn100):
    """The real car sees ~24.5 uT against the model's 51.4 uT: W scales the readings by ~2.1, which is said."""
    vr = run_vehicle({"turn": vn100}, method="turn-only", max_heading_error_deg=10.0, **VN_SITE)
    msgs = [w for w in vr.calibration.warnings if "differs from the model's total field" in w]
    assert len(msgs) == 1 and "\n" not in msgs[0]
    assert __import__("re").search(r"the field the fit sees, 2\d\.\d uT, differs from the model's total field F 51\.\d\d uT by "
                     r"-5\d % \(more than 20 %\), so W scales the readings by 2\.\d\d: check --units, a sensor shielded "
                     r"or surrounded by steel, or a sensor gain error", msgs[0]), msgs[0]


def test_turn_only_no_field_warning_when_field_matches_model(sim):
    site = dict(lat=SITE.lat_deg, lon=SITE.lon_deg, date=SITE.date)
    vr = run_vehicle({"turn": sim.recordings["turn"]}, method="turn-only", **site)
    assert not any("differs from the model's total field" in w for w in vr.calibration.warnings)
