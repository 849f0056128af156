"""Is every family solvable? Per family, the share of seeds in which each of several runs (e.g. ``expert``
and ``pdm_closed`` over the same suite) passes every multiplier (NC, DAC, DDC, TLC).

A family no run passes says more about the harness than about the planners; a family the expert passes
and PDM-Closed does not is fine when the family's ``tests:`` text says why (e.g. PDM-Closed's 3 m/s²
braking cap against a lead braking at 4-7 m/s²), and the expert's run shows that a planner which can pass
exists.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from simbench.records import MULTIPLIERS, failed_metrics
from simbench.report.folder import ResultsFolder, load_results_folder

EXPERT_PASS_TARGET = 0.9  # the expert should pass every multiplier in at least 90% of a family's seeds


@dataclass(frozen=True, slots=True)
class FamilyPasses:
    """One run on one family: ``passed`` of ``scenarios`` passed every multiplier; ``errors`` raised (counted as not
    passed); ``failing`` counts, per multiplier, the scenarios it failed."""

    scenarios: int
    passed: int
    errors: int
    failing: dict[str, int]

    @property
    def share(self) -> float:
        return self.passed / self.scenarios if self.scenarios else 0.0


def family_passes(run: ResultsFolder) -> dict[str, FamilyPasses]:
    """Per family of ``run`` (a closed-loop results folder), how many scenarios passed every multiplier."""
    if run.kind != "run":
        raise ValueError(f"{run.path}: expected a closed-loop run folder (simbench run), got an {run.kind} folder")
    rows: dict[str, list[dict]] = {}
    for record in run.scenes:
        rows.setdefault(record["family"], []).append(record)
    out = {}
    for family, records in sorted(rows.items()):
        ok = [r for r in records if r["status"] == "ok"]
        failing = {m: sum(m in failed_metrics(r) for r in ok) for m in MULTIPLIERS}
        out[family] = FamilyPasses(len(records), sum(not failed_metrics(r) for r in ok), len(records) - len(ok),
                                   {m: n for m, n in failing.items() if n})
    return out


def solvability(run_dirs: list[Path]) -> dict:
    """Per family, each run's :class:`FamilyPasses` (by the run's label: its policy, or its folder's name where two
    runs share a policy), and whether some run passes the family in at least one seed."""
    runs = [load_results_folder(Path(d)) for d in run_dirs]
    policies = [(r.config or {}).get("policy") or r.path.name for r in runs]
    labels = [p if policies.count(p) == 1 else f"{p} ({r.path.name})" for p, r in zip(policies, runs)]
    table: dict[str, dict[str, FamilyPasses]] = {}
    for label_, run in zip(labels, runs):
        for family, passes in family_passes(run).items():
            table.setdefault(family, {})[label_] = passes
    return {"runs": labels, "families": {f: {"passes": table[f], "solved": any(p.passed for p in table[f].values())}
                                         for f in sorted(table)}}


def markdown(report: dict) -> str:
    """The report as a Markdown table: one row per family, one column per run (share passed, and what failed)."""
    runs = report["runs"]
    lines = ["| family | " + " | ".join(runs) + " |", "|---|" + "---|" * len(runs)]
    for family, row in report["families"].items():
        cells = []
        for name in runs:
            p = row["passes"].get(name)
            if p is None:
                cells.append("")
                continue
            failing = ", ".join(f"{m.upper()} {n}" for m, n in p.failing.items())
            errors = f", {p.errors} errors" if p.errors else ""
            cells.append(f"{p.share:.0%} ({p.passed}/{p.scenarios}{'; ' + failing if failing else ''}{errors})")
        lines.append(f"| {family}{'' if row['solved'] else ' (no run passes)'} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
