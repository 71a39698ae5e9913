"""The folder of ``mgdispatch commit``: the commitment's report (docs/commitment.md, "Results").

    OUT/report.html, report.md   the schedules and their costs, the line-up per period (chart and
                                 table: binding trip and its simulated nadir), every judgement made
    OUT/summary.json             {"workbook", "mgdispatch", "commitment": Commitment.to_json()}
    OUT/results.xlsx             one sheet per table (commit_<key>), strings stored as text
    OUT/figures/commit_lineup.png

Written as the run's report is (:mod:`.write`): assembled in a hidden staging folder beside the target,
then swapped in; a target holding anything but these entries is refused, never replaced.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from .. import __version__
from .._fs import make_staging, ordinary_permissions, swap_in, why_unwritable, write_json
from ..studies.commit.run import SCHEDULES, Commitment
from .figures import figure_png
from .render import Figure, Page, Section, write_page, write_tables_xlsx
from .tables import Col, Table
from .write import ReportError, check_target

#: The entries a commitment folder holds.
COMMIT_ENTRIES = frozenset({"report.html", "report.md", "summary.json", "results.xlsx", "figures"})
LINEUP_FIGURE = "commit_lineup.png"


def default_commit_out(workbook: str | Path) -> Path:
    stem = Path(workbook).stem
    return Path("reports") / (stem if stem.endswith("_commit") else stem + "_commit")


def _lineup_text(L) -> str:
    return "+".join(L) if L else "-"


def schedules_table(c: Commitment) -> Table:
    rows = []
    for k, title in SCHEDULES.items():
        p = c.plans.get(k)
        if p is None:
            rows.append([title, None, None, None, None, None, None, None, "no schedule holds"])
            continue
        b = c.breakdown_usd(k)
        rows.append([title, p.total_usd, b["fuel_usd"], b["no_load_usd"], b["battery_usd"], p.startup_usd,
                     float(sum(p.operation_usd)), p.starts, ""])
    sec = c.cost_of_security_usd
    note = ("The cost of security: the secured schedule minus the unsecured one "
            + ("n/a" if sec["vs_unsecured"] is None else f"${sec['vs_unsecured']:,.2f}")
            + "; minus every unit on " + ("n/a" if sec["vs_all_on"] is None else f"${sec['vs_all_on']:,.2f}")
            + ". Operation is each period's dispatch (Table II on the simulated P_m, no-load cost c included, "
              "and the batteries' throughput) for its hours: fuel + no-load + battery; the start-ups include "
              "each run-up's no-load cost (startup_time x c). The secured and all-on line-ups are each judged by "
              "the security LP and the simulation of every trip of a running unit and the period's contingencies.")
    return Table("schedules", "Schedules over the day",
                 [Col("schedule"), Col("total [$]", ",.2f"), Col("fuel [$]", ",.2f"), Col("no-load [$]", ",.2f"),
                  Col("battery [$]", ",.2f"), Col("start-ups [$]", ",.2f"), Col("operation [$]", ",.2f"),
                  Col("starts", ".0f"), Col("note")], rows, note)


def periods_table(c: Commitment) -> Table:
    rows = []
    for t, (p, row) in enumerate(c.book.periods.iterrows()):
        rec = [str(p), str(row["mode"] or ""), float(row["duration_h"]), float(row["load_scale"])]
        for k in SCHEDULES:
            plan = c.plans.get(k)
            rec.append(None if plan is None else _lineup_text(plan.lineups[t]))
        plan = c.plans.get("secured")
        j = c.judgement(t, plan.lineups[t]) if plan else None
        rec += [None if plan is None else plan.operation_usd[t], j.binding if j else None,
                j.nadir_hz if j else None, j.shed_mw if j else None]
        rows.append(rec)
    return Table("periods", "Line-up per period",
                 [Col("period"), Col("mode"), Col("hours", "g"), Col("load scale", "g"),
                  *[Col(f"{k} line-up") for k in SCHEDULES], Col("secured operation [$]", ",.2f"),
                  Col("binding event"), Col("its simulated nadir [Hz]", ".4f"), Col("its shed [MW]", ".3f")],
                 rows, "The binding event is the secured line-up's scenario with the lowest simulated nadir.")


def judgements_table(c: Commitment) -> Table:
    rows, batteries = [], bool(len(c.case.storage))
    for (L, lev, secured), j in sorted(c.judgements.items(), key=lambda kv: (not kv[0][2], kv[0][1].load_scale,
                                                                             kv[0][1].contingencies, kv[0][0])):
        limits = "; ".join(f"{k} {v:g}" for k, v in (("f_min", lev.f_min), ("rocof_max", lev.rocof_max))
                           if v is not None)
        rows.append([_lineup_text(L), lev.load_scale, "; ".join(lev.contingencies), limits, "yes" if secured else "no",
                     j.status, j.cost_usd_h, j.binding, j.nadir_hz, j.bridge_mwh if batteries else None,
                     j.rounds, j.seconds, j.why])
    return Table("judgements", "Every line-up judged",
                 [Col("line-up"), Col("load scale", "g"), Col("contingencies"), Col("period limits"),
                  Col("with security"), Col("status"),
                  Col("cost [$/h]", ",.2f"), Col("binding event"), Col("nadir [Hz]", ".4f"),
                  Col("battery bridge [MWh]", ".3f"), Col("rounds", ".0f"),
                  Col("time [s]", ".1f"), Col("why")], rows,
                 f"{len(c.judgements)} judgements, {c.cache_hits} more answered from the cache (periods of equal "
                 "level, and the schedules sharing them).")


def lineup_figure(c: Commitment):
    """Units x periods: a filled cell where the secured schedule runs the unit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gens = [str(g) for g in c.case.generators.index]
    periods = [str(p) for p in c.book.periods.index]
    plan = c.plans["secured"]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.3 * len(periods) + 2), 0.45 * len(gens) + 2.4))
    for t, L in enumerate(plan.lineups):
        for i, g in enumerate(gens):
            if g in L:
                ax.add_patch(plt.Rectangle((t, i), 1, 1, color="tab:blue"))
    ax.set_xlim(0, len(periods))
    ax.set_ylim(0, len(gens))
    short = [p if len(p) <= 12 else p[:11] + "…" for p in periods]  # the full ids are in the tables
    ax.set_xticks([t + 0.5 for t in range(len(periods))], short, rotation=90, fontsize=7)
    ax.set_yticks([i + 0.5 for i in range(len(gens))], gens)
    ax.set_xlabel("period")
    ax.set_ylabel("generator")
    ax.set_title("Secured line-up (filled: running)")
    fig.tight_layout()
    return fig


def build_commit_page(c: Commitment, workbook: Path) -> tuple[Page, dict[str, bytes], list[Table]]:
    tables = [schedules_table(c), periods_table(c), judgements_table(c)]
    pngs = {LINEUP_FIGURE: figure_png(lineup_figure(c))} if c.plans.get("secured") else {}
    intro = (f"The unit commitment of {workbook.name}: {len(c.book.periods)} periods, {len(c.case.generators)} "
             f"generators, method {c.method}. Each period's line-up must keep the simulated frequency within the "
             "limits after the trip of every running unit and the period's contingencies (docs/commitment.md).")
    figs = tuple(Figure(LINEUP_FIGURE, "The secured schedule's line-up per period.") for _ in pngs)
    page = Page(f"mgdispatch commit: {workbook.stem}", intro,
                (Section("Schedules", (tables[0],)), Section("Line-up", (tables[1],), figs),
                 Section("Judgements", (tables[2],))),
                "mgdispatch commit", ("report.md", "summary.json", "results.xlsx"))
    return page, pngs, tables


def write_commit_report(c: Commitment, workbook: str | Path, out: str | Path | None = None) -> Path:
    """The folder ``out`` (default reports/<stem>_commit), replaced as a whole; returns report.html."""
    workbook = Path(workbook)
    target = Path(out) if out is not None else default_commit_out(workbook)
    check_target(target, workbook, COMMIT_ENTRIES)
    try:
        tmp = make_staging(target)
    except OSError as exc:
        raise ReportError(f"cannot write the commitment to {target}: {why_unwritable(target.parent, exc)}") from None
    try:
        page, pngs, tables = build_commit_page(c, workbook)
        files = write_page(tmp, page, pngs, prefix="commit_")
        files.append(write_json(tmp / "summary.json", {"workbook": workbook.name, "mgdispatch": __version__,
                                                       "commitment": c.to_json()}))
        files.append(write_tables_xlsx(tmp / "results.xlsx", tables, prefix="commit_"))
        ordinary_permissions(files)
        check_target(target, workbook, COMMIT_ENTRIES)
        swap_in(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target / "report.html"
