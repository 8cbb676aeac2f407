"""compasscal against the calibrations our users compare it with, on the same simulated recordings.

    .venv/bin/python benchmarks/bench_peers.py [--seeds 20] [--quick]

Peers (``benchmarks/peers/``, each a re-implementation that cites the source it follows):

* ArduPilot ``CompassCalibrator`` (``libraries/AP_Compass/CompassCalibrator.cpp``): samples fed one by one through
  its 300-sample thinning buffer; "strict" = what it reports when the data end (a buffer never filled = still
  running = no calibration), "fit on buffer" = the same fits run on the partial buffer (not ArduPilot behaviour; it
  shows the quality of the fit itself);
* PX4 (``src/modules/commander/mag_calibration.cpp`` + ``lm_fit.cpp``), with the WMM field strength from GPS;
* MATLAB ``magcal`` 'auto', re-implemented from MathWorks' documentation (not MATLAB itself);
* compasscal ``calibrate(recording, field_strength=50.0)`` (auto, with the accelerometer) and ``use_accel=False``.

Data: ``compasscal.simulation.simulate`` with motion "sphere" and "tilt" (max_tilt_deg 20: pitch and roll each
<= 20 deg, <= 28 from level), N = 300 and 1000,
noise 0.3 uT, 50 uT field (dip 60 deg), misalignment_deg 1.5 (magnetometer vs accelerometer/body), simulator
defaults otherwise (|hard iron| 50 uT, +-5 % soft iron, 2 deg non-orthogonality), seeds 0..19.

Metrics per method and scenario: hard-iron RMSE (|o_fit - o_true|, RMS over the runs that returned parameters),
worst heading error at 30 deg tilt (noise-free readings of the true sensor at 30 deg tilt in 8 tilt directions x
360 deg of yaw, calibrated with the fitted parameters, tilt-compensated with the *true* pitch/roll, compared with
the true yaw; median and max over seeds; and the same after removing the rotation between the fitted and the true
correction (Procrustes), which no magnetometer-only fit can observe), and counts: "success" reported, failures (no parameters), NaN
parameters, and "success" reported while the worst heading error exceeds 2 deg.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from compasscal.pipeline import calibrate  # noqa: E402
from compasscal.core.errors import CompassCalError  # noqa: E402
from compasscal.geometry.heading import tilt_compensated_heading, wrap180  # noqa: E402
from compasscal.simulation import field_ned, simulate  # noqa: E402
from compasscal.geometry.rotations import R_body_to_ned_from_euler  # noqa: E402
from peers import PeerResult, ardupilot, magcal, px4  # noqa: E402

FIELD_UT = 50.0
DIP_DEG = 60.0
BAD_HEADING_DEG = 2.0
METHODS = ("ArduPilot (strict)", "ArduPilot (fit on buffer)", "PX4", "magcal 'auto' (docs re-impl.)",
           "compasscal auto (accel)", "compasscal use_accel=False")


NOTES = """
(Written for the 20-seed run of this commit; the table above is regenerated, these notes are not.)

* **With the accelerometer, compasscal is the only method under 2 deg** at 30 deg tilt in every scenario: the 1.5 deg
  magnetometer-accelerometer misalignment and the 2 deg non-orthogonality leave a rotation that no magnetometer-only
  fit can observe (a symmetric W cannot represent it); at dip 60 deg it costs about 3.5-5.5 deg of worst heading at
  30 deg tilt. The last column removes that rotation: on full-sphere data ArduPilot's and PX4's fits are then as
  good as compasscal's magnetometer-only fit (~0.2 deg) -- the LM sphere-then-ellipsoid fits are sound.
* **compasscal use_accel=False is no better than the peers here.** On full-sphere data it matches them. On
  tilt-limited data it refuses most runs (18 of 20 at N=300, 11 of 20 at N=1000: the field covers 22-24 % of the
  sphere, below what the full model needs, or the data determine it too poorly, and no smaller model passes), a
  refusal no peer gives; but the runs it returns (2 and 9) all exceed 2 deg (median 3.9 / 3.5 deg, on other seeds
  than PX4's 5.4 / 5.6, so not like for like), with hard iron similar to PX4's. Returning those at all is a finding
  against us, not for us.
* **auto's held-back model choice is gated** (``compasscal.pipeline.choice.decidable``, issue 20). simulate(N,
  duration_s=120) samples at N / 120 Hz: at N=300 (2.5 Hz) a 1 s pair of the criterion spans 3 gyro samples, each
  the central difference of the sampled attitude, 25 deg apart on the sphere, and the criterion's floor (the
  noise-free true field's pair cost, 9-10 deg on the sphere, 0.5 on tilt) is the gyro's, not the calibration's: it
  ranked sphere / axis fits first on 5 of 20 sphere and 2 of 20 tilt seeds (worst heading 3.3-6.0 deg where
  full-accel reaches 0.1-0.7). Where a pair spans fewer than 5 gyro samples, or integrating the gyro on every other
  sample moves the held-back field directions by more than 75 % of the best candidate's criterion (the sphere at
  N=1000: 92-96 %), auto now chooses as before the criterion (full-accel where its rotation holds up, else BIC) and
  says why in ``quality["model_choice"]["why"]``; every run above is then within 0.7 deg. The BROAD tuning trials
  (70 Hz: 71 samples per pair, floor 6-27 % of the criterion) keep their choices, as does every recording of
  ``benchmarks/real/bench_real.py``.
* **PX4** never refused and never produced NaN; on tilt-limited data it has the smallest heading error of the
  magnetometer-only methods that return every run (its 240-sample thinning spreads the few distinct directions
  evenly). It reports success on (almost) every run, including the 18-20 tilt-limited runs whose worst heading is 5-9
  deg: its only acceptance tests are finiteness, 0.2 <= radius < 0.7 Gauss and positive diagonal.
* **ArduPilot (strict)** completes only when the stream gives it 300 well-separated samples twice (before and after
  thinning): never with N=300, and never on +-20 deg tilt data (the buffer stalls at ~150-200 samples), so it reports
  no calibration rather than a bad one -- arguably the right answer for tilt-limited data. With N=1000 full-sphere
  data it succeeds 20/20 with a hard-iron RMSE (0.048 uT) twice compasscal's (0.021 with the accelerometer, 0.025
  without). Its fit on a partial tilt-limited buffer is poor (hard iron ~17-22 uT) yet passes ``fit_acceptable``
  (fitness <= 16 mGauss): the fitness only measures the radius residual on the samples it has.
* **magcal 'auto'** (our re-implementation from the documentation: algebraic least-squares ellipsoid, 'auto' by the
  AN4246 fit error) is ~4x worse in hard iron than the LM fits on full-sphere data (algebraic fits are biased by
  noise) and on tilt-limited data once picked a degenerate ellipsoid (worst heading 179 deg) without any failure
  signal. Real MATLAB may differ in details its documentation does not state.
* Not modelled (see each module's docstring): ArduPilot's orientation check, retries and newer WMM radius
  correction; PX4's per-side orientation detection and time limits; float32 arithmetic in both.
"""


def worst_heading_error_30(offset, matrix, sim) -> float:
    """Worst |heading error| (deg) over 360 deg of yaw at 30 deg tilt in 8 directions, true pitch/roll."""
    D, o_true = sim.truth.distortion, sim.truth.offset
    yaw = np.radians(np.arange(360.0))
    bned = field_ned(FIELD_UT, DIP_DEG)
    t = np.radians(30.0)
    worst = 0.0
    for a in np.radians(np.arange(0.0, 360.0, 45.0)):
        pitch, roll = t * np.cos(a), t * np.sin(a)
        R = R_body_to_ned_from_euler(yaw, np.full_like(yaw, pitch), np.full_like(yaw, roll))
        b_body = np.einsum("nji,j->ni", R, bned)
        m = b_body @ D.T + o_true
        bc = (m - offset) @ np.asarray(matrix).T
        h = tilt_compensated_heading(bc, np.degrees(pitch), np.degrees(roll)).heading_deg
        worst = max(worst, float(np.max(np.abs(wrap180(h - np.degrees(yaw))))))
    return worst


def best_rotation(W_fit, W_true):
    """Q W_fit with the rotation Q closest to W_true (orthogonal Procrustes): removes the part of the error that a
    magnetometer-only fit cannot observe (a rotation of the sensor axes), to judge the fit itself."""
    U, _, Vt = np.linalg.svd(W_true @ np.asarray(W_fit).T)
    if np.linalg.det(U @ Vt) < 0:
        U[:, -1] *= -1
    return (U @ Vt) @ W_fit


def run_compasscal(sim, use_accel: bool) -> PeerResult:
    name = "compasscal auto (accel)" if use_accel else "compasscal use_accel=False"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cal = calibrate(sim.recording, field_strength=FIELD_UT, use_accel=use_accel)
    except CompassCalError as err:      # FitRefused: compasscal says no, with the reason
        return PeerResult(name, None, None, False, f"refused: {str(err).splitlines()[0][:80]}", len(sim.recording))
    return PeerResult(name, np.asarray(cal.offset), np.asarray(cal.matrix), True, f"model {cal.model}",
                      len(sim.recording))


def run_one(motion: str, n: int, seed: int) -> dict[str, PeerResult]:
    sim = simulate(n, motion=motion, max_tilt_deg=20.0, noise_std=0.3, field_strength=FIELD_UT, dip_deg=DIP_DEG,
                   misalignment_deg=1.5, seed=seed)
    mag = sim.recording.mag
    strict, buffered = ardupilot.calibrate(mag, to_mgauss=10.0, seed=seed)
    out = {METHODS[0]: strict, METHODS[1]: buffered,
           METHODS[2]: px4.calibrate(mag, to_gauss=0.01, field_gauss=FIELD_UT / 100.0),
           METHODS[3]: magcal.calibrate(mag, "auto"),
           METHODS[4]: run_compasscal(sim, True), METHODS[5]: run_compasscal(sim, False)}
    for r in out.values():
        r.extra["hard_iron_err"] = float(np.linalg.norm(r.offset - sim.truth.offset)) if r.finite else None
        r.extra["heading30"] = worst_heading_error_30(r.offset, r.matrix, sim) if r.finite else None
        r.extra["heading30_rot"] = (worst_heading_error_30(r.offset, best_rotation(r.matrix, sim.truth.matrix), sim)
                                    if r.finite else None)
    return out


def summarise(results: list[dict[str, PeerResult]]) -> dict[str, dict]:
    rows = {}
    for m in METHODS:
        rs = [r[m] for r in results]
        errs = [r.extra["hard_iron_err"] for r in rs if r.extra["hard_iron_err"] is not None]
        heads = [r.extra["heading30"] for r in rs if r.extra["heading30"] is not None]
        heads_rot = [r.extra["heading30_rot"] for r in rs if r.extra["heading30_rot"] is not None]
        nan = sum(1 for r in rs if r.offset is not None and not r.finite)
        rows[m] = {
            "runs": len(rs),
            "with_params": len(errs),
            "success": sum(r.success_reported for r in rs),
            "failed": sum(1 for r in rs if r.offset is None or r.matrix is None),
            "nan": nan,
            "success_but_bad": sum(1 for r in rs if r.success_reported and r.extra["heading30"] is not None
                                   and r.extra["heading30"] > BAD_HEADING_DEG),
            "hard_iron_rmse": float(np.sqrt(np.mean(np.square(errs)))) if errs else None,
            "heading30_median": float(np.median(heads)) if heads else None,
            "heading30_max": float(np.max(heads)) if heads else None,
            "heading30_rot_median": float(np.median(heads_rot)) if heads_rot else None,
            "statuses": sorted({r.status for r in rs if not r.success_reported})[:3],
        }
    return rows


def _f(v, d=3):
    return "—" if v is None else f"{v:.{d}g}"


def table(scenarios: dict[tuple[str, int], dict[str, dict]]) -> str:
    lines = ["| scenario | method | success reported | failed (no params) | NaN | success but worst heading > 2° | "
             "hard-iron RMSE (µT) | worst heading @30° tilt, median / max (°) | same, fit's axis rotation removed, median (°) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (motion, n), rows in scenarios.items():
        for m, s in rows.items():
            lines.append(f"| {motion} N={n} | {m} | {s['success']}/{s['runs']} | {s['failed']} | {s['nan']} | "
                         f"{s['success_but_bad']} | {_f(s['hard_iron_rmse'])} | "
                         f"{_f(s['heading30_median'])} / {_f(s['heading30_max'])} | {_f(s['heading30_rot_median'])} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--quick", action="store_true", help="3 seeds")
    ap.add_argument("--no-write", action="store_true", help="do not write benchmarks/results_peers.md")
    args = ap.parse_args(argv)
    seeds = 3 if args.quick else args.seeds
    t0 = time.time()
    scenarios: dict[tuple[str, int], dict[str, dict]] = {}
    notes: dict[tuple[str, int], dict[str, list[str]]] = {}
    for motion in ("sphere", "tilt"):
        for n in (300, 1000):
            res = [run_one(motion, n, seed) for seed in range(seeds)]
            scenarios[(motion, n)] = summarise(res)
            notes[(motion, n)] = {m: scenarios[(motion, n)][m]["statuses"] for m in METHODS}
            print(f"{motion} N={n}: done ({time.time() - t0:.0f} s)", file=sys.stderr)
    text = table(scenarios)
    print(text)
    status_lines = []
    for (motion, n), per in notes.items():
        for m, st in per.items():
            if st:
                status_lines.append(f"- {motion} N={n}, {m}: " + "; ".join(st))
    if not args.no_write and not args.quick:
        md = [
            "# compasscal vs ArduPilot, PX4, MATLAB magcal (re-implementations)", "",
            "Command: `.venv/bin/python benchmarks/bench_peers.py` "
            f"({seeds} seeds, {time.time() - t0:.0f} s, Python {platform.python_version()}, numpy {np.__version__}).",
            "", __doc__.split("\n\n", 2)[2].strip(), "",
            "## Results", "", text, "",
            "## What the failures were (up to three distinct messages per row)", "",
            *status_lines, "",
            "## Reading the table", "", NOTES.strip(), "",
        ]
        out = HERE / "results_peers.md"
        out.write_text("\n".join(md), encoding="utf-8")
        print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
