"""The policy API: a small protocol, and a registry filled from entry points, ``module:Class`` and ``path/file.py:Class``.

A policy plans from an :class:`~simbench.scene.observation.Observation` and returns a
:class:`~simbench.trajectory.Trajectory` (rear axle, ego frame at t0, by default 8 poses at 0.5 s).
See ``docs/policy-api.md``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Protocol, runtime_checkable

from simbench.scene.observation import Observation
from simbench.trajectory import Trajectory

ENTRY_POINT_GROUP = "simbench.policies"


@dataclass(frozen=True, slots=True)
class ScenarioInfo:
    """What a policy is told at the start of an episode."""

    scenario_id: str
    family: str
    seed: int
    replan_interval: float  # [s]
    policy_seed: int = 0  # for stochastic policies (``simbench run --seed``)


@runtime_checkable
class Policy(Protocol):
    """``name`` and ``version`` identify results; ``reset`` starts an episode; ``plan`` answers one observation."""

    name: str
    version: str

    def reset(self, scenario: ScenarioInfo) -> None: ...

    def plan(self, observation: Observation) -> Trajectory: ...


def plan_batch(policy: Policy, observations: list[Observation]) -> list[Trajectory]:
    """The policy's own ``plan_batch`` when it has one (a learned model batches on its device), else ``plan`` in turn."""
    batched = getattr(policy, "plan_batch", None)
    return list(batched(observations)) if batched is not None else [policy.plan(o) for o in observations]


def drives_in_sumo(policy: Policy) -> bool:
    """True for policies that let SUMO's own driver model drive the ego (the ``expert``)."""
    return bool(getattr(policy, "drives_in_sumo", False))


def _check(cls, where: str):
    missing = [m for m in ("reset", "plan") if not callable(getattr(cls, m, None))]
    missing += [a for a in ("name", "version") if not isinstance(getattr(cls, a, None), str)]
    if missing:
        raise TypeError(f"{where}: not a simbench policy, missing {', '.join(missing)} (see docs/policy-api.md)")
    return cls


def registered() -> dict[str, object]:
    """Entry points of the ``simbench.policies`` group, by name (not loaded)."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def load_policy(name: str):
    """The policy class for a registered ``name``, a ``module:Class`` path (the module importable, e.g. on
    PYTHONPATH) or a ``path/to/file.py:Class`` file; unknown names list the known ones."""
    if ":" in name:
        module, _, attr = name.rpartition(":")
        where = f"policy {name!r}"
        if module.endswith(".py"):
            loaded = _import_file(Path(module), where)
        else:
            try:
                loaded = importlib.import_module(module)
            except ModuleNotFoundError as e:
                own = e.name is not None and (module + ".").startswith(e.name + ".")  # not a module that it imports
                hint = "; put its folder on PYTHONPATH, or give the file as path/to/file.py:Class" if own else ""
                raise ValueError(f"{where}: cannot import module {module!r} ({e}){hint}") from None
            except Exception as e:
                raise ValueError(f"{where}: cannot import module {module!r} ({type(e).__name__}: {e})") from None
        if not hasattr(loaded, attr):
            raise ValueError(f"{where}: cannot import: module {module!r} has no attribute {attr!r}")
        return _check(getattr(loaded, attr), where)
    known = registered()
    if name not in known:
        listed = ", ".join(sorted(known)) or "none"
        raise ValueError(f"unknown policy {name!r}; known: {listed} (or give module:Class or path/to/file.py:Class)")
    return _check(known[name].load(), f"policy {name!r}")


def _import_file(path: Path, where: str):
    """Import a policy file once per process under a name of its own (worker processes import it again, by path)."""
    if not path.is_file():
        raise ValueError(f"{where}: cannot import: no such file {str(path)!r}")
    resolved = path.resolve()
    module_name = f"simbench_policy_file_{resolved.stem}_{hashlib.sha256(str(resolved).encode()).hexdigest()[:8]}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, resolved)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module  # dataclasses and pickling look classes up by their module's name
    try:
        spec.loader.exec_module(module)
    except Exception as e:
        del sys.modules[module_name]
        raise ValueError(f"{where}: cannot import {str(path)!r} ({type(e).__name__}: {e})") from None
    return module


def make_policy(name: str, **kwargs) -> Policy:
    return load_policy(name)(**kwargs)
