"""Every plausibility limit and default that more than one part of compasscal decides with, named once.

Layer 0: no project imports. A module that judges with one of these imports it from here, so that the pipeline,
the calibration file, export and the vehicle workflow can never disagree about what is plausible.
"""

from __future__ import annotations

import math

#: Earth's field strength anywhere on the surface (uT), with margin (the WMM spans ~22-67 uT; ArduPilot accepts
#: 150-950 mGauss): a fitted or stored field outside it means wrong units or a disturbed site
EARTH_FIELD_UT = (15.0, 100.0)
#: Earth's main field strength over the surface by the WMM (uT, rounded out): a fitted field is matched against
#: this range in each candidate unit to name the unit a recording is likely in
EARTH_FIELD_WMM_UT = (22.0, 67.0)
#: median size of the magnetometer readings outside which no unit explains them (a unit or scaling problem, refused
#: before the fits underflow or overflow): their 4th powers (moments of the algebraic fits) must stay far inside
#: float64's range, and no magnetometer unit in use comes near (tesla: 5e-5, nT: 5e4, raw counts: 1e2-1e4)
READING_MAGNITUDE_RANGE = (1e-30, 1e30)
#: dip (inclination) assumed when neither the data nor a location give one (mid-latitudes; the predicted heading
#: error grows with dip, so 60 deg is a cautious middle)
DEFAULT_DIP_DEG = 60.0
#: beyond this share of samples that are not quasi-static (the vehicle accelerates), per-sample tilt from the
#: accelerometer is unreliable and one mean level frame is suggested / used
DYNAMIC_SHARE = 0.2
#: gravity-direction uncertainty (rad) assumed for a recording without accelerometer that is taken as level
ASSUMED_LEVEL_STD_RAD = math.radians(2.0)
#: condition number of the Jacobian of a conditioned (unit-scale) magnetometer fit above which it is flagged as
#: ill-conditioned: full-sphere data give ~2-3, tilt-limited (20 deg) magnetometer-only data ~250, yaw-only > 1e3
MAX_JACOBIAN_CONDITION = 50.0
#: the same for the joint magnetometer-accelerometer fit (13 parameters, the dip among them)
MAX_JACOBIAN_CONDITION_JOINT = 100.0
#: log readers interpolate accelerometer/gyro onto magnetometer times only across gaps shorter than this (s)
MAX_RESAMPLE_GAP_S = 0.2

#: residual degrees of freedom a least-squares fit must keep beyond its parameters (n >= n_params + this), so that
#: the noise it estimates from its own residual cannot make the stated 1-sigma heading error more than 2x optimistic
#: (target (c)'s band) at 95 % confidence: sqrt(nu / chi2_{nu, 0.05}) / t_{nu}(0.8413) <= 2 first holds at nu = 5
#: (nu = 4: 2.08, 5: 1.88; tests/pipeline/test_pipeline_samples.py derives it). Replaces AN4246's fixed 50 / 100 / 150
RESIDUAL_DOF_MIN = 5

#: ``compasscal calibrate`` fits at most this many samples: a longer CSV is thinned while it is read (a
#: pseudo-random share by reading, compasscal.io.csv_stream.thin_recording). At 1e6 samples the parameters'
#: part of the predicted heading error is ~0.003 deg, far below what the model's own misfit adds; 10x more data
#: would cost 10x the time and memory for nothing a user can see (benchmarks/results_scale.md)
MAX_FIT_SAMPLES = 1_000_000

#: default heading-error limit, the one rule for every refusal on heading: calibrate, flight and vehicle refuse a
#: calibration whose predicted heading error (worst 1-sigma over yaw, level or at 30 deg tilt) exceeds it, and export
#: refuses a parameter file whose unexpressed mounting rotation costs more (--max-heading-error in each). The whole
#: predicted figure (parameters, a simpler model's misfit, the gyro-measured rotation's uncertainty, an uncompensated lag;
#: each candidate is first judged on its parameter part). What no fit can determine is assumed and stated apart,
#: not refused on. The rule it is set by, on the tuning recordings of benchmarks/real/manifest.toml only (issue 20):
#: the smallest value at which no tuning recording is refused where a plain ellipsoid reaches < 5 deg (target (a)),
#: while every accepted one is realised within 2x its prediction (target (c)); 1 deg refused broad_03, whose plain
#: ellipsoid reaches 3.5 deg. Today's tuning figures (the judged part, lag apart; benchmarks/real/bench_real.py,
#: 2026-12-25): accepted ckexplorer 0.70, magcal_fixture_ab 1.42, broad_31 1.47, broad_03 1.72, broad_09 1.98,
#: broad_35's magnet phase 2.25, and broad_01, whose input kept as it stands states 2.83 from its own misfit
#: (pipeline.prediction.identity_prediction; 2.98 with its lag, 1.74 realised, the input tying the best peer), each
#: realised within 2x and beating or tying every baseline; refused broad_16 (its full fit 21.7, full-accel's rotation
#: unobserved; a plain ellipsoid 58 deg), broad_35 (12.9) and broad_27 (implausible field strength). broad_01 asks
#: for >= 2.83 (at 2.5 it is refused where a plain ellipsoid reaches 4.0 deg, a miss of (a)); 3.0 is that, rounded
#: up: the tuning table meets (a) on 10 of 10 and (b) on 7 of 7. The judging recordings were not used to choose it:
#: what it does there is reported in benchmarks/real/results.md, not a reason for the value.
MAX_HEADING_ERROR_DEG = 3.0


__all__ = ["MAX_FIT_SAMPLES", "READING_MAGNITUDE_RANGE", "RESIDUAL_DOF_MIN", "EARTH_FIELD_UT", "EARTH_FIELD_WMM_UT", "DEFAULT_DIP_DEG", "DYNAMIC_SHARE",
           "ASSUMED_LEVEL_STD_RAD", "MAX_JACOBIAN_CONDITION",
           "MAX_JACOBIAN_CONDITION_JOINT", "MAX_RESAMPLE_GAP_S", "MAX_HEADING_ERROR_DEG"]
