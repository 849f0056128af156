"""The WAM-Flow steps table from the study's figures: a rich table for the terminal, Markdown for docs/wamflow.md.

``figures`` is the dict that ``bench_wamflow.py`` writes as JSON (see that module); this module only reads it, so a
saved study can be rendered again (``bench_wamflow.py --render FIGURES.json``) without measuring anything.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

BEGIN, END = "<!-- steps-table:begin -->", "<!-- steps-table:end -->"
COLUMNS = ("Planner", "n", "Open-loop PDMS (v1.1)", "Open-loop EPDMS (v2.2)", "Closed-loop EPDMS", "ms/plan, batch 1",
           "ms/plan, batch 32")
PAPER_AR_S, PAPER_DFM1_S = 0.27, 0.09  # WAM-Flow: Janus AR vs 1-step DFM, s per plan
LINEAR_TOLERANCE = 0.25  # worst relative residual of the straight-line fit that still reads as "roughly linear"


def _score(block: dict | None, key: str) -> str:
    if not block or block.get(key) is None:
        return "—"
    errors = block.get("errors", 0)
    return f"{block[key]:.3f}" + (f" ({errors} err.)" if errors else "")


def _ms(value: float | None) -> str:
    if value is None:
        return "—"
    return f"{value:.1f}" if value >= 1 else f"{value:.2f}"


def table_rows(figures: dict) -> list[tuple[str, ...]]:
    """One tuple of cell texts per row, in :data:`COLUMNS` order ("—" where a figure is absent)."""
    out = []
    for row in figures["rows"]:
        steps = "16 tok." if row["policy"] == "wamflow_ar" else (str(row["steps"]) if row.get("steps") else "—")
        out.append((row["planner"], steps, _score(row.get("open_loop"), "pdms"), _score(row.get("open_loop"), "epdms"),
                    _score(row.get("closed_loop"), "epdms"), _ms(row.get("ms_batch1")), _ms(row.get("ms_batch32"))))
    return out


def _row(figures: dict, label: str) -> dict | None:
    return next((r for r in figures["rows"] if r["label"] == label and r.get("ms_batch1") is not None), None)


def speed_sentence(figures: dict) -> str:
    """1-step DFM against the AR twin at batch 1, beside the paper's ratio."""
    dfm, ar = _row(figures, "dfm-1"), _row(figures, "ar")
    paper = f"the paper: {PAPER_AR_S:.2f} s vs {PAPER_DFM1_S:.2f} s, {PAPER_AR_S / PAPER_DFM1_S:.0f}×"
    if dfm is None or ar is None:
        missing = " and ".join(x for x, r in (("1-step DFM", dfm), ("the AR twin", ar)) if r is None)
        return f"DFM vs AR: not measured ({missing} not in this study; {paper})."
    ratio = ar["ms_batch1"] / dfm["ms_batch1"]
    inputs = f"; both include {_ms(dfm['ms_inputs'])} ms of model inputs from the observation" if dfm.get("ms_inputs") else ""
    return (f"DFM vs AR at batch 1: the AR twin takes {_ms(ar['ms_batch1'])} ms per plan, 1-step DFM "
            f"{_ms(dfm['ms_batch1'])} ms: DFM is {ratio:.1f}× faster ({paper}{inputs}).")


def linear_fit(figures: dict, key: str) -> dict | None:
    """Least-squares ms = fixed + per_step * n over the DFM rows (labels ``dfm-N``) with ``key`` measured; None with
    fewer than two. ``worst``: the largest |residual| / measured over those rows."""
    points = [(r["steps"], r[key]) for r in figures["rows"]
              if re.fullmatch(r"dfm-\d+", r["label"]) and r.get(key) is not None]
    if len(points) < 2:
        return None
    n, ms = np.array(points, dtype=float).T
    per_step, fixed = np.polyfit(n, ms, 1)
    worst = float(np.max(np.abs(fixed + per_step * n - ms) / ms))
    return {"per_step": float(per_step), "fixed": float(fixed), "worst": worst, "steps": [int(x) for x in n]}


def linearity_sentence(figures: dict) -> str:
    """ms per extra sampler step (batch 1 and batch 32) and how well a straight line fits."""
    one, many = linear_fit(figures, "ms_batch1"), linear_fit(figures, "ms_batch32")
    if one is None:
        return "Time against n: not measured (fewer than two DFM step counts in this study)."
    if len(one["steps"]) == 2:
        verdict, fit = "", " (two points: any line fits them)"
    else:
        verdict = "roughly linear, " if one["worst"] <= LINEAR_TOLERANCE else "not linear, "
        fit = f" (the line is within {one['worst']:.0%} of every point)"
    text = (f"Time against n ({', '.join(map(str, one['steps']))} steps): {verdict}{_ms(one['per_step'])} ms per extra step "
            f"at batch 1 over a fixed {_ms(one['fixed'])} ms{fit}")
    if many is not None:
        text += f"; at batch 32, {_ms(many['per_step'])} ms per plan per extra step over {_ms(many['fixed'])} ms"
    return text + "."


def _count(n: int, word: str, plural: str = "") -> str:
    return f"{n} {word if n == 1 else plural or word + 's'}"  # "1 scene", "2 scenes"


def subset_sentence(figures: dict) -> str:
    s = figures["subset"]
    k = s["scenarios_per_family"]
    families = _count(s["families"], "family", "families")
    which = "every scenario" if k == 0 else f"the {_count(k, 'lowest seed')} of each of {families}"
    if s.get("only_families"):
        which += f": {', '.join(s['only_families'])}"
    text = f"Open loop: {_count(s['scenes'], 'scene')} of {_count(s['scenarios'], 'scenario')} ({which}) of `{s['cache']}`"
    if s.get("closed_loop_scenarios"):
        text += f"; closed loop: {_count(s['closed_loop_scenarios'], 'scenario')} of the `{s['suite']}` suite"
    else:
        text += "; closed loop: not run"
    return text + "."


def machine_sentence(figures: dict) -> str:
    m = figures["machine"]
    return (f"Measured in one run ({figures.get('date', '?')}, git {str(figures.get('git_revision', '?'))[:10]}, "
            f"{figures['stages_s']['total'] / 60:.1f} min) on {m['platform']}, {m['cpu_count']} CPUs, torch {m['torch']} "
            f"with {m['torch_threads']} threads (load average {m['load_average'][0]:.1f} at the start; numpy baseline "
            f"unit {m['unit_ms']:.1f} ms).")


def notes(figures: dict) -> list[str]:
    """The checkpoint of each WAM-Flow row and every skipped row, one line each."""
    out = []
    for row in figures["rows"]:
        if row.get("status") == "skipped":
            out.append(f"{row['planner']}{' n = ' + str(row['steps']) if row.get('steps') else ''}: skipped, {row['note']}")
        elif row.get("checkpoint"):
            meta = row.get("checkpoint_meta") or {}
            trained = f", {meta['steps']} training steps" if meta.get("steps") is not None else ""
            init = (meta.get("trained") or {}).get("init")
            if isinstance(init, dict) and init.get("steps") is not None and meta.get("steps") is not None:  # --init
                trained = f", {init['steps']} base + {meta['steps']} fine-tuning steps"
            embedding = f", {meta['embedding']} embedding" if meta.get("embedding") else ""
            out.append(f"{row['label']}: checkpoint `{row['checkpoint']}`{trained}{embedding}")
    return out


def markdown(figures: dict) -> str:
    """The block that goes between :data:`BEGIN` and :data:`END` (markers excluded)."""
    lines = ["<!-- written by `python benchmarks/bench_wamflow.py --write-docs`; edit that script, not this block -->", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "|".join(["---"] + ["---:"] * (len(COLUMNS) - 1)) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in table_rows(figures)]
    lines += ["", subset_sentence(figures) + " EPDMS is one-stage; ms/plan includes the observation raster "
              "(batch 32: one `plan_batch` of 32 observations, divided by 32).", "",
              machine_sentence(figures), "", speed_sentence(figures), "", linearity_sentence(figures)]
    extra = notes(figures)
    if extra:
        lines += [""] + [f"- {n}" for n in extra]
    return "\n".join(lines)


def replace_block(text: str, block: str) -> str:
    """``text`` with everything between the markers replaced by ``block``; the markers, with the block, are appended
    where the text lacks them. A text with one marker but not the other, or out of order, is a ValueError."""
    begin, end = text.find(BEGIN), text.find(END)
    if begin < 0 and end < 0:
        return text + ("" if text.endswith("\n") or not text else "\n") + ("\n" if text else "") + f"{BEGIN}\n{block}\n{END}\n"
    if begin < 0 or end < 0 or end < begin or text.count(BEGIN) > 1 or text.count(END) > 1:
        raise ValueError(f"docs: expected one {BEGIN} before one {END}, found {text.count(BEGIN)} and {text.count(END)}"
                         + (" (end before begin)" if 0 <= end < begin else ""))
    return text[:begin + len(BEGIN)] + f"\n{block}\n" + text[end:]


def write_docs(path: Path, figures: dict) -> None:
    """Write the table into ``path`` between the markers (the file is created if absent); nothing else changes."""
    text = path.read_text() if path.exists() else ""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(replace_block(text, markdown(figures)))


def print_table(figures: dict, console) -> None:
    """The table and its sentences on a rich ``console``."""
    from rich.table import Table

    table = Table(title="WAM-Flow: sampler steps, the AR twin and the embedding ablation")
    for k, name in enumerate(COLUMNS):
        table.add_column(name, justify="left" if k == 0 else "right")
    for cells in table_rows(figures):
        table.add_row(*cells)
    console.print(table)
    for text in (subset_sentence(figures), machine_sentence(figures), speed_sentence(figures), linearity_sentence(figures),
                 *notes(figures)):
        console.print(text, markup=False)
