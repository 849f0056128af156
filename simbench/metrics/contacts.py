"""NAVSIM's sequential contact logic over broad-phase candidates, with FCL deciding each contact.

NC and TTC walk contacts in time order per proposal: a contact that is not an infraction puts the
agent on that proposal's ignore list; an infraction lowers the proposal's value. Walking the
candidates in that order lets the exact FCL test be skipped for everything that can no longer
change the result: candidates of a proposal already at its lowest value, of ignored agents, and of
agents already hit (their later contacts carry the same penalty, after the first infraction step).
The ego box is posed only for the pairs FCL tests (a few per call), not for every candidate; an agent's box
in a frame is posed once per scene (:meth:`SceneIndex.posed_agent`); the map-area tests that decide some
infractions run only once a contact FCL confirms needs them.
"""

from __future__ import annotations

from collections.abc import Callable

import fcl
import numpy as np
from numba import njit

from simbench.collision.narrowphase import pose_box
from simbench.metrics.base import NO_VIOLATION
from simbench.scene.index import SceneIndex
from simbench.scene.polygon_index import contains_any_compiled, straddles_compiled


def sweep_contacts(
    index: SceneIndex,
    num_proposals: int,
    g: np.ndarray,
    step: np.ndarray,
    agent: np.ndarray,
    frame: np.ndarray,
    ego_xy: np.ndarray,
    ego_cos: np.ndarray,
    ego_sin: np.ndarray,
    infraction: np.ndarray,
    penalty: np.ndarray,
    undecided: np.ndarray | None = None,
    decide: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Value ``(G,)`` (1 without infractions, else the minimum ``penalty``) and the first infraction step ``(G,)``.

    Candidates ``(K,)`` must be sorted by proposal ``g`` then by the order in which NAVSIM visits
    them; ``step`` is the state index reported as first violation; ``penalty`` is the same for all candidates
    of one agent (NC: 0.5 for a static object, else 0). Per candidate: the agent ``agent``
    in agent frame ``frame``, and the ego box (centre ``ego_xy`` ``(K, 2)``, cos and sin of its heading).
    ``undecided`` ``(K,)``: candidates whose infraction is ``infraction | decide(indices)`` (the map-area tests),
    asked (for all of them in one call) only once FCL confirms one that the walk reaches.

    The walk is compiled and speculative: it assumes that FCL confirms every candidate it reaches (the broad phase
    passes only pairs no separating axis parts by more than 1e-5 m, so it almost always does), and returns the
    candidates it reached. FCL then tests exactly those; if it confirms them all, the walk went as it would have with
    FCL's answers at each step, so its result is exact. Otherwise the walk is redone here with FCL deciding each step.
    """
    if len(g) == 0:
        return np.ones(num_proposals), np.full(num_proposals, NO_VIOLATION, dtype=np.int64)
    maybe = _NO_FLAGS if undecided is None else undecided
    decided = _NO_FLAGS
    while True:
        value, first, probes, needs_decide = speculative_probes(num_proposals, g, agent, step, frame, ego_xy, ego_cos,
                                                                ego_sin, infraction, penalty, maybe, decided)
        if not all_touch(index, probes):
            return _walk(index, num_proposals, g, step, agent, frame, ego_xy, ego_cos, ego_sin, infraction, penalty,
                         undecided, decide)
        if not needs_decide:
            return value, first
        # one batched area test, not one per contact (each call costs ~10 us)
        decided = np.zeros(len(g), np.bool_)
        asked = np.flatnonzero(undecided)
        decided[asked] = decide(asked)


_NO_FLAGS = np.zeros(0, np.bool_)


@njit(cache=True, error_model="numpy")
def speculative_probes(num_proposals, g, agent, step, frame, ego_xy, ego_cos, ego_sin, infraction, penalty, undecided,
                       decided):
    """:func:`sweep_contacts`' speculative walk, for a compiled caller: the value ``(G,)``, the first step ``(G,)``, the
    FCL tests it reached ``(R, 6)`` (ego x, y, cos, sin, agent, agent frame: what :func:`all_touch` poses) and whether
    it stopped at a candidate whose infraction needs the area tests, ``decided`` being empty (not asked yet; else
    their answer per candidate). The result is exact when that is False and FCL confirms every probe.
    (Few outputs on purpose: boxing each array a compiled call returns costs about 1 us.)"""
    value = np.ones(num_proposals)
    first = np.full(num_proposals, -1, np.int64)
    if len(g) == 0:
        return value, first, np.empty((0, 6)), False
    value, first, reached, needs_decide = _speculative_walk(num_proposals, g, agent, step, infraction, penalty, undecided,
                                                            decided)
    probes = np.empty((len(reached), 6))
    for i in range(len(reached)):
        k = reached[i]
        probes[i, 0], probes[i, 1], probes[i, 2], probes[i, 3] = ego_xy[k, 0], ego_xy[k, 1], ego_cos[k], ego_sin[k]
        probes[i, 4], probes[i, 5] = agent[k], frame[k]
    return value, first, probes, needs_decide


@njit(cache=True, error_model="numpy")
def area_tests(g, t, undecided, corners, rear_axle, lanes, intersections, with_intersections):
    """The map-area tests of the ``undecided`` candidates ``(K,)`` at states (g, t), all at once, for a compiled caller:
    the box corners ``corners`` ``(G, T, 4, 2)`` in more than one lane (``lanes``: :meth:`PolygonIndex.query_inputs`),
    or, ``with_intersections``, the rear axle ``rear_axle`` ``(G, T, >=2)`` in an intersection. False elsewhere."""
    asked = np.flatnonzero(undecided)
    quads = np.empty((len(asked), 4, 2))
    points = np.empty((len(asked), 2))
    for i in range(len(asked)):
        gk, tk = g[asked[i]], t[asked[i]]
        quads[i] = corners[gk, tk]
        points[i, 0], points[i, 1] = rear_axle[gk, tk, 0], rear_axle[gk, tk, 1]
    held = straddles_compiled(quads, lanes)
    if with_intersections:
        held = held | contains_any_compiled(points, intersections)
    decided = np.zeros(len(g), np.bool_)
    decided[asked] = held
    return decided


def all_touch(index: SceneIndex, probes: np.ndarray) -> bool:
    """Whether FCL confirms every probe of :func:`speculative_probes` (stopping at the first it rejects)."""
    if len(probes) == 0:
        return True
    ego, request, (rotation, translation) = index.fcl_ego
    for x, y, c, s, agent, frame in probes.tolist():
        pose_box(ego, rotation, translation, c, s, x, y)
        if fcl.collide(ego, index.posed_agent(int(agent), int(frame)), request, fcl.CollisionResult()) == 0:
            return False
    return True


@njit(cache=True, error_model="numpy")
def _speculative_walk(num_proposals, g, agent, step, infraction, penalty, undecided, decided):
    """:func:`_walk` with every candidate it reaches taken as a confirmed contact: the value ``(G,)``, the first
    step ``(G,)``, the candidates reached in order, and whether it stopped at one whose infraction needs the area tests
    (``decided`` empty: not asked yet; that candidate is the last reached)."""
    count = len(g)
    value = np.ones(num_proposals)
    first = np.full(num_proposals, -1, np.int64)
    reached = np.empty(count, np.int64)
    num_reached = 0
    floor = penalty.min()
    num_agents = agent.max() + 1
    ignored_in = np.full(num_agents, -1, np.int64)  # the proposal whose ignore list holds the agent
    begin = 0
    while begin < count:
        gk = g[begin]
        end = begin
        while end < count and g[end] == gk:
            end += 1
        for k in range(begin, end):
            nk = agent[k]
            if ignored_in[nk] == gk:
                continue
            reached[num_reached] = k
            num_reached += 1
            ignored_in[nk] = gk  # a contact: ignored if no infraction, done for this proposal after one
            hit = infraction[k]
            if not hit and len(undecided) > 0 and undecided[k]:
                if len(decided) == 0:
                    return value, first, reached[:num_reached], True
                hit = decided[k]
            if not hit:
                continue
            value[gk] = min(value[gk], penalty[k])
            if first[gk] == -1:
                first[gk] = step[k]
            if value[gk] <= floor:
                break
        begin = end
    return value, first, reached[:num_reached], False


def _walk(index, num_proposals, g, step, agent, frame, ego_xy, ego_cos, ego_sin, infraction, penalty, undecided, decide):
    """The walk with FCL deciding each contact as it is reached (:func:`sweep_contacts`' arguments)."""
    value = [1.0] * num_proposals
    first = [NO_VIOLATION] * num_proposals
    count = len(g)
    ego, request, (rotation, translation) = index.fcl_ego
    posed_agent = index.posed_agent
    g_list, agent_list, step_list, frame_list = g.tolist(), agent.tolist(), step.tolist(), frame.tolist()
    infraction_list, penalty_list = infraction.tolist(), penalty.tolist()
    decided = None  # decide's answers, asked once for all undecided candidates when a confirmed contact needs one
    floor = min(penalty_list)
    ends = (np.flatnonzero(g[1:] != g[:-1]) + 1).tolist() + [count]  # each run: one proposal's candidates
    begin = 0
    for end in ends:
        run, begin = range(begin, end), end
        gk = g_list[run.start]
        ignored: set[int] = set()
        for k in run:
            nk = agent_list[k]
            if nk in ignored:
                continue
            pose_box(ego, rotation, translation, ego_cos[k], ego_sin[k], ego_xy[k, 0], ego_xy[k, 1])
            if fcl.collide(ego, posed_agent(nk, frame_list[k]), request, fcl.CollisionResult()) == 0:
                continue
            # Either way this agent is done for this proposal: a contact that is no infraction puts it on the ignore
            # list, and after an infraction its later ones cannot change the result (a penalty is the agent's own,
            # the first step is set).
            ignored.add(nk)
            if not infraction_list[k]:
                if undecided is None or not undecided[k]:
                    continue
                if decided is None:
                    asked = np.flatnonzero(undecided)
                    decided = dict(zip(asked.tolist(), decide(asked).tolist()))
                if not decided[k]:
                    continue
            value[gk] = min(value[gk], penalty_list[k])
            if first[gk] == NO_VIOLATION:
                first[gk] = step_list[k]
            if value[gk] <= floor:
                break
    return np.array(value), np.array(first, dtype=np.int64)
