"""Where a result came from: the git revision and the versions of the packages that shape the numbers; and the
check that a resumed run continues the run its folder records (same policy, suite, options)."""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

PACKAGES = ("simbench", "numpy", "scipy", "python-fcl", "numba", "libsumo", "eclipse-sumo", "torch", "rerun-sdk", "trimesh")


def git_revision() -> str:
    """The checkout's HEAD commit (``+dirty`` with uncommitted changes), or ``unknown`` outside a git checkout."""
    cwd = Path(__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=cwd, timeout=5).stdout.strip()
        if not head:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, cwd=cwd, timeout=5
        ).stdout.strip()
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def package_versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def provenance() -> dict:
    """``git_revision``, ``python`` and ``packages``, to store beside a run's results."""
    return {"git_revision": git_revision(), "python": platform.python_version(), "packages": package_versions()}


def scenario_set(scenario_ids) -> str:
    """A short digest of a set of scenario ids (order aside), to record what a run covers without listing it."""
    return hashlib.sha256("\n".join(sorted(scenario_ids)).encode()).hexdigest()[:16]


def read_recorded_settings(path: Path) -> dict:
    """The settings a folder records (its ``config.json`` or ``cache.json``), for a resume to compare with; {} where the
    file is missing. Results (``results.jsonl``) without that file are refused: they cannot be checked to be the same run."""
    try:
        recorded = json.loads(path.read_text())
    except FileNotFoundError:
        results = path.parent / "results.jsonl"
        if results.exists():
            raise ValueError(f"--resume: {results} has no {path.name} beside it, so it cannot be checked to be the same run")
        return {}
    except json.JSONDecodeError as e:
        raise ValueError(f"--resume: {path}: not valid JSON ({e}); cannot check that it is the same run") from None
    if not isinstance(recorded, dict):
        raise ValueError(f"--resume: {path}: expected a JSON object, got {type(recorded).__name__}")
    return recorded


def setting_differences(recorded: Mapping[str, object], wanted: Mapping[str, object]) -> list[str]:
    """``NAME RECORDED, not WANTED`` for each setting of ``wanted`` that ``recorded`` holds with another value.

    A setting missing from ``recorded`` (an older file) is not compared. Values also compare as text, so that
    an older config.json that stored ``"0"`` or ``"False"`` still matches ``0`` or ``False``.
    """
    return [
        f"{name} {_show(recorded[name])}, not {_show(value)}"
        for name, value in wanted.items()
        if name in recorded and not _same(recorded[name], value)
    ]


def refuse_other_run(folder: Path, differences: list[str]) -> None:
    """Raise the one-line refusal (ValueError) of a resume into ``folder`` whose run differs in ``differences``."""
    if differences:
        raise ValueError(
            f"--resume: {folder} was made with {'; '.join(differences)}; resume with those settings, or choose another --out"
        )


def _same(a: object, b: object) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or str(a) == str(b)


def _show(value: object) -> str:
    if isinstance(value, (list, tuple)):
        shown = ", ".join(map(str, value[:3]))
        return f"[{shown}, ... ({len(value)} in all)]" if len(value) > 3 else f"[{shown}]"
    return repr(value)


__all__ = ["git_revision", "package_versions", "provenance", "read_recorded_settings", "refuse_other_run", "scenario_set",
           "setting_differences"]
