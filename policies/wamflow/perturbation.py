"""Synthesized perturbations: expert scenes with the ego moved off its logged state, labelled with a recovery.

Imitation from expert states alone never shows the model a state the expert did not drive into, so in closed loop
its small errors compound: a plan 0.3 m off the lane centre is read as the start of a lane change and continued,
a speed 2 m/s too high ahead of a standing car is kept. ChauffeurNet (Bansal et al. 2018, §4.2) perturbs the
current pose of logged examples and fits a smooth trajectory from there back to the logged future; this module
does the same for a scene:

- the ego is shifted sideways by ``dy`` [m], turned by ``dh`` [rad] and its speed scaled by ``c``
  (:func:`simbench.perturbed_scene`: the past moves rigidly with it and the raster is drawn from the
  new pose);
- the label converges to the human future: the lateral offset decays along a cubic Hermite curve that starts with
  the offset and the sideways speed the heading error gives (``v0 sin dh``) and reaches 0 with zero slope after
  RECOVERY s; the excess speed ``(c - 1) v0`` decays by a smoothstep over SPEED_RECOVERY s, which moves the ego
  along the human path by its integral (never backwards).

Draws are uniform in [-max, max] per component, from (seed, scene id, copy) alone, so a copy is the same in
every run and process.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import numpy as np

from simbench import Scene, Trajectory, perturbed_scene, to_local

HORIZON_INTERVAL = 0.5  # [s] between the human future's poses


@dataclass(frozen=True, slots=True)
class Perturbations:
    """``copies`` perturbed copies of every scene, each with ``|dy| <= lateral`` [m], ``|dh| <= heading`` [rad],
    ``|c - 1| <= speed``; offsets recover over ``recovery`` [s], the speed over ``speed_recovery`` [s]."""

    copies: int = 1
    lateral: float = 1.0
    heading: float = 0.12
    speed: float = 0.3
    recovery: float = 3.0
    speed_recovery: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("lateral", "heading", "speed"):
            if not 0.0 <= getattr(self, name) < (1.0 if name == "speed" else np.inf):
                raise ValueError(f"Perturbations.{name}: expected a finite value >= 0{' and < 1' if name == 'speed' else ''}, "
                                 f"got {getattr(self, name)}")
        for name in ("recovery", "speed_recovery"):
            if not 0.0 < getattr(self, name) < np.inf:
                raise ValueError(f"Perturbations.{name}: expected a positive number of seconds, got {getattr(self, name)}")
        if self.copies < 1:
            raise ValueError(f"Perturbations.copies: expected at least 1, got {self.copies}")

    def draw(self, scene_id: str, copy: int) -> tuple[float, float, float]:
        """(dy [m], dh [rad], speed factor c) of copy ``copy`` of scene ``scene_id``."""
        digest = hashlib.sha256(f"{self.seed}:{scene_id}:{copy}".encode()).digest()
        u = np.frombuffer(digest[:24], dtype="<u8") / 2.0**64  # three uniforms in [0, 1)
        dy, dh, dc = (2.0 * u - 1.0) * np.array([self.lateral, self.heading, self.speed])
        return float(dy), float(dh), float(1.0 + dc)


def perturbed_copy(scene: Scene, copy: int, config: Perturbations) -> Scene:
    """Copy ``copy`` of ``scene``: the ego perturbed (see the module docstring), ``human`` the recovery to the logged
    future in the new ego frame, no reference. The scene id gets ``~p<copy>``."""
    if scene.human is None:
        raise ValueError(f"scene {scene.meta.scene_id!r}: no human future to recover to")
    dy, dh, c = config.draw(scene.meta.scene_id, copy)
    moved = perturbed_scene(scene, (0.0, dy, dh, c), copy)
    speed = float(scene.ego.velocity[0])
    recovery = recovery_path(scene.human.poses[0, :, :2], scene.human.interval, speed, dy, dh, c, config)
    local = to_local(np.column_stack([recovery, np.zeros(len(recovery))]), np.array([0.0, dy, dh]))
    human = Trajectory(local[None], scene.human.interval)
    meta = dataclasses.replace(moved.meta, scene_id=f"{scene.meta.scene_id}~p{copy}")
    return dataclasses.replace(moved, meta=meta, human=human)


def recovery_path(future: np.ndarray, interval: float, speed: float, dy: float, dh: float, c: float,
                  config: Perturbations) -> np.ndarray:
    """(K, 2) positions, in the *original* ego frame, from the perturbed start (0, dy) heading dh back onto
    ``future`` (K, 2) (poses ``interval`` s apart, the first at ``interval``)."""
    t = interval * np.arange(1, len(future) + 1)
    path = np.vstack([[0.0, 0.0], future])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    shift = (c - 1.0) * speed * _smoothstep_integral(t, config.speed_recovery)
    along = np.maximum.accumulate(np.maximum(arc[1:] + shift, 0.0))
    base = _along(path, arc, along)
    x = np.minimum(t / config.recovery, 1.0)
    h00, h10 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x  # cubic Hermite: value dy, slope v0 sin(dh), then 0, 0
    lateral = h00 * dy + h10 * config.recovery * c * speed * np.sin(dh)
    return base + np.column_stack([np.zeros_like(lateral), lateral])


def _smoothstep_integral(t: np.ndarray, duration: float) -> np.ndarray:
    """integral_0^t (1 - smoothstep(u / duration)) du: the distance an excess speed of 1 m/s adds while it decays."""
    x = np.minimum(t / duration, 1.0)
    return duration * (x - x**3 + 0.5 * x**4)


def _along(path: np.ndarray, arc: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` along ``path`` (P, 2) with cumulative ``arc``; past its end, straight on along its
    last moving direction (+x for a path that never moves). Not ``simbench.polyline_poses``: that clips at the end,
    and a stopped future's repeated points give its last segments no direction."""
    out = np.column_stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])])
    moving = np.flatnonzero(np.diff(arc) > 1e-6)
    if len(moving):
        d = path[moving[-1] + 1] - path[moving[-1]]
        direction = d / np.hypot(*d)
    else:
        direction = np.array([1.0, 0.0])
    beyond = np.maximum(s - arc[-1], 0.0)
    return out + beyond[:, None] * direction


__all__ = ["Perturbations", "perturbed_copy", "recovery_path"]
