"""The sign of the dip given (--dip-deg) against the one the recording measures: the site's inclination is signed
(positive in the northern magnetic hemisphere), and a measured dip that is its mirror is a reading mirrored (the
accelerometer's sign, the magnetometer's z axis) or a site of the other sign (``given_dip_sign``). Apart from
``assumed_dip``, which the estimators' judges import: the rule is ``heading.conventions``', which imports them."""

from __future__ import annotations

from ..core.errors import InputError
from ..data.recording import Recording
from ..heading.conventions import DIP_MIRRORED, DIP_OPPOSITE, dip_sign_against, mirrored_dip_causes


def given_dip_sign(quality_figures: dict, given_deg: float | None, recording: Recording) -> list[str]:
    """The dip given (--dip-deg, signed: ``given_deg``) against the sign of the one the recording measured
    (``quality_figures``' completed prediction; ``heading.conventions.dip_sign_against``). Its mirror is refused
    (InputError): either the readings are mirrored (the accelerometer's sign, the magnetometer's z axis), which makes
    every tilt-compensated heading wrong and fits the mounting rotation turned ~180 deg, or the site's sign is wrong,
    and nothing here tells the two apart. Of the opposite sign but no mirror (a disturbed field near the magnetic
    equator): a warning, the measured dip being what is used. Nothing where no dip is measured or given."""
    pred = quality_figures.get("predicted_heading_error_deg") or {}
    measured = pred.get("dip_deg") if pred.get("dip_source") == "measured" else None
    if given_deg is None or measured is None:
        return []
    found = dip_sign_against(float(measured), float(given_deg))
    said = f"the dip given ({given_deg:+g} deg) has the opposite sign of the {measured:+.1f} deg the recording measures"
    if found == DIP_OPPOSITE:
        return [f"{said}, though not its mirror (a sign error mirrors it): a disturbed field (near the magnetic "
                "equator a small one) or a wrong site; the measured dip is used"]
    if found != DIP_MIRRORED:
        return []
    raise InputError(f"{said} (its mirror): either {mirrored_dip_causes(recording)} -- every tilt-compensated "
                     "heading would be wrong --, or the site's inclination has the other sign (negative in the "
                     "southern magnetic hemisphere; compasscal field --lat --lon --date prints it): give --dip-deg "
                     f"{-given_deg:+g} if that is the site's, else fix the reading")


__all__ = ["given_dip_sign"]
