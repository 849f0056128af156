"""NAVSIM's sequential contact logic over broad-phase candidates, with FCL deciding each contact.

NC and TTC walk contacts in time order per proposal: a contact that is not an infraction puts the
agent on that proposal's ignore list; an infraction lowers the proposal's value. Walking the
candidates in that order lets the exact FCL test be skipped for everything that can no longer
change the result: candidates of a proposal already at its lowest value, and of ignored agents.
"""

from __future__ import annotations

import fcl
import numpy as np

from simbench.collision import BoxCollider, rotations
from simbench.metrics.base import NO_VIOLATION


def sweep_contacts(
    collider: BoxCollider,
    num_proposals: int,
    g: np.ndarray,
    step: np.ndarray,
    agent: np.ndarray,
    ego_center: np.ndarray,
    ego_heading: np.ndarray,
    ego_size: tuple[float, float],
    agent_center: np.ndarray,
    agent_heading: np.ndarray,
    agent_objects: tuple[list, np.ndarray],
    infraction: np.ndarray,
    penalty: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Value ``(G,)`` (1 without infractions, else the minimum ``penalty``) and the first infraction step ``(G,)``.

    Candidates ``(K,)`` must be sorted by proposal ``g`` then by the order in which NAVSIM visits
    them; ``step`` is the state index reported as first violation. Boxes are given per candidate
    (ego: centre, heading; agent: centre, heading); ``agent_objects`` is (FCL objects, the object
    index of every agent), as :meth:`BoxCollider.objects_for_sizes` returns.
    """
    value = np.ones(num_proposals)
    first = np.full(num_proposals, NO_VIOLATION, dtype=np.int64)
    if len(g) == 0:
        return value, first
    floor = penalty.min()
    objects, which = agent_objects[0], agent_objects[1][agent].tolist()
    ego = collider._object(0, float(ego_size[0]), float(ego_size[1]))
    r_ego, r_agent = rotations(ego_heading), rotations(agent_heading)
    t_ego = np.column_stack([ego_center, np.zeros(len(g))])
    t_agent = np.column_stack([agent_center, np.zeros(len(g))])
    request = collider._request
    g_list, agent_list, step_list = g.tolist(), agent.tolist(), step.tolist()
    infraction_list, penalty_list = infraction.tolist(), penalty.tolist()
    ignored: set[tuple[int, int]] = set()
    decided = [False] * num_proposals
    for k in range(len(g_list)):
        gk = g_list[k]
        if decided[gk] or (gk, agent_list[k]) in ignored:
            continue
        ego.setRotation(r_ego[k])
        ego.setTranslation(t_ego[k])
        ob = objects[which[k]]
        ob.setRotation(r_agent[k])
        ob.setTranslation(t_agent[k])
        if fcl.collide(ego, ob, request, fcl.CollisionResult()) == 0:
            continue
        if infraction_list[k]:
            if penalty_list[k] < value[gk]:
                value[gk] = penalty_list[k]
            if first[gk] == NO_VIOLATION:
                first[gk] = step_list[k]
            decided[gk] = value[gk] <= floor
        else:
            ignored.add((gk, agent_list[k]))
    return value, first
