"""The ``mgdispatch`` command as a whole: every subcommand has help with an example, and the
exit codes are the documented ones (0 ok, 1 bad input, 2 solver failure, 3 missing backend),
each failure a one-line ``error: ...`` on stderr, never a traceback."""
from __future__ import annotations

import json

import openpyxl
import pytest

from conftest import ROOT, TINY, find_row, header_col
from mgdispatch.opf.backends import find
from mgdispatch.cli import build_parser, main
from mgdispatch.errors import BackendUnavailable
from mgdispatch.stages import STAGES

SUBCOMMANDS = ["validate", "info", "template", "run", "report", "solvers", "export", "calibrate", "import", "sweep", "mpc", "commit", "compare"]


def run_cli(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


@pytest.fixture
def not_a_workbook(tmp_path):
    path = tmp_path / "broken.xlsx"
    path.write_text("gen,bus\n1,1\n")  # a CSV saved with an .xlsx name
    return path


@pytest.fixture
def infeasible(tmp_path):
    """tiny2 with its one load at 60 MW: generators 2 and 3 give at most 20 + 20 = 40 MW
    (data_xlsx/tiny2.xlsx, generators!D2:D3), so no dispatch covers it."""
    path = tmp_path / "infeasible.xlsx"
    wb = openpyxl.load_workbook(TINY)
    ws = wb["loads"]
    ws.cell(find_row(ws, "load_id", "D1"), header_col(ws, "P_d")).value = 60.0
    wb.save(path)
    return path


@pytest.fixture
def a_file(tmp_path):
    """A plain file, so that ``a_file / "x"`` cannot be created (works as root too)."""
    path = tmp_path / "a_file"
    path.write_text("")
    return path


# ----------------------------------------------------------------------------- help


def test_every_subcommand_is_there():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(SUBCOMMANDS) <= set(sub.choices)


@pytest.mark.parametrize("cmd", SUBCOMMANDS)
def test_each_subcommand_has_help_with_an_example(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "example:" in out and f"mgdispatch {cmd}" in out.split("example:", 1)[1]
    assert "exit codes: 0 ok, 1 bad input, 2 solver failure, 3 missing backend" in out


def test_top_level_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for cmd in SUBCOMMANDS:
        assert cmd in out


def test_readme_documents_every_command_and_the_exit_codes():
    text = (ROOT / "README.md").read_text()
    for cmd in SUBCOMMANDS:
        assert f"`mgdispatch {cmd}" in text, cmd
    assert "`0` ok, `1` bad input" in text and "`2` solver failure" in text and "`3` missing backend" in text


# ----------------------------------------------------------------------------- exit 0


def test_ok_commands_exit_0(tmp_path, capsys):
    assert run_cli(["validate", TINY], capsys)[0] == 0
    code, out, _ = run_cli(["info", TINY, "--json"], capsys)
    assert code == 0 and json.loads(out)["generators"] == 2  # tiny2: generators 2 and 3
    code, out, _ = run_cli(["solvers"], capsys)
    assert code == 0 and any(line.split()[:2] == ["highs", "yes"] for line in out.splitlines())  # highspy wheel
    assert run_cli(["template", tmp_path / "t.xlsx"], capsys)[0] == 0


def test_report_prints_the_costs_and_shows_every_stage_on_stderr(tmp_path, capsys):
    code, out, err = run_cli(["report", TINY, "--out", tmp_path / "rep"], capsys)
    assert code == 0
    for k in "012":
        assert f"case {k}: cost $" in out
    assert f"wrote {tmp_path / 'rep' / 'report.html'}" in out
    for i, stage in enumerate(STAGES, 1):  # read, validate, build, solve, simulate, plot, write
        assert f"[{i}/{len(STAGES)}] {stage}" in err
    assert (tmp_path / "rep" / "report.html").is_file()


@pytest.mark.parametrize("argv", [["-q", "report"], ["report", "--quiet"]])
def test_quiet_silences_the_progress(argv, tmp_path, capsys):
    code, out, err = run_cli(argv + [TINY, "--out", tmp_path / "rep"], capsys)
    assert code == 0 and err == ""
    assert "case 0: cost $" in out


# ----------------------------------------------------------------------------- exit 1: bad input


@pytest.mark.parametrize("cmd", [["validate"], ["info"], ["run"], ["report"], ["export", "-o", "x.lp"],
                                 ["calibrate", "-o", "x.xlsx"]])
def test_a_file_that_is_not_a_workbook_exits_1(cmd, not_a_workbook, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli([cmd[0], not_a_workbook, *cmd[1:]], capsys)
    assert code == 1
    assert "not an Excel .xlsx workbook" in out + err  # validate lists the problems on stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.xlsx"]  # nothing written, no empty reports/


def test_a_bad_cell_exits_1_and_names_the_cell(tmp_path, capsys):
    path = tmp_path / "bad.xlsx"
    wb = openpyxl.load_workbook(TINY)
    ws = wb["generators"]
    ws.cell(find_row(ws, "gen", "2"), header_col(ws, "M")).value = "heavy"  # generators!H2 in tiny2
    wb.save(path)
    for cmd in ("run", "report"):
        code, _, err = run_cli([cmd, path, "--out", tmp_path / f"out_{cmd}"], capsys)
        assert code == 1 and "generators!H2" in err, cmd
    assert not (tmp_path / "out_report").exists()


@pytest.mark.parametrize("argv", [["run", "--bogus"], ["nosuchcommand"], ["report", "--method", "magic"]])
def test_usage_errors_exit_1_not_2(argv, capsys):
    with pytest.raises(SystemExit) as e:  # argparse's own exit code would be 2, which means solver failure here
        main(argv)
    assert e.value.code == 1
    assert "usage: mgdispatch" in capsys.readouterr().err


def test_no_command_prints_help_and_exits_1(capsys):
    assert main([]) == 1
    assert "COMMAND" in capsys.readouterr().out


@pytest.mark.parametrize("cmd", [["report", TINY, "--out"], ["run", TINY, "--out"], ["template"],
                                 ["export", TINY, "-o"]])
def test_an_unwritable_output_exits_1_with_a_message(cmd, a_file, capsys):
    target = a_file / ("x.lp" if cmd[0] == "export" else "x.xlsx" if cmd[0] == "template" else "x")
    code, _, err = run_cli(cmd + [target], capsys)
    assert code == 1
    assert err.startswith("error: ") and str(a_file) in err


@pytest.mark.parametrize("fails", ["results.xlsx", "summary.json"])
def test_a_full_disk_under_run_out_leaves_no_folder_and_an_earlier_result_intact(fails, tmp_path, monkeypatch,
                                                                                  capsys):
    """Issue 32: a full disk while ``run --out`` wrote left an empty output folder (and, had the second
    file failed, a new results.xlsx beside the earlier summary.json).  Both files are written to
    temporaries first and renamed in together: the failure is one error line (exit 1), a new folder is
    gone, an earlier run's two files are as they were, and no temporary is left."""
    import errno
    import os
    from pathlib import Path

    import mgdispatch.data.xlsx_write as xw

    real_bytes, real_text = xw.write_bytes, Path.write_text

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    if fails == "results.xlsx":
        monkeypatch.setattr(xw, "write_bytes", full)
    else:
        monkeypatch.setattr(Path, "write_text", lambda self, *a, **k: full() if self.name.startswith(
            ".summary.json") else real_text(self, *a, **k))
    new = tmp_path / "deep" / "new"
    code, _, err = run_cli(["run", TINY, "--case", "0", "--no-simulate", "--out", new], capsys)
    assert code == 1 and err.startswith(f"error: cannot write the results to {new}: No space left on device"), err
    assert not (tmp_path / "deep").exists()  # the folders the run made for its files are gone
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    (earlier / "results.xlsx").write_bytes(b"old results")
    (earlier / "summary.json").write_bytes(b'{"old": true}')
    (earlier / "mine.txt").write_bytes(b"keep me")
    code, _, err = run_cli(["run", TINY, "--case", "0", "--no-simulate", "--out", earlier], capsys)
    assert code == 1
    assert {p.name: p.read_bytes() for p in earlier.iterdir()} == {
        "results.xlsx": b"old results", "summary.json": b'{"old": true}', "mine.txt": b"keep me"}
    monkeypatch.setattr(xw, "write_bytes", real_bytes)
    monkeypatch.setattr(Path, "write_text", real_text)
    assert run_cli(["run", TINY, "--case", "0", "--no-simulate", "--out", earlier], capsys)[0] == 0
    assert json.loads((earlier / "summary.json").read_text())["cases"]["0"]


def test_export_with_an_unknown_suffix_exits_1(tmp_path, capsys):
    code, _, err = run_cli(["export", TINY, "-o", tmp_path / "model.txt"], capsys)
    assert code == 1 and "--format" in err


def test_report_refuses_a_folder_with_other_files(tmp_path, capsys):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.docx").write_text("")
    code, _, err = run_cli(["report", TINY, "--out", tmp_path / "mine"], capsys)
    assert code == 1 and "thesis.docx" in err
    assert (tmp_path / "mine" / "thesis.docx").exists()


# ----------------------------------------------------------------------------- exit 2: solver failure


@pytest.mark.parametrize("cmd", ["run", "report"])
def test_an_infeasible_workbook_exits_2(cmd, infeasible, tmp_path, capsys):
    code, _, err = run_cli([cmd, infeasible, "--case", "0"] if cmd == "run" else
                           [cmd, infeasible, "--out", tmp_path / "rep"], capsys)
    assert code == 2
    assert "infeasible" in err
    assert not (tmp_path / "rep").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging folder left


# ----------------------------------------------------------------------------- exit 3: missing backend


def _cplex_missing() -> bool:
    try:
        find("cplex")
    except BackendUnavailable:
        return True
    return False


@pytest.mark.parametrize("cmd", ["run", "report"])
def test_an_absent_solver_exits_3(cmd, tmp_path, capsys):
    if not _cplex_missing():
        pytest.skip("CPLEX is installed here")
    code, _, err = run_cli([cmd, TINY, "--solver", "cplex"] + (["--out", tmp_path / "rep"] if cmd == "report" else []),
                           capsys)
    assert code == 3
    assert "cplex" in err and "mgdispatch solvers" in err
    assert not (tmp_path / "rep").exists()


def test_mpc_template_is_a_case_workbook_with_the_mpc_sheets(tmp_path, capsys):
    """`template --mpc`: every case sheet plus mpc (defaults) and profile (a header only); its empty
    profile sheet is no profile, so the events sheet still applies when the workbook is read."""
    import openpyxl

    from mgdispatch.data.schema import MPC_SHEETS, SHEETS

    assert run_cli(["template", tmp_path / "m.xlsx", "--mpc"], capsys)[0] == 0
    assert openpyxl.load_workbook(tmp_path / "m.xlsx").sheetnames == [*SHEETS, *MPC_SHEETS, "_schema"]
    assert run_cli(["template", tmp_path / "n.xlsx", "--mpc", "--study"], capsys)[0] == 1
    from mgdispatch.data.mpc_input import read_mpc
    from mgdispatch.data.records import records_of, write_mpc
    from mgdispatch.data.validate import read_case

    book = write_mpc({"mpc": {}, "profile": []}, tmp_path / "tiny2_mpc.xlsx",
                     with_case=records_of(read_case(TINY)))
    assert read_mpc(book)[0].truth.source == "events sheet"


def test_compare_of_a_workbook_with_itself_reports_no_change(tmp_path, capsys):
    """`mgdispatch compare A A`: the inputs the same, every case's cost difference +0.0000."""
    code, out, _ = run_cli(["compare", TINY, TINY, "--out", tmp_path / "cmp", "--quiet"], capsys)
    assert code == 0 and "inputs: the same" in out, out
    assert out.count("(+0.0000, +0.00 %)") == 3 and (tmp_path / "cmp" / "report.html").is_file()
