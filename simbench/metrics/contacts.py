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

from simbench.metrics.base import NO_VIOLATION
from simbench.scene.index import SceneIndex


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
    """
    value = [1.0] * num_proposals
    first = [NO_VIOLATION] * num_proposals
    count = len(g)
    if count == 0:
        return np.array(value), np.array(first, dtype=np.int64)
    ego, request, (rotation, translation) = index.fcl_ego
    posed_agent = index.posed_agent
    g_list, agent_list, step_list, frame_list = g.tolist(), agent.tolist(), step.tolist(), frame.tolist()
    infraction_list, penalty_list = infraction.tolist(), penalty.tolist()
    decided = None  # decide's answers, asked once for all undecided candidates when a confirmed contact needs one
    floor = min(penalty_list)
    ends = (np.flatnonzero(g[1:] != g[:-1]) + 1).tolist() + [count]  # each run: one proposal's candidates
    done = -1  # a proposal whose result nothing later can change
    begin = 0
    for end in ends:
        run, begin = range(begin, end), end
        gk = g_list[run.start]
        if gk == done:
            continue
        ignored: set[int] = set()
        for k in run:
            nk = agent_list[k]
            if nk in ignored:
                continue
            _pose(ego, rotation, translation, ego_cos[k], ego_sin[k], ego_xy[k, 0], ego_xy[k, 1])
            if fcl.collide(ego, posed_agent(nk, frame_list[k]), request, fcl.CollisionResult()) == 0:
                continue
            # Either way this agent is done for this proposal: a contact that is no infraction puts it on the ignore
            # list, and after an infraction its later ones cannot change the result (a penalty is the agent's own,
            # the first step is set).
            ignored.add(nk)
            if not infraction_list[k]:
                if undecided is None or not undecided[k]:
                    continue
                if decided is None:  # one batched area test, not one per contact (each call costs ~10 us)
                    asked = np.flatnonzero(undecided)
                    decided = dict(zip(asked.tolist(), decide(asked).tolist()))
                if not decided[k]:
                    continue
            value[gk] = min(value[gk], penalty_list[k])
            if first[gk] == NO_VIOLATION:
                first[gk] = step_list[k]
            if value[gk] <= floor:
                done = gk
                break
    return np.array(value), np.array(first, dtype=np.int64)


def _pose(obj: fcl.CollisionObject, rotation: np.ndarray, translation: np.ndarray, c, s, x, y) -> None:
    """Pose ``obj`` at (x, y) with the z-rotation of cosine ``c`` and sine ``s`` (as ``collision.rotations``
    builds it), through the buffers ``rotation`` (3, 3) and ``translation`` (3,)."""
    rotation[0, 0], rotation[0, 1], rotation[1, 0], rotation[1, 1] = c, -s, s, c
    translation[0], translation[1] = x, y
    obj.setRotation(rotation)
    obj.setTranslation(translation)
