"""``simbench.report.compare.compare_runs`` and ``report_table.compare_table`` on two synthetic run folders with known means."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pytest
from report_fixtures import compared_runs, eval_run
from rich.console import Console

from simbench.report.compare import compare_runs
from simbench.report.table import compare_table


@pytest.fixture
def runs(tmp_path) -> tuple[Path, Path]:
    return compared_runs(tmp_path)


def test_deltas_per_family_and_overall(runs):
    c = compare_runs(*runs)
    assert c["kind"] == "run" and c["a"]["path"] == str(runs[0]) and c["b"]["suite"] == "smoke"
    f1 = c["families"]["f1"]
    assert (f1["ok_a"], f1["total_a"], f1["ok_b"], f1["total_b"]) == (2, 3, 3, 3)
    assert f1["metrics"]["epdms"] == {"a": pytest.approx(0.7), "b": pytest.approx(1.4 / 3), "delta": pytest.approx(1.4 / 3 - 0.7)}
    assert f1["metrics"]["nc"]["delta"] == pytest.approx(-1 / 3)
    assert f1["metrics"]["ep"]["delta"] == pytest.approx(2.3 / 3 - 0.7)
    assert f1["metrics"]["dac"]["delta"] == 0.0
    assert f1["metrics"]["ec"] == {"a": None, "b": pytest.approx(0.7), "delta": None}  # a metric only B has
    overall = c["overall"]
    assert (overall["ok_a"], overall["total_a"], overall["ok_b"], overall["total_b"]) == (3, 4, 4, 4)
    assert overall["metrics"]["epdms"]["delta"] == pytest.approx(2.36 / 4 - 1.8 / 3)
    assert overall["metrics"]["ep"]["delta"] == pytest.approx(3.3 / 4 - 1.8 / 3)
    assert c["metrics"][:2] == ["epdms", "pdms"] and "ec" in c["metrics"]
    json.dumps(c)  # --json prints it as it is


def test_families_and_metrics_in_one_run_only_are_reported(runs):
    c = compare_runs(*runs)
    assert set(c["families"]) == {"f1", "f2", "f3"}
    f2, f3 = c["families"]["f2"], c["families"]["f3"]
    assert (f2["ok_a"], f2["ok_b"], f2["total_b"]) == (1, None, None)
    assert f2["metrics"]["epdms"] == {"a": pytest.approx(0.4), "b": None, "delta": None}
    assert f3["ok_a"] is None and f3["metrics"]["epdms"] == {"a": None, "b": pytest.approx(0.96), "delta": None}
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
    assert "0.700 (only B)" in text and "- (only A: 0.400)" in text
    assert "f2 (only A)" in text and "f3 (only B)" in text and "2/3 → 3/3" in text and "1/1 → -" in text
    assert "new failures (failed in B, not in A): 1: f1-1" in text
    assert "fixed (failed in A, not in B): 1: f1-2" in text
    assert "families only in A (not in B): f2" in text and "metrics only in B (not in A): EC" in text
    styled = console.export_text(styles=True)
    assert re.search(r"\x1b\[31m *0\.467 \(-0\.233\)", styled)  # worse: red
    assert re.search(r"\x1b\[32m *0\.767 \(\+0\.067\)", styled)  # better: green
    assert re.search(r"│ +1\.000 \(\+0\.000\) │", styled)  # unchanged: plain
