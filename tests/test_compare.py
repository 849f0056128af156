"""``simbench.report.compare.compare_runs`` and ``report_table.compare_table`` on two synthetic run folders with known means."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pytest
from report_fixtures import SMALL_CONFIG, compared_runs, errored, eval_run, make_run, run_record, scored
from rich.console import Console

from simbench.cli import main
from simbench.report.compare import compare_runs
from simbench.report.table import compare_table


@pytest.fixture
def runs(tmp_path) -> tuple[Path, Path]:
    return compared_runs(tmp_path)


def test_deltas_per_family_and_overall(runs):
    c = compare_runs(*runs)
    assert c["kind"] == "run" and c["a"]["path"] == str(runs[0]) and c["b"]["suite"] == "smoke"
    f1 = c["families"]["f1"]
    assert (f1["scenarios"], f1["failed_a"], f1["failed_b"], f1["errors_a"], f1["errors_b"]) == (3, 0, 1, 1, 0)
    assert f1["metrics"]["epdms"] == {"a": pytest.approx(0.7), "b": pytest.approx(1.4 / 3), "delta": pytest.approx(1.4 / 3 - 0.7)}
    assert f1["metrics"]["nc"]["delta"] == pytest.approx(-1 / 3)
    assert f1["metrics"]["ep"]["delta"] == pytest.approx(2.3 / 3 - 0.7)
    assert f1["metrics"]["dac"]["delta"] == 0.0
    assert f1["metrics"]["ec"] == {"a": None, "b": pytest.approx(0.7), "delta": None}  # a metric only B has
    overall = c["overall"]  # over the ids both runs hold: f1's three
    assert [overall[k] for k in ("scenarios", "failed_a", "failed_b", "errors_a", "errors_b")] == [3, 0, 1, 1, 0]
    assert overall["metrics"]["epdms"]["delta"] == pytest.approx(1.4 / 3 - 0.7)
    assert overall["metrics"]["ep"]["delta"] == pytest.approx(2.3 / 3 - 0.7)
    assert c["metrics"][:2] == ["epdms", "pdms"] and "ec" in c["metrics"]
    json.dumps(c)  # --json prints it as it is


def test_families_and_metrics_in_one_run_only_are_reported(runs):
    c = compare_runs(*runs)
    assert set(c["families"]) == {"f1"}  # f2 (only in A) and f3 (only in B) hold no shared id
    assert c["scope"] == "compared on the 3 scenarios both runs hold (run A has 1 more, run B 1 more)"
    assert c["only_in"] == {"a": {"families": ["f2"], "metrics": []}, "b": {"families": ["f3"], "metrics": ["ec"]}}
    assert c["scenarios"] == {"shared": 3, "only_a": ["f2-1"], "only_b": ["f3-1"]}


def test_new_failures_and_fixed(runs):
    c = compare_runs(*runs)
    assert c["new_failures"] == ["f1-1"] and c["fixed"] == ["f1-2"]
    reverse = compare_runs(runs[1], runs[0])
    assert reverse["new_failures"] == ["f1-2"] and reverse["fixed"] == ["f1-1"]
    assert reverse["families"]["f1"]["metrics"]["epdms"]["delta"] == pytest.approx(0.7 - 1.4 / 3)


def test_kinds_and_presets_must_match(runs, tmp_path):
    ev = eval_run(tmp_path / "e1", "navsim-v1.1", 0.5)
    with pytest.raises(ValueError, match=r"kind 'run'.*kind 'eval'"):
        compare_runs(runs[0], ev)
    with pytest.raises(ValueError, match=r"preset 'navsim-v1.1'.*preset 'navsim-v2.2'"):
        compare_runs(ev, eval_run(tmp_path / "e2", "navsim-v2.2", 0.7))
    same = compare_runs(ev, eval_run(tmp_path / "e3", "navsim-v1.1", 0.75))
    assert same["kind"] == "eval" and same["overall"]["metrics"]["score"]["delta"] == pytest.approx(0.25)
    assert same["families"]["f1"]["metrics"]["ep"]["delta"] == pytest.approx(0.25)
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "missing")):
        compare_runs(runs[0], tmp_path / "missing")
    (tmp_path / "no-results").mkdir()
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "no-results" / "results.jsonl")):
        compare_runs(tmp_path / "no-results", runs[1])


def test_compare_table_prints_b_with_coloured_deltas(runs):
    console = Console(record=True, width=200, force_terminal=True, color_system="standard", file=io.StringIO())
    compare_table(compare_runs(*runs), console=console)
    text = console.export_text(clear=False)
    assert "0.467 (-0.233)" in text  # f1 EPDMS
    assert "0.767 (+0.067)" in text  # f1 EP
    assert "1.000 (+0.000)" in text  # f1 DAC, unchanged
    assert "EC (B only)" in text and "0.700 │" in text and "only B)" not in text and "(only A" not in text
    assert "compared on the 3 scenarios both runs hold (run A has 1 more, run B 1 more)" in text
    assert re.search(r"│ f1 +│ +3 │ +0 → 1 │ +1 → 0 │", text)  # scenarios, failed A → B, errors A → B
    assert "new failures (failed in B, not in A): 1: f1-1" in text
    assert "fixed (failed in A, not in B): 1: f1-2" in text
    assert "families only in A (not in B): f2" in text and "metrics only in B (not in A): EC" in text
    assert "ids only in" not in text  # the scope line counts them; --json lists them
    styled = console.export_text(styles=True)
    assert re.search(r"\x1b\[31m *0\.467 \(-0\.233\)", styled)  # worse: red
    assert re.search(r"\x1b\[32m *0\.767 \(\+0\.067\)", styled)  # better: green
    assert re.search(r"│ +1\.000 \(\+0\.000\) │", styled)  # unchanged: plain


LONG_FAMILIES = ("pedestrian_crossing_at_night", "unprotected_left_turn", "on_ramp_merge")


def _long_named_runs(root: Path, every_metric: bool) -> tuple[Path, Path]:
    """Two runs of the same 6 scenarios in three long-named families; ``every_metric``: all 14 closed-loop columns."""
    a, b = [], []
    for family in LONG_FAMILIES:
        for seed in (1000, 1001):
            sid = f"{family}-{seed}"
            if every_metric:
                a.append(run_record(sid, family, 0.5, ep=0.7))
                b.append(run_record(sid, family, 0.6, ep=0.6, nc=0.5))
            else:
                a.append(scored(sid, 0.5, ep=0.7))
                b.append(scored(sid, 0.6, ep=0.6))
    return make_run(root / "a", a, SMALL_CONFIG), make_run(root / "b", b, SMALL_CONFIG)


def _printed(comparison: dict, width: int) -> str:
    console = Console(width=width, record=True, file=io.StringIO())
    compare_table(comparison, console=console)
    return console.export_text()


def _family_column(text: str) -> str:
    """The first column's text, its lines joined (a folded name reads whole again)."""
    return "".join(line.split("│")[1].strip() for line in text.splitlines() if line.startswith("│"))


@pytest.mark.parametrize("every_metric, width", [(True, 200), (True, 250), (False, 130)])
def test_compare_table_shows_family_names_whole_on_one_line(tmp_path, every_metric, width):
    text = _printed(compare_runs(*_long_named_runs(tmp_path, every_metric)), width)
    assert "…" not in text
    for family in LONG_FAMILIES:
        assert re.search(rf"^│ {family} +│", text, re.MULTILINE), f"{family} is not whole on one line at width {width}"
    assert max(map(len, text.splitlines())) <= width
    assert "0.600" in text and "+0.100" in text  # EPDMS of B and its delta, on one line or two


@pytest.mark.parametrize("every_metric, width", [(False, 110), (True, 90), (True, 60)])
def test_compare_table_on_a_narrow_console_folds_family_names_but_never_cuts_them(tmp_path, every_metric, width):
    text = _printed(compare_runs(*_long_named_runs(tmp_path, every_metric)), width)
    assert "…" not in text
    assert _family_column(text) == "".join(sorted(LONG_FAMILIES)) + "overall"  # folded, every character kept
    assert re.search(r"│ +0\.600 │", text) and re.search(r"│ +\+0\.100 │", text)  # B over its delta, never cut
    if not every_metric:  # 7 metric columns fit in 110 characters once the names fold; 14 cannot fit in 90
        assert max(map(len, text.splitlines())) <= width


def test_compare_is_over_the_scenarios_both_runs_hold_and_says_so_once(tmp_path, capsys):
    """B holds one more scenario of f1 (scored 0) and a family A lacks: the means are over the two shared ids only."""
    a = make_run(tmp_path / "a", [scored("f1-1", 0.5), scored("f1-2", 0.5), errored("f1-3")], SMALL_CONFIG)
    b = make_run(tmp_path / "b", [scored("f1-1", 0.7), scored("f1-2", 0.7), scored("f1-4", 0.0, nc=0.0), scored("g-1", 0.9)],
                 SMALL_CONFIG)
    c = compare_runs(a, b)
    epdms = c["families"]["f1"]["metrics"]["epdms"]  # not B's 1.4/3 over f1-1, f1-2 and f1-4
    assert (epdms["a"], epdms["b"], epdms["delta"]) == (pytest.approx(0.5), pytest.approx(0.7), pytest.approx(0.2))
    sentence = "compared on the 2 scenarios both runs hold (run A has 1 more, run B 2 more)"
    assert c["scope"] == sentence
    assert c["scenarios"] == {"shared": 2, "only_a": ["f1-3"], "only_b": ["f1-4", "g-1"]}
    assert [c["families"]["f1"][k] for k in ("scenarios", "failed_a", "failed_b", "errors_a", "errors_b")] == [2, 0, 0, 0, 0]
    assert set(c["families"]) == {"f1"} and c["only_in"]["b"]["families"] == ["g"]
    text = _printed(c, 200)
    assert text.count(sentence) == 1 and "only A" not in text and "only B" not in text
    assert main(["compare", str(a), str(b), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["scope"] == sentence and printed["scenarios"]["only_b"] == ["f1-4", "g-1"]


def test_compare_refuses_runs_that_share_no_scenario(tmp_path):
    a = make_run(tmp_path / "a", [scored("f1-1", 0.5)], SMALL_CONFIG)
    b = make_run(tmp_path / "b", [scored("f1-2", 0.5)], SMALL_CONFIG)
    with pytest.raises(ValueError, match=r"\(1 scenarios\).*\(1 scenarios\): they hold no scenario in common"):
        compare_runs(a, b)

