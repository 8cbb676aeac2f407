"""Helpers for the pipeline tests."""

from __future__ import annotations

from compasscal.estimators import alignment


def rotation_fails_held_back_check(monkeypatch, factor: float = 1.2) -> None:
    """Make the held-back check find the fitted rotation worse (dip-angle std ``factor`` times that without it)."""
    real = alignment.holdout_dip_std

    def worse(*args, **kwargs):
        out = real(*args, **kwargs)
        out["dip_std_with_rotation_deg"] = out["dip_std_without_rotation_deg"] * factor
        out["improves"] = False
        return out

    monkeypatch.setattr(alignment, "holdout_dip_std", worse)
