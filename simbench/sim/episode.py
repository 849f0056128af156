"""The closed loop: replan every ``replan_interval``, track at 0.1 s, step SUMO; and the episode log it leaves.

Between two SUMO steps everything is pure: the plan is simulated by the same tracker the scorer
uses, and the ego is placed at the tracker's next state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from simbench.geometry import PolylineIndex, polyline_project, unwrap_angles
from simbench.policy import Policy, ScenarioInfo, drives_in_sumo
from simbench.scene.observation import Observation, make_observation
from simbench.scene.record import HISTORY_FRAMES, AgentTracks, EgoHistory, EgoState, Lanes, MapGeometry, RedLights
from simbench.sim.sumo_build import BuiltScenario
from simbench.sim.sumo_world import SumoWorld
from simbench.states import PACIFICA, STEP, rear_axle_to_center
from simbench.states import StateIndex as S
from simbench.tracking import Tracker
from simbench.trajectory import Trajectory

OFF_MAP_DISTANCE = 20.0  # [m] from every lane centreline: the episode ends
YAW_WINDOW = 5  # samples: the Savitzky-Golay window of the expert's yaw rate, as comfort's yaw checks (0.5 s)


@dataclass(frozen=True, slots=True)
class PlanRecord:
    step: int  # episode step at which the plan was made
    poses: np.ndarray  # (K, 3) rear axle, ego frame at that step
    interval: float
    states: np.ndarray  # (41, 11) the tracker's simulation of the plan from that step


@dataclass(frozen=True, slots=True)
class EpisodeLog:
    """One executed episode: ego states ``(T, 11)`` at 0.1 s, the other agents and lights over the same frames."""

    scenario_id: str
    family: str
    seed: int
    policy: str
    ego_states: np.ndarray
    agents: AgentTracks
    red_lights: RedLights
    map: MapGeometry
    plans: tuple[PlanRecord, ...]
    collisions: tuple[dict, ...]
    termination: str  # "goal", "duration" or "off_map"
    replan_steps: int
    commands: np.ndarray  # (T,) int8 NavigationCommand per step

    @property
    def duration(self) -> float:
        return (len(self.ego_states) - 1) * STEP

    def route_progress(self) -> float:
        """Box-centre progress [m] along the route centreline over the episode."""
        center = rear_axle_to_center(self.ego_states[[0, -1], :3], PACIFICA)
        arc, _ = polyline_project(center[:, :2], self.map.centerline)
        return float(max(arc[1] - arc[0], 0.0))


def run_episode(built: BuiltScenario, policy: Policy, tracker: Tracker | None = None, policy_seed: int = 0) -> EpisodeLog:
    """Drive ``policy`` through ``built`` until the goal, the duration or the ego leaving the map."""
    spec = built.spec
    tracker = tracker or Tracker()
    expert = drives_in_sumo(policy)
    steps_per_plan = max(int(round(spec.replan_interval / STEP)), 1)
    total = int(round(spec.duration / STEP))
    policy.reset(ScenarioInfo(spec.scenario_id, spec.family, spec.seed, spec.replan_interval, policy_seed))
    plans: list[PlanRecord] = []
    ego_states, commands = [], []
    termination = "duration"
    with SumoWorld(built, expert=expert) as world:
        goal = _goal_progress(world)
        off_map = OffMapCheck(world.map.geometry.lanes)
        ego_states.append(world.ego_state)
        commands.append(int(world.navigation_command()))
        cursor, states = 0, None
        for step in range(total):
            if expert:
                world.step()
            else:
                if step % steps_per_plan == 0:
                    plan = _checked(policy.plan(observe(world, ego_states)), policy)
                    states = tracker.simulate_plan(plan, world.ego_state)[0]
                    plans.append(PlanRecord(step, plan.poses[0], plan.interval, states))
                    cursor = 1
                world.step(states[min(cursor, len(states) - 1)])
                cursor += 1
            ego_states.append(world.ego_state)
            commands.append(int(world.navigation_command()))
            if world.ego_route_progress() >= goal:
                termination = "goal"
                break
            if off_map(world.ego_state[:2]):
                termination = "off_map"
                break
        recorder = world.recorder
        ego = np.stack(ego_states)
        return EpisodeLog(
            scenario_id=spec.scenario_id,
            family=spec.family,
            seed=spec.seed,
            policy=getattr(policy, "name", type(policy).__name__),
            ego_states=with_smoothed_yaw(ego) if expert else ego,
            agents=recorder.agent_tracks(),
            red_lights=recorder.red_lights(world.red_light_ids, world.red_light_polygons),
            map=world.map.geometry,
            plans=tuple(plans),
            collisions=tuple(world.collisions),
            termination=termination,
            replan_steps=steps_per_plan,
            commands=np.array(commands, dtype=np.int8),
        )


def with_smoothed_yaw(states: np.ndarray) -> np.ndarray:
    """The expert's states ``(T, 11)`` with yaw rate, yaw acceleration and steering angle from its heading smoothed
    (Savitzky-Golay, YAW_WINDOW samples, quadratic, scipy's 'interp' ends), not finite differences; a cubic's second
    derivative at the ends of an episode is as spiky as the differences were.

    SUMO turns a car by the segments of its lane shape, so step-to-step differences of its heading make the yaw
    acceleration jump by 2-4 rad/s^2 at every vertex and at the first step; v2.2's comfort adds 1.46 m times it to
    the longitudinal acceleration, where it fails the 2.4 m/s^2 bound on a gentle curve. The heading, which the
    yaw checks read, is unchanged; a tracked ego's rates come from its bicycle model and are left as they are."""
    out = states.copy()
    if len(states) < YAW_WINDOW:
        return out
    heading = unwrap_angles(states[:, S.HEADING])
    out[:, S.ANGULAR_VELOCITY] = savgol_filter(heading, YAW_WINDOW, 2, deriv=1, delta=STEP, mode="interp")
    out[:, S.ANGULAR_ACCELERATION] = savgol_filter(heading, YAW_WINDOW, 2, deriv=2, delta=STEP, mode="interp")
    speed = states[:, S.VELOCITY_X]
    moving = speed > 0.1
    out[:, S.STEERING_ANGLE] = 0.0
    out[moving, S.STEERING_ANGLE] = np.arctan(PACIFICA.wheel_base * out[moving, S.ANGULAR_VELOCITY] / speed[moving])
    return out


def _checked(plan, policy) -> Trajectory:
    if not isinstance(plan, Trajectory):
        raise TypeError(
            f"policy {getattr(policy, 'name', policy)!r}: plan() returned {type(plan).__name__}, expected a simbench Trajectory"
        )
    if plan.num_trajectories != 1:
        raise ValueError(
            f"policy {getattr(policy, 'name', policy)!r}: plan() returned {plan.num_trajectories} trajectories, expected 1"
        )
    return plan


def _goal_progress(world: SumoWorld) -> float:
    spec = world.spec
    total = float(np.sum(np.linalg.norm(np.diff(world.map.geometry.centerline, axis=0), axis=1)))
    if spec.ego.goal is None:
        return total - 5.0  # stop short of the dead end at the last edge's end
    last_lane = world.map.geometry.lanes.centerlines[int(world.map.geometry.route[-1])]
    last_length = float(np.sum(np.linalg.norm(np.diff(last_lane, axis=0), axis=1)))
    return total - last_length + spec.ego.goal


class OffMapCheck:
    """Whether a point is farther than OFF_MAP_DISTANCE from every lane centreline of ``lanes`` (the episode's end).

    The ego stays near one lane for many steps, so the lane found nearest last time is measured first: within the
    distance by a margin far above rounding, the answer of the test against every lane is known (False); else every
    lane is measured, as before (on a city map that was a pass over 20 000 points at every step)."""

    def __init__(self, lanes: Lanes) -> None:
        self.centerlines = lanes.centerlines
        self._near: PolylineIndex | None = None  # the centreline found nearest at the last full test

    def __call__(self, point: np.ndarray) -> bool:
        """``point`` ``(2,)``: world frame [m]."""
        if self._near is not None and float(self._near.project(point)[1]) < OFF_MAP_DISTANCE - 1e-3:
            return False
        distances = self.centerlines.distances(point)
        nearest = int(np.argmin(distances))
        self._near = PolylineIndex.build(self.centerlines[nearest]) if np.isfinite(distances[nearest]) else None
        return bool(distances[nearest] > OFF_MAP_DISTANCE)


def observe(world: SumoWorld, ego_states: list[np.ndarray]) -> Observation:
    """The policy's view of the world now (see :class:`~simbench.scene.observation.Observation`)."""
    k = len(world.recorder.frames)
    start = max(k - HISTORY_FRAMES, 0)
    agents = world.recorder.agent_tracks(start, k)
    ego = world.ego_state
    past = np.stack(ego_states[-HISTORY_FRAMES:])
    red = world.recorder.red_lights(world.red_light_ids, world.red_light_polygons, k - 1, k)
    history = EgoHistory((np.arange(len(past)) - (len(past) - 1)) * STEP, past)
    return make_observation(
        world.spec.scenario_id,
        world.time,
        EgoState.from_state(ego, PACIFICA),
        history,
        world.navigation_command(),
        agents,
        world.map.geometry,
        red,
    )


__all__ = ["EpisodeLog", "PlanRecord", "observe", "run_episode"]
