"""What supports a written motor compensation: each coefficient with its 1-sigma, and the held-back gain of the
interference term (refc finding, stop 39: a weak current term, k = (-0.53+-0.78, 2.11+-1.00, 0.31+-0.64) mGauss/A,
held-back 27.4 -> 27.1 mGauss, set COMPASS_MOTCT 2 without a word of either)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..data.calibration import Calibration


def mapped_interference(cal: Calibration, m: np.ndarray) -> Calibration:
    """``cal`` with its interference coefficients re-expressed by ``m`` (c' = m c: an export writing them in other
    axes) and their per-axis 1-sigma with them (independent, as ``term_evidence`` takes them), so that the sigmas
    a file states belong to the axes it writes (final read: a COMPASS_ORIENT 2 log printed X's sigma for Y's)."""
    if cal.interference is None:
        return cal
    c = m @ np.asarray(cal.interference["coefficients"], dtype=np.float64)
    std = cal.quality.interference_std
    quality = cal.quality if std is None else replace(cal.quality, interference_std=np.sqrt(
        np.diag(m @ np.diag(np.asarray(std, dtype=np.float64) ** 2) @ m.T)))
    return replace(cal, interference={**cal.interference, "coefficients": c.tolist()}, quality=quality)


def heldout_with_without(cal: Calibration) -> tuple[float, float] | None:
    """(held-back residual with the interference term, without it, mGauss) of a flight fit's chosen structure, as
    its model table scored them on held-back blocks; None where the fit records no such pair."""
    if not str(cal.model).startswith("flight-"):
        return None
    chosen = str(cal.model)[len("flight-"):]
    scores = {m["model"]: float(m["heldout_residual_mgauss"]) for m in cal.quality.models or ()
              if m.get("determined") and m.get("heldout_residual_mgauss") is not None}
    with_term, without = scores.get(f"{chosen} + interference"), scores.get(chosen)
    return None if with_term is None or without is None else (with_term, without)


def term_evidence(cal: Calibration, to_written: np.ndarray, names: list[str], unit: str) -> str:
    """One comment line: the written coefficients (``to_written`` @ the fit's, in the fit's units) with their
    1-sigma (the fit's per-axis sigmas mapped the same way; the file records no correlations, so they are taken as
    independent), how many sigma each is, and the held-back residual with and without the term."""
    assert cal.interference is not None
    mapped = mapped_interference(cal, to_written)     # the written coefficients and their sigmas, one mapping
    assert mapped.interference is not None
    written, sig = np.asarray(mapped.interference["coefficients"]), mapped.quality.interference_std
    if sig is None:
        each = ", ".join(f"{n} {v:.3g}" for n, v in zip(names, written)) + " (no 1-sigma recorded)"
    else:
        each = ", ".join(f"{n} {v:.3g} +- {s:.2g} ({abs(v) / s:.1f} sigma)" if s > 0 else f"{n} {v:.3g}"
                         for n, v, s in zip(names, written, sig))
    pair = heldout_with_without(cal)
    gain = "" if pair is None else (
        f"; held-back residual {pair[0]:.1f} mGauss with the term, {pair[1]:.1f} without "
        f"({abs(100 * (pair[1] - pair[0]) / pair[1]):.1f} % {'lower' if pair[0] <= pair[1] else 'higher'})")
    return f"# the interference term written ({unit}, 1 sigma): {each}{gain}"
