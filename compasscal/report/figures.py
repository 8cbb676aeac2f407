"""The calibration report's figures, as PNG bytes.

Drawn with ``matplotlib.figure.Figure`` and the Agg canvas directly: no pyplot, no global backend state, safe in
threads and on machines without a display. Scatter plots and time series show at most ``MAX_POINTS`` evenly spaced
samples (the caption says so); every number is computed from all samples.
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure

from ..quality import figures as quality
from .metrics import ellipse_points, ellipsoid_projection

#: most points drawn per scatter or line
MAX_POINTS = 20_000
DPI = 100
BEFORE = "#d62728"
AFTER = "#1f77b4"
REFERENCE = "#2ca02c"


def decimate(n: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of at most ``max_points`` evenly spaced samples out of ``n`` (all of them when n is small)."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(np.int64))


def new_figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def to_png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def x_axis(t: np.ndarray | None, n: int) -> tuple[np.ndarray, str]:
    """The x values and label of a trace over ``n`` samples: time when every sample has a finite time stamp,
    else the sample number (labelled "sample": a recording without time stamps has no seconds to show)."""
    if t is not None:
        t = np.asarray(t, dtype=np.float64)
        if t.shape == (n,) and np.isfinite(t).all():
            return t, "time (s)"
    return np.arange(n, dtype=np.float64), "sample"


def break_at_wraps(x: np.ndarray, y: np.ndarray, period: float = 360.0) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and ``y`` with a NaN put between neighbours whose ``y`` jumps by more than half a ``period``, so an
    angle wrapping at +-180 deg (or 0/360) is drawn as a broken line, not as a bar across the whole axis."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    jumps = np.flatnonzero(np.abs(np.diff(y)) > period / 2) + 1
    return np.insert(x, jumps, np.nan), np.insert(y, jumps, np.nan)


# ------------------------------------------------------------------------------------------------ figure 4
def components_figure(raw: np.ndarray, calibrated: np.ndarray | None, t: np.ndarray | None, units: str,
                      field_strength: float | None) -> bytes:
    """Field components before/after against time or sample number, one panel per axis (paper Fig. 4); without
    ``calibrated`` (a refused fit) the raw components alone."""
    idx = decimate(raw.shape[0])
    x, xlabel = x_axis(t, raw.shape[0])
    columns = [(raw, "before (raw m)", BEFORE, "m")]
    if calibrated is not None:
        columns.append((calibrated, "after (calibrated b = W (m - o))", AFTER, "b"))
    fig = new_figure(12 if calibrated is not None else 8, 7.5)
    axes = fig.subplots(3, len(columns), sharex=True, squeeze=False)
    for col, (pts, label, colour, sym) in enumerate(columns):
        for i, name in enumerate("xyz"):
            ax = axes[i, col]
            ax.plot(x[idx], pts[idx, i], color=colour, lw=0.7, label=label)
            if col == 1 and field_strength is not None:
                for s in (-1, 1):
                    ax.axhline(s * field_strength, color="0.5", lw=0.6, ls="--",
                               label=f"±F = ±{field_strength:.4g} {units}" if s == 1 else None)
            ax.set_ylabel(f"${sym}_{name}$ ({units})")
            ax.grid(alpha=0.3)
        axes[0, col].set_title(label)
        axes[0, col].legend(loc="upper right", fontsize=8)
        axes[-1, col].set_xlabel(xlabel)
    fig.suptitle("Field components before and after calibration (cf. paper Fig. 4)" if calibrated is not None
                 else "Raw field components (no calibration: the fit was refused)")
    return to_png(fig)


# ------------------------------------------------------------------------------------------------ figure 5
def _ellipse_label(prefix: str, e: dict) -> str:
    return (f"{prefix}: a={e['a']:.4g}, b={e['b']:.4g}\nflattening 1-b/a={e['flattening']:.4g}, "
            f"eccentricity={e['eccentricity']:.4g}")


def horizontal_figure(raw: np.ndarray, calibrated: np.ndarray, hz: dict, units: str) -> bytes:
    """Horizontal distribution before/after with the fitted ellipses (paper Fig. 5)."""
    fig = new_figure(11, 5.6)
    axes = fig.subplots(1, 2)
    section = hz["model_section"]
    for ax, pts, mask, fit, title, colour in (
            (axes[0], raw, hz["mask_before"], hz["before"], "before (raw)", BEFORE),
            (axes[1], calibrated, hz["mask_after"], hz["after"], "after (calibrated)", AFTER)):
        sel = np.flatnonzero(mask) if mask is not None else np.arange(pts.shape[0])
        sel = sel[decimate(sel.size)]
        ax.scatter(pts[sel, 0], pts[sel, 1], s=7, color=colour, alpha=0.7, lw=0,
                   label=f"horizontal samples ({int(mask.sum()) if mask is not None else pts.shape[0]})")
        if fit is not None:
            xy = ellipse_points(fit["centre"], fit["a"], fit["b"], fit["angle_deg"])
            ax.plot(xy[:, 0], xy[:, 1], color="k", lw=1.2, label=_ellipse_label("fitted ellipse", fit))
        if ax is axes[0] and section is not None:
            xy = ellipse_points(section["centre"], section["a"], section["b"], section["angle_deg"])
            ax.plot(xy[:, 0], xy[:, 1], color="0.4", lw=1.0, ls="--",
                    label=_ellipse_label("model section z = o_z", section))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"x ({units})")
        ax.set_ylabel(f"y ({units})")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=8, frameon=False)
    fig.suptitle("Horizontal distribution before and after (cf. paper Fig. 5; its \"eccentricity\" is the "
                 "flattening 1-b/a)", fontsize=11)
    return to_png(fig)


# ------------------------------------------------------------------------------------------------ figure 6
def heading_figure(hd: dict) -> bytes:
    """Heading before/after against time, with the reference when there is one, and the deviation (paper Fig. 6):
    from uniform rotation (when the recording is a constant-rate level turn, or has no reference) and from the
    reference heading (when there is one)."""
    before, after, t = hd["before_deg"], hd["after_deg"], hd["t"]
    x, xlabel = x_axis(t, before.size)
    idx = decimate(before.size)
    turn, ref = hd["turn"], hd.get("reference")
    # the deviation from uniform rotation says something only about a constant-rate level turn: otherwise left out
    show_turn = bool(turn["applicable"])
    n = 1 + int(show_turn) + int(ref is not None)
    fig = new_figure(11, 2.2 + 2.6 * n)
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    ax1 = axes[0]
    if ref is not None:
        ax1.scatter(x[idx], hd["reference_deg"][idx], s=6, color=REFERENCE, lw=0, alpha=0.35,
                    label="reference heading")
    ax1.scatter(x[idx], before[idx], s=2, color=BEFORE, lw=0, label="before (raw)")
    ax1.scatter(x[idx], after[idx], s=2, color=AFTER, lw=0, label="after (calibrated)")
    ax1.set_ylim(0, 360)
    ax1.set_yticks(range(0, 361, 90))
    ax1.set_ylabel("magnetic heading (deg)")
    ax1.set_title(f"heading: {hd['method']}", fontsize=9)
    ax1.legend(loc="upper right", fontsize=8, markerscale=4)
    ax1.grid(alpha=0.3)
    k = 1
    if show_turn:
        ax = axes[k]
        k += 1
        for key, colour in (("before", BEFORE), ("after", AFTER)):
            r = turn[key]
            if r.get("residual") is None:
                continue
            sel = decimate(r["t"].size)
            ax.scatter(r["t"][sel], r["residual"][sel], s=2, color=colour, lw=0,
                       label=f"{key}: max {r['max_deg']:.3g}, RMS {r['rms_deg']:.3g} deg")
        ax.set_ylabel("unwrapped heading\n- fitted line (deg)")
        ax.set_title("deviation from uniform rotation (line fitted to the unwrapped heading)", fontsize=9)
    if ref is not None:
        ax = axes[k]
        for key, colour in (("before", BEFORE), ("after", AFTER)):
            r = ref[key]
            if r.get("residual") is None:
                continue
            ax.scatter(x[idx], r["residual"][idx], s=2, color=colour, lw=0,
                       label=f"{key}: max {r['max_deg']:.3g}, RMS {r['rms_deg']:.3g} deg")
        ax.set_ylabel("heading - reference\n- mean offset (deg)")
        ax.set_title("deviation from the reference heading (mean offset removed)", fontsize=9)
    for ax in axes[1:]:
        ax.axhline(0, color="0.5", lw=0.6)
        ax.legend(loc="upper right", fontsize=8, markerscale=4)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle("Heading before and after calibration (cf. paper Fig. 6)")
    return to_png(fig)


# ------------------------------------------------------------------------------------------------ point clouds
def clouds_figure(raw: np.ndarray, calibrated: np.ndarray, offset, matrix, field_strength: float,
                  units: str) -> bytes:
    """Raw and calibrated point clouds in three orthogonal projections with the fitted ellipsoid's outline."""
    idx = decimate(raw.shape[0])
    fig = new_figure(12, 8.2)
    axes = fig.subplots(2, 3)
    pairs = ((0, 1), (0, 2), (1, 2))
    eye = np.eye(3)
    for row, (pts, o, W, label, colour) in enumerate((
            (raw, np.asarray(offset), np.asarray(matrix), "raw", BEFORE),
            (calibrated, np.zeros(3), eye, "calibrated", AFTER))):
        for col, (i, j) in enumerate(pairs):
            ax = axes[row, col]
            ax.scatter(pts[idx, i], pts[idx, j], s=2, color=colour, alpha=0.4, lw=0, label=f"{label} samples")
            try:
                e = ellipsoid_projection(o, W, field_strength, (i, j))
            except (ValueError, np.linalg.LinAlgError):
                e = None  # a degenerate matrix has no outline: the samples are still shown
            if e is not None:
                xy = ellipse_points(e["centre"], e["a"], e["b"], e["angle_deg"])
                ax.plot(xy[:, 0], xy[:, 1], color="k", lw=1.1,
                        label="fitted ellipsoid (outline)" if row == 0 else f"sphere |b| = F = {field_strength:.4g}")
            ax.plot(*o[[i, j]], "k+", ms=10)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel(f"{'xyz'[i]} ({units})")
            ax.set_ylabel(f"{'xyz'[j]} ({units})")
            ax.set_title(f"{label}: {'xyz'[i]}-{'xyz'[j]} projection", fontsize=10)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.legend(loc="lower left", fontsize=7, markerscale=4)
    fig.suptitle("Point clouds on the fitted ellipsoid (top, raw) and sphere (bottom, calibrated)")
    return to_png(fig)


# ------------------------------------------------------------------------------------------------ coverage
def cell_counts(directions: np.ndarray) -> np.ndarray:
    """Samples per coverage cell, like ``quality.cell_counts`` (nearest cell centre) but with a k-d tree: the same
    cells (nearest by angle = nearest by chord on the unit sphere) in a fraction of the time for 1e6 samples."""
    from scipy.spatial import cKDTree

    d = np.asarray(directions, dtype=np.float64)
    norm = np.linalg.norm(d, axis=1)
    ok = np.isfinite(norm) & (norm > 0)
    if not ok.any():
        return np.zeros(quality.COVERAGE_CELLS, dtype=np.int64)
    _, idx = cKDTree(quality.fibonacci_sphere(quality.COVERAGE_CELLS)).query(d[ok] / norm[ok, None], workers=-1)
    return np.bincount(idx, minlength=quality.COVERAGE_CELLS)


def _cell_map(counts: np.ndarray, n_lat: int = 180, n_lon: int = 360):
    lat = np.radians(90 - (np.arange(n_lat) + 0.5) * 180 / n_lat)
    lon = np.radians(-180 + (np.arange(n_lon) + 0.5) * 360 / n_lon)
    LON, LAT = np.meshgrid(lon, lat)
    d = np.stack([np.cos(LAT) * np.cos(LON), np.cos(LAT) * np.sin(LON), np.sin(LAT)], -1).reshape(-1, 3)
    cell = quality.cell_index(d).reshape(n_lat, n_lon)
    return np.asarray(counts)[cell]


def _centres_deg() -> tuple[np.ndarray, np.ndarray]:
    c = quality.fibonacci_sphere(quality.COVERAGE_CELLS)
    return np.degrees(np.arctan2(c[:, 1], c[:, 0])), np.degrees(np.arcsin(np.clip(c[:, 2], -1, 1)))


def coverage_title(label: str, counts: np.ndarray, missing_regions: list[str]) -> str:
    """A coverage panel's title: the covered and empty cells it marks, counted from the same ``counts``, and the
    regions named missing (those where most cells are empty, as ``quality.coverage`` names them)."""
    counts = np.asarray(counts)
    empty = int(np.sum(counts < quality.COVERAGE_MIN_SAMPLES))
    covered = counts.size - empty
    regions = f"missing regions: {', '.join(missing_regions)}" if missing_regions else "no whole region missing"
    return (f"{label}: {covered} of {counts.size} cells covered ({100 * covered / counts.size:.0f}%), "
            f"{empty} empty (x)\n{regions}")


def coverage_figure(field_counts: np.ndarray, missing_field: list[str], gravity_counts: np.ndarray | None,
                    missing_attitudes: list[str], *,
                    field_label: str = "calibrated field direction in sensor axes") -> bytes:
    """Azimuth/elevation map of the ~100 equal-area coverage cells, coloured by sample count; empty cells marked."""
    panels = [(field_label, field_counts, missing_field)]
    if gravity_counts is not None:
        panels.append(("gravity direction in body axes (attitude; +z = level)", gravity_counts, missing_attitudes))
    fig = new_figure(11, 4.4 * len(panels) + 0.4)
    axes = np.atleast_1d(fig.subplots(len(panels), 1))
    top = max(int(max(np.max(c) for _, c, _ in panels)), 1)
    bounds = [0, 1] + [b for b in (2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10_000, 100_000, 1_000_000)
                       if b < top] + [top + 1]
    colours = ["#f2f2f2"] + [c for c in _viridis(len(bounds) - 2)]
    cmap = ListedColormap(colours)
    norm = BoundaryNorm(bounds, cmap.N)
    lon_c, lat_c = _centres_deg()
    for ax, (title, counts, missing) in zip(axes, panels):
        counts = np.asarray(counts)
        img = _cell_map(counts)
        im = ax.imshow(img, extent=(-180, 180, -90, 90), origin="upper", cmap=cmap, norm=norm, aspect="auto",
                       interpolation="nearest")
        empty = counts < quality.COVERAGE_MIN_SAMPLES
        ax.plot(lon_c[empty], lat_c[empty], "x", color="#d62728", ms=7, mew=1.6,
                label=f"empty cell ({int(empty.sum())} of {counts.size})")
        ax.plot(lon_c[~empty], lat_c[~empty], ".", color="k", ms=2, label="covered cell centre")
        for name, (lo, la) in {"+x": (0, 0), "-x": (180, 0), "+y": (90, 0), "-y": (-90, 0), "+z": (0, 90),
                               "-z": (0, -90)}.items():
            ax.annotate(name, (lo if lo < 180 else 175, la if abs(la) < 90 else 82 * np.sign(la)), fontsize=8,
                        ha="center", va="center", color="0.2", weight="bold")
        ax.set_xlim(-180, 180)
        ax.set_ylim(-90, 90)
        ax.set_xticks(range(-180, 181, 45))
        ax.set_yticks(range(-90, 91, 30))
        ax.set_xlabel("azimuth atan2(y, x) (deg)")
        ax.set_ylabel("elevation asin(z/|v|) (deg)")
        ax.set_title(coverage_title(title, counts, missing), fontsize=9)
        ax.legend(loc="lower right", fontsize=7, framealpha=0.8)
        cb = fig.colorbar(im, ax=ax, shrink=0.9)
        cb.set_label("samples per cell")
    fig.suptitle("Sphere coverage (equal-area cells; an x marks a cell no sample fell in)")
    return to_png(fig)


def _viridis(n: int) -> list:
    from matplotlib import colormaps
    cm = colormaps["viridis"]
    return [cm(v) for v in np.linspace(0.15, 1.0, max(n, 1))][:n]


# ------------------------------------------------------------------------------------------------ residual
def residual_figure(residual: np.ndarray, field_strength: float, units: str) -> bytes:
    """Histogram of |b| - F after calibration (every sample)."""
    r = np.asarray(residual, dtype=np.float64)
    fig = new_figure(8, 4.2)
    ax = fig.subplots()
    bins = int(np.clip(math.sqrt(r.size), 10, 120))
    ax.hist(r, bins=bins, color=AFTER, alpha=0.8, label=f"{r.size} samples")
    std = float(np.std(r))
    ax.axvline(0, color="k", lw=0.8)
    for s in (-1, 1):
        ax.axvline(s * std, color="0.4", lw=0.8, ls="--", label=f"±1 std = {std:.3g} {units} "
                   f"({100 * std / field_strength:.3g}% of F)" if s == 1 else None)
    ax.set_xlabel(f"|b| - F ({units}), F = {field_strength:.4g} {units}")
    ax.set_ylabel("samples")
    ax.set_title("Residual of the field strength after calibration")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return to_png(fig)
