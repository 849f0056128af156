"""Policies and helpers the closed-loop tests run in worker processes (importable by module path)."""

from __future__ import annotations

import hashlib
import os
import signal

import numpy as np

from simbench.policy import ScenarioInfo
from simbench.scene.observation import Observation
from simbench.trajectory import Trajectory


class StopPolicy:
    """Brakes at ``decel`` m/s^2 to a standstill, straight ahead."""

    name = "stop_for_tests"
    version = "1"
    decel = 3.0

    def reset(self, scenario: ScenarioInfo) -> None:
        pass

    def plan(self, observation: Observation) -> Trajectory:
        v0 = float(observation.ego.velocity[0])
        t = np.arange(1, 9) * 0.5
        t_stop = v0 / self.decel
        tt = np.minimum(t, t_stop)
        x = v0 * tt - 0.5 * self.decel * tt**2
        return Trajectory(np.stack([x, np.zeros(8), np.zeros(8)], axis=-1))


class KillOnParked:
    """Constant velocity, except that the worker process is killed in the ``parked_ahead`` family."""

    name = "kill_for_tests"
    version = "1"

    def reset(self, scenario: ScenarioInfo) -> None:
        if scenario.family == "parked_ahead":
            os.kill(os.getpid(), signal.SIGKILL)

    def plan(self, observation: Observation) -> Trajectory:
        from policies.constant_velocity import ConstantVelocity

        return ConstantVelocity().plan(observation)


def episode_fingerprint(scenario_id: str, policy: str) -> tuple[str, dict]:
    """A hash of the executed ego states and agent tracks, and the scores, of one episode (run in a worker)."""
    from simbench.policy import make_policy
    from simbench.sim.episode import run_episode
    from simbench.sim.episode_scoring import score_episode
    from simbench.sim.suites import load_scenario
    from simbench.sim.sumo_build import build

    spec, folder = load_scenario(scenario_id)
    log = run_episode(build(spec, folder), make_policy(policy))
    digest = hashlib.sha256(log.ego_states.tobytes() + log.agents.center.tobytes() + log.agents.valid.tobytes()).hexdigest()
    return digest, score_episode(log, reference_progress=100.0)["scores"]
