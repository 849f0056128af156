"""``simbench report`` and ``simbench compare`` through :func:`simbench.cli.main`, on synthetic run folders."""

from __future__ import annotations

import json

import pytest
from report_fixtures import closed_loop_records, compared_runs, eval_run, make_run

from simbench.cli import main
from simbench.report.compare import compare_runs
from simbench.report.folder import load_results_folder
from simbench.report.html import render_html
from simbench.report.markdown import render_markdown


@pytest.mark.parametrize("stale", [False, True], ids=["fresh", "stale"])
def test_report_writes_both_files_and_prints_where(tmp_path, capsys, stale):
    run = make_run(tmp_path / "run", closed_loop_records())
    html_path, md_path = run / "report.html", run / "report.md"
    if stale:
        html_path.write_text("<p>stale report</p>")
        md_path.write_text("stale report\n")
    assert main(["report", str(run)]) == 0
    out, err = capsys.readouterr()
    folder = load_results_folder(run)
    assert html_path.read_text() == render_html(folder) and "stale" not in html_path.read_text()
    assert md_path.read_text() == render_markdown(folder) and "stale" not in md_path.read_text()
    assert out == f"report: {html_path} (report.md); 0 replays: simbench replay {run}\n"
    assert err == ""


def test_report_counts_the_replays(tmp_path, capsys):
    run = make_run(tmp_path / "run", closed_loop_records())
    (run / "replays").mkdir()
    for name in ("braking_lead-9000.rrd", "free_lane-9000.rrd"):
        (run / "replays" / name).write_bytes(b"RRF2 dummy")
    assert main(["report", str(run)]) == 0
    assert "; 2 replays: simbench replay " in capsys.readouterr().out


def test_report_of_a_missing_folder_fails_naming_it(tmp_path, capsys):
    missing = tmp_path / "missing"
    assert main(["report", str(missing)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("simbench report: ") and str(missing) in err
    assert not missing.exists()


def test_compare_prints_the_deltas_per_family(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    a, b = compared_runs(tmp_path)
    assert main(["compare", str(a), str(b)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert "0.467 (-0.233)" in out  # f1 EPDMS: 1.4/3 − 0.7
    assert "0.767 (+0.067)" in out  # f1 EP: 2.3/3 − 0.7
    assert "compared on the 3 scenarios both runs hold (run A has 1 more, run B 1 more)" in out  # f1's: overall = f1
    assert "│ f2" not in out and "│ f3" not in out and "0 → 1" in out and "1 → 0" in out  # no row of a family in one run
    assert "new failures (failed in B, not in A): 1: f1-1" in out and "fixed (failed in A, not in B): 1: f1-2" in out


def test_compare_json_is_the_comparison(tmp_path, capsys):
    a, b = compared_runs(tmp_path)
    assert main(["compare", str(a), str(b), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["overall"]["metrics"]["epdms"]["delta"] == pytest.approx(1.4 / 3 - 0.7)  # over the 3 shared ids
    assert printed["scenarios"] == {"shared": 3, "only_a": ["f2-1"], "only_b": ["f3-1"]}
    assert printed["scope"] == "compared on the 3 scenarios both runs hold (run A has 1 more, run B 1 more)"
    assert printed["families"]["f1"]["metrics"]["ep"]["delta"] == pytest.approx(2.3 / 3 - 0.7)
    assert printed == json.loads(json.dumps(compare_runs(a, b)))


def test_compare_refuses_a_closed_loop_run_against_an_eval(tmp_path, capsys):
    a, _ = compared_runs(tmp_path)
    ev = eval_run(tmp_path / "eval", "navsim-v1.1", 0.5)
    for args in ([str(a), str(ev)], [str(ev), str(a)]):
        assert main(["compare", *args]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err.startswith("simbench compare: cannot compare ")
        assert "kind 'run'" in err and "kind 'eval'" in err and "closed-loop runs compare only with closed-loop runs" in err


def test_compare_with_a_missing_folder_fails_naming_it(tmp_path, capsys):
    a, _ = compared_runs(tmp_path)
    assert main(["compare", str(a), str(tmp_path / "missing")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("simbench compare: ") and str(tmp_path / "missing") in err
