"""``simbench compare RUN_A RUN_B``: B − A of every metric's mean, per family and overall, and the scenarios that changed.

Both folders are read with :func:`simbench.report.folder.load_results_folder` (means from ``summarise`` / ``summarise_eval``).
Every metric is in [0, 1] and higher is better, so a positive delta is an improvement. Families and
metrics present in only one run are reported with a ``None`` delta, not dropped. A failure is
:func:`simbench.records.is_failure` (an error, or NC, DAC, DDC or TLC below 1).
"""

from __future__ import annotations

from pathlib import Path

from simbench.records import is_failure
from simbench.report.folder import Group, ResultsFolder, columns, groups, load_results_folder, ordered


def compare_runs(run_a: Path, run_b: Path) -> dict:
    """The comparison of two run folders of the same kind (and, for evals, the same preset), JSON-serialisable.

    Keys: ``kind``; ``a`` and ``b`` (path, policy, suite or cache, preset); ``metrics`` (the union, in
    column order); ``families`` and ``overall``: per group ``ok_a``/``total_a``/``ok_b``/``total_b`` (None
    where the group is absent) and ``metrics``: metric -> ``{"a", "b", "delta"}`` (delta = b − a, None
    unless both are present); ``only_in``: the families and metrics found in only ``a`` or ``b``;
    ``new_failures`` (failed in B, not in A) and ``fixed`` (the reverse), over the ids both runs have;
    ``scenarios``: the count of shared ids and the ids found in only one run.
    """
    a, b = load_results_folder(Path(run_a)), load_results_folder(Path(run_b))
    if a.kind != b.kind:
        raise ValueError(f"cannot compare {a.path} (kind {a.kind!r}) with {b.path} (kind {b.kind!r}): "
                         "closed-loop runs compare only with closed-loop runs, evals only with evals")
    if a.kind == "eval" and a.preset is not None and b.preset is not None and a.preset != b.preset:
        raise ValueError(f"cannot compare {a.path} (preset {a.preset!r}) with {b.path} (preset {b.preset!r}): "
                         "eval scores are comparable only under the same preset")
    metrics = ordered(set(columns(a)) | set(columns(b)))
    groups_a, groups_b = groups(a), groups(b)
    fam_a = {g.name: g for g in groups_a if not g.overall}
    fam_b = {g.name: g for g in groups_b if not g.overall}
    records_a = {r[a.key]: r for r in a.scenes}
    records_b = {r[b.key]: r for r in b.scenes}
    shared = sorted(set(records_a) & set(records_b), key=str)
    return {
        "kind": a.kind,
        "a": _describe(a),
        "b": _describe(b),
        "metrics": metrics,
        "families": {
            name: _compare_group(fam_a.get(name), fam_b.get(name), metrics) for name in sorted(fam_a.keys() | fam_b.keys())
        },
        "overall": _compare_group(groups_a[-1], groups_b[-1], metrics),
        "only_in": {
            "a": {"families": sorted(fam_a.keys() - fam_b.keys()), "metrics": [m for m in columns(a) if m not in columns(b)]},
            "b": {"families": sorted(fam_b.keys() - fam_a.keys()), "metrics": [m for m in columns(b) if m not in columns(a)]},
        },
        "new_failures": [i for i in shared if is_failure(records_b[i]) and not is_failure(records_a[i])],
        "fixed": [i for i in shared if is_failure(records_a[i]) and not is_failure(records_b[i])],
        "scenarios": {
            "shared": len(shared),
            "only_a": sorted(records_a.keys() - records_b.keys(), key=str),
            "only_b": sorted(records_b.keys() - records_a.keys(), key=str),
        },
    }


def _describe(run: ResultsFolder) -> dict:
    where = "suite" if run.kind == "run" else "cache"
    return {
        "path": str(run.path),
        "policy": run.setting("policy"),
        where: run.setting(where),
        "preset": run.preset if run.kind == "eval" else run.setting("presets"),
    }


def _compare_group(a: Group | None, b: Group | None, metrics: list[str]) -> dict:
    out = {
        "ok_a": a.ok if a else None,
        "total_a": a.total if a else None,
        "ok_b": b.ok if b else None,
        "total_b": b.total if b else None,
        "metrics": {},
    }
    for m in metrics:
        va = a.means.get(m) if a else None
        vb = b.means.get(m) if b else None
        if va is None and vb is None:
            continue
        out["metrics"][m] = {"a": va, "b": vb, "delta": vb - va if va is not None and vb is not None else None}
    return out


__all__ = ["compare_runs"]
