"""Gauss coefficients of the shipped field models: parsing of WMM-style ``.COF`` files (one model, or IGRF's
series of 5-year models).

Every model is reduced to the same shape: a list of time *segments*, each valid from its start epoch, in which
the coefficients vary linearly, ``g(t) = g[k] + (t - epoch[k]) * g_sv[k]``. The WMM has one segment (epoch 2025.0
plus secular variation); IGRF-14 has one per 5-year span, the SV of a span being the difference of its two end
models over 5 years, the last span (2025-2030) carrying IGRF's predictive SV.

The coefficient files are not copied into compasscal: they come from the registry packages that distribute them
(pinned dependencies, see ``COEFFICIENT_SOURCES`` and compasscal/geomag/NOTICE). They are read from the packages'
directories without importing those packages (their imports cost time and pull in code compasscal never uses).
"""

from __future__ import annotations

import functools
import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import FieldModelError

MODELS = ("wmm2025", "wmmhr2025", "igrf14")



@dataclass(frozen=True)
class CoefficientSource:
    """Where a model's coefficient file comes from: a file inside an installed registry package."""

    distribution: str         # the name pip installs, e.g. "wmm-calculator"
    version: str              # the pinned version (pyproject.toml pins the same)
    package: str              # the importable top-level package that holds the file
    path: str                 # the file, relative to that package's directory
    name: str                 # display name of the model
    valid_from_yr: float      # first epoch the file must carry (guards against another model under the same path)
    requires_python: tuple[int, int] = (3, 10)  # the package's own Requires-Python

    @property
    def pip_command(self) -> str:
        return f"pip install {self.distribution}=={self.version}"


#: WMM2025 and WMMHR2025: public domain (NOAA NCEI / BGS); IGRF-14: IAGA. WMMHR.COF is byte-identical to NOAA's
#: file; wmm-calculator's WMM.COF differs from NOAA's WMM2025.COF only in the spacing of its header line (the same
#: coefficients). IGRF-14 comes from geomaglib (NOAA's library under wmm-calculator and wmmhr, numpy its only
#: dependency) rather than ppigrf, which brings pandas: its IGRF14_sv.COF parses to exactly the coefficients of
#: IAGA's IGRF14.shc (checked when switching, tests/geomag/test_igrf.py checks the field against IAGA's routine).
COEFFICIENT_SOURCES = {
    "wmm2025": CoefficientSource("wmm-calculator", "1.4.3", "wmm", "coefs/WMM.COF", "WMM2025", 2025.0),
    # wmmhr 1.2.4 declares Requires-Python >=3.11: on 3.10 pyproject.toml leaves it out and WMMHR2025 is refused
    "wmmhr2025": CoefficientSource("wmmhr", "1.2.4", "wmmhr", "coefs/WMMHR.COF", "WMMHR2025", 2025.0, (3, 11)),
    "igrf14": CoefficientSource("geomaglib", "1.2.4", "geomaglib", "cof/IGRF14_sv.COF", "IGRF-14", 1900.0),
}


@dataclass(frozen=True, eq=False)
class SphericalHarmonicModel:
    """Piecewise-linear-in-time spherical harmonic model of the internal field (reference radius 6371.2 km).

    ``g``, ``h`` are indexed ``[segment, n, m]`` in nT; ``g_sv``, ``h_sv`` in nT/yr. Arrays are read-only because
    the model is cached and shared.
    """

    name: str                 # display name, e.g. "WMM2025"
    valid_from_yr: float
    valid_to_yr: float
    epochs_yr: np.ndarray     # start of each segment, decimal years, shape (S,)
    g: np.ndarray             # (S, nmax+1, nmax+1)
    h: np.ndarray
    g_sv: np.ndarray
    h_sv: np.ndarray
    nmax: int                 # highest degree of the main field
    nmax_sv: int              # highest degree with non-zero secular variation

    def segment_index(self, date_yr: np.ndarray) -> np.ndarray:
        """Index of the segment holding each date; dates outside the model clamp to the first/last segment,
        which makes extrapolation linear in the nearest span."""
        index = np.searchsorted(self.epochs_yr, date_yr, side="right") - 1
        return np.clip(index, 0, len(self.epochs_yr) - 1)


def coefficient_file(model: str) -> Path:
    """Path of the coefficient file of ``model`` inside its registry package, found without importing it."""
    source = COEFFICIENT_SOURCES[model]
    if sys.version_info[:2] < source.requires_python:
        needed = ".".join(map(str, source.requires_python))
        raise FieldModelError(f"{source.name} needs Python {needed} or newer (its coefficient package "
                              f"{source.distribution} {source.version} requires it; this is Python "
                              f"{sys.version_info[0]}.{sys.version_info[1]}): use the model wmm2025 (degree 12 "
                              f"instead of 133) or igrf14, or a Python {needed} environment")
    # find_spec of a top-level name locates the package without executing its __init__
    spec = importlib.util.find_spec(source.package)
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    for location in locations:
        path = Path(location) / source.path
        if path.is_file():
            return path
    missing = "is not installed" if not locations else f"lacks {source.package}/{source.path}"
    raise FieldModelError(f"{source.name} coefficients not found: the package {source.distribution} {missing}; "
                          f"run: {source.pip_command}")


def _highest_nonzero_degree(*arrays: np.ndarray) -> int:
    """Largest n with a non-zero coefficient in any of the ``[..., n, m]`` arrays (0 if all are zero)."""
    nonzero = np.zeros(arrays[0].shape[-2], dtype=bool)
    for array in arrays:
        nonzero |= np.any(array != 0, axis=tuple(i for i in range(array.ndim) if i != array.ndim - 2))
    degrees = np.flatnonzero(nonzero)
    return int(degrees[-1]) if degrees.size else 0


def _frozen(*arrays: np.ndarray) -> None:
    for array in arrays:
        array.flags.writeable = False


def parse_cof(text: str, name: str, validity_years: float = 5.0) -> SphericalHarmonicModel:
    """Parse a WMM-style ``.COF`` file: a header ``epoch name release-date`` then ``n m g h g_sv h_sv`` rows
    ending with a line of 9s. The WMM is valid for ``validity_years`` after its epoch."""
    lines = text.splitlines()
    epoch = float(lines[0].split()[0])
    rows = []
    for line in lines[1:]:
        fields = line.split()
        if not fields or fields[0].startswith("9999"):
            break
        rows.append([float(f) for f in fields[:6]])
    table = np.array(rows)
    n = table[:, 0].astype(int)
    m = table[:, 1].astype(int)
    nmax = int(n.max())
    g, h, g_sv, h_sv = (np.zeros((1, nmax + 1, nmax + 1)) for _ in range(4))
    for array, column in ((g, 2), (h, 3), (g_sv, 4), (h_sv, 5)):
        array[0, n, m] = table[:, column]
    _frozen(g, h, g_sv, h_sv)
    return SphericalHarmonicModel(
        name=name, valid_from_yr=epoch, valid_to_yr=epoch + validity_years, epochs_yr=np.array([epoch]),
        g=g, h=h, g_sv=g_sv, h_sv=h_sv, nmax=nmax, nmax_sv=_highest_nonzero_degree(g_sv, h_sv))


def parse_cof_series(text: str, name: str) -> SphericalHarmonicModel:
    """Parse a series of WMM-style models in one file, as NOAA's geomag programs read IGRF (``IGRF14_sv.COF``).

    Each model opens with an indented header ``name epoch nmax nmax_sv 0 valid_from valid_to ...`` followed by
    ``n m g h g_sv h_sv name index`` rows. A segment's SV is the difference to the next model over the span (the
    files' own SV columns before the last are that difference rounded to 0.01 nT/yr); the last model's SV is the
    file's (IGRF's predictive SV), valid to the last header's ``valid_to``.
    """
    blocks: list[tuple[float, float, list[list[float]]]] = []
    for line in text.splitlines():
        fields = line.split()
        if not fields:
            continue
        if line[:1].isspace():
            blocks.append((float(fields[1]), float(fields[6]), []))
        elif blocks:
            blocks[-1][2].append([float(f) for f in fields[:6]])
    if not blocks or not all(rows for _, _, rows in blocks):
        raise FieldModelError(f"{name}: no model found in the coefficient file")
    nmax = max(int(max(row[0] for row in rows)) for _, _, rows in blocks)
    count = len(blocks)
    g, h = (np.zeros((count + 1, nmax + 1, nmax + 1)) for _ in range(2))
    for k, (_, _, rows) in enumerate(blocks):
        table = np.array(rows)
        n, m = table[:, 0].astype(int), table[:, 1].astype(int)
        g[k, n, m], h[k, n, m] = table[:, 2], table[:, 3]
    first_yr, last_yr, last_rows = blocks[-1]
    table = np.array(last_rows)
    n, m = table[:, 0].astype(int), table[:, 1].astype(int)
    g[count, n, m] = table[:, 2] + (last_yr - first_yr) * table[:, 4]
    h[count, n, m] = table[:, 3] + (last_yr - first_yr) * table[:, 5]
    epochs = np.array([start for start, _, _ in blocks] + [last_yr])
    return _piecewise_linear(name, epochs, g, h)


def _piecewise_linear(name: str, epochs: np.ndarray, g: np.ndarray, h: np.ndarray) -> SphericalHarmonicModel:
    """The model whose coefficients run linearly between the snapshots ``g[k]``, ``h[k]`` at ``epochs[k]``."""
    span = np.diff(epochs)[:, None, None]
    g_sv = np.diff(g, axis=0) / span
    h_sv = np.diff(h, axis=0) / span
    g, h = g[:-1].copy(), h[:-1].copy()
    _frozen(g, h, g_sv, h_sv)
    return SphericalHarmonicModel(
        name=name, valid_from_yr=float(epochs[0]), valid_to_yr=float(epochs[-1]), epochs_yr=epochs[:-1].copy(),
        g=g, h=h, g_sv=g_sv, h_sv=h_sv, nmax=_highest_nonzero_degree(g, h),
        nmax_sv=_highest_nonzero_degree(g_sv, h_sv))


@functools.lru_cache(maxsize=None)
def load_model(model: str) -> SphericalHarmonicModel:
    """The named model (one of ``MODELS``), parsed once from the package data and cached."""
    key = model.lower()
    if key not in COEFFICIENT_SOURCES:
        raise FieldModelError(f"unknown field model {model!r}; choose one of {', '.join(MODELS)}")
    source = COEFFICIENT_SOURCES[key]
    path = coefficient_file(key)
    text = path.read_text(encoding="ascii")
    parsed = parse_cof_series(text, source.name) if key == "igrf14" else parse_cof(text, source.name)
    if parsed.valid_from_yr != source.valid_from_yr:
        raise FieldModelError(f"{path} starts at {parsed.valid_from_yr:g}, not {source.valid_from_yr:g}: it is not "
                              f"{source.name}; run: {source.pip_command}")
    return parsed
