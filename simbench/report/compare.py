"""``simbench compare RUN_A RUN_B``: B − A of every metric's mean, per family and overall, and the scenarios that changed.

Both folders are read with :func:`simbench.report.folder.load_results_folder`. Where the two runs hold
different scenario (or scene) sets, both are cut to the ids they share before any mean is taken
(:func:`simbench.report.folder.restricted`), so every delta compares the same scenarios; the ids left
out are counted in one sentence (``scope``) and listed under ``scenarios``. Every metric is in [0, 1] and
higher is better, so a positive delta is an improvement. A metric present in only one run is reported
with a ``None`` delta, not dropped. ``failed`` counts the scored records with a multiplier below 1,
``errors`` the records that raised; a failure (:func:`simbench.records.is_failure`) is either. The score's
delta comes with its paired bootstrap interval (:mod:`simbench.report.interval`), overall and per family, so
that a difference within what the choice of scenarios explains is read as such.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from simbench.records import is_failure
from simbench.report.folder import Group, ResultsFolder, columns, groups, load_results_folder, ordered, restricted
from simbench.report.interval import paired_difference


def compare_runs(run_a: Path, run_b: Path) -> dict:
    """The comparison of two run folders of the same kind (and, for evals, the same preset), JSON-serialisable.

    Keys: ``kind``; ``a`` and ``b`` (path, policy, suite or cache, preset); ``scope``: the sentence saying
    which scenarios were compared; ``scenarios``: ``shared`` (how many ids both runs hold, the ones compared)
    and ``only_a``/``only_b`` (the ids left out); ``metrics`` (the union, in column order); ``families`` and
    ``overall``, over the shared ids: per group ``scenarios`` and ``failed_a``/``failed_b``/``errors_a``/
    ``errors_b`` (None where the group is absent from one run) and ``metrics``: metric -> ``{"a", "b", "delta"}``
    (delta = b − a, None unless both are present) and ``interval``: the score's
    :class:`~simbench.report.interval.PairedDifference` as a dict (None where no record is scored in both);
    ``only_in``: per run the ``families`` with no shared id and the ``metrics`` the other run lacks;
    ``new_failures`` (failed in B, not in A) and ``fixed`` (the reverse).
    Raises ValueError where the kinds or presets differ or the runs share no id.
    """
    full_a, full_b = load_results_folder(Path(run_a)), load_results_folder(Path(run_b))
    if full_a.kind != full_b.kind:
        raise ValueError(f"cannot compare {full_a.path} (kind {full_a.kind!r}) with {full_b.path} (kind {full_b.kind!r}): "
                         "closed-loop runs compare only with closed-loop runs, evals only with evals")
    if full_a.kind == "eval" and full_a.preset is not None and full_b.preset is not None and full_a.preset != full_b.preset:
        raise ValueError(f"cannot compare {full_a.path} (preset {full_a.preset!r}) with {full_b.path} "
                         f"(preset {full_b.preset!r}): eval scores are comparable only under the same preset")
    key, unit = full_a.key, _unit(full_a)
    ids_a, ids_b = {r[key] for r in full_a.scenes}, {r[key] for r in full_b.scenes}
    shared = sorted(ids_a & ids_b, key=str)
    if not shared:
        raise ValueError(f"cannot compare {full_a.path} ({len(ids_a)} {unit}s) with {full_b.path} ({len(ids_b)} {unit}s): "
                         f"they hold no {unit} in common")
    # Two-stage group records (evals) have ids of their own: keep those both runs hold too.
    kept = set(shared) | ({r[key] for r in full_a.records} & {r[key] for r in full_b.records})
    a, b = restricted(full_a, kept), restricted(full_b, kept)
    metrics = ordered(set(columns(a)) | set(columns(b)))
    groups_a, groups_b = groups(a), groups(b)
    fam_a = {g.name: g for g in groups_a if not g.overall}
    fam_b = {g.name: g for g in groups_b if not g.overall}
    records_a = {r[key]: r for r in a.scenes}
    records_b = {r[key]: r for r in b.scenes}
    only_a, only_b = sorted(ids_a - ids_b, key=str), sorted(ids_b - ids_a, key=str)
    return {
        "kind": a.kind,
        "a": _describe(full_a),
        "b": _describe(full_b),
        "scope": scope_sentence(len(shared), len(only_a), len(only_b), unit),
        "scenarios": {"shared": len(shared), "only_a": only_a, "only_b": only_b},
        "metrics": metrics,
        "families": {
            name: _compare_group(fam_a.get(name), fam_b.get(name), metrics)
            | {"interval": _interval(records_a, records_b, family=name)}
            for name in sorted(fam_a.keys() | fam_b.keys())
        },
        "overall": _compare_group(groups_a[-1], groups_b[-1], metrics) | {"interval": _interval(records_a, records_b)},
        "only_in": {
            "a": {"families": _families_left_out(full_a, fam_a), "metrics": [m for m in columns(a) if m not in columns(b)]},
            "b": {"families": _families_left_out(full_b, fam_b), "metrics": [m for m in columns(b) if m not in columns(a)]},
        },
        "new_failures": [i for i in shared if is_failure(records_b[i]) and not is_failure(records_a[i])],
        "fixed": [i for i in shared if is_failure(records_a[i]) and not is_failure(records_b[i])],
    }


def scope_sentence(shared: int, only_a: int, only_b: int, unit: str = "scenario") -> str:
    """Which ids were compared, e.g. ``compared on the 10 scenarios both runs hold (run A has 2 more, run B 1 more)``."""
    noun = unit if shared == 1 else unit + "s"
    if not only_a and not only_b:
        return f"compared on the {shared} {noun} both runs hold (neither run holds another)"
    more = [f"run A has {only_a} more"] if only_a else []
    if only_b:
        more.append(f"run B {only_b} more" if only_a else f"run B has {only_b} more")
    return f"compared on the {shared} {noun} both runs hold ({', '.join(more)})"


def _unit(run: ResultsFolder) -> str:
    return "scenario" if run.kind == "run" else "scene"


def _families_left_out(full: ResultsFolder, compared: dict[str, Group]) -> list[str]:
    """The families of ``full`` none of whose records is in the comparison."""
    return sorted({str(r["family"]) for r in full.scenes} - compared.keys())


def _describe(run: ResultsFolder) -> dict:
    where = "suite" if run.kind == "run" else "cache"
    return {
        "path": str(run.path),
        "policy": run.setting("policy"),
        where: run.setting(where),
        "preset": run.preset if run.kind == "eval" else run.setting("presets"),
    }


def _interval(records_a: dict, records_b: dict, family: str | None = None) -> dict | None:
    """The score's paired bootstrap interval (:func:`simbench.report.interval.paired_difference`), as a dict."""
    if family is not None:
        records_a = {i: r for i, r in records_a.items() if r["family"] == family}
    difference = paired_difference(records_a, records_b)
    return None if difference is None else dataclasses.asdict(difference)


def _compare_group(a: Group | None, b: Group | None, metrics: list[str]) -> dict:
    out = {
        "scenarios": (a or b).total,
        "failed_a": a.failed if a else None,
        "failed_b": b.failed if b else None,
        "errors_a": a.errors if a else None,
        "errors_b": b.errors if b else None,
        "metrics": {},
    }
    for m in metrics:
        va = a.means.get(m) if a else None
        vb = b.means.get(m) if b else None
        if va is None and vb is None:
            continue
        out["metrics"][m] = {"a": va, "b": vb, "delta": vb - va if va is not None and vb is not None else None}
    return out


__all__ = ["compare_runs", "scope_sentence"]
