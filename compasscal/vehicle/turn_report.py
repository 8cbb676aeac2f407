"""Turn-only's step 5: the steps and assumptions the user reads (moved out of ``turn_only``)."""

from __future__ import annotations

import math

from .common import fmt_vector


def report(site, field_, cov_turn, grav, n, hs, ratio, rms, R_raw, to_ut, units, gain, iso_rel, incl, Wn, chi2,
            o, std, contributions) -> tuple[list[str], list[str]]:
    """Step 5: the steps and assumptions the user reads."""
    R_h = math.cos(math.radians(incl)) / math.sqrt(max(Wn[0, 0] * Wn[1, 1] - Wn[0, 1] ** 2, 1e-300))
    if gain is None:
        z_how = (f"z scale assumed equal to the horizontal mean scale (isotropic, +-{100 * iso_rel:.1f}%): "
                 f"Z offset = mean(mz) - R_h tan(I) with R_h = {R_h:.3g} {units}, I = {incl:.2f} deg")
    else:
        z_how = f"z scale from --gain {gain:g} {units}/uT (+-{100 * iso_rel:.0f}%)"
    if grav.mode == "per-sample":
        tilt_txt = (f"tilt up to {cov_turn.tilt_max_deg:.1f} deg" if cov_turn.tilt_max_deg is not None else "")
    elif grav.mode == "mean level frame":
        tilt_txt = (f"apparent tilt of the quasi-static samples up to {cov_turn.tilt_max_deg:.1f} deg "
                    "(accelerations, not attitude)")
    else:
        tilt_txt = "no accelerometer"
    per_sample = grav.mode == "per-sample"
    steps = [
        f"field model {field_['model']} at {site.lat_deg:.4f}, {site.lon_deg:.4f}, {site.date}: F "
        f"{field_['total_nT'] / 1000:.2f} uT, H {field_['horizontal_nT'] / 1000:.2f} uT, Z "
        f"{field_['down_nT'] / 1000:.2f} uT, I {field_['inclination_deg']:.2f} +- {field_['inclination_std_deg']:.2f} deg",
        f"step 3 turn: {cov_turn.span_deg:.0f} deg of heading (from the {cov_turn.source}), {n} samples, {tilt_txt}",
        f"turn-only gravity: {grav.describe()}",
        f"turn-only horizontal ellipse (circle, algebraic conic, geometric refinement): scales {hs[0]:.3g}, "
        f"{hs[1]:.3g} {units} per |B| (ratio {ratio:.2f}), rms residual {100 * rms:.2f}% of the radius"
        + ("" if to_ut is None else f", field seen {R_raw * to_ut:.1f} uT (isotropic)"),
        f"turn-only: {z_how}",
        f"turn-only fit: {'joint |b| and b.g refinement, chi2/dof %.2f' % chi2 if per_sample else 'closed form'}, "
        f"offset {fmt_vector(o, std, 3)}; Z offset uncertainty from the WMM inclination "
        f"{abs(contributions['inclination'][2]):.3g}, from the z-scale assumption {abs(contributions['z_scale' if gain is None else 'gain'][2]):.3g}"
        f" {units}",
    ]
    assumptions = [
        "W has no coupling between z and the horizontal axes (in the level frame) and no magnetometer-to-"
        "accelerometer rotation",
        ("the z-axis scale equals the horizontal mean scale (isotropic); its uncertainty is taken as the "
         f"horizontal scale spread, {100 * iso_rel:.1f}%") if gain is None else
        f"the z-axis gain is the given {gain:g} {units} per uT",
        "the local field equals the WMM (its stated uncertainty is included; local anomalies near steel or ore bodies "
        "are not)",
    ]
    if grav.mode == "mean level frame":
        assumptions.append("the vehicle turned on level ground: its real tilt during the turn is that of the mean "
                           "level frame" + (" (the gyro's rotation axis)" if "level_frame_source" in grav.info
                                            else ""))
    return steps, assumptions


__all__ = ["report"]
