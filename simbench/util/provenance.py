"""Where a result came from: the git revision and the versions of the packages that shape the numbers."""

from __future__ import annotations

import platform
import subprocess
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


__all__ = ["git_revision", "package_versions", "provenance"]
