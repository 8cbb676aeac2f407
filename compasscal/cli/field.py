"""``compasscal field``: the geomagnetic field (declination, inclination, intensity) at a place and date."""

from __future__ import annotations

import argparse
import datetime as _dt
import json

from ..core.errors import InputError
from ..geomag import MODELS, automatic_model, decimal_year, field
from .common import check_location
from .parser import COMMANDS

_HELP = COMMANDS["field"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "field", help=_HELP, description=_HELP + ". Heights are above the WGS84 ellipsoid, not mean sea level.")
    parser.add_argument("--lat", type=float, required=True, help="geodetic latitude in degrees, north positive")
    parser.add_argument("--lon", type=float, required=True, help="longitude in degrees, east positive")
    parser.add_argument("--alt-km", type=float, default=0.0,
                        help="height above the WGS84 ellipsoid in km (not above mean sea level), -1 to 850; "
                             "default 0")
    parser.add_argument("--date", default=None,
                        help="date as YYYY-MM-DD or decimal year (e.g. 2026.5); default today (UTC)")
    parser.add_argument("--model", choices=("auto",) + MODELS, default="auto",
                        help="field model (default auto: WMM2025 in its window 2025-2030, else IGRF-14, as every "
                             "other command chooses; the table names the one used)")
    parser.add_argument("--allow-extrapolation", action="store_true",
                        help="evaluate outside the model's validity window (with a warning) instead of failing")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the API field names")
    parser.set_defaults(func=run)


def _parse_date(text: str | None) -> float:
    if text is None:
        return float(decimal_year(_dt.datetime.now(_dt.timezone.utc).date()))
    try:
        return float(decimal_year(text))
    except InputError as err:
        raise InputError(f"--date: {err}") from None


def run(args: argparse.Namespace) -> int:
    check_location(args.lat, args.lon, args.alt_km)
    date_yr = _parse_date(args.date)
    # auto: the rule flight, heading and export follow (geomag.automatic_model), so a 2023 date is IGRF-14, not
    # refused as outside WMM2025
    model, why = automatic_model(date_yr) if args.model == "auto" else (args.model, None)
    why = why and why.replace("--field-model auto", "--model auto")   # this command's name of the option
    result = field(args.lat, args.lon, args.alt_km, date_yr, model=model,
                   allow_extrapolation=args.allow_extrapolation)
    values = result.to_dict()
    if args.json:
        inputs = {"lat_deg": args.lat, "lon_deg": args.lon, "alt_km": args.alt_km, "date_decyear": date_yr}
        print(json.dumps({**inputs, **values, **({"model_note": why} if why else {})}))
        return 0
    print(_table(args, date_yr, values, why))
    return 0


def _table(args: argparse.Namespace, date_yr: float, v: dict, model_note: str | None = None) -> str:
    ns = "N" if args.lat >= 0 else "S"
    ew = "E" if args.lon >= 0 else "W"
    lines = [
        f"Geomagnetic field, {v['model']}",
        f"  location  {abs(args.lat):.4f} {ns}  {abs(args.lon):.4f} {ew}  "
        f"{args.alt_km:g} km above the WGS84 ellipsoid",
        f"  date      {date_yr:.4f}",
    ] + ([f"  model     {model_note}"] if model_note else []) + [
        "",
        f"  {'element':<26}{'value':>22}{'rate per year':>18}",
        f"  {'declination D':<26}{_angle(v['declination_deg'], v['declination_uncertainty_deg']):>22}"
        f"{v['declination_rate_deg_yr']:>+15.3f} deg",
        f"  {'inclination I':<26}{_angle(v['inclination_deg'], v['inclination_uncertainty_deg']):>22}"
        f"{v['inclination_rate_deg_yr']:>+15.3f} deg",
    ]
    if v["grid_variation_deg"] is not None:
        lines.append(f"  {'grid variation GV':<26}{v['grid_variation_deg']:>18.2f} deg")
    for label, key in (("north X", "north"), ("east Y", "east"), ("down Z", "down"),
                       ("horizontal H", "horizontal"), ("total F", "total")):
        lines.append(f"  {label:<26}{v[key + '_nT']:>19.1f} nT{v[key + '_rate_nT_yr']:>+15.1f} nT")
    if v["blackout"]:
        lines += ["", "  WARNING: blackout zone (H < 2000 nT): the compass is unreliable here and the declination "
                      "error is large"]
    elif v["caution"]:
        lines += ["", "  CAUTION: caution zone (H < 6000 nT): compass accuracy is degraded, declination error is "
                      "large"]
    return "\n".join(lines)


def _angle(value_deg: float, uncertainty_deg: float) -> str:
    return f"{value_deg:.2f} +/- {uncertainty_deg:.2f} deg"
