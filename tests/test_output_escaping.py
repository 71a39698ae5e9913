"""Workbooks come from untrusted senders: what mgdispatch writes never turns their text into
live content.

* spreadsheets (results.xlsx, written cases, the template, ``mgdispatch calibrate``'s cells):
  every string is stored as text, never a formula, also after LibreOffice re-saves the file;
* a failing write (file-size limit) is one ``error:`` line and leaves nothing half-written;
* report.md: workbook text renders as itself (no tags, no links), and reads back unchanged.

Hostile workbooks are made in tmp_path from the bundled 2-bus case (data_xlsx/tiny2.xlsx).
"""
from __future__ import annotations

import html
import importlib.util
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import openpyxl
import pytest
from conftest import libreoffice_copy, needs_soffice

from conftest import TINY
from mgdispatch.data.records import case_from_records, records_of, write_case, write_template
from mgdispatch.data.validate import read_case
from mgdispatch.data.xlsx_write import build_workbook, save_workbook
from mgdispatch.report.write import make_report
from mgdispatch.studies.paper.calibrate import write_settings

# ----------------------------------------------------------------------------- hostile text

FORMULA_BUS = "=1+1"
HYPERLINK = '=HYPERLINK("http://example.invalid","x")'
DDE = "=cmd|' /C calc'!A0"
PLUS, MINUS, AT = "+1+1", "-1+2", "@SUM(1,1)"
ERROR_CODE = "#N/A"  # openpyxl would store it as an error value (and the reader then rejects it)
SCRIPT = "<script>alert(1)</script>"
IMG = "<img src=x onerror=alert(1)>"
IFRAME = "<iframe src=javascript:alert(1)>"
MDLINK = "[click](javascript:alert(1))"
#: Strings that must come out of every spreadsheet as the same text (not a formula, not an error).
SHEET_TEXT = [FORMULA_BUS, HYPERLINK, DDE, PLUS, MINUS, AT]
#: Generator ids (they appear in report.md's tables); the provenance source of a calibrated value.
GEN_IDS = (MINUS + " " + IFRAME, MDLINK)
SOURCE = f"calibrated: {IMG} simulated Case 2 cost"
MD_FORBIDDEN = ("<script", "<img", "<iframe", "](javascript:")


def hostile_records() -> dict:
    """tiny2's records with workbook text that is live markup in a spreadsheet or in Markdown."""
    r = records_of(read_case(TINY))
    buses = {"1": SCRIPT, "2": FORMULA_BUS}
    gens = dict(zip(("2", "3"), GEN_IDS))
    for b in r["buses"]:
        b["bus"] = buses[b["bus"]]
    r["buses"][0]["notes"], r["buses"][1]["notes"] = HYPERLINK, DDE
    for g in r["generators"]:
        g["gen"], g["bus"] = gens[g["gen"]], buses[g["bus"]]
    r["generators"][0]["notes"], r["generators"][1]["notes"] = IFRAME, MINUS
    for a in r["agc"]:
        a["gen"] = gens[a["gen"]]
    (line,) = r["lines"]
    line.update(line=PLUS, from_bus=buses[line["from_bus"]], to_bus=buses[line["to_bus"]], notes=MDLINK)
    (load,) = r["loads"]
    load.update(load_id=AT, bus=buses[load["bus"]], notes=SCRIPT)
    r["provenance"].append({"sheet": "generators", "key": GEN_IDS[0], "column": "M", "source": SOURCE})
    return r


def hostile_workbook(path: Path, records: dict | None = None) -> Path:
    """The hostile records as a workbook made here, every str a text cell whatever the product's
    writers do (so the tests of the report see the same input on any version)."""
    wb = build_workbook(records or hostile_records())
    for ws in wb.worksheets:
        for row in ws.iter_rows():
            for c in row:
                if isinstance(c.value, str):
                    c.data_type = "s"
    wb.save(path)
    return path


@pytest.fixture(scope="module")
def hostile_path(tmp_path_factory) -> Path:
    return hostile_workbook(tmp_path_factory.mktemp("hostile_in") / "hostile.xlsx")


@pytest.fixture(scope="module")
def hostile_case(hostile_path):
    return read_case(hostile_path)


def worksheet_xml(path: Path) -> dict[str, str]:
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n).decode("utf-8") for n in zf.namelist() if n.startswith("xl/worksheets/sheet")}


def string_cells(path: Path) -> dict[str, list]:
    """Every str cell of the workbook (formulas included, as their text), by its value."""
    out: dict[str, list] = {}
    for ws in openpyxl.load_workbook(path, data_only=False).worksheets:
        for row in ws.iter_rows():
            for c in row:
                if isinstance(c.value, str):
                    out.setdefault(c.value, []).append(c)
    return out


def assert_text_only(path: Path, expected: list[str]) -> None:
    """No formula anywhere in ``path``; each of ``expected`` is there, as a text cell."""
    for name, xml in worksheet_xml(path).items():
        assert "<f>" not in xml and "<f " not in xml, f"{path.name}:{name} holds a formula"
    cells = string_cells(path)
    for s in expected:
        assert s in cells, f"{s!r} missing from {path.name}"
        assert {c.data_type for c in cells[s]} == {"s"}, (s, [(c.parent.title, c.coordinate) for c in cells[s]])


# ----------------------------------------------------------------------------- spreadsheets


def test_hostile_text_makes_valid_ids(hostile_case):
    """Ids are plain text keys: the hostile ones read back exactly, also from records
    (case_from_records lays them out with the product's build_workbook)."""
    for case in (hostile_case, case_from_records(hostile_records(), name="hostile")):
        assert set(case.buses.index) == {SCRIPT, FORMULA_BUS}
        assert set(case.generators.index) == set(GEN_IDS)
        assert list(case.lines.index) == [PLUS] and list(case.loads.index) == [AT]
        assert set(case.buses["notes"]) == {HYPERLINK, DDE}


def test_written_case_and_template_store_text_as_text(hostile_case, tmp_path):
    path = write_case(hostile_case, tmp_path / "case.xlsx")
    assert_text_only(path, SHEET_TEXT)
    formula_start = [c for s, cs in string_cells(path).items() if s[:1] in "=+-@" for c in cs]
    assert formula_start and all(c.quotePrefix for c in formula_start)  # Excel keeps them text when edited
    again = read_case(path)
    assert set(again.buses.index) == {SCRIPT, FORMULA_BUS} and set(again.generators.index) == set(GEN_IDS)
    template = write_template(tmp_path / "template.xlsx")
    assert_text_only(template, [])
    records = hostile_records()
    records["loads"][0]["notes"] = ERROR_CODE
    save_workbook(build_workbook(records), tmp_path / "error_code.xlsx")
    assert_text_only(tmp_path / "error_code.xlsx", SHEET_TEXT + [ERROR_CODE])


def test_calibrate_writes_its_cells_as_text_and_keeps_the_users_formulas(broken, tmp_path):
    def edit(wb):  # the user's own formula, which must stay one
        wb["system"]["F1"] = "=1+1"

    src = broken(TINY, edit)
    out = write_settings(src, {"solver_options": HYPERLINK}, {"load_scale": DDE, "T": FORMULA_BUS},
                         tmp_path / "calibrated.xlsx")
    wb = openpyxl.load_workbook(out)
    assert wb["system"]["F1"].data_type == "f" and wb["system"]["F1"].value == "=1+1"
    cells = string_cells(out)
    for s in (HYPERLINK, DDE, FORMULA_BUS):
        written = [c for c in cells[s] if (c.parent.title, c.coordinate) != ("system", "F1")]
        assert written and all(c.data_type == "s" for c in written), s
    prov = {(r[0], r[1]): r[3] for r in wb["provenance"].iter_rows(min_row=2, values_only=True)}
    assert prov[("system", "load_scale")] == DDE and prov[("system", "T")] == FORMULA_BUS


@pytest.fixture(scope="module")
def hostile_report(hostile_path, tmp_path_factory):
    """A full report of the hostile case (~3 s), from a workbook whose file name is markup too."""
    folder = tmp_path_factory.mktemp("hostile")
    try:
        workbook = Path(shutil.copy(hostile_path, folder / "h<b>[x](javascript:y).xlsx"))
    except OSError:  # a file system that refuses the name
        workbook = Path(shutil.copy(hostile_path, folder / "hostile.xlsx"))
    return make_report(workbook, folder / "report"), workbook


def test_results_xlsx_stores_workbook_text_as_text(hostile_report):
    rep, _ = hostile_report
    assert_text_only(rep.out / "results.xlsx", SHEET_TEXT + [SCRIPT, IFRAME, MDLINK])


@needs_soffice
def test_results_xlsx_text_survives_a_libreoffice_round_trip(hostile_report, tmp_path):
    rep, _ = hostile_report
    assert_text_only(libreoffice_copy(rep.out / "results.xlsx", tmp_path), SHEET_TEXT)


# ----------------------------------------------------------------------------- write failures


def test_a_failing_results_write_is_one_clean_error(tmp_path):
    """RLIMIT_FSIZE = 16 KiB: tiny2 is read and solved, results.xlsx (~49 kB; summary.json ~1.4 kB)
    cannot be written."""
    limit = 16 * 1024
    workbook = tmp_path / "tiny2.xlsx"
    shutil.copy(TINY, workbook)
    out = tmp_path / "out"

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.run([sys.executable, "-m", "mgdispatch", "run", str(workbook), "--out", str(out),
                           "--no-simulate"], cwd=tmp_path, env=env, preexec_fn=limit_file_size,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "results.xlsx" in errors[0], proc.stderr  # it got as far as the results
    assert not out.exists() or os.listdir(out) == [], os.listdir(out)


# ----------------------------------------------------------------------------- report.md

def md_text(text: str) -> str:
    """mgdispatch.report.render.md_text, imported when called (each test fails alone without it)."""
    from mgdispatch.report.render import md_text as escape

    return escape(text)


_MD_UNESCAPE = re.compile(r"\\([!-/:-@\[-`{-~])|&(#[0-9]+|#[xX][0-9a-fA-F]+|[A-Za-z][A-Za-z0-9]*);")


def md_unescape(text: str) -> str:
    """The literal text Markdown shows for ``text``: backslash escapes and entities, in one pass."""
    return _MD_UNESCAPE.sub(lambda m: m.group(1) if m.group(1) else html.unescape(m.group(0)), text)


def md_cells(text: str) -> dict[str, list[dict[str, str]]]:
    """### title -> rows (header -> cell as written) of the pipe table under it."""
    out = {}
    for block in text.split("\n### ")[1:]:
        title, _, body = block.partition("\n")
        lines = [ln for ln in body.splitlines() if ln.startswith("|")]
        split = [[c.strip() for c in re.split(r"(?<!\\)\|", ln)[1:-1]] for ln in lines]
        out[md_unescape(title.strip())] = [dict(zip(split[0], r)) for r in split[2:]]
    return out


HOSTILE_MD = [SCRIPT, IMG, IFRAME, MDLINK, "![x](javascript:y)", "a|b", "**bold** _it_ `code`",
              "# not a heading", "- not a list", "1. not a list", "[x]: javascript:y", "[^1]",
              "~~struck~~", "&amp; &lt;", "back\\slash\\", "line\none\r\ntwo", "load_scale"]


@pytest.mark.parametrize("text", HOSTILE_MD)
def test_md_text_is_inert_and_reads_back(text):
    md = md_text(text)
    assert md_unescape(md) == text
    assert not any(s in md for s in MD_FORBIDDEN) and "<" not in md and "\n" not in md
    assert "](" not in md and "`" not in md.replace("\\`", "")


def test_md_text_leaves_plain_text_alone():
    for plain in ("load_scale", "calibrated (agc_K_I)", "cost total [$]", "P_m at T, LP [MW]", "0.123",
                  "x86_64", "paper Sec. IV-B"):
        assert md_text(plain) == plain


def test_report_md_shows_workbook_text_literally(hostile_report):
    rep, workbook = hostile_report
    text = (rep.out / "report.md").read_text(encoding="utf-8")
    for s in MD_FORBIDDEN:
        assert s not in text, s
    title = text.splitlines()[0]
    assert md_unescape(title) == f"# mgdispatch report: {workbook.stem}"
    assert md_unescape(text.splitlines()[2]).startswith(f"Workbook {workbook.name}: ")
    tables = md_cells(text)
    nadir = tables["Frequency of every generator after the load step"]
    assert {md_unescape(r["generator"]) for r in nadir} == set(GEN_IDS)
    (cal,) = tables["Calibrated values"]
    assert md_unescape(cal["key"]) == GEN_IDS[0] and md_unescape(cal["source"]) == SOURCE
    meta = {r["item"]: md_unescape(r["value"]) for r in tables["Run metadata"]}
    assert meta["workbook"] == str(workbook)
    costs = {r["case"]: md_unescape(r["ours is"]) for r in tables[
        "Operation cost (Table II quadratic cost of the simulated P_m)"]}
    assert costs["2"].startswith(f"calibrated (generators.{GEN_IDS[0]}.M)")


def _render(text: str) -> str | None:
    """report.md as HTML with a Markdown renderer of the venv (raw HTML allowed), or None."""
    if importlib.util.find_spec("markdown_it"):
        from markdown_it import MarkdownIt

        return MarkdownIt("commonmark", {"html": True}).enable("table").render(text)
    if importlib.util.find_spec("markdown"):
        import markdown

        return markdown.markdown(text, extensions=["tables"])
    return None


def test_rendered_report_md_has_no_tags_or_links_from_the_workbook(hostile_report):
    rep, _ = hostile_report
    rendered = _render((rep.out / "report.md").read_text(encoding="utf-8"))
    if rendered is None:
        pytest.skip("no Markdown renderer (markdown-it-py or Markdown) installed")
    tags = re.findall(r"<[^>]+>", rendered)
    assert not [t for t in tags if re.match(r"</?(script|iframe|a)\b", t) or "javascript:" in t or "onerror" in t]
    images = [t for t in tags if t.startswith("<img")]
    assert images and all('src="figures/' in t for t in images)  # only the report's own figures
    assert md_unescape(MDLINK) in html.unescape(rendered)  # shown as text


# ----------------------------------------------------------------------------- the security study's tables

#: Contingency ids (security study): markup in Markdown and HTML, mathtext in a figure's title.
CONTINGENCY_IDS = (SCRIPT + " | " + IMG, MDLINK + r" *$\undefined$*")


def hostile_security_records() -> dict:
    """The hostile records with two contingencies whose ids, elements (a generator, the load) and the
    loads shed are workbook text, and every limit enforced (so every security column is shown)."""
    r = hostile_records()
    r["system"].update(f_min=59.0, rocof_max=3.0, qss_band=100.0, qss_time=2.0)
    r["loads"][0].update(shed_max=0.3, voll=5000.0)
    r["contingencies"] = [
        dict(contingency=CONTINGENCY_IDS[0], kind="gen_trip", element=GEN_IDS[0], t=5.0, considered="yes"),
        dict(contingency=CONTINGENCY_IDS[1], kind="load_step", element=AT, t=5.0, scale_P=1.2, considered="yes")]
    return r


@pytest.fixture(scope="module")
def hostile_security_report(tmp_path_factory):
    """``mgdispatch report --case security`` of the hostile case with hostile contingencies (~8 s)."""
    folder = tmp_path_factory.mktemp("hostile_security")
    workbook = hostile_workbook(folder / "hostile_security.xlsx", hostile_security_records())
    return make_report(workbook, folder / "report", cases="security")


SECURITY_TABLES = ("security_limits", "security", "security_baselines", "security_cost", "security_lp")


def test_security_tables_show_contingency_and_element_ids_literally(hostile_security_report):
    rep = hostile_security_report
    assert set(SECURITY_TABLES) <= set(rep.tables)
    text = (rep.out / "report.md").read_text(encoding="utf-8")
    for s in MD_FORBIDDEN:
        assert s not in text, s
    tables = md_cells(text)
    study = rep.summary.security
    rows = tables[rep.tables["security"].title]
    assert [md_unescape(r["scenario"]) for r in rows] == [o.scenario for o in study.outcomes["secure"]]
    assert [md_unescape(r["scenario"]) for r in rows[1:]] == list(CONTINGENCY_IDS)
    assert [md_unescape(r["element"]) for r in rows[1:]] == [GEN_IDS[0], AT]
    assert any(mw > 0 for shed in study.dispatch.extension.shed_MW for mw in shed.values())  # the trip sheds the load
    for row, shed in zip(rows[1:], study.dispatch.extension.shed_MW):  # the loads shed, by their (hostile) id
        named = [f"{load}: " for load, mw in shed.items() if mw > 0]
        cell = md_unescape(row["shed per load [MW]"])
        assert all(n in cell for n in named) and (named or cell == "-"), cell
    baselines = tables[rep.tables["security_baselines"].title]
    assert [md_unescape(r["scenario"]) for r in baselines][1:] == list(CONTINGENCY_IDS)
    page = (rep.out / "report.html").read_text(encoding="utf-8")
    for s in (*CONTINGENCY_IDS, GEN_IDS[0], AT):
        assert html.escape(s) in page, s
    assert "<script" not in page and "<iframe" not in page and "<img src=x" not in page


def test_security_report_md_renders_no_tags_or_links_and_xlsx_keeps_text(hostile_security_report):
    rep = hostile_security_report
    rendered = _render((rep.out / "report.md").read_text(encoding="utf-8"))
    if rendered is not None:
        tags = re.findall(r"<[^>]+>", rendered)
        assert not [t for t in tags if re.match(r"</?(script|iframe|a)\b", t) or "javascript:" in t or "onerror" in t]
        assert all('src="figures/' in t for t in tags if t.startswith("<img"))
    assert (rep.out / "figures" / "fig5_frequency_per_contingency.png").is_file()  # mathtext in an id: drawn as text
    assert_text_only(rep.out / "results.xlsx", [*CONTINGENCY_IDS, GEN_IDS[0], AT])
    import pandas as pd  # the trajectories' Parquet files keep the ids as they are (typed strings, no markup)

    traces = pd.read_parquet(rep.out / "security_traces.parquet")
    assert list(dict.fromkeys(traces["scenario"])) == [o.scenario for o in rep.summary.security.outcomes["secure"]]
    assert list(dict.fromkeys(traces["scenario"]))[1:] == list(CONTINGENCY_IDS)
    assert set(traces["gen"]) == {str(g) for g in rep.case.generators.index}
