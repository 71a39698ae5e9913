"""The report's figures: the paper's Fig. 2a-c and Fig. 3, a comparison of the cases, and with the
security study (``--case security``) the frequency per contingency (fig5).

matplotlib's object API only (``Figure`` + ``FigureCanvasAgg``: no global figure state, no display).
A new figure is a function here returning a Figure, listed in :func:`build_figures`, with a
caption in :data:`FIGURE_CAPTIONS` and a place in a section of ``render.SECTIONS``.
"""
from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from ..data.case import Case
from ..studies.paper.names import CASE_NAMES
from ..studies.run import RunSummary

CASE_LETTER = {"0": "a", "1": "b", "2": "c"}
#: The security study's figure (``--case security``).
SECURITY_FIGURE = "fig5_frequency_per_contingency.png"
#: The batteries' figure (a workbook with batteries in service).
STORAGE_FIGURE = "fig6_batteries.png"



def plain_text(s) -> str:
    """Workbook text as plain text in a figure: a ``$`` would start matplotlib's mathtext."""
    return str(s).replace("$", r"\$")

def new_figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def fig_frequency(case: Case, cr, ylim: tuple[float, float] | None = None):
    """The paper's Fig. 2 (a-c): every generator's frequency in one case (fine simulation)."""
    fig = new_figure(8.5, 4.2)
    ax = fig.add_subplot()
    sim = cr.sim
    for j, g in enumerate(sim.gen_ids):
        ax.plot(sim.t, sim.f_hz[:, j], lw=1.6, label=f"generator {plain_text(g)}")
    f_nom = float(case.settings["f_nom"])
    ax.axhline(f_nom, color="0.4", lw=0.9, ls=":", label=f"nominal {f_nom:g} Hz")
    ax.set(xlabel="time t [s]", ylabel="frequency f [Hz]", xlim=(float(sim.t[0]), float(sim.t[-1])),
           title=f"Fig. 2{CASE_LETTER.get(cr.key, '')}: Case {cr.key}, {CASE_NAMES[cr.key]}")
    if ylim:
        ax.set_ylim(*ylim)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", ncols=2, fontsize=9)
    return fig


def fig_setpoints(case: Case, cr0):
    """The paper's Fig. 3 (a-d): per generator, Case 0's P_m and set-points P_r from the LP
    (solid and dashed black) with the simulated P_m overlaid (dashed red), in MW."""
    gens = list(case.generators.index)
    S_base = float(case.settings["S_base"])
    ncols = 2 if len(gens) > 1 else 1
    nrows = math.ceil(len(gens) / ncols)
    fig = new_figure(10, 3.3 * nrows + 0.4)
    lp = cr0.dispatch.results.gen
    sim = cr0.sim
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False).ravel()
    for j, g in enumerate(gens):
        ax = axes[j]
        rows = lp.xs(g, level="gen")
        t = rows.index.to_numpy(dtype=float)
        ax.plot(t, rows["P_m"].to_numpy() * S_base, color="black", lw=1.6, label="P_m, LP")
        ax.step(t, rows["P_r"].to_numpy() * S_base, where="post", color="black", ls="--", lw=1.2,
                label="set-point P_r, LP")
        ax.plot(sim.t, sim.P_m[:, sim.gen_ids.index(g)] * S_base, color="tab:red", ls="--", lw=1.4,
                label="P_m, simulation")
        ax.set(title=f"({chr(ord('a') + j)}) generator {plain_text(g)}", xlabel="time t [s]", ylabel="power [MW]",
               xlim=(0.0, float(case.settings["T"])))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for ax in axes[len(gens):]:
        ax.set_visible(False)
    fig.suptitle("Fig. 3: Case 0 mechanical power and set-points")
    return fig


def fig_storage(case: Case, summary: RunSummary):
    """The batteries beside the generators: (a) Case 0's P_m of every generator (simulation) and each
    battery's injection P_b, LP (solid) and simulation (dashed), with Cases 1 and 2's idle batteries
    (dotted); (b) the state of charge, LP and simulation, in MW and shares of E_max."""
    S_base = float(case.settings["S_base"])
    r0 = summary.results["0"]
    fig = new_figure(10, 6.4)
    ax_p, ax_s = fig.subplots(2, 1, sharex=True)
    sim = r0.sim
    for j, g in enumerate(sim.gen_ids):
        ax_p.plot(sim.t, sim.P_m[:, j] * S_base, lw=1.0, alpha=0.6, label=f"P_m generator {plain_text(g)}")
    lp = r0.dispatch.results.storage
    for j, b in enumerate(sim.storage_ids):
        rows = lp.xs(b, level="storage")
        t = rows.index.to_numpy(dtype=float)
        ax_p.plot(t, rows["P_b"].to_numpy() * S_base, color="black", lw=1.8, label=f"P_b {plain_text(b)}, LP")
        ax_p.plot(sim.t, sim.P_b[:, j] * S_base, color="tab:red", ls="--", lw=1.5, label=f"P_b {plain_text(b)}, simulation")
        ax_s.plot(t, rows["SoC"].to_numpy(), color="black", lw=1.8, label=f"SoC {plain_text(b)}, LP")
        ax_s.plot(sim.t, sim.SoC[:, j], color="tab:red", ls="--", lw=1.5, label=f"SoC {plain_text(b)}, simulation")
        for k in ("1", "2"):
            if k in summary.results:
                other = summary.results[k].sim
                ax_p.plot(other.t, other.P_b[:, j] * S_base, ls=":", lw=1.2, label=f"P_b {plain_text(b)}, Case {k}")
    ax_p.set(ylabel="power [MW]", title="(a) Case 0: the generators' P_m and the batteries' injection P_b")
    ax_s.set(xlabel="time t [s]", ylabel="state of charge [-]", title="(b) state of charge",
             xlim=(0.0, float(case.settings["T"])))
    for ax in (ax_p, ax_s):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8, ncols=2)
    fig.suptitle("Batteries with fast frequency response")
    return fig


#: Bar colours of the reference series (one per source the workbook names), after ours in blue.
REFERENCE_COLORS = ("0.65", "tab:olive", "tab:cyan", "tab:pink", "tab:brown")


def fig_comparison(summary: RunSummary, case: Case | None = None):
    """The cases side by side: cost (ours, and beside it each value of the workbook's references,
    one bar series per source, labelled with it; none without references) and the largest frequency drop."""
    keys = list(summary.cases)
    fig = new_figure(10, 4.0)
    ax_cost, ax_nadir = fig.subplots(1, 2)
    x = np.arange(len(keys))
    ours = [summary.cases[k].cost_usd for k in keys]
    refs = [case.reference(f"case{k}_cost_usd") if case is not None else None for k in keys]
    sources = list(dict.fromkeys(r.source for r in refs if r is not None))
    width = 0.8 / (1 + len(sources))
    left = x - 0.4 + width / 2
    b1 = ax_cost.bar(left, ours, width, label="ours (simulated)", color="tab:blue")
    ax_cost.bar_label(b1, fmt="%.3f", fontsize=8)
    top = list(ours)
    for j, src in enumerate(sources, 1):
        vals = [r.value if r is not None and r.source == src else np.nan for r in refs]
        label = plain_text(src)
        label = " " + label if label.startswith("_") else label  # matplotlib leaves "_..." out of a legend
        b = ax_cost.bar(left + j * width, vals, width, label=label,
                        color=REFERENCE_COLORS[(j - 1) % len(REFERENCE_COLORS)])
        ax_cost.bar_label(b, labels=["" if np.isnan(v) else f"{v:.3f}" for v in vals], fontsize=8)
        top += [v for v in vals if not np.isnan(v)]
    ax_cost.set(xticks=x, xticklabels=[f"Case {k}" for k in keys], ylabel="operation cost [$]",
                title="(a) operation cost over the horizon", ylim=(0, 1.25 * max(max(top), 1e-9)))
    ax_cost.legend(loc="upper left", ncols=2, fontsize=9)
    f_nom = float(summary.case_info["f_nom_Hz"])
    drop = [1e3 * (f_nom - summary.cases[k].metrics.lowest_nadir_hz) for k in keys]
    b3 = ax_nadir.bar(x, drop, 0.5, color=["tab:green", "tab:orange", "tab:purple"][:len(keys)])
    ax_nadir.bar_label(b3, fmt="%.0f", fontsize=8)
    ax_nadir.set(ylim=(0, 1.2 * max(drop + [1e-3])), xticks=x, xticklabels=[f"Case {k}" for k in keys],
                 ylabel=f"largest drop below {f_nom:g} Hz [mHz]", title="(b) deepest frequency nadir of any generator")
    for ax in (ax_cost, ax_nadir):
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("Case comparison: " + "; ".join(f"{k} = {CASE_NAMES[k]}" for k in keys), fontsize=9)
    return fig


#: Legend label and line style of each strategy of the security study (studies.security.study.STRATEGIES):
#: the secured dispatch wide and underneath, Case 0 (often on top of it) dashed.
SECURITY_STYLE = {"secure": ("secured: dynamics-aware OPF with security limits", dict(color="black", lw=2.2, zorder=2)),
                  "0": (f"Case 0: {CASE_NAMES['0']}", dict(color="tab:green", lw=1.3, ls="--", zorder=4)),
                  "1": (f"Case 1: {CASE_NAMES['1']}", dict(color="tab:orange", lw=1.1, zorder=3)),
                  "2": (f"Case 2: {CASE_NAMES['2']}", dict(color="tab:purple", lw=1.1, zorder=3))}
#: A scenario id or element longer than this is shortened in its panel's title (the tables show it whole).
TITLE_CHARS = 30


def lowest_online_hz(sim) -> np.ndarray:
    """Per instant the lowest frequency of the machines online (a tripped machine is NaN after its
    trip): what the security verdict's nadir is the minimum of."""
    f = np.where(np.asarray(sim.online) > 0.5, sim.f_hz, np.nan)
    return np.nanmin(f, axis=1)


def short_title(text: str) -> str:
    """``text`` cut to TITLE_CHARS characters (with "...")."""
    return text if len(text) <= TITLE_CHARS else text[:TITLE_CHARS - 3] + "..."


def _panel_title(scenario: str, kind: str, element: str | None) -> str:
    """The scenario's id over its kind and element, as plain text, each shortened (:func:`short_title`)."""
    return plain_text(short_title(scenario) + "\n" + kind + (f" {short_title(element)}" if element is not None else ""))


def fig_security(case: Case, study):
    """Frequency per contingency: one panel per scenario of the security study (base first), the lowest
    frequency of the machines online under each strategy against time, f_min dashed where given and
    the event dotted."""
    first = study.outcomes["secure"]
    heads = [(first[0].scenario, "no contingency", None, None)] + [(c.id, c.kind, c.element, c.t)
                                                              for c in study.contingencies]
    n = len(heads)
    ncols = min(n, 4)
    nrows = math.ceil(n / ncols)
    fig = new_figure(3.3 * ncols, 2.7 * nrows + 0.9)
    axes = fig.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False).ravel()
    T = float(case.settings["T"])
    f_min = study.limits.f_min
    for p, (ax, (sid, kind, element, t)) in enumerate(zip(axes, heads)):
        for key, outcomes in study.outcomes.items():
            label, style = SECURITY_STYLE.get(key, (key, dict(color="0.5", lw=1.0)))
            sim = outcomes[p].sim
            ax.plot(sim.t, lowest_online_hz(sim), label=label, **style)
        if f_min is not None:
            ax.axhline(f_min, color="tab:red", ls="--", lw=1.0, label=f"f_min = {f_min:g} Hz")
        if t is not None:
            ax.axvline(t, color="0.5", ls=":", lw=0.9)
        ax.set_title(_panel_title(sid, kind, element), fontsize=9)
        ax.set_xlim(0.0, T)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    for ax in axes[::ncols]:
        ax.set_ylabel("frequency [Hz]", fontsize=9)
    for j, ax in enumerate(axes[:n]):
        if j + ncols >= n:  # the lowest panel of its column: its own time axis
            ax.set_xlabel("time t [s]", fontsize=9)
            ax.xaxis.set_tick_params(labelbottom=True)
    for ax in axes[n:]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 3), fontsize=8)
    fig.suptitle("Frequency per contingency: lowest frequency of the machines online", fontsize=10)
    return fig


def build_figures(case: Case, summary: RunSummary) -> dict[str, Any]:
    """File name -> Figure, in report order; Fig. 2a-c share their frequency axis; the security
    study's figure last (with ``--case security``).  None for a run without a simulation (the
    standard OPF alone: a steady case has no trajectories)."""
    results = summary.results
    if not results:
        return {}
    lo = min(c.metrics.lowest_nadir_hz for c in summary.cases.values())
    hi = max(float(np.max(r.sim.f_hz)) for r in results.values())
    pad = 0.06 * max(hi - lo, 1e-3)
    ylim = (lo - pad, hi + pad)
    figs: dict[str, Any] = {}
    for k, r in results.items():
        figs[f"fig2{CASE_LETTER[k]}_frequency_case{k}.png"] = fig_frequency(case, r, ylim)
    if "0" in results:
        figs["fig3_case0_power_setpoints.png"] = fig_setpoints(case, results["0"])
    figs["fig4_case_comparison.png"] = fig_comparison(summary, case)
    if "0" in results and len(results["0"].grid.storage_ids):
        figs[STORAGE_FIGURE] = fig_storage(case, summary)
    if summary.security is not None:
        figs[SECURITY_FIGURE] = fig_security(case, summary.security)
    return figs


def figure_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


FIGURE_CAPTIONS = {
    "fig2a": "Fig. 2a: generator frequencies, Case 0 (dynamics-aware OPF).",
    "fig2b": "Fig. 2b: generator frequencies, Case 1 (standard OPF, primary control and AGC).",
    "fig2c": "Fig. 2c: generator frequencies, Case 2 (standard OPF, primary control only).",
    "fig3": "Fig. 3: Case 0 per generator: P_m (solid black) and set-points P_r (dashed black) from the LP, "
            "simulated P_m (dashed red).",
    "fig4": "Case comparison: the cost of each case and the deepest frequency nadir.",
    "fig6": "Batteries: (a) Case 0's mechanical power of every generator and each battery's injection P_b from the "
            "LP (black) and the simulation (dashed red), with the idle batteries of Cases 1 and 2 answering by droop "
            "and virtual inertia (dotted); (b) the state of charge, LP and simulation.",
    "fig5": "Frequency per contingency: in each scenario (base case first) the lowest frequency of the machines "
            "online (the one the security verdict judges, not the centre of inertia) under the secured dispatch "
            "(black) and Cases 0, 1 and 2; dashed red: f_min (where enforced); dotted: the contingency's event.",
}


def caption(name: str) -> str:
    return FIGURE_CAPTIONS.get(name.split("_", 1)[0], name)
