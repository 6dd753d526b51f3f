"""Figure helpers shared by every report figure: sizes, margins, colours, drawing and text.

Every figure is a :class:`matplotlib.figure.Figure` on an Agg canvas (no pyplot, no display,
no global state), of a fixed size in pixels so that file sizes and layouts are
deterministic. Long traces are never plotted by plain subsampling, which would alias the
3 kHz orbit into false slow beats: each pixel column shows the minimum and maximum of the
full-rate samples that fall in it (a min/max envelope), and short stretches are drawn
sample by sample.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import Bbox, TransformedBbox

DPI = 100
# Figure sizes in inches at DPI: the PNGs are exactly these sizes times DPI, in pixels.
SIZES: dict[str, tuple[float, float]] = {
    "fig06_states": (15.0, 11.0),
    "fig07_parameters": (15.0, 11.0),
    "fig08_orbit": (9.0, 8.0),
    "fig09_spectrum": (15.0, 8.5),
    "fig10_angle": (15.0, 8.5),
    "fig11_event_parameters": (15.0, 11.0),
    "fig12_event_angle": (15.0, 8.5),
    "fig_attribution": (15.0, 9.0),
    "sweep_dist": (15.0, 10.0),
    "sweep_heatmap": (14.0, 10.0),
    "sweep_success": (10.0, 6.5),
    "sweep_metric": (15.0, 11.0),
    "sweep_draw": (15.0, 11.0),
    "ds_scale_factor": (10.0, 5.5),
    "ds_drift": (10.0, 5.5),
    "ds_bode": (10.0, 8.0),
    "ds_allan": (10.0, 6.5),
}


# Fixed margins (figure fractions) per figure: a constrained layout gives the same look but
# doubles the rendering time (it measures every tick label twice), and the paper's run must
# report in a few seconds.
def _margins(
    left: float, right: float, bottom: float, top: float, wspace: float = 0.2, hspace: float = 0.2
) -> dict[str, float]:
    return {"left": left, "right": right, "bottom": bottom, "top": top, "wspace": wspace, "hspace": hspace}


MARGINS: dict[str, dict[str, float]] = {
    "fig06_states": _margins(0.05, 0.99, 0.065, 0.93, 0.2, 0.26),
    "fig07_parameters": _margins(0.07, 0.99, 0.065, 0.93, 0.28, 0.16),
    "fig08_orbit": _margins(0.1, 0.97, 0.08, 0.9),
    "fig09_spectrum": _margins(0.06, 0.99, 0.08, 0.91, 0.14, 0.34),
    "fig10_angle": _margins(0.06, 0.99, 0.09, 0.92, 0.17, 0.12),
    "fig_attribution": _margins(0.1, 0.99, 0.07, 0.92, 0.25, 0.3),
    "sweep_dist": _margins(0.06, 0.99, 0.09, 0.94, 0.14, 0.5),
    "sweep_heatmap": _margins(0.08, 0.99, 0.07, 0.92, 0.18, 0.3),
    "sweep_success": _margins(0.08, 0.98, 0.1, 0.92),
    "sweep_metric": _margins(0.06, 0.99, 0.07, 0.9, 0.22, 0.32),
    "sweep_draw": _margins(0.06, 0.99, 0.07, 0.9, 0.22, 0.32),
    "ds_scale_factor": _margins(0.1, 0.97, 0.11, 0.9),
    "ds_drift": _margins(0.1, 0.97, 0.11, 0.9),
    "ds_bode": _margins(0.1, 0.97, 0.08, 0.93, 0.2, 0.12),
    "ds_allan": _margins(0.1, 0.97, 0.1, 0.92),
}
MARGINS["fig11_event_parameters"] = MARGINS["fig07_parameters"]
MARGINS["fig12_event_angle"] = MARGINS["fig10_angle"]
ENVELOPE_BINS = 1200  # about one bin per pixel column of a panel
TRUE_COLOR, EST_COLOR, ERR_COLOR, ALT_COLOR = "#1f3b73", "#e07b00", "#b22222", "#2e8b57"
PARAM_LABELS = {
    "kxx_m": r"$k_{xx}/m$",
    "kyy_m": r"$k_{yy}/m$",
    "kxy_m": r"$k_{xy}/m$",
    "dxx_m": r"$d_{xx}/m$",
    "dyy_m": r"$d_{yy}/m$",
    "dxy_m": r"$d_{xy}/m$",
    "inv_m": r"$1/m$",
}
PHYS_ORDER = ("m", "kxx", "kyy", "kxy", "dxx", "dyy", "dxy")


# ---------------------------------------------------------------------------------------------
# Helpers


def new_figure(name: str) -> Figure:
    """A figure of the registered size for ``name``, on an Agg canvas.

    Parameters
    ----------
    name : str
        A key of :data:`SIZES`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=SIZES[name], dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def grid(fig: Figure, name: str, nrows: int = 1, ncols: int = 1, **kw):
    """``fig.subplots`` with the registered margins of ``name``."""
    return fig.subplots(nrows, ncols, gridspec_kw=MARGINS[name], **kw)


def png_bytes(fig: Figure) -> bytes:
    """Render a figure to PNG bytes (no version metadata, so reruns give identical files).

    Parameters
    ----------
    fig : matplotlib.figure.Figure

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def finite(y: np.ndarray) -> np.ndarray:
    """The array as float with inf replaced by NaN (a diverged run's last samples)."""
    y = np.asarray(y, dtype=float)
    return np.where(np.isfinite(y), y, np.nan)


def window(t: np.ndarray, t0: float, t1: float) -> slice:
    """The slice of the sorted times ``t`` inside [t0, t1]."""
    return slice(int(np.searchsorted(t, t0, "left")), int(np.searchsorted(t, t1, "right")))


def envelope(t: np.ndarray, y: np.ndarray, bins: int = ENVELOPE_BINS):
    """Min/max of ``y`` over ``bins`` equal groups of consecutive samples.

    Parameters
    ----------
    t, y : ndarray
        Times and values, full rate.
    bins : int
        Number of groups (about the panel's width in pixels).

    Returns
    -------
    tuple of ndarray or None
        ``(t_start, lo, hi)`` per group, or None when ``y`` is short enough to draw as is.
        NaN samples are ignored unless a whole group is NaN.
    """
    n = y.size
    if n <= 2 * bins:
        return None
    per = math.ceil(n / bins)
    groups = math.ceil(n / per)
    pad = groups * per - n
    yy = np.concatenate([y, np.full(pad, np.nan)]).reshape(groups, per)
    # fmin/fmax skip NaN without the all-NaN RuntimeWarning of nanmin/nanmax.
    lo = np.fmin.reduce(yy, axis=1)
    hi = np.fmax.reduce(yy, axis=1)
    return t[::per][:groups], lo, hi


def trace(
    ax,
    t: np.ndarray,
    y: np.ndarray,
    *,
    color: str,
    label: str | None = None,
    lw: float = 0.8,
    alpha: float = 0.3,
    bins: int = ENVELOPE_BINS,
    band: bool = False,
    **kw,
) -> None:
    """Draw ``y(t)`` without aliasing: sample by sample when short, else its min/max envelope.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    t, y : ndarray
        Full-rate data.
    color, label, lw : optional
        Line style.
    alpha : float
        Opacity of a band.
    bins : int
        Envelope groups (about the panel's width in pixels).
    band : bool
        Draw a long trace as a shaded band between the envelopes (for a fast oscillation
        shown over a long span). Otherwise the envelope is one polyline through each group's
        minimum and maximum in turn, as an oscilloscope does: a smooth signal reads as a
        line, a fast one fills its range.
    **kw
        Passed to ``ax.plot``.
    """
    y = finite(y)
    env = envelope(t, y, bins)
    if env is None:
        ax.plot(t, y, color=color, lw=lw, label=label, **kw)
        return
    tc, lo, hi = env
    if band:
        ax.fill_between(tc, lo, hi, color=color, alpha=alpha, lw=0, label=label)
        ax.plot(tc, lo, color=color, lw=0.4, **kw)
        ax.plot(tc, hi, color=color, lw=0.4, **kw)
        return
    ax.plot(np.repeat(tc, 2), np.column_stack([lo, hi]).ravel(), color=color, lw=lw, label=label, **kw)


def upper_envelope(t: np.ndarray, y: np.ndarray, bins: int = ENVELOPE_BINS):
    """Per-group maximum of ``y`` (for magnitudes on log axes); short input is returned as is."""
    env = envelope(t, y, bins)
    return (t, y) if env is None else (env[0], env[2])


def shade(ax, span: tuple[float, float] | None, label: str | None = None, color: str = "0.85") -> None:
    """Shade a time window (a metric's window) behind the data."""
    if span is not None:
        ax.axvspan(span[0], span[1], color=color, alpha=0.6, lw=0, zorder=0, label=label)


def mark_events(ax, events: Sequence[float], reset: float | None = None, labels: bool = True) -> None:
    """Vertical lines at parameter events, and at the change detector's first reset.

    ``labels=False`` draws them unlabelled (a panel whose neighbour's legend names them).
    """
    for j, te in enumerate(events):
        ax.axvline(
            te, color="purple", ls="-.", lw=1.0, label="parameter event" if j == 0 and labels else None
        )
    if reset is not None:
        ax.axvline(
            reset,
            color="purple",
            ls=":",
            lw=1.0,
            label=f"gain re-opened at {reset:.4g} s" if labels else None,
        )


def robust_limits(y: np.ndarray, q: float = 0.999, pad: float = 0.1) -> tuple[float, float] | None:
    """Limits holding the central ``q`` of the finite samples (so a start-up spike does not
    squash the rest); None when there is nothing finite."""
    v = y[np.isfinite(y)]
    if v.size == 0:
        return None
    lo, hi = np.quantile(v, [(1 - q) / 2, (1 + q) / 2])
    if hi <= lo:
        lo, hi = lo - 1.0, hi + 1.0
    span = hi - lo
    return float(lo - pad * span), float(hi + pad * span)


def fmt(value, digits: int = 3) -> str:
    """A metric for a legend or a caption: significant digits, '-' when undefined."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{float(value):.{digits}g}"


def legend_above_data(ax, ncol: int = 1, fontsize: float = 7.0, loc: str = "upper center") -> None:
    """Raise the panel's top so the data keep clear of a band at the top, and put the legend there.

    A legend placed "best" still lands on a curve when the data fill the panel (a transient,
    a band over the whole run); a band of its own height above the data never does. Call it
    once the data and the y limits are final.
    """
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return
    fig = ax.figure
    rows = math.ceil(len(handles) / ncol)
    panel_px = ax.get_position().height * fig.get_figheight() * fig.dpi
    legend_px = (rows * 1.45 + 1.0) * fontsize * fig.dpi / 72
    frac = min(0.7, legend_px / max(panel_px, 1.0) + 0.03)
    lo, hi = ax.get_ylim()
    if ax.get_yscale() == "log":
        llo, lhi = math.log10(lo), math.log10(hi)
        ax.set_ylim(lo, 10 ** (llo + (lhi - llo) / (1 - frac)))
    else:
        ax.set_ylim(lo, lo + (hi - lo) / (1 - frac))
    # Data beyond the former top (a start-up spike the limits leave out on purpose) stay
    # clipped there instead of running into the band.
    below = TransformedBbox(Bbox.from_bounds(0.0, 0.0, 1.0, 1.0 - frac), ax.transAxes)
    for artist in [*ax.lines, *ax.collections]:
        if artist.get_transform() == ax.transData:
            artist.set_clip_box(below)
    ax.legend(handles, labels, loc=loc, ncol=ncol, fontsize=fontsize, framealpha=0.9)


def paper(value) -> str:
    """`` (paper X)`` for a legend or title, or nothing when the paper gives no value."""
    return "" if value is None else f" (paper {fmt(value)})"


def stated(what: str, value, unit: str = "", ref=None, missing: str = "not measured") -> str:
    """``"std = 0.87 deg (paper 0.23)"``, or ``"std: not measured"`` when the metric is undefined.

    A diverged run leaves its metrics null; a title must then say so in words instead of
    printing ``std = -``.
    """
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return f"{what}: {missing}"
    return f"{what} = {fmt(value)}" + (f" {unit}" if unit else "") + paper(ref)


def note(fig: Figure, text: str) -> None:
    """A one-line footnote under the axes (how the data were drawn)."""
    fig.text(0.005, 0.005, text, fontsize=8, color="0.35", ha="left", va="bottom")


ENVELOPE_NOTE = (
    "Long traces show the minimum and maximum of the full-rate samples in each pixel column "
    "(a band, or one line through both): no subsampling, so the 3 kHz orbit cannot alias. "
    "Short spans are drawn sample by sample."
)
