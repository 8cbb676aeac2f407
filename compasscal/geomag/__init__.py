"""Geomagnetic main-field models: WMM2025, WMMHR2025 and IGRF-14, vectorised over points.

``field(lat_deg, lon_deg, alt_km, date, model="wmm2025")`` returns a ``GeomagResult`` with the north, east and
down components, H, F, declination, inclination, grid variation, their annual rates, the model uncertainty of D
and I and the blackout/caution zone flags. Heights are above the WGS84 ellipsoid.
"""

from .coefficients import MODELS
from .dates import decimal_year
from .model import AUTO_MODELS, FieldModelWarning, GeomagResult, automatic_model, error_model_basis, field

__all__ = ["AUTO_MODELS", "MODELS", "FieldModelWarning", "GeomagResult", "automatic_model", "error_model_basis", "decimal_year", "field"]
