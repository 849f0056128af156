"""The WAM-Flow study's table writer (benchmarks/wamflow_study_report.py) on a made-up figures dict: nothing is measured."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from wamflow_study_report import (  # noqa: E402
    BEGIN,
    END,
    linear_fit,
    linearity_sentence,
    markdown,
    replace_block,
    speed_sentence,
    write_docs,
)


def _row(label, policy, steps=None, ms1=None, ms32=None, **extra):
    return {"label": label, "planner": label.upper(), "policy": policy, "steps": steps, "status": "ok",
            "open_loop": {"pdms": 0.8, "epdms": 0.75, "errors": 0}, "closed_loop": None, "ms_batch1": ms1, "ms_batch32": ms32,
            **extra}


def figures(rows=None):
    dfm = [_row(f"dfm-{n}", "wamflow", n, ms1=2.0 + 3.0 * n, ms32=0.5 + 0.25 * n) for n in (1, 2, 3, 5, 10)]
    return {
        "date": "2026-01-01T00:00:00+00:00", "git_revision": "abcdef0123456",
        "machine": {"platform": "Linux", "cpu_count": 2, "torch": "2.13", "torch_threads": 2, "load_average": [1.0, 1, 1],
                    "unit_ms": 8.0},
        "subset": {"cache": "cache/test", "scenarios_per_family": 2, "families": 12, "scenarios": 24, "scenes": 670,
                   "suite": "smoke", "closed_loop_scenarios": 12},
        "stages_s": {"total": 600.0},
        "rows": rows if rows is not None else dfm + [
            _row("ar", "wamflow_ar", ms1=20.0, ms32=2.0),
            {"label": "ablation-plain", "planner": "DFM, plain embedding (ablation)", "policy": "wamflow", "steps": 5,
             "status": "skipped", "note": "no checkpoint given (--ablation-plain PATH)"},
        ],
    }


def test_markdown_has_every_row_and_the_figures():
    text = markdown(figures())
    table = [line for line in text.splitlines() if line.startswith("| ")]
    assert len(table) == 1 + 7  # header, five DFM rows, AR, the skipped ablation
    assert "| DFM-1 | 1 | 0.800 | 0.750 | — | 5.0 | 0.75 |" in table
    assert "| AR | 16 tok. |" in text and "skipped, no checkpoint given (--ablation-plain PATH)" in text
    assert "670 scenes of 24 scenarios" in text and "12 scenarios of the `smoke` suite" in text


def test_speed_sentence_is_the_ar_over_dfm1_ratio_at_batch_1():
    assert "DFM is 4.0× faster" in speed_sentence(figures())  # 20 ms / 5 ms
    assert "not measured (the AR twin" in speed_sentence(figures([_row("dfm-1", "wamflow", 1, ms1=5.0)]))


def test_linear_fit_recovers_the_per_step_cost():
    fit = linear_fit(figures(), "ms_batch1")
    assert fit["per_step"] == pytest.approx(3.0) and fit["fixed"] == pytest.approx(2.0) and fit["worst"] < 1e-9
    assert "linear, 3.0 ms per extra step at batch 1 over a fixed 2.0 ms" in linearity_sentence(figures())
    assert linear_fit(figures([_row("dfm-1", "wamflow", 1, ms1=5.0)]), "ms_batch1") is None


def test_replace_block_touches_only_the_text_between_the_markers():
    doc = f"# Model card\n\nintro\n\n{BEGIN}\nold table\n{END}\n\n## After\nkept\n"
    out = replace_block(doc, "NEW")
    assert out == f"# Model card\n\nintro\n\n{BEGIN}\nNEW\n{END}\n\n## After\nkept\n"
    assert replace_block(out, "NEW") == out


def test_replace_block_appends_markers_where_missing_and_refuses_a_broken_pair():
    assert replace_block("# Card\ntext", "T") == f"# Card\ntext\n\n{BEGIN}\nT\n{END}\n"
    assert replace_block("", "T") == f"{BEGIN}\nT\n{END}\n"
    with pytest.raises(ValueError, match="expected one"):
        replace_block(f"x\n{END}\n{BEGIN}\n", "T")
    with pytest.raises(ValueError, match="expected one"):
        replace_block(f"x\n{BEGIN}\n", "T")


def test_write_docs_keeps_the_rest_of_the_file(tmp_path):
    path = tmp_path / "wamflow.md"
    path.write_text("# WAM-Flow\n\nlead's text\n")
    write_docs(path, figures())
    first = path.read_text()
    assert first.startswith("# WAM-Flow\n\nlead's text\n\n" + BEGIN) and first.endswith(END + "\n")
    write_docs(path, figures())
    assert path.read_text() == first
