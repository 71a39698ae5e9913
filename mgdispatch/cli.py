"""The ``mgdispatch`` command: thin subcommands over the library.

Exit codes: 0 ok, 1 bad input (workbook, arguments, files), 2 solver failure,
3 missing backend, 4 a sweep with failed or invalid scenarios (``sweep --check``: invalid ones); 130 interrupted (Ctrl-C, SIGINT),
143 terminated (SIGTERM).
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
from pathlib import Path

from . import __version__, interrupts
from .report.watch import DEFAULT_PORT as WATCH_PORT
from .errors import EXIT_BAD_INPUT, EXIT_OK, EXIT_SCENARIOS_FAILED, MgdispatchError
from .limits import ENV, Limits

BUNDLED = Path(__file__).resolve().parent.parent / "data_xlsx" / "shipboard18.xlsx"
BUNDLED_STUDY = BUNDLED.with_name("shipboard18_sweep.xlsx")
BUNDLED_MPC = BUNDLED.with_name("shipboard18_mpc.xlsx")
BUNDLED_DAY = BUNDLED.with_name("shipboard18_day.xlsx")

EPILOG = """exit codes: 0 ok, 1 bad input, 2 solver failure, 3 missing backend, 4 a sweep with failed or invalid scenarios"""


def _cmd_validate(args) -> int:
    from .errors import WorkbookError
    from .studies.workbook_kinds import check_workbook

    try:  # checked as the command that runs the workbook's kind checks it (docs/data_format.md)
        checked = check_workbook(args.workbook)
        issues = checked.warnings
    except WorkbookError as exc:
        checked, issues = None, exc.issues
    errors = [i for i in issues if i.severity == "error"]
    for i in issues:
        print(f"{args.workbook}: {i}" if i.sheet is None else str(i))
    if errors or checked is None:
        print(f"{len(errors)} error(s), {len(issues) - len(errors)} warning(s) in {args.workbook}", file=sys.stderr)
        return EXIT_BAD_INPUT
    kinds = " and ".join(f"a {k.title} ({k.command})" for k in checked.kinds)
    print(f"{args.workbook}: ok ({len(issues)} warning(s)): {kinds}")
    return EXIT_OK


def _cmd_info(args) -> int:
    from .studies.workbook_kinds import check_workbook

    checked = check_workbook(args.workbook)
    info = {"kinds": [k.name for k in checked.kinds], **checked.case.summary(), **checked.blocks}
    if args.json:
        print(json.dumps(info, indent=2))
        return EXIT_OK
    source = checked.case.source  # the workbook itself, or the case workbook beside it that a study names
    same = os.path.abspath(source) == os.path.abspath(args.workbook)
    case_path = args.workbook if same else os.path.join(os.path.dirname(args.workbook), os.path.basename(source))
    sections = [(f"case {case_path}", checked.case.summary())]
    sections += [(f"{k.title} {args.workbook}", checked.blocks[k.name]) for k in checked.kinds if k.name != "case"]
    width = max(len(k) for _, block in sections for k in block)
    for head, block in sections:
        print(head)
        for k, v in block.items():
            v = "; ".join(map(str, v)) if isinstance(v, list) else f"{v:g}" if isinstance(v, float) else v
            print(f"  {k:<{width}}  {v}")
    return EXIT_OK


def _cmd_template(args) -> int:
    from .data.records import write_commit_template, write_mpc_template, write_study_template, write_template

    if args.study + args.mpc + args.commit > 1:
        print("error: --study, --mpc and --commit exclude each other", file=sys.stderr)
        return EXIT_BAD_INPUT
    write = (write_study_template if args.study else write_mpc_template if args.mpc
             else write_commit_template if args.commit else write_template)
    try:
        path = write(args.out, overwrite=args.force)
    except FileExistsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote template {path}")
    return EXIT_OK


def _cmd_import(args) -> int:
    from .data.matpower import import_matpower

    notes: list[str] = []
    try:
        path = import_matpower(args.case_file, args.output, overwrite=args.force, reference=args.reference,
                               reference_source=args.reference_source, f_nom=args.f_nom, notes=notes)
    except FileExistsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for n in notes:
        print(f"note: {n}")
    print(f"wrote {path} from {Path(args.case_file).name} (machine dynamics assumed by documented rules: "
          f"`mgdispatch validate {path}` names them; docs/matpower_import.md)")
    return EXIT_OK


def _cmd_solvers(args) -> int:
    from .opf.backends import availability

    rows = availability()
    print(f"{'solver':<8} {'available':<9} {'interface':<14} {'version':<10} license")
    for r in rows:
        print(f"{r['solver']:<8} {'yes' if r['available'] else 'no':<9} {r['interface'] or '-':<14} "
              f"{r['version'] or '-':<10} {r['license']}")
    return EXIT_OK


def _cmd_export(args) -> int:
    from .data.validate import read_case
    from .opf.export import EXPORT_FORMATS, export
    from .opf.solve import build_instance

    fmt = (args.format or Path(args.output).suffix.lstrip(".")).lower()
    if fmt not in EXPORT_FORMATS:
        print(f"error: cannot tell the format of {args.output}: give --format or a suffix of "
              f"{', '.join('.' + f for f in EXPORT_FORMATS)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    case = read_case(args.workbook)
    inst = build_instance(case, dynamics=not args.standard_opf)
    path = export(inst, args.output, args.format)
    print(f"wrote {path} ({inst.nvariables()} variables, {inst.nconstraints()} constraints)")
    return EXIT_OK


def _versus(summary, quantity: str, unit: str) -> str:
    """`` (<source> <value>, +x.xx %)``: the workbook's reference for ``quantity``, or "" when it names none."""
    r = summary.references.get(quantity)
    if r is None:
        return ""
    value = f"${r.value:g}" if unit == "$" else f"{r.value:g} {unit}"
    from .report.tables import number

    pct = "" if r.difference_pct is None else f", {number(r.difference_pct, '+.2f')} %"
    return f" ({r.source} {value}{pct})"


def _print_opf(summary) -> None:
    c = summary.cases["opf"]
    print(f"standard OPF: cost {c.cost_usd_per_h:.4f} $/h{_versus(summary, 'opf_cost_usd_per_h', '$/h')}, "
          f"losses {c.losses_MW:.4f} MW, " + ", ".join(f"{g} {p:.3f} MW" for g, p in c.P_g_MW.items()))


def _print_savings(summary) -> None:
    if summary.savings_pct is not None:
        r = summary.references.get("savings_pct")
        ref = f" ({r.source} {r.value:g} %)" if r else ""
        print(f"savings of Case 0 against Case 1: {summary.savings_pct:.2f} %{ref}")


def _traces_written(summary) -> str:
    """", security_traces.parquet, security_system.parquet" after a security run (studies.run.write_run)."""
    from .studies.security.traces import PARQUET

    return ", " + ", ".join(PARQUET.values()) if summary.security is not None else ""


def _cmd_run(args) -> int:
    from .studies.run import run_cases

    if args.case == "commit":  # the commitment's own folder (summary.json, results.xlsx and its report)
        return _commit(args.workbook, args.out, args.quiet, True, solver=args.solver)
    summary = run_cases(args.workbook, cases=args.case, out=args.out, solver=args.solver, method=args.method,
                        tee=args.verbose >= 2, simulate=not args.no_simulate)
    for key, c in summary.cases.items():
        if key == "opf":
            _print_opf(summary)
            continue
        extra = f", LP cost ${c.cost_lp_usd:.4f}, objective {c.lp.objective:.4f}" if c.lp is not None else ""
        nadir = f", nadir {c.metrics.lowest_nadir_hz:.3f} Hz" if c.metrics is not None else ""
        print(f"case {key}: cost ${c.cost_usd:.4f}{_versus(summary, f'case{key}_cost_usd', '$')}{extra}{nadir}"
              f"{_ufls_text(getattr(c, 'ufls', None))}")
    _print_savings(summary)
    _print_security(summary)
    if args.out:
        print(f"wrote {Path(args.out) / 'summary.json'} (and results.xlsx{_traces_written(summary)})")
    return EXIT_OK


def _ufls_text(operations) -> str:
    """", UFLS UF1 at 5.165 s (2.831 MW)" for the relay stages that operated in a simulation ("" for none)."""
    if not operations:
        return ""
    return ", UFLS " + ", ".join(f"{o['stage']} at {o['t_s']:.3f} s ({o['P_MW']:.3f} MW)" for o in operations)


def _print_security(summary) -> None:
    """One line per scenario of the security study (its verdict from the simulation), and the cost."""
    if summary.security is None:
        return
    from .report.tables import number

    sec = summary.security.summary()
    for o in sec.scenarios:
        shed = f", shed {o.shed_mw:.3f} MW" if o.shed_mw > 0 else ""
        verdict = "secure" if o.secure else "NOT secure"
        volts = "" if o.voltage_pu is None else f", V {o.voltage_pu[0]:.3f}-{o.voltage_pu[1]:.3f} pu"
        print(f"security {o.scenario}: nadir {o.nadir_hz:.3f} Hz, RoCoF {o.rocof_hz_s:.3f} Hz/s{shed}"
              f"{_ufls_text(o.ufls)}{volts}, cost ${o.cost_usd:.4f}: {verdict}")
    print(f"cost of security: ${number(sec.cost_of_security_usd, '.4f')}")
    left = {k: v for k, v in sec.remaining_violation.items() if v is not None and v > sec.tolerance[k]}
    print(f"security loop: {sec.rounds} round(s) of solve and simulate; "
          + ("every limit held in simulation (within the verdict's tolerance)" if not left else
             "still beyond the limits in simulation: " + ", ".join(f"{k} {v:.4g}" for k, v in left.items())))
    if sec.limits.f_min is not None:
        binds = sec.binding()
        print(f"nadir limit f_min = {sec.limits.f_min:g} Hz binds in: " + (", ".join(binds) if binds else "no scenario"))
        bad = sec.insecure_under("0")
        print("Case 0's dispatch in simulation: " + ("NOT secure under " + ", ".join(bad) if bad else "secure under every scenario"))
    for key, outs in sec.baselines.items():
        relayed = [f"{o.scenario}{_ufls_text(o.ufls)}" for o in outs if o.ufls]
        if relayed:
            print(f"under-frequency relays operate under Case {key}'s dispatch: " + "; ".join(relayed))


def _cmd_calibrate(args) -> int:
    from .data.validate import read_case
    from .studies.paper.calibrate import calibrate, write_settings

    if not args.in_place and not args.output:
        print("error: give -o OUT.xlsx, or --in-place to update WORKBOOK itself", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = args.workbook if args.in_place else args.output
    if not args.in_place and Path(out).exists() and not args.force:
        print(f"error: {out} exists; pass --force to replace it", file=sys.stderr)
        return EXIT_BAD_INPUT
    case = read_case(args.workbook)
    found = calibrate(case)
    for c in found:
        print(f"{c.setting} = {c.value:.6f}: simulated cost ${c.achieved_usd:.5f} vs target ${c.target_usd:g} "
              f"({c.target_source}; {100 * c.rel_error:+.3f} %, {c.evaluations} evaluations)")
    write_settings(args.workbook, {c.setting: c.value for c in found}, {c.setting: c.source for c in found}, out)
    print(f"wrote {out}")
    return EXIT_OK


def _cmd_report(args) -> int:
    from .report.tables import cost_rows
    from .report.write import make_report
    from .stages import Progress

    if args.case == "commit":
        if args.watch:
            print("error: --watch follows a case report; a commitment runs for minutes (run mgdispatch commit "
                  "after each edit)", file=sys.stderr)
            return EXIT_BAD_INPUT
        return _commit(args.workbook, args.out, args.quiet, True, solver=args.solver)
    if args.watch:
        return _watch_report(args)
    rep = make_report(args.workbook, args.out, solver=args.solver, method=args.method, tee=args.verbose >= 1,
                      progress=Progress(sys.stderr, enabled=not args.quiet), cases=args.case)
    if "opf" in rep.summary.cases:
        _print_opf(rep.summary)
    for r in cost_rows(rep.case, rep.summary):
        print(f"case {r.key}: cost ${r.cost_usd:.4f}{_versus(rep.summary, f'case{r.key}_cost_usd', '$')}, {r.status}")
    _print_savings(rep.summary)
    _print_security(rep.summary)
    figs = ", figures/" if (rep.out / "figures").is_dir() else ""
    print(f"wrote {rep.out / 'report.html'} (and report.md, summary.json, results.xlsx{_traces_written(rep.summary)}{figs})")
    return EXIT_OK


def _port(text: str) -> int:
    """--port: a TCP port, 0-65535 (0 = any free one)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a port (0-65535; 0 = any free port)")
    return port


def _watch_report(args) -> int:
    """``mgdispatch report WB --watch``: the report again at every save (mgdispatch.report.watch)."""
    from .report.watch import ReportServer, WatchState, watch_report
    from .report.write import REPORT_ENTRIES, check_target, default_out, make_report
    from .stages import Progress

    out = Path(args.out) if args.out else default_out(args.workbook)
    if not Path(args.workbook).is_file():
        print(f"error: {args.workbook}: no such workbook to watch", file=sys.stderr)
        return EXIT_BAD_INPUT
    check_target(out, Path(args.workbook))  # before the server: a folder it must not replace is refused at once
    state = WatchState()
    try:
        server = ReportServer(out, state, Path(args.workbook).name, port=args.port, entries=REPORT_ENTRIES).start()
    except OSError as exc:
        print(f"error: cannot serve the report on 127.0.0.1:{args.port} ({exc.strerror or exc}); choose another "
              "--port (0 = any free port)", file=sys.stderr)
        return EXIT_BAD_INPUT

    last: list = []  # the report written last: its results serve a save that changed what no study reads

    def write() -> str:
        rep = make_report(args.workbook, out, solver=args.solver, method=args.method, cases=args.case,
                          progress=Progress(sys.stderr, enabled=not args.quiet), reuse=last[0] if last else None)
        last[:] = [rep]
        costs = ", ".join(f"case {k} ${v['cost_usd']:.4f}" for k, v in rep.summary.to_json()["cases"].items()
                          if isinstance(v, dict) and v.get("cost_usd") is not None)
        again = " with the previous results (only provenance, references or notes changed)" if rep.reused else ""
        return f"wrote {rep.out / 'report.html'}{again}" + (f" ({costs})" if costs else "")

    print(f"watch: the report follows {args.workbook} at {server.url} (loopback only; Ctrl-C ends)", flush=True)
    try:
        watch_report(args.workbook, write, lambda line: print(line, flush=True), state=state)
    finally:
        server.close()
    return EXIT_OK


def _printable(text) -> str:
    """Workbook text for the terminal: characters that are not printable (escape sequences, line breaks) escaped."""
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in str(text))


def _blank(v) -> str:
    return "(blank)" if v is None else _printable(v)


def _cmd_compare(args) -> int:
    """``mgdispatch compare A B``: what changed and what it did (mgdispatch.report.compare)."""
    from .report.compare import SAVINGS_CASE, compare
    from .stages import Progress

    c = compare(args.a, args.b, args.out, cases=args.case, solver=args.solver,
                progress=Progress(sys.stderr, enabled=not args.quiet))
    d, shown = c.inputs, 20
    if d is None:
        print("inputs: not compared (see the notes)")
    elif d.same:
        print("inputs: the same")
    else:
        only = "".join(f"; sheets only in {t}: {', '.join(map(_printable, names))}"
                       for t, names in (("A", d.only_a), ("B", d.only_b)) if names)
        print(f"inputs: {len(d.changed)} value(s) changed, {len(d.added)} row(s) added, {len(d.removed)} removed{only}")
        for x in d.changed[:shown]:
            where = x.cell or x.cell_a or f"{x.sheet} {x.key}"
            print(f"  {_printable(where)} {_printable(x.key)} {_printable(x.column)}: "
                  f"{_blank(x.a)} -> {_blank(x.b)} {_printable(x.unit)}")
        for r in (d.added + d.removed)[:shown]:
            print(f"  {r.change} {_printable(r.cell or r.sheet)} {_printable(r.key)}")
        if len(d.changed) > shown or len(d.added) + len(d.removed) > shown:
            print(f"  ... (all of them in {c.out / 'report.html'})")
    for q in c.quantities:
        if q.quantity == "cost_usd" and q.generator is None and q.difference is not None:
            print(f"case {q.case}: cost ${q.a:.4f} -> ${q.b:.4f} ({q.difference:+.4f}, {q.difference_pct:+.2f} %)")
    s = c.quantity(SAVINGS_CASE, "savings_pct")
    if s is not None and s.difference is not None:
        print(f"savings of Case 0 against Case 1: {s.a:.2f} % -> {s.b:.2f} %")
    changed = [v for v in c.verdicts if v.changed]
    if c.verdicts:
        print(f"security: {len(changed)} of {len(c.verdicts)} verdicts changed"
              + "".join(f"; {_printable(v.scenario)} under {v.strategy}" for v in changed[:shown]))
    for n in c.notes:
        print(f"note: {_printable(n)}")
    print(f"wrote {c.out / 'report.html'} (and report.md, summary.json, results.xlsx)")
    return EXIT_OK


def _cmd_sweep(args) -> int:
    from .studies.sweep.definition import check_study
    from .studies.sweep.run import Progress, check_folder, run_sweep

    if args.workers is not None and args.workers < 0:
        print("error: --workers must be 0 (in-process) or more", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.workers is not None and args.scheduler:
        print("error: --workers and --scheduler exclude each other (the scheduler's cluster has its own workers)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.worker_wait is not None and not (math.isfinite(args.worker_wait) and args.worker_wait > 0):
        print(f"error: --worker-wait must be a positive number of seconds (got {args.worker_wait:g})", file=sys.stderr)
        return EXIT_BAD_INPUT
    say = None if args.quiet else (lambda line: print(f"sweep: {line}", file=sys.stderr, flush=True))
    defn = check_study(args.workbook, args.solver, progress=say)  # --solver: part of every scenario's id, so a
    for w in defn.warnings + defn.case.warnings:  # rerun with another solver computes its own rows
        print(w, file=sys.stderr)
    invalid = sum(bool(s.invalid) for s in defn.scenarios)
    if args.check:
        print(f"{defn.name}: {len(defn.scenarios)} scenario(s) x {len(defn.studies)} study(ies), {invalid} invalid")
        for s in defn.scenarios:
            if s.invalid:
                print(f"  invalid {s.id} {s.values}: {s.invalid}")
        if invalid:  # the code the sweep would exit with (its rows would be invalid): a CI gate must not pass
            print(f"error: {invalid} scenario(s) invalid", file=sys.stderr)
            return EXIT_SCENARIOS_FAILED
        return EXIT_OK
    out = Path(args.out) if args.out else Path("reports") / Path(args.workbook).stem
    check_folder(out)
    wait = {} if args.worker_wait is None else {"worker_wait": args.worker_wait}
    summary = run_sweep(defn, out, workers=args.workers, scheduler=args.scheduler, retry_failed=args.retry_failed,
                        progress=Progress(0, enabled=not args.quiet), **wait)
    if not args.no_report and len(summary.rows):
        from .report.sweep_report import write_sweep_report

        print(f"wrote {write_sweep_report(summary.rows, summary.info, out)}")
    for study, c in summary.counts.items():
        print(f"study {study}: {c.ok} ok, {c.failed} failed, {c.invalid} invalid")
    rerun = f" ({summary.rerun} rerun after a lost worker)" if summary.rerun else ""
    print(f"{summary.computed} scenario(s) computed{rerun}, {summary.present} row(s) already there; "
          f"dataset {out / 'rows'}")
    if summary.failed:
        print(f"error: {summary.failed} row(s) failed or invalid (status and message in the dataset)", file=sys.stderr)
        return EXIT_SCENARIOS_FAILED
    return EXIT_OK


def _cmd_mpc(args) -> int:
    from .studies.mpc.output import folder_lock

    stem = Path(args.workbook).stem
    out = Path(args.out) if args.out else Path("reports") / (stem if stem.endswith("_mpc") else stem + "_mpc")
    with folder_lock(out) as lock:  # held from the run through its report: one run per folder
        return _mpc_locked(args, out, lock)


def _mpc_locked(args, out: Path, lock) -> int:
    from .report.mpc_report import write_mpc_report
    from .studies.mpc.run import run_mpc, say_progress

    try:
        run = run_mpc(args.workbook, out, profile=args.profile, window=args.window, duration=args.duration,
                      progress=None if args.quiet else say_progress, lock=lock)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        wrote = ""
        if not args.no_report and (out / "summary.json").is_file():
            try:  # the report of what was done; a second Ctrl-C skips it (the datasets are written already)
                write_mpc_report(out)
                wrote = "report.html, "
            except (Exception, KeyboardInterrupt):  # noqa: BLE001 - the run's own interruption is what is reported
                pass
        print(f"mpc: interrupted; results up to t = {_mpc_stopped(out)} s are in {out} ({wrote}summary.json, "
              "intervals/, trajectories/)", file=sys.stderr)
        raise
    if not args.no_report:
        print(f"wrote {write_mpc_report(out)}")
    s = run.summary()
    for key, st in s.strategies.items():
        print(f"{key:12s} cost ${st.cost_usd:.4f}, lowest nadir {st.nadir_hz:.4f} Hz, "
              f"{st.time_outside_band_s:.2f} s outside +-{s.settings.f_band_mhz:g} mHz, "
              f"solve median {st.solve_s.median:.3f} s / max {st.solve_s.max:.3f} s")
    print(f"simulated {s.simulated_s:g} s in {s.real_time.wall_s:.1f} s (real-time factor "
          f"{s.real_time.real_time_factor:.2f}x); wrote {out}")
    return EXIT_OK


def _cmd_commit(args) -> int:
    return _commit(args.workbook, args.out, args.quiet, not args.no_report, method=args.method, solver=args.solver,
                   workers=args.workers, scheduler=args.scheduler)


def _commit(workbook, out, quiet: bool, report: bool, **kw) -> int:
    """mgdispatch commit, and run/report --case commit (its defaults: the workbook's method, one Dask
    worker per core): the schedules printed and, with ``report``, the commitment's folder written."""
    from .report.commit_report import write_commit_report
    from .studies.commit.run import SCHEDULES, run_commitment

    say = None if quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    kw.setdefault("workers", None)
    c = run_commitment(workbook, progress=say, **kw)
    for key, title in SCHEDULES.items():
        p = c.plans.get(key)
        print(f"{title:40s} " + ("no schedule holds" if p is None else
                                 f"${p.total_usd:,.2f} ({p.starts} start(s), start-ups ${p.startup_usd:,.2f})"))
    sec = c.cost_of_security_usd
    for k, label in (("vs_unsecured", "against the unsecured commitment"), ("vs_all_on", "against every unit on")):
        if sec[k] is not None:
            print(f"cost of security {label}: ${sec[k]:+,.2f}")
    print(f"{len(c.judgements)} line-up judgements ({c.cache_hits} cache hits), method {c.method}, "
          f"{c.timings_s['total']:.1f} s")
    if report:
        print(f"wrote {write_commit_report(c, workbook, out)}")
    return EXIT_OK


def _mpc_stopped(out: Path) -> str:
    import json

    try:
        from .studies.run import RunSummary

        return f"{RunSummary.of_mpc_file(json.loads((out / 'summary.json').read_text())).mpc.stopped_at_s:g}"
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return "?"


def _cmd_synth(args) -> int:
    from .tools.synth import write_synth

    try:
        path = write_synth(args.out, args.buses, args.gens, horizon=args.horizon, dt_S=args.setpoint_interval,
                           overwrite=args.force)
    except (FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {path} ({args.buses} buses, {args.gens} generators, {args.horizon:g} s horizon)")
    return EXIT_OK


def _save_json(path, out) -> None:
    from ._fs import write_text
    from .tools.bench import to_json

    write_text(path, to_json(out))


def _bench_suite(args, suite: str) -> int:
    """``--suite realtime`` (mgdispatch.tools.bench_realtime: --repeat = re-solves, at least 10),
    ``--suite security`` (mgdispatch.tools.bench_security), ``--suite sweep``
    (mgdispatch.tools.bench_sweep, on a study workbook), ``--suite mpc`` (mgdispatch.tools.bench_mpc, on
    an mpc workbook), ``--suite networks`` (mgdispatch.tools.bench_networks, on MATPOWER case files) or
    ``--suite commit`` (mgdispatch.tools.bench_commit, synthetic fleets of 4, 8 and 12 units): run it, print
    its table, write --json."""
    import json

    from ._fs import write_text
    from .tools import bench_commit, bench_mpc, bench_networks, bench_realtime, bench_security, bench_sweep

    if args.config or args.from_json:
        print(f"error: --suite {suite} takes no --config or --from-json", file=sys.stderr)
        return EXIT_BAD_INPUT
    say = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    if suite == "networks":
        from .opf.backends import BACKENDS

        mod = bench_networks
        if args.solver and args.solver.lower() not in BACKENDS:
            print(f"error: --solver {args.solver}: not a backend ({', '.join(sorted(BACKENDS))})", file=sys.stderr)
            return EXIT_BAD_INPUT
        try:
            out = mod.run(args.paths, solver=args.solver, timeout=args.timeout, report=say)
        except mod.NoCases as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    elif suite == "commit":
        mod = bench_commit
        if args.workbook != str(BUNDLED):
            print("error: --suite commit builds its own fleets (mgdispatch synth): it takes no workbook", file=sys.stderr)
            return EXIT_BAD_INPUT
        out = mod.run(timeout=args.timeout or mod.TIMEOUT_S, report=say)
    elif suite == "realtime":
        mod = bench_realtime
        out = mod.run(args.workbook, resolves=max(args.repeat, 10), timeout=args.timeout, report=say)
    elif suite == "sweep":
        mod = bench_sweep
        study = BUNDLED_STUDY if args.workbook == str(BUNDLED) else args.workbook
        out = mod.run(study, repeat=args.repeat, report=say)
    elif suite == "mpc":
        mod = bench_mpc
        out = mod.run(BUNDLED_MPC if args.workbook == str(BUNDLED) else args.workbook, report=say)
    else:
        mod = bench_security
        out = mod.run(args.workbook, repeat=args.repeat, report=say)
    if args.json:
        write_text(args.json, json.dumps(out, indent=2, default=float))
    return _bench_section(args, mod.render_markdown(out), mod.BEGIN, mod.END)


def _bench_section(args, section: str, *markers: str) -> int:
    """Print a bench table and, with --write-doc, put it between its markers in that file."""
    from .tools.bench import write_doc

    print(section)
    if args.write_doc:
        try:
            print(f"wrote {write_doc(args.write_doc, section, *markers)}", file=sys.stderr)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    return EXIT_OK


def _cmd_bench(args) -> int:
    from .opf.backends import availability
    from .tools.bench import Config, bench, from_json, render_markdown, suite

    if args.repeat < 1:
        print("error: --repeat must be at least 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json and Path(args.json).exists() and not args.force:  # checked before a long run, not after
        print(f"error: {args.json} exists; pass --force to replace it", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.suite != "networks":  # one workbook (default the bundled one); the networks suite takes case files
        if len(args.paths) > 1 or args.solver:
            print(f"error: --suite {args.suite} takes one workbook and no --solver (--suite networks takes several "
                  "case files and --solver)", file=sys.stderr)
            return EXIT_BAD_INPUT
        args.workbook = args.paths[0] if args.paths else str(BUNDLED)
    if args.suite in ("realtime", "security", "sweep", "mpc", "networks", "commit"):  # the re-solve engine; the security LP; the sweeps; mpc
        return _bench_suite(args, args.suite)
    if args.from_json:  # render saved runs again (no solving), merged into one table
        if args.config or args.suite != "targets" or args.workbook != str(BUNDLED):
            print("error: --from-json renders saved runs: it takes no workbook, --config or --suite", file=sys.stderr)
            return EXIT_BAD_INPUT
        try:
            out = from_json(*(Path(p).read_text() for p in args.from_json))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"error: --from-json: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    else:
        try:
            configs = ([Config.parse(c) for c in args.config] if args.config
                       else suite(args.suite, {r["solver"] for r in availability() if r["available"]}))
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        say = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
        out = bench(args.workbook, configs, repeat=args.repeat, timeout=args.timeout, report=say,
                    save=(lambda partial: _save_json(args.json, partial)) if args.json else None)
    if args.json:
        _save_json(args.json, out)
    return _bench_section(args, render_markdown(out))


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error exits with 1 (bad input), not 2 (which means solver failure here)."""

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="mgdispatch",
        description="Dynamics-aware optimal operation of islanded microgrids (a Pyomo LP from an Excel workbook).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"mgdispatch {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    p.add_argument("-q", "--quiet", action="store_true", help="only errors")
    p.add_argument("--limit", action="append", default=[], metavar="NAME=VALUE",
                   help="raise (or lower) a size limit for this run, e.g. lp_memory_gib=64 (repeatable; names: "
                        f"{', '.join(Limits.names())}; docs/untrusted_workbooks.md)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    common = argparse.ArgumentParser(add_help=False)  # -v/-q also after the subcommand (SUPPRESS: keep the top level's)
    common.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS, help="more log output")
    common.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS, help="only errors")

    def add(name, func, help_, example):
        sp = sub.add_parser(name, help=help_, description=help_, epilog=f"example:\n  {example}\n\n{EPILOG}",
                            formatter_class=argparse.RawDescriptionHelpFormatter, parents=[common])
        sp.set_defaults(func=func)
        return sp

    sp = add("validate", _cmd_validate, "check a workbook (a case, a study, an mpc run: told by its sheets) as the "
                                        "command that runs it does, and list every problem as sheet!CELL: message",
             "mgdispatch validate data_xlsx/shipboard18.xlsx")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED), help="workbook (.xlsx); default: the bundled shipboard case")

    sp = add("info", _cmd_info, "print a short summary of a workbook (a case; a study or an mpc run also its case)",
             "mgdispatch info data_xlsx/shipboard18_sweep.xlsx")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED), help="workbook (.xlsx); default: the bundled shipboard case")
    sp.add_argument("--json", action="store_true", help="machine-readable output")

    sp = add("template", _cmd_template, "write an empty workbook with every sheet and a _schema sheet",
             "mgdispatch template my_case.xlsx")
    sp.add_argument("out", help="file to create (.xlsx)")
    sp.add_argument("--force", action="store_true", help="overwrite an existing file")
    sp.add_argument("--study", action="store_true", help="a study workbook instead (sheets study and sweep, for "
                                                         "mgdispatch sweep)")
    sp.add_argument("--mpc", action="store_true", help="a case workbook with the sheets of a receding-horizon run "
                                                       "too (mpc and profile, for mgdispatch mpc)")
    sp.add_argument("--commit", action="store_true", help="a case workbook with the sheets of a unit commitment "
                                                          "too (commitment, periods and units, for mgdispatch commit)")

    sp = add("import", _cmd_import, "write a MATPOWER case file (.m) as a workbook (dynamics by documented rules; "
                                    "docs/matpower_import.md)",
             "mgdispatch import case9.m -o case9.xlsx --reference 5296.69 --reference-source 'MATPOWER case9 AC OPF'")
    sp.add_argument("case_file", metavar="CASE.m", help="MATPOWER case file (format version 2, a plain .m file)")
    sp.add_argument("-o", "--output", required=True, help="workbook to create (.xlsx)")
    sp.add_argument("--force", action="store_true", help="overwrite an existing -o file")
    sp.add_argument("--reference", type=float, metavar="USD_PER_H",
                    help="a published OPF optimum [$/h] for the references sheet (opf_cost_usd_per_h)")
    sp.add_argument("--reference-source", default="published AC OPF optimum", metavar="TEXT",
                    help="where that optimum is published (default: %(default)s)")
    sp.add_argument("--f-nom", type=float, metavar="HZ", help="nominal frequency (default: 60 Hz, assumed)")

    sp = add("run", _cmd_run, "solve the case studies and write summary.json and results.xlsx",
             "mgdispatch run data_xlsx/shipboard18.xlsx --case 0 --out out/")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED), help="workbook (.xlsx); default: the bundled shipboard case")
    sp.add_argument("--case", default="0", help="0 (dynamics-aware OPF), 1, 2, all, opf (the standard OPF "
                                                "alone, no simulation), security (Cases 0, 1, 2 and every "
                                                "contingency of the workbook), or commit (the unit commitment of "
                                                "its periods sheet, as mgdispatch commit; --out its folder) "
                                                "(default: 0)")
    sp.add_argument("--out", help="folder for summary.json and results.xlsx (created; existing files are replaced)")
    sp.add_argument("--solver", help="LP solver (default: the workbook's system.solver)")
    sp.add_argument("--method", choices=("auto", "ipm", "simplex", "pdlp"), help="LP method (default: the workbook's)")
    sp.add_argument("--no-simulate", action="store_true",
                    help="Case 0's LP only: cost_usd from the LP's P_m instead of the simulation")

    sp = add("calibrate", _cmd_calibrate,
             "fit load_scale and agc_K_I to the published Case 2 and Case 1 costs of the workbook's references "
             "sheet (rows case2_cost_usd, case1_cost_usd; refused without them)",
             "mgdispatch calibrate data_xlsx/shipboard18.xlsx -o calibrated.xlsx")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED), help="workbook (.xlsx)")
    sp.add_argument("-o", "--output", help="write the calibrated copy here")
    sp.add_argument("--in-place", action="store_true", help="update WORKBOOK itself (only the two cells and their provenance)")
    sp.add_argument("--force", action="store_true", help="replace an existing -o file")

    sp = add("report", _cmd_report,
             "run Cases 0, 1, 2 (or --case) and write report.html, report.md, summary.json, results.xlsx and figures",
             "mgdispatch report data_xlsx/shipboard18.xlsx --out reports/shipboard18")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED), help="workbook (.xlsx); default: the bundled shipboard case")
    sp.add_argument("--case", default="all", help="as for run: 0, 1, 2, a comma list, all, opf (the standard OPF "
                                                  "alone: its cost, dispatch and losses, no figures), security "
                                                  "(all, plus the contingencies), or commit (mgdispatch commit's "
                                                  "report; default folder reports/<stem>_commit) (default: all)")
    sp.add_argument("--out", help="report folder (default: reports/<workbook stem>); a previous report there is "
                                  "replaced atomically, a folder holding other files is refused")
    sp.add_argument("--solver", help="LP solver (default: the workbook's system.solver)")
    sp.add_argument("--method", choices=("auto", "ipm", "simplex", "pdlp"), help="LP method (default: the workbook's)")
    sp.add_argument("--watch", action="store_true",
                    help="write the report, then again every time the workbook is saved (a save that does not "
                         "validate keeps the last good report and shows its errors), and serve it on a loopback-only "
                         "page that reloads itself; Ctrl-C ends (docs/watch.md)")
    sp.add_argument("--port", type=_port, default=WATCH_PORT,
                    help=f"--watch: the port of the page on 127.0.0.1 (default {WATCH_PORT}; 0 = any free port)")

    sp = add("compare", _cmd_compare,
             "what changed between two workbooks (per sheet, rows by key, each value at its cell) and what it did "
             "(costs, nadirs, Case 0's dispatch, security verdicts) side by side; a run folder stands in for a "
             "workbook, read back and not solved again (docs/compare.md)",
             "mgdispatch compare reports/shipboard18 my_ship.xlsx")
    sp.add_argument("a", metavar="A", help="workbook (.xlsx) or run folder (of mgdispatch report or run)")
    sp.add_argument("b", metavar="B", help="workbook (.xlsx) or run folder, compared with A")
    sp.add_argument("--case", default="all", help="the cases run on a workbook side, as for run: 0, 1, 2, a comma "
                                                  "list, all, opf or security (default: all); a run folder has "
                                                  "those it ran")
    sp.add_argument("--out", help="folder (default: reports/compare_<A>_vs_<B>); a previous comparison there is "
                                  "replaced atomically, a folder holding other files is refused")
    sp.add_argument("--solver", help="LP solver of a workbook side (default: the workbook's system.solver)")

    sp = add("mpc", _cmd_mpc,
             "run the dynamics-aware OPF as a receding-horizon controller over a load profile, in closed loop with "
             "the simulator, against the standard OPF re-dispatched with and without AGC (docs/mpc.md)",
             "mgdispatch mpc data_xlsx/shipboard18_mpc.xlsx --out reports/shipboard18_mpc")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED_MPC),
                    help="workbook (.xlsx; its mpc and profile sheets); default: the bundled shipboard example")
    sp.add_argument("--profile", metavar="FILE", help="the true load profile (.csv or .parquet) instead of the "
                                                       "workbook's")
    sp.add_argument("--window", type=float, metavar="SECONDS", help="look-ahead of each re-solve (default: the mpc "
                                                                    "sheet's window)")
    sp.add_argument("--duration", type=float, metavar="SECONDS", help="simulated time (default: the mpc sheet's)")
    sp.add_argument("--out", help="run folder (default: reports/<workbook stem>, _mpc appended unless it ends so); "
                                  "an earlier run there is replaced, a folder holding other files is refused")
    sp.add_argument("--no-report", action="store_true", help="the datasets and summary.json only")

    sp = add("commit", _cmd_commit,
             "choose which generating sets run in each period of an operating day, at least cost, such that the "
             "trip of any running set keeps the simulated frequency within the limits (docs/commitment.md)",
             "mgdispatch commit data_xlsx/shipboard18_day.xlsx --out reports/shipboard18_day_commit")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED_DAY),
                    help="workbook (.xlsx; its periods, units and commitment sheets); default: the bundled ship's day")
    sp.add_argument("--method", choices=("auto", "enumerate", "milp"), help="line-up search (default: the "
                                                                           "commitment sheet's)")
    sp.add_argument("--solver", help="LP solver of the judgements (default: the workbook's system.solver)")
    sp.add_argument("--out", help="report folder (default: reports/<workbook stem>_commit); a previous one there is "
                                  "replaced atomically, a folder holding other files is refused")
    sp.add_argument("--workers", type=int, metavar="N", help="judge the line-ups on a local Dask cluster of N worker "
                                                             "processes (default: one per core; 0: in this process)")
    sp.add_argument("--scheduler", metavar="ADDRESS", help="judge them on an existing Dask scheduler "
                                                           "(tcp://host:8786), as mgdispatch sweep does")
    sp.add_argument("--no-report", action="store_true", help="print the schedules only")

    sp = add("sweep", _cmd_sweep,
             "run a scenario study (the workbook's sweep sheet) on Dask and write a resumable Parquet dataset "
             "and the sweep report (docs/sweep.md)",
             "mgdispatch sweep data_xlsx/shipboard18_sweep.xlsx --out reports/shipboard18_sweep --workers 2")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED_STUDY),
                    help="study workbook (.xlsx with a sweep sheet); default: the bundled shipboard study")
    sp.add_argument("--out", help="sweep folder (default: reports/<workbook stem>); a rerun into it computes only "
                                  "the rows missing")
    sp.add_argument("--workers", type=int, metavar="N",
                    help="worker processes of the local Dask cluster (default: one per core); 0 = in this "
                         "process, one scenario after the other (debugging)")
    sp.add_argument("--scheduler", metavar="ADDRESS",
                    help="an existing Dask scheduler (tcp://host:8786) instead of a local cluster; its workers "
                         "need mgdispatch installed")
    sp.add_argument("--worker-wait", type=float, metavar="SECONDS",
                    help="how long a Dask sweep waits for a worker when its cluster has none left (default: "
                         "600); then it stops with exit 1, the finished rows written (docs/sweep.md)")
    sp.add_argument("--solver", help="LP solver (default: the case workbook's system.solver; part of every "
                                     "scenario's id)")
    sp.add_argument("--retry-failed", action="store_true", help="compute the failed rows again")
    sp.add_argument("--check", action="store_true",
                    help="check the definition and every scenario, print the scenario count, run nothing "
                         "(exit 4 when a scenario is invalid, as the sweep would)")
    sp.add_argument("--no-report", action="store_true", help="the dataset only (no report.html)")

    sp = add("solvers", _cmd_solvers, "list the LP solvers mgdispatch knows and whether they are installed",
             "mgdispatch solvers")

    sp = add("export", _cmd_export, "write the built LP as .lp, .mps or .gms (GAMS, as in the paper)",
             "mgdispatch export data_xlsx/shipboard18.xlsx --format gms -o case0.gms")
    sp.add_argument("workbook", nargs="?", default=str(BUNDLED), help="workbook (.xlsx)")
    sp.add_argument("--format", choices=("lp", "mps", "gms"), help="file format (default: from the suffix of -o)")
    sp.add_argument("-o", "--output", required=True, help="file to write")
    sp.add_argument("--standard-opf", action="store_true", help="export the standard OPF snapshot instead of Case 0")

    sp = add("synth", _cmd_synth, "write a synthetic zonal ship/island case of any size (for scaling studies)",
             "mgdispatch synth big.xlsx --buses 100 --gens 20 --horizon 7.5")
    sp.add_argument("out", help="workbook to create (.xlsx)")
    sp.add_argument("--buses", type=int, required=True, help="number of buses (switchboards + load centres)")
    sp.add_argument("--gens", type=int, required=True, help="number of generators, one per switchboard")
    sp.add_argument("--horizon", type=float, default=7.5, help="horizon T [s] (default 7.5, the paper's)")
    sp.add_argument("--setpoint-interval", type=float, default=2.5, help="dt^S [s] (default 2.5, the paper's)")
    sp.add_argument("--force", action="store_true", help="overwrite an existing file")

    sp = add("bench", _cmd_bench, "time every stage per formulation and backend (medians, peak memory, iterations)",
             "mgdispatch bench data_xlsx/shipboard18.xlsx --repeat 5 --write-doc docs/performance.md")
    sp.add_argument("paths", nargs="*", metavar="WORKBOOK",
                    help="workbook (.xlsx); default: the bundled shipboard case (--suite networks: MATPOWER case "
                         "files (.m) or folders of them; default: case14, case30, case57, case118 of the matpower "
                         "package)")
    sp.add_argument("--repeat", type=int, default=5, help="runs per configuration; medians are reported (default 5)")
    sp.add_argument("--suite", default="targets",
                    choices=("quick", "targets", "methods", "realtime", "security", "sweep", "mpc", "networks", "commit"),
                    help="configurations to run (default: targets; see mgdispatch/tools/bench.py); realtime: the "
                         "persistent re-solve engine, mgdispatch/tools/bench_realtime.py (--repeat = re-solves, "
                         "at least 10); security: the security LP with 0, 1, 4 and 8 contingencies, "
                         "mgdispatch/tools/bench_security.py; sweep: mgdispatch sweep with 1 and 2 Dask workers "
                         "against a bare loop on a study workbook (default the bundled study), "
                         "mgdispatch/tools/bench_sweep.py; mpc: the receding-horizon loop on an mpc workbook (default "
                         "the bundled 10-minute example), mgdispatch/tools/bench_mpc.py; networks: the standard OPF "
                         "and Case 0 (+10 %% load step) on imported MATPOWER cases, mgdispatch/tools/bench_networks.py; "
                         "commit: mgdispatch commit by both methods on synthetic fleets of 4, 8 and 12 units, "
                         "mgdispatch/tools/bench_commit.py (--timeout per run, default 3600 s)")
    sp.add_argument("--solver", help="--suite networks: solve with this backend instead of each imported workbook's")
    sp.add_argument("--config", action="append", metavar="SPEC",
                    help="instead of a suite: case:scope:formulation:solver:method[:key=value;...], e.g. "
                         "workbook:case0:compact:clarabel:ipm (repeatable)")
    sp.add_argument("--timeout", type=float, help="give up on a configuration (--suite networks: a study of a case) "
                                                  "after this many seconds")
    sp.add_argument("--json", help="also write the results as JSON here (the medians, every run's build + solve "
                                   "and total; render again with --from-json)")
    sp.add_argument("--force", action="store_true", help="replace an existing --json file")
    sp.add_argument("--write-doc", metavar="MD", help="replace the generated section of this file (docs/performance.md)")
    sp.add_argument("--from-json", metavar="JSON", action="append",
                    help="render a run saved with --json again instead of running (repeatable: the runs are merged, a "
                         "configuration measured again in a later file replacing the earlier row)")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.ERROR if args.quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    env_before = os.environ.get(ENV)
    if args.limit:  # through the environment, so the processes the run starts (bench workers) see it too
        try:
            Limits.current().raised(",".join(args.limit))
        except (ValueError, MgdispatchError) as exc:
            print(f"error: --limit: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        os.environ[ENV] = ",".join(filter(None, [env_before, *args.limit]))
    previous = interrupts.install()  # only the command installs signal handlers, never the library
    try:
        try:
            return args.func(args)
        except MgdispatchError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.exit_code
        except OSError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except Exception:
            signalled = interrupts.interruption()
            if signalled is not None:  # a library's own error made of the signal (an extension's import)
                raise signalled from None
            raise
    except interrupts.Terminated:  # also while an error above was being printed
        print("terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        interrupts.restore(previous)
        if args.limit:
            if env_before is None:
                os.environ.pop(ENV, None)
            else:
                os.environ[ENV] = env_before


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
