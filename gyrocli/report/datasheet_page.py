"""The datasheet's figures and its self-contained HTML page.

Figures, each drawn from ``datasheet.json``'s ``series`` (what the rows were computed from):
the scale-factor error against rate, the drift against the pattern angle with the fitted
harmonics, the Bode plot of the output angle against the table angle, and the Allan
deviation of the output with its -1/2 and 0 slopes marked.
"""

from __future__ import annotations

import html

import numpy as np

from .html import html_figure, html_page, html_table
from .style import ERR_COLOR, EST_COLOR, TRUE_COLOR, grid, new_figure, png_bytes


def _labelled(fig, ax, xlabel: str, ylabel: str, title: str):
    """The axes' labels, title, legend and grid every datasheet figure has; the figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return fig


def scale_factor_figure(sf: dict):
    fig = new_figure("ds_scale_factor")
    ax = grid(fig, "ds_scale_factor")
    rates = np.asarray(sf["rates_dps"])
    errs = np.asarray(sf["errors_ppm"])
    for sign, color, label in ((1, TRUE_COLOR, "positive rates"), (-1, EST_COLOR, "negative rates")):
        keep = np.sign(rates) == sign
        ax.semilogx(np.abs(rates[keep]), errs[keep], "o-", color=color, label=label)
    ax.axhline(
        sf["scale_factor_error_ppm"], color="0.4", ls="--", lw=1, label="least-squares scale factor error"
    )
    return _labelled(
        fig,
        ax,
        "|input rate| (deg/s)",
        "scale factor error (ppm)",
        "Scale factor error against rate (output angle / table angle - 1)",
    )


def drift_figure(d: dict):
    fig = new_figure("ds_drift")
    ax = grid(fig, "ds_drift")
    pts = d.get("points", [])
    for sign, color in ((1, TRUE_COLOR), (-1, EST_COLOR)):
        sel = [p for p in pts if np.sign(p["rate_dps"]) == sign]
        if sel:
            ax.plot(
                [p["pattern_deg"] for p in sel],
                [p["drift_dph"] for p in sel],
                ".",
                ms=3,
                color=color,
                alpha=0.6,
                label=f"measured, {'+' if sign > 0 else '-'}{abs(sel[0]['rate_dps']):g} deg/s",
            )
    ax.plot(
        d["curve_pattern_deg"],
        d["curve_dph"],
        color=ERR_COLOR,
        lw=2,
        label="fit: B0 + 2 theta + 4 theta harmonics",
    )
    ax.set_xlim(0, 180)
    return _labelled(
        fig, ax, "pattern angle theta (deg, case frame)", "drift (deg/h)", "Drift against the pattern angle"
    )


def bode_figure(t: dict):
    fig = new_figure("ds_bode")
    ax_g, ax_p = grid(fig, "ds_bode", 2, 1, sharex=True)
    f = np.array([p["frequency_hz"] for p in t["points"]])
    gain = np.array([p["gain"] for p in t["points"]])
    phase = np.array([p["phase_deg"] for p in t["points"]])
    ax_g.semilogx(f, 20 * np.log10(gain), "o-", color=TRUE_COLOR)
    ax_g.axhline(20 * np.log10(t["gain_low"] / np.sqrt(2)), color="0.5", ls="--", lw=1, label="-3 dB")
    if t.get("bandwidth_hz"):
        ax_g.axvline(
            t["bandwidth_hz"], color=ERR_COLOR, ls=":", label=f"bandwidth {t['bandwidth_hz']:.4g} Hz"
        )
    ax_g.set_ylabel("gain (dB)")
    ax_g.legend(fontsize=8)
    ax_g.set_title("Output angle against table angle")
    ax_p.semilogx(f, phase, "o-", color=TRUE_COLOR)
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    for ax in (ax_g, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    return fig


def allan_figure(n: dict):
    fig = new_figure("ds_allan")
    ax = grid(fig, "ds_allan")
    tau, adev = np.asarray(n["tau_s"]), np.asarray(n["adev_dps"]) * 3600.0
    ax.loglog(tau, adev, "o-", color=TRUE_COLOR, ms=3, label="overlapping Allan deviation of the output")
    if n.get("min_tau_s"):
        ax.axvspan(
            tau[0], n["min_tau_s"], color="0.9", label="the output filter's taus (left out of the fits)"
        )
    arw = n.get("angle_random_walk_dpsh")
    if arw:
        ax.loglog(
            tau,
            arw / 60.0 * 3600.0 / np.sqrt(tau),
            "--",
            color=EST_COLOR,
            lw=1,
            label=f"slope -1/2: ARW {arw:.3g} deg/sqrt(h)",
        )
    bi = n.get("bias_instability_dph")
    if bi:
        ax.axhline(
            0.664 * bi, color=ERR_COLOR, ls=":", lw=1, label=f"slope 0: bias instability {bi:.3g} deg/h"
        )
    return _labelled(fig, ax, "tau (s)", "Allan deviation (deg/h)", "Allan deviation at zero rate")


CAPTIONS = {
    "ds_scale_factor": "Scale factor error of each constant-rate run; the dashed line is the least-squares "
    "scale factor over all of them.",
    "ds_drift": "Drift (deg/h) against the pattern angle: local slopes of the angle error (dots) and the "
    "least-squares fit of the bias and the 2 theta and 4 theta harmonics (line).",
    "ds_bode": "Gain and phase of the output angle against the table angle, sinusoidal rates.",
    "ds_allan": "Overlapping Allan deviation of the output at zero rate, with the angle random walk "
    "(slope -1/2) and the bias instability (flat floor, 0.664 B) marked; the taus shorter than two periods "
    "of the output filter's cutoff (shaded) show the filter, not the gyroscope, and are left out.",
}


def figures(doc: dict) -> list[tuple[str, object]]:
    """(name, figure) of every series the datasheet has data for."""
    s = doc["series"]
    out = []
    if "errors_ppm" in s.get("scale_factor", {}):
        out.append(("ds_scale_factor", scale_factor_figure(s["scale_factor"])))
    if "curve_dph" in s.get("drift", {}):
        out.append(("ds_drift", drift_figure(s["drift"])))
    if "points" in s.get("transfer", {}):
        out.append(("ds_bode", bode_figure(s["transfer"])))
    if "tau_s" in s.get("noise", {}):
        out.append(("ds_allan", allan_figure(s["noise"])))
    return out


def render(doc: dict) -> tuple[str, dict[str, bytes]]:
    """The HTML page and the PNG of each figure (``figures/NAME.png``)."""
    pngs = {name: png_bytes(fig) for name, fig in figures(doc)}
    prov = doc["provenance"]
    rows = [
        [
            r["section"],
            r["parameter"],
            "n/a" if r["value"] is None else f"{r['value']:.6g}",
            r["unit"],
            r["test"],
            r["conditions"],
        ]
        for r in doc["rows"]
    ]
    body = [
        f"<h1>Datasheet: {html.escape(doc['scenario_name'])}</h1>",
        f"<p>Test plan <code>{html.escape(doc['plan']['name'])}</code> in the manner of IEEE Std 1431-2004; "
        f"start-up {doc['startup_s']:g} s before each test's rate. gyrocli "
        f"{html.escape(prov.get('gyrocli_version', '?'))}, "
        f"commit {html.escape(prov.get('git_commit', '?'))}.</p>",
        html_table(["section", "parameter", "value", "unit", "test", "conditions"], rows),
    ]
    if doc["diverged"] or doc["errors"]:
        items = [f"<li>diverged: {html.escape(n)}</li>" for n in doc["diverged"]]
        items += [f"<li>error: {html.escape(e)}</li>" for e in doc["errors"]]
        body.append("<h2>Runs that did not finish</h2><ul>" + "".join(items) + "</ul>")
    body += [html_figure(name, png, html.escape(CAPTIONS[name])) for name, png in pngs.items()]
    body.append(f"<h2>Scenario</h2><pre>{html.escape(doc['scenario_yaml'])}</pre>")
    return html_page(f"Datasheet: {doc['scenario_name']}", "\n".join(body)), pngs
