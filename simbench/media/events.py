"""What happened in an episode, as time-stamped events: contacts (with whom, at fault or not), leaving
the drivable area, driving against traffic, red lights, and the step where each sub-metric dropped.

The replay's text log and the failure picture read these; the scores themselves come from
:func:`simbench.sim.episode_scoring.score_episode`, and the events are derived from the same metric
results, so an event's step is the step the metric reports.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from simbench.metrics.base import METRIC_NAMES
from simbench.metrics.collision import classify_contacts
from simbench.metrics.lane import LANE_KEEPING_LIMIT, LANE_KEEPING_STEPS
from simbench.metrics.ttc import OFFSETS as TTC_OFFSETS
from simbench.records import MULTIPLIERS
from simbench.scene.record import AgentType
from simbench.sim.episode import EpisodeLog
from simbench.sim.episode_scoring import EpisodeMetrics
from simbench.states import STEP

Level = Literal["ERROR", "WARN", "INFO"]  # rerun's text-log levels
Kind = Literal["contact", "metric", "sumo_collision", "termination"]


@dataclass(frozen=True, slots=True)
class Event:
    step: int  # episode step (0.1 s each)
    level: Level  # "ERROR" for a multiplier dropping, "WARN" for a weighted one or a contact, "INFO"
    kind: Kind
    text: str
    agent: str | None = None  # the other agent's id, for contacts
    at_fault: bool = False  # for contacts: the ego is at fault, as NC classifies it

    @property
    def time(self) -> float:
        """[s] since the episode's start"""
        return self.step * STEP


def contact_events(log: EpisodeLog, metrics: EpisodeMetrics) -> list[Event]:
    """The first overlap of the ego box with each agent (exact FCL test), classified as NC classifies it."""
    index, rollout = metrics.index, metrics.rollout
    center = rollout.center[..., :2]
    g, t, n = index.overlaps(center, rollout.center[..., 2], np.arange(center.shape[1]), metrics.agent_mask)
    if len(g) == 0:
        return []
    _, first = np.unique(n, return_index=True)  # overlaps are sorted by step, so this is each agent's first
    g, t, n = g[first], t[first], n[first]
    at_fault, _ = classify_contacts(rollout, index, g, t, n)
    agents = index.scene.agents
    events = []
    for step, agent, fault in zip(t.tolist(), n.tolist(), at_fault.tolist()):
        kind = AgentType(int(agents.kind[agent])).name.lower()
        speed = float(np.hypot(*agents.velocity[step, agent]))
        who = f"{agents.ids[agent]} ({kind}, {speed:.1f} m/s)"
        text = f"collision with {who}: {'ego at fault' if fault else 'not at fault'}"
        events.append(Event(step, "WARN", "contact", text, agents.ids[agent], bool(fault)))
    return events


WHAT_DROPPED = {
    "nc": "at-fault collision", "dac": "left the drivable area", "ddc": "drove against the traffic direction",
    "tlc": "ran a red light", "ttc": f"time to collision under {TTC_OFFSETS.max() * STEP:.1f} s",
    "lk": f"more than {LANE_KEEPING_LIMIT:g} m off the centreline for {LANE_KEEPING_STEPS * STEP:g} s",
    "c": "comfort bounds exceeded", "hc": "comfort bounds exceeded",
}


def metric_events(metrics: EpisodeMetrics) -> list[Event]:
    """Where each run-level sub-metric first dropped below 1, what that means, and to what it dropped."""
    events = []
    for name, result in metrics.results.items():
        step = int(result.first_step[0])
        if step < 0:
            continue
        what = WHAT_DROPPED.get(name, METRIC_NAMES.get(name, name))
        if name == "tlc":
            light = red_light_at(metrics, step)
            what += f" ({light})" if light else ""
        level = "ERROR" if name in MULTIPLIERS else "WARN"
        events.append(Event(step, level, "metric", f"{name.upper()} dropped to {float(result.value[0]):g}: {what}"))
    return events


def red_light_at(metrics: EpisodeMetrics, step: int) -> str | None:
    """The id of the red-light connector the ego box touches at ``step`` (the first, if several)."""
    index = metrics.index
    lights = index.scene.red_lights
    if len(lights.ids) == 0:
        return None
    center = metrics.rollout.center[0, step]
    active = np.flatnonzero(lights.active[min(step, lights.active.shape[0] - 1)])
    hit = index.red_lights.overlaps(
        np.repeat(center[None, :2], len(active), 0), np.repeat(center[2], len(active)), index.ego_size, active
    )
    return lights.ids[int(active[np.argmax(hit)])] if hit.any() else None


def episode_events(log: EpisodeLog, metrics: EpisodeMetrics) -> list[Event]:
    """Every event of the episode in time order: contacts, metric drops, SUMO's collision reports, the end."""
    events = contact_events(log, metrics) + metric_events(metrics)
    seen = set()
    for c in log.collisions:
        pair = (c["collider"], c["victim"])
        if pair not in seen:
            seen.add(pair)
            events.append(
                Event(int(c["step"]), "WARN", "sumo_collision", f"SUMO reports a {c['type']} collision: {pair[0]} hit {pair[1]}")
            )
    last = len(log.ego_states) - 1
    events.append(Event(last, "INFO", "termination", f"episode ended ({log.termination}) after {log.duration:.1f} s"))
    return sorted(events, key=lambda e: (e.step, e.kind != "contact", e.text))


def failure_step(metrics: EpisodeMetrics) -> int | None:
    """The first step at which a multiplier (NC, DAC, DDC, TLC) dropped, or None."""
    steps = [int(metrics.results[m].first_step[0]) for m in MULTIPLIERS if m in metrics.results]
    steps = [s for s in steps if s >= 0]
    return min(steps) if steps else None


__all__ = ["Event", "contact_events", "episode_events", "failure_step", "metric_events"]
