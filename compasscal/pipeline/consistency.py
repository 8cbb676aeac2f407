"""Does the model describe the data at all? Tests a fit must pass whatever its parameter covariance says.

The covariance an estimator reports assumes that the model is right and only the noise is random: with many
samples it shrinks to nothing even when the samples are not a distorted sphere at all (uniform noise in a cube,
field directions unrelated to the attitude). Two figures catch that, both in radians of field direction so that one
limit serves both:

* field scatter s = RMS(|b| - F) / F, the radial misfit. Whatever causes it (noise or an unmodelled distortion), a
  radial error of s F comes with a transverse one of the same order, so the direction of a calibrated sample, and
  with it the heading, is uncertain by at least s rad (s F / H >= s).
* dip scatter: the robust spread (1.4826 x MAD, which tolerates up to half of the samples disturbed, e.g. by
  accelerations that the quasi-static mask let through) of the angle between the calibrated field and the
  accelerometer's down vector on quasi-static samples. Where the model holds, that angle is the site's dip, the
  same in every attitude.

Either above MODEL_MISFIT_LIMIT_RAD refuses the fit (see the limit for the argument). Below it, the radial residual
is compared with the sensor noise floor from sample-to-sample differences: a residual significantly larger than
the noise (chi-square test) whose excess costs more heading than allowed and than predicted gives a loud warning
(the model does not describe all of the data) rather than a refusal, because the noise floor from differences is
itself unreliable on recordings of isolated static shots.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry.heading import measured_dip_deg
from .represent import scaled_dof

#: largest field scatter (relative RMS of |b| - F) and dip-angle scatter (rad) a fit may leave: 0.1, i.e. 10 % of
#: the field or 5.7 deg. Argument: a magnetometer's white noise is below ~1 % of Earth's field (datasheets: 0.2-0.5
#: uT against 25-65 uT; 16-bit quantisation far below), and the tuning recordings (benchmarks/real/manifest.toml)
#: whose fits auto accepts leave at most 3.2 % scatter (broad_01) and 1.8 deg robust dip scatter (ckexplorer), on
#: the first 60 % as bench_real fits them: 10 % is 3x the worst. Beyond it a single calibrated sample's heading is uncertain by more than 5.7 deg whatever
#: the cause, and the linearised covariance behind the predicted error no longer holds (its noise bias sigma^2 / F
#: reaches 1 % of F): the model does not describe the data.
MODEL_MISFIT_LIMIT_RAD = 0.1
#: significance of the chi-square test of the radial residual against the noise floor (one false alarm in 1000)
RESIDUAL_TEST_ALPHA = 1e-3
#: a residual this many times the noise floor's variance is a field the model misses (a time-varying interference,
#: say), not hand-held dynamics: its excess then enters the predicted heading error. Set on the tuning recordings
#: (benchmarks/real/manifest.toml), whose accepted fits leave 2.5-5.5x (broad_09 2.5, ckexplorer 3.2, broad_01 5.5:
#: motion that costs little heading); a simulated flight through calibrate (current interference 5-60 A, no current
#: term) leaves 180x and stated 1.8 deg where the truth was 10.5
RESIDUAL_IN_PREDICTION_RATIO = 20.0
#: quasi-static samples the dip test needs (as many as gravity needs to enter a fit)
MIN_DIP_SAMPLES = 100
#: 1.4826 x MAD estimates a Gaussian standard deviation
_MAD_TO_STD = 1.4826


def _upper_gamma_q(a: float, x: float) -> float:
    """Regularised upper incomplete gamma Q(a, x): the series of P below x = a + 1, Lentz's continued fraction of Q
    above (Numerical Recipes 6.2), to ~1e-15 relative."""
    if x <= 0.0:
        return 1.0
    log_prefactor = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:
        term = total = 1.0 / a
        k = a
        while abs(term) > abs(total) * 1e-16:
            k += 1.0
            term *= x / k
            total += term
        return 1.0 - total * math.exp(log_prefactor)
    tiny = 1e-300
    b = x + 1.0 - a
    c, d = 1.0 / tiny, 1.0 / b
    h = d
    i = 0
    while True:
        i += 1
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16 or i > 100_000:
            break
    return math.exp(log_prefactor) * h


def chi2_upper_quantile(alpha: float, dof: float) -> float:
    """x with P(chi2_dof > x) = alpha, i.e. scipy's ``chi2.isf(alpha, dof)`` (to ~1e-12 relative).

    By hand (Newton's method on log Q(dof / 2, x / 2), started from Wilson-Hilferty) so that calibrate imports no
    scipy at all: scipy.special alone cost 1.2 s of CPU at start-up with scipy 1.17 (issue 23)."""
    from statistics import NormalDist

    a = 0.5 * float(dof)
    z = NormalDist().inv_cdf(1.0 - float(alpha))
    h = 2.0 / (9.0 * float(dof))
    x = max(float(dof) * (1.0 - h + z * math.sqrt(h)) ** 3, 1e-3) / 2.0   # gamma(a) scale: chi2 / 2
    log_alpha = math.log(alpha)
    last = math.inf
    for _ in range(100):
        q = _upper_gamma_q(a, x)
        if not q > 0.0:
            x *= 0.5
            continue
        density = math.exp(-x + (a - 1.0) * math.log(x) - math.lgamma(a))
        step = (math.log(q) - log_alpha) * q / density     # d log Q / dx = -density / Q
        x_new = x + step
        x = x_new if x_new > 0 else 0.5 * x
        if abs(step) <= 1e-14 * x or (abs(step) >= 0.5 * last and abs(step) <= 1e-11 * x):
            break   # converged, or down to rounding (Q's own ~1e-15 relative error)
        last = abs(step)
    return 2.0 * x


def _median_1d(a: np.ndarray) -> float:
    """np.median of a finite 1-D array, by one in-place partition of a copy: ~5x faster than np.median (which
    partitions about both middle elements and scans for NaN first); the same value to the bit."""
    a = np.array(a, dtype=np.float64)
    h = a.size // 2
    a.partition(h)
    return float(a[h]) if a.size % 2 else float((a[:h].max() + a[h]) / 2.0)


def robust_std(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """1.4826 x median absolute deviation: a standard deviation that ignores up to half of the samples."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0 or x.ndim > 2 or np.isnan(x).any():
        centre = np.expand_dims(np.median(x, axis=axis), axis)
        return _MAD_TO_STD * np.median(np.abs(x - centre), axis=axis)
    rows = np.moveaxis(x, axis, -1).reshape(-1, x.shape[axis])   # one row per figure
    out = np.array([_median_1d(np.abs(r - _median_1d(r))) for r in rows])
    return _MAD_TO_STD * (out.reshape(np.moveaxis(x, axis, -1).shape[:-1]) if x.ndim > 1 else out[0])


def noise_floor(values: np.ndarray) -> float:
    """White-noise std per axis from second differences x[k+1] - 2 x[k] + x[k-1] in time order, robust
    (1.4826 MAD / sqrt 6: white noise gives them variance 6 sigma^2), RMS over axes; NaN with fewer than 10.

    Second rather than first differences: a sensor turning steadily moves its reading by a similar step every
    sample, which first differences take for noise (a 1000-sample sweep of the sphere: 4x the true noise) and
    second differences cancel; what remains of the motion (its curvature) only adds, so this is still an upper
    bound. Independent samples (isolated static shots) give the spread of the data, not the noise."""
    xT = np.asarray(values, dtype=np.float64).T
    # axis by axis on contiguous rows (3, N): the medians are the cost, and they are ~2x faster on contiguous data
    d = xT[:, 2:] - 2.0 * xT[:, 1:-1] + xT[:, :-2]
    finite = np.isfinite(d[0] + d[1] + d[2])
    if not finite.all():
        d = d[:, finite]
    if d.shape[1] < 10:
        return float("nan")
    return float(np.sqrt(np.mean(robust_std(d, axis=1) ** 2)) / math.sqrt(6.0))


def check_model(field_body: np.ndarray, residual: np.ndarray, field_strength: float, inflation: float,
                accel_static: np.ndarray | None, n_total: int | None = None) -> dict:
    """The consistency figures of one fit: field and dip scatter against MODEL_MISFIT_LIMIT_RAD, the residual
    against the noise floor. ``field_body`` = the calibrated samples in time order, ``residual`` = |b| - F,
    ``inflation`` = the variance inflation of correlated residuals ((1 + rho) / (1 - rho)), ``accel_static`` = the
    accelerometer on the same rows with NaN where a sample is not quasi-static (or None), ``n_total`` = the samples
    the rows represent where they are a representative sample of a longer recording (the residual test counts
    them; ``pipeline.represent``)."""
    out: dict = {"model_misfit_limit_rad": MODEL_MISFIT_LIMIT_RAD}
    r = residual[np.isfinite(residual)]
    if r.size == 0 or not field_strength > 0:
        return out
    rms = float(np.sqrt(np.mean(r * r)))
    out["relative_field_scatter"] = rms / field_strength
    sigma = noise_floor(field_body)
    out["noise_floor"] = sigma
    if math.isfinite(sigma) and sigma > 0:
        # radial residual of isotropic white noise: variance sigma^2 per sample; correlated residuals carry fewer
        # independent samples, N / inflation
        dof = max(scaled_dof(r.size, n_total) / max(inflation, 1.0), 1.0)
        ratio = (rms / sigma) ** 2
        limit = chi2_upper_quantile(RESIDUAL_TEST_ALPHA, dof) / dof
        excess = math.sqrt(max(rms * rms - sigma * sigma, 0.0)) / field_strength
        out.update({"residual_to_noise_variance_ratio": ratio, "residual_to_noise_limit": limit,
                    "residual_beyond_noise": ratio > limit,
                    # the same conversion as a simpler model's misfit (judge.add_model_misfit): sqrt(2) e rad
                    "misfit_heading_deg": math.degrees(math.sqrt(2.0) * excess)})
    if accel_static is not None:
        # a row holding a NaN or inf has a non-finite sum (readings are far below overflow): one test per row
        ok = np.isfinite(accel_static[:, 0] + accel_static[:, 1] + accel_static[:, 2] + field_body[:, 0] +
                         field_body[:, 1] + field_body[:, 2])
        if np.count_nonzero(ok) >= MIN_DIP_SAMPLES:
            dip = np.radians(measured_dip_deg(field_body[ok], accel_static[ok]))
            dip = dip[np.isfinite(dip)]
            if dip.size >= MIN_DIP_SAMPLES:
                out["dip_scatter_rad"] = float(robust_std(dip))
                out["dip_samples"] = int(dip.size)
    return out


def model_problems(check: dict) -> list[str]:
    """Refusal reasons: field or dip scatter beyond MODEL_MISFIT_LIMIT_RAD (empty when both are within it)."""
    limit = MODEL_MISFIT_LIMIT_RAD
    problems = []
    scatter = check.get("relative_field_scatter", 0.0)
    if not scatter <= limit:
        problems.append(f"the model does not describe the data: the calibrated field strength scatters by "
                        f"{100 * scatter:.3g} % (limit {100 * limit:g} %), so no sample's direction is known to better "
                        f"than {math.degrees(scatter):.2g} deg whatever the parameter uncertainty says; these readings "
                        "are not a magnetometer turned in a steady field (noise, a moving magnet, the wrong columns?)")
    dip = check.get("dip_scatter_rad", 0.0)
    if not dip <= limit:
        problems.append(f"the model does not describe the data: the angle between the calibrated field and gravity "
                        f"wanders by {math.degrees(dip):.3g} deg (robust std over {check['dip_samples']} quasi-static "
                        f"samples; limit {math.degrees(limit):.2g} deg), but it is the site's dip, the same in every "
                        "attitude; check that the magnetometer and accelerometer columns belong together and share "
                        "axes (--columns, --axes, --accel-axes), or calibrate without it (--no-accel)")
    return problems


def misfit_warning(check: dict, allowed_deg: float) -> str | None:
    """A loud warning when the residual is significantly beyond the noise floor and its excess costs more heading
    than ``allowed_deg`` (the caller passes the larger of --max-heading-error and the predicted heading error,
    which comes from the parameters and priors and does not carry this misfit)."""
    if not check.get("residual_beyond_noise") or not check["misfit_heading_deg"] > allowed_deg:
        return None
    return (f"WARNING: the fit leaves a residual {math.sqrt(check['residual_to_noise_variance_ratio']):.2g}x the "
            f"sensor's sample-to-sample noise (field scatter {100 * check['relative_field_scatter']:.2g} %): the model "
            f"does not describe all of the data (a field that is not uniform where the sensor moved, iron that moves "
            f"with it, a disturbance); what it leaves may cost up to {check['misfit_heading_deg']:.2g} deg of "
            "heading, which the predicted heading error does not include -- check the heading against a reference")


__all__ = ["MODEL_MISFIT_LIMIT_RAD", "RESIDUAL_TEST_ALPHA", "RESIDUAL_IN_PREDICTION_RATIO", "MIN_DIP_SAMPLES", "chi2_upper_quantile", "robust_std", "noise_floor",
           "check_model", "model_problems", "misfit_warning"]
