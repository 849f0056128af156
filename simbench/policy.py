"""The policy API: a small protocol, and a registry filled from entry points and ``module:Class``.

A policy plans from an :class:`~simbench.scene.observation.Observation` and returns a
:class:`~simbench.trajectory.Trajectory` (rear axle, ego frame at t0, by default 8 poses at 0.5 s).
See ``docs/policy-api.md``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from importlib.metadata import entry_points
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
    """The policy class for a registered ``name`` or a ``module:Class`` path; unknown names list the known ones."""
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ValueError(f"policy {name!r}: cannot import ({e})") from None
        return _check(cls, f"policy {name!r}")
    known = registered()
    if name not in known:
        raise ValueError(f"unknown policy {name!r}; known: {', '.join(sorted(known)) or 'none'} (or give module:Class)")
    return _check(known[name].load(), f"policy {name!r}")


def make_policy(name: str, **kwargs) -> Policy:
    return load_policy(name)(**kwargs)
