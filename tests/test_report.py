"""``simbench.report.pages``: the run folder's report.html / report.md from synthetic run folders of both kinds."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest
from PIL import Image
from report_fixtures import CONFIG, ODD_ID, SUB, closed_loop_records, error_record, make_run, run_record, write_png
from rich.console import Console

from simbench.report.html import SUMMARY_HEADER_COLOUR, score_colour
from simbench.report.pages import write_report
from simbench.report.summary import summarise, summarise_eval
from simbench.report.table import eval_table, summary_table
from simbench.util import atomic_files
from simbench.util.jsonl import append_record


@pytest.fixture
def run_dir(tmp_path) -> Path:
    folder = make_run(tmp_path / "run", closed_loop_records())
    (folder / "replays").mkdir()
    (folder / "replays" / "braking_lead-9000.rrd").write_bytes(b"RRF2 dummy")
    (folder / "replays" / f"{ODD_ID}.rrd").write_bytes(b"RRF2 dummy")
    write_png(folder / "pictures" / "braking_lead-9000.png")
    write_png(folder / "pictures" / f"{ODD_ID}.png")
    return folder


class Page(HTMLParser):
    """Tables by id (rows: attributes, cell texts, the links inside) and every href/src of the page."""

    def __init__(self, text: str):
        super().__init__()
        self.tables: dict[str, list[dict]] = {}
        self.links: list[str] = []
        self.tags: list[str] = []
        self._table = self._row = self._cell = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append(tag)
        if tag == "table":
            self._table = self.tables.setdefault(attrs.get("id"), [])
        elif tag == "tr" and self._table is not None:
            self._row = {"attrs": attrs, "cells": [], "links": []}
            self._table.append(self._row)
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        for key in ("href", "src"):
            if key in attrs:
                self.links.append(attrs[key])
                if self._row is not None:
                    self._row["links"].append((tag, key, attrs[key]))

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row["cells"].append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "tr":
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)

    def rows(self, table: str) -> list[dict]:
        """Body rows of a table as {heading: cell text} (with the row's attributes and links under ``_attrs`` and ``_links``)."""
        head, *body = self.tables[table]
        return [dict(zip(head["cells"], r["cells"])) | {"_attrs": r["attrs"], "_links": r["links"]} for r in body]


def page_of(run_dir: Path) -> Page:
    html_path, _ = write_report(run_dir)
    return Page(html_path.read_text())


def expected_means(records: list[dict], metric: str) -> float:
    values = [r["scores"][metric] if metric in r["scores"] else r[metric] for r in records if r["status"] == "ok"]
    return float(np.mean(values))


def test_summary_has_one_row_per_family_and_one_overall_row_with_the_means(run_dir):
    records = closed_loop_records()
    rows = page_of(run_dir).rows("summary")
    families = sorted({r["family"] for r in records})
    family_rows = [r for r in rows if "data-family" in r["_attrs"]]
    overall = [r for r in rows if r["_attrs"].get("class") == "overall"]
    assert [r["_attrs"]["data-family"] for r in family_rows] == families
    assert len(overall) == 1 and len(rows) == len(families) + 1
    for row, family in list(zip(family_rows, families)) + [(overall[0], None)]:
        mine = [r for r in records if family is None or r["family"] == family]
        failed = sum(r["status"] == "ok" and min(r["scores"][m] for m in ("nc", "dac", "ddc", "tlc")) < 1 for r in mine)
        errors = sum(r["status"] != "ok" for r in mine)
        assert (row["scenarios"], row["failed"], row["errors"]) == (str(len(mine)), str(failed), str(errors))
        for metric, heading in [("epdms", "EPDMS"), ("pdms", "PDMS"), ("plan_pdms", "plan PDMS")] + [(m, m.upper()) for m in SUB]:
            assert float(row[heading]) == pytest.approx(expected_means(mine, metric), abs=5e-4), (family, metric)
    assert overall[0]["EPDMS"] == f"{expected_means(records, 'epdms'):.3f}"


def test_every_link_resolves_inside_the_run_folder_and_records_without_files_get_none(run_dir):
    page = page_of(run_dir)
    assert page.links, "the page links the replays and pictures that exist"
    for link in page.links:
        parsed = urlparse(link)
        assert not parsed.scheme and not parsed.netloc and not link.startswith("/"), link
        assert (run_dir / unquote(link)).is_file(), link
    worst = {r["id"]: r for r in page.rows("worst")}
    assert sorted(v for _, _, v in worst["braking_lead-9000"]["_links"]) == ["pictures/braking_lead-9000.png"] * 2 + [
        "replays/braking_lead-9000.rrd"
    ]
    assert ("img", "src", "pictures/braking_lead-9000.png") in worst["braking_lead-9000"]["_links"]
    odd = {unquote(v) for _, _, v in worst[ODD_ID]["_links"]}
    assert odd == {f"replays/{ODD_ID}.rrd", f"pictures/{ODD_ID}.png"}
    assert all("#" not in v and "?" not in v and " " not in v for _, _, v in worst[ODD_ID]["_links"])  # quoted
    assert worst["free_lane-9000"]["_links"] == []  # its replay is named but missing
    assert worst["free_lane-9000"]["replay"] == "replay file missing"
    assert worst["free_lane-9001"]["_links"] == [] and worst["free_lane-9001"]["replay"] == "no replay (run with --record all)"
    assert worst["braking_lead-9004"]["_links"] == []


def test_worst_lists_every_error_then_the_ten_lowest_scores_in_order(run_dir):
    rows = page_of(run_dir).rows("worst")
    records = closed_loop_records()
    errors = sorted(r["scenario_id"] for r in records if r["status"] != "ok")
    ok = sorted((r for r in records if r["status"] == "ok"), key=lambda r: r["scores"]["epdms"])
    assert [r["id"] for r in rows] == errors + [r["scenario_id"] for r in ok[:10]]
    assert [r["EPDMS"] for r in rows[:2]] == ["error", "error"]
    scores = [float(r["EPDMS"]) for r in rows[2:]]
    assert scores == sorted(scores) and scores[-1] < ok[10]["scores"]["epdms"]
    by_id = {r["id"]: r for r in rows}
    assert by_id["braking_lead-9000"]["what failed"] == "NC below 1" and by_id["braking_lead-9000"]["at [s]"] == "4.2"
    assert by_id["free_lane-9000"]["what failed"] == "DAC below 1" and by_id["free_lane-9000"]["at [s]"] == "7.5"
    assert by_id["braking_lead-9001"]["what failed"] == "lowest TTC 0.400" and by_id["braking_lead-9001"]["at [s]"] == "-"
    assert by_id["free_lane-9001"]["what failed"] == "lowest EP 0.200"
    assert by_id["braking_lead-9000"]["termination"] == "duration"


def test_failures_counted_and_errors_listed_with_their_first_line(run_dir):
    page = page_of(run_dir)
    text = (run_dir / "report.html").read_text()
    errors = {r["id"]: r for r in page.rows("errors")}
    assert set(errors) == {"braking_lead-9004", "odd lane#1 ?%&-9006"}
    assert errors["braking_lead-9004"]["error"] == "RuntimeError: SUMO closed the connection"
    assert errors["braking_lead-9004"]["full message"].endswith("Traceback (most recent call last): x")
    assert errors["odd lane#1 ?%&-9006"]["error"] == "ValueError: bad <route> & lane"
    assert errors["odd lane#1 ?%&-9006"]["family"] == "odd lane#1 ?%&"
    assert "bad &lt;route&gt; &amp; lane" in text and "<route>" not in text  # escaped
    # 2 errors + NC, DAC, TLC below 1 in three ok records
    assert "5 of 15 are failures: 3 failed (multipliers below 1: NC 1, DAC 1, TLC 1) and 2 errors." in text


def test_failed_table_lists_every_failed_record_lowest_first_with_its_files(run_dir):
    from simbench.records import is_failure

    rows = page_of(run_dir).rows("failed")
    records = closed_loop_records()
    failed = sorted(
        (r for r in records if r["status"] == "ok" and is_failure(r)), key=lambda r: (r["scores"]["epdms"], r["scenario_id"])
    )
    assert [r["id"] for r in rows] == [r["scenario_id"] for r in failed]
    for row in rows:
        assert all((run_dir / unquote(link)).is_file() for _, _, link in row["_links"])


def test_configuration_shows_provenance(run_dir):
    page = page_of(run_dir)
    config = dict(r["cells"] for r in page.tables["config"])
    assert config["policy"] == "idm" and config["policy version"] == "7b" and config["git revision"] == "ab19d7cfeedbeef"
    assert (
        config["suite"] == "smoke"
        and config["seed"] == "3"
        and config["record mode"] == "failures"
        and config["python"] == "3.11.7"
    )
    assert config["presets"] == "navsim-v2.2 (EPDMS), navsim-v1.1 (PDMS)"
    assert {r["package"]: r["version"] for r in page.rows("packages")} == CONFIG["packages"]
    assert {r["option"]: r["value"] for r in page.rows("options")} == CONFIG["config"]


def test_page_is_self_contained_and_escaped(run_dir):
    page = page_of(run_dir)
    text = (run_dir / "report.html").read_text()
    assert "script" not in page.tags and "link" not in page.tags and "iframe" not in page.tags
    assert "http:" not in text and "https:" not in text and "url(" not in text
    assert page.tags.count("svg") == 2 and "style" in page.tags
    assert "<h1>simbench report: idm on smoke</h1>" in text


def test_markdown_has_the_family_rows_and_relative_links(run_dir):
    _, md_path = write_report(run_dir)
    md = md_path.read_text()
    lines = md.splitlines()
    records = closed_loop_records()
    for family in sorted({r["family"] for r in records}):
        mine = [r for r in records if r["family"] == family]
        row = [line for line in lines if line.startswith(f"| {family} |")]
        assert len(row) == 1, family
        assert f"| {expected_means(mine, 'epdms'):.3f} |" in row[0]
    assert sum(line.startswith("| **overall** |") for line in lines) == 1
    assert "idm on smoke" in lines[0] and "ab19d7cfeedbeef" in md and "rerun-sdk" in md and "0.99.1" in md
    links = [part.split(")")[0] for part in md.split("](")[1:]]
    assert len(set(links)) == 4 and all((run_dir / unquote(link)).is_file() for link in links)
    assert "█" in md and "[0.9, 1.0]" in md


def test_writes_are_atomic(run_dir, monkeypatch):
    html_path, md_path = write_report(run_dir)
    assert sorted(p.name for p in run_dir.iterdir() if p.is_file()) == [
        "config.json",
        "report.html",
        "report.md",
        "results.jsonl",
    ]
    before = html_path.read_text()
    append_record(run_dir / "results.jsonl", run_record("free_lane-9009", "free_lane", 0.01))

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(atomic_files.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_report(run_dir)
    assert html_path.read_text() == before  # the old report stays whole
    assert not [p.name for p in run_dir.iterdir() if p.name.startswith(".")]  # no temporary file left behind
    monkeypatch.undo()
    write_report(run_dir)
    assert "free_lane-9009" in html_path.read_text()


def test_missing_or_empty_results_are_refused_naming_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        write_report(tmp_path / "nowhere")
    folder = make_run(tmp_path / "empty", [])
    with pytest.raises(FileNotFoundError, match=str(folder / "results.jsonl")):
        write_report(folder)
    (folder / "results.jsonl").write_text("")
    with pytest.raises(ValueError, match=f"{folder / 'results.jsonl'}: no records"):
        write_report(folder)
    (folder / "results.jsonl").write_text(json.dumps({"scenario_id": "a-1", "status": "ok", "scores": {}}) + "\n")
    with pytest.raises(ValueError, match="record 'a-1': missing field.*family"):
        write_report(folder)
    (folder / "config.json").write_text(json.dumps({"kind": "replay"}))
    with pytest.raises(ValueError, match="config.json: kind: expected one of"):
        write_report(folder)


def test_without_config_the_report_says_not_recorded(tmp_path):
    folder = make_run(tmp_path / "old", closed_loop_records()[:4], config=None)
    page = page_of(folder)
    text = (folder / "report.html").read_text()
    assert "not recorded (no config.json in the run folder)" in text
    assert "idm on not recorded" in text  # the policy from the records, the suite unknown
    assert len([r for r in page.rows("summary") if "data-family" in r["_attrs"]]) == 1
    replays = {r["id"]: r["replay"] for r in page.rows("worst")}
    assert replays.pop("braking_lead-9000") == "replay file missing"  # named by the record, not in this folder
    assert set(replays.values()) == {"no replay (run with --record all)"}


def eval_records() -> list[dict]:
    def scene(sid, family, score, **filtered):
        values = {m: 1.0 for m in ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec")} | filtered
        return {
            "scene_id": sid,
            "scenario_id": sid.rsplit("-t", 1)[0],
            "family": family,
            "split": "test",
            "status": "ok",
            "score": score,
            "filtered": values,
            "raw": values,
        }

    return [
        scene("free_lane-1000-t0020", "free_lane", 0.9, ep=0.8),
        scene("free_lane-1000-t0025", "free_lane", 0.7, ep=0.6) | {"picture": "pictures/free_lane-1000-t0025.png"},
        scene("cut_in-1000-t0020", "cut_in", 0.0, nc=0.0),
        {
            "scene_id": "cut_in-1000-t0025",
            "scenario_id": "cut_in-1000",
            "family": "cut_in",
            "split": "test",
            "status": "error",
            "error": "RuntimeError: first",
        },
        {
            "group": "free_lane-1000-t0025",
            "scene_id": "free_lane-1000-t0025#two-stage",
            "scenario_id": "free_lane-1000",
            "family": "free_lane",
            "split": "test",
            "status": "ok",
            "score": 0.05,
            "stage_one": {"orig": 0.7, "prev": 0.9},
            "stage_two": {"now": 0.1, "prev": 0.2},
            "filtered": {},
            "raw": {},
        },
    ]


def test_eval_run_report(tmp_path):
    config = {
        "kind": "eval",
        "policy": "pdm_closed",
        "policy_version": "2",
        "preset": "navsim-v2.2",
        "cache": "cache/test",
        "git_revision": "cafe",
        "python": "3.11.7",
        "packages": {"numpy": "2.4.6"},
    }
    folder = make_run(tmp_path / "eval", eval_records(), config)
    write_png(folder / "pictures" / "free_lane-1000-t0025.png")
    page = page_of(folder)
    text = (folder / "report.html").read_text()
    rows = {r["_attrs"].get("data-family", "overall"): r for r in page.rows("summary")}
    assert set(rows) == {"cut_in", "free_lane", "overall"}
    assert (rows["free_lane"]["scenes"], rows["free_lane"]["failed"], rows["free_lane"]["errors"]) == ("2", "0", "0")
    assert rows["free_lane"]["score"] == "0.800" and rows["free_lane"]["EP"] == "0.700"
    assert (rows["cut_in"]["scenes"], rows["cut_in"]["failed"], rows["cut_in"]["errors"]) == ("2", "1", "1")
    assert rows["cut_in"]["NC"] == "0.000"
    assert (rows["overall"]["scenes"], rows["overall"]["failed"], rows["overall"]["errors"]) == ("4", "1", "1")
    assert float(rows["overall"]["score"]) == pytest.approx(1.6 / 3, abs=5e-4)
    assert "pdm_closed on cache/test (navsim-v2.2)" in text
    assert "two-stage EPDMS 0.050 over 1/1 groups (stage one 0.800, stage two 0.150)" in text
    worst = page.rows("worst")
    assert [r["id"] for r in worst] == ["cut_in-1000-t0025", "cut_in-1000-t0020", "free_lane-1000-t0025", "free_lane-1000-t0020"]
    assert worst[1]["what failed"] == "NC below 1"
    assert [v for _, _, v in worst[2]["_links"]] == ["pictures/free_lane-1000-t0025.png"] * 2
    assert "2 of 4 are failures: 1 failed (multipliers below 1: NC 1) and 1 error." in text
    md = (folder / "report.md").read_text()
    assert sum(line.startswith(("| cut_in |", "| free_lane |", "| **overall** |")) for line in md.splitlines()) == 3


# --- what a browser shows ---------------------------------------------------------------------------------


def _chromium() -> str | None:
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)


def _screenshot(browser: str, page: Path, png: Path, profile: Path) -> np.ndarray:
    cmd = [
        browser,
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        "--window-size=1280,1600",
        f"--user-data-dir={profile}",
        f"--screenshot={png}",
        page.resolve().as_uri(),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and png.is_file(), f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr[-2000:]}"
    return np.asarray(Image.open(png).convert("RGB"))


def _count(pixels: np.ndarray, colour: str) -> int:
    rgb = [int(colour[i : i + 2], 16) for i in (1, 3, 5)]
    return int(np.all(pixels == rgb, axis=-1).sum())


def test_chromium_renders_the_summary_table(tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("Chromium not installed: apt-get install chromium chromium-driver (the .ci/run script installs it)")
    # family "mid" scores 0.25 and 0.75: its EPDMS cell (mean 0.5) is the only amber on the page
    records = [
        run_record("mid-1", "mid", 0.25),
        run_record("mid-2", "mid", 0.75),
        run_record("top-1", "top", 0.9),
        run_record("top-2", "top", 0.95),
    ]
    folder = make_run(tmp_path / "run", records)
    html_path, _ = write_report(folder)
    text = html_path.read_text()
    start = text.index('<table id="summary">')
    stripped = folder / "stripped.html"
    stripped.write_text(text[:start] + text[text.index("</table>", start) + len("</table>") :])
    full = _screenshot(browser, html_path, tmp_path / "full.png", tmp_path / "profile-1")
    bare = _screenshot(browser, stripped, tmp_path / "bare.png", tmp_path / "profile-2")
    amber = score_colour(0.5)
    assert full.shape[:2] == (1600, 1280)
    assert len(np.unique(full.reshape(-1, 3), axis=0)) > 50 and (full != 255).any(axis=-1).mean() > 0.02  # not blank
    assert _count(full, SUMMARY_HEADER_COLOUR) > 5000, "the summary table's header row is not on the screenshot"
    assert _count(full, amber) > 400, "the 0.5 score cell is not on the screenshot"
    assert _count(bare, SUMMARY_HEADER_COLOUR) < 50 and _count(bare, amber) < 50


def _terminal_rows(text: str) -> dict[str, list[str]]:
    """The body rows of a rich table printed as text: first cell -> the cells (one line per row)."""
    rows = [[c.strip() for c in line.strip().strip("│").split("│")] for line in text.splitlines() if line.startswith("│")]
    return {r[0]: r[1:] for r in rows}


def test_summary_tables_count_a_scenario_that_scored_zero_as_failed_not_ok(tmp_path):
    """One scenario scored 0 (NC 0): every summary table reads scenarios 1, failed 1, errors 0 for it (it read 1/1)."""
    records = [
        run_record("cut_in-1000", "cut_in", 0.0, nc=0.0),
        run_record("free_lane-1000", "free_lane", 0.95),
        error_record("free_lane-1001", "free_lane", "RuntimeError: boom"),
    ]
    want = {"cut_in": ["1", "1", "0"], "free_lane": ["2", "0", "1"], "overall": ["3", "1", "1"]}  # scenarios, failed, errors

    console = Console(width=200, record=True, file=io.StringIO())
    summary_table(summarise(records), "idm on smoke", console=console)
    text = console.export_text()
    assert "scenarios ┃ failed ┃ errors" in text and "ok/all" not in text and "1/1" not in text
    assert {name: cells[:3] for name, cells in _terminal_rows(text).items()} == want
    assert "failed: scored, with NC, DAC, DDC or TLC below 1; errors: raised, not scored" in text

    folder = make_run(tmp_path / "run", records)
    page = page_of(folder)
    counts = ("scenarios", "failed", "errors")
    assert {r["_attrs"].get("data-family", "overall"): [r[k] for k in counts] for r in page.rows("summary")} == want
    markdown = (folder / "report.md").read_text()
    assert "| family | scenarios | failed | errors | EPDMS |" in markdown
    assert "| cut_in | 1 | 1 | 0 | 0.000 |" in markdown and "| **overall** | 3 | 1 | 1 |" in markdown
    assert "scenarios: 3 · failed: 1 · errors: 1" in markdown  # the headline, the same counts


def test_eval_table_counts_failed_scenes_apart_from_errors():
    def scene(sid: str, family: str, score: float, **filtered) -> dict:
        values = {"nc": 1.0, "dac": 1.0, "ep": 1.0} | filtered
        return {"scene_id": sid, "family": family, "status": "ok", "score": score, "filtered": values, "raw": values}

    records = [
        scene("cut_in-1000-t0020", "cut_in", 0.0, nc=0.0),
        scene("cut_in-1000-t0025", "cut_in", 0.8, ep=0.8),
        {"scene_id": "cut_in-1000-t0030", "family": "cut_in", "status": "error", "error": "RuntimeError: boom"},
    ]
    console = Console(width=200, record=True, file=io.StringIO())
    eval_table(summarise_eval(records, "navsim-v2.2"), "eval", console=console)
    rows = _terminal_rows(console.export_text())
    assert rows["cut_in"][:4] == ["3", "1", "1", "0.4000"] and rows["overall"][:3] == ["3", "1", "1"]  # scenes, failed, errors

