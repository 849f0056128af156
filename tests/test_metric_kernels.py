"""The compiled kernels give bit-identical results to the numpy formulations they replaced."""

from __future__ import annotations

import dataclasses

import numpy as np
from test_api import _busy_scene, _plans

from simbench.geometry import box_corners, to_world, unwrap_angles, wrap_angle
from simbench.metrics.lane import LANE_KEEPING_LIMIT, LANE_KEEPING_STEPS, lane_keeping
from simbench.metrics.map_compliance import DDC_COMPLIANT, DDC_HORIZON, DDC_VIOLATION, driving_direction_compliance
from simbench.metrics.rollout import EgoRollout
from simbench.scene.index import SceneIndex
from simbench.scoring import _simulate
from simbench.states import rear_axle_to_center
from simbench.trajectory import Trajectory, resample_plan


def _resample_numpy(trajectory: Trajectory, ego_pose: np.ndarray, num_states: int = 41, step: float = 0.1) -> np.ndarray:
    world = to_world(trajectory.poses, ego_pose)
    first = np.broadcast_to(ego_pose, (len(world), 1, 3))
    if trajectory.start is not None:
        first = to_world(trajectory.start, ego_pose)[:, None]
    knots = np.concatenate([first, world], axis=1)
    knots[..., 2] = unwrap_angles(knots[..., 2], axis=-1)
    t = np.minimum(np.arange(num_states) * step, trajectory.duration)
    position = t / trajectory.interval
    lower = np.minimum(np.floor(position + 1e-9).astype(np.int64), knots.shape[1] - 2)
    frac = (position - lower)[None, :, None]
    out = knots[:, lower] * (1.0 - frac) + knots[:, lower + 1] * frac
    out[..., 2] = wrap_angle(out[..., 2])
    return out


def test_resample_plan_matches_numpy():
    rng = np.random.default_rng(0)
    poses = np.cumsum(rng.normal(0.0, 2.0, (50, 8, 3)), axis=1)
    poses[..., 2] = rng.uniform(-7, 7, (50, 8))  # headings far past +-pi
    ego = np.array([12.0, -3.0, 3.1])
    for interval, k in ((0.5, 8), (0.3, 8), (1.0, 3)):
        plan = Trajectory(poses[:, :k], interval)
        assert np.array_equal(resample_plan(plan, ego), _resample_numpy(plan, ego))
    start = Trajectory(poses, 0.5, start=rng.normal(0.0, 1.0, (50, 3)))
    assert np.array_equal(resample_plan(start, ego), _resample_numpy(start, ego))


def _rollout():
    index = SceneIndex.build(_busy_scene())
    return EgoRollout.build(_simulate(index, [Trajectory(_plans())]), index), index


def test_box_geometry_matches_numpy():
    r, index = _rollout()
    vehicle = index.scene.ego.vehicle
    center = rear_axle_to_center(r.states[..., :3], vehicle)
    assert np.array_equal(r.center, center)
    assert np.array_equal(r.corners, box_corners(center[..., :2], center[..., 2], vehicle.length, vehicle.width))
    assert np.array_equal(r.speed, np.hypot(r.states[..., 3], r.states[..., 4]))


def test_lane_keeping_and_ddc_match_numpy():
    r, index = _rollout()
    _, distance = index.centerline.project(r.center[..., :2])
    skipped = r.center_in_intersection
    off, reset = (distance > LANE_KEEPING_LIMIT) & ~skipped, (distance <= LANE_KEEPING_LIMIT) & ~skipped
    count = np.cumsum(off, axis=1)
    t = np.arange(off.shape[1])
    last_reset = np.maximum.accumulate(np.where(reset, t, -1), axis=1)
    at_reset = np.where(last_reset >= 0, np.take_along_axis(count, np.maximum(last_reset, 0), axis=1), 0)
    violated = count - at_reset >= LANE_KEEPING_STEPS
    lk = lane_keeping(r, index)
    assert np.array_equal(lk.value, np.where(violated.any(1), 0.0, 1.0))
    assert np.array_equal(lk.first_step, np.where(violated.any(1), np.argmax(violated, 1), -1))
    assert 0 < lk.value.mean() < 1  # both outcomes occur
    for skip in (False, True):
        travel = np.zeros(r.center.shape[:2])
        travel[:, 1:] = np.linalg.norm(np.diff(r.center[..., :2], axis=1), axis=-1)
        travel = np.where(r.oncoming & ~(r.center_in_intersection if skip else False), travel, 0.0)
        cumulative = np.concatenate([np.zeros((len(travel), 1)), np.cumsum(travel, axis=1)], axis=1)
        window = cumulative[:, t + 1] - cumulative[:, np.maximum(t - DDC_HORIZON, 0)]
        worst = window.max(axis=1)
        value = np.where(worst < DDC_COMPLIANT, 1.0, np.where(worst < DDC_VIOLATION, 0.5, 0.0))
        ddc = driving_direction_compliance(r, skip)
        assert np.array_equal(ddc.value, value)
        assert np.array_equal(ddc.first_step, np.where(value < 1.0, np.argmax(window >= DDC_COMPLIANT, axis=1), -1))
        assert 0 < ddc.value.mean() < 1


def test_ego_areas_in_one_call_match_one_query_each():
    # EgoRollout.build's map tests, the intersection test and the centreline projection in one compiled call, against
    # each as its own query (the indexes' public methods), on a busy scene, the representative scenes (dense
    # centrelines, detailed polygons) and a scene whose indexes are empty.
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import legacy_scoring
    from scenes import curved_scene, road_plans

    from simbench.metrics import rollout as rollout_module
    from simbench.scene.polygon_index import PolygonIndex
    from simbench.scene.record import Ragged

    cases = [(_busy_scene(), Trajectory(_plans()))]
    for seed in (0, 1):
        scene = curved_scene(num_agents=10, seed=seed)
        cases.append((scene, road_plans(scene, 24, seed=seed)))
    indexes = [SceneIndex.build(scene) for scene, _ in cases]
    nothing = PolygonIndex.build(Ragged.from_rows([]))
    indexes.append(dataclasses.replace(indexes[0], drivable=nothing, lanes=nothing, intersections=nothing))
    cases.append(cases[0])
    seen = np.zeros(3, bool)
    for (_, plans), index in zip(cases, indexes):
        r = EgoRollout.build(_simulate(index, [plans]), index)
        for intersections in (False, True):
            for projection in (False, True):
                for _ in range(5):  # past the polygon indexes' raster build (their 4th query)
                    got = rollout_module.ego_areas(index, r.corners, r.center, intersections, projection)
                    want = legacy_scoring.ego_areas(index, r.corners, r.center, intersections, projection)
                    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        seen |= got[0].reshape(3, -1).any(axis=1) & ~got[0].reshape(3, -1).all(axis=1)
        fused = EgoRollout.build(r.states, index, intersections=True, projection=True)
        assert np.array_equal(fused.non_drivable, r.non_drivable) and np.array_equal(fused.oncoming, r.oncoming)
        assert np.array_equal(fused.center_in_intersection, r.center_in_intersection)
        assert np.array_equal(np.stack(fused.centerline_projection), np.stack(r.centerline_projection))
    assert seen.all()  # every flag both set and clear somewhere


def test_state_metrics_computed_in_the_build_match_each_metric_alone():
    # EgoRollout.build's state_metrics (DAC, DDC with and without the intersection skip, LK, TLC's candidates in the
    # rollout's own compiled call) against each metric computing its own answer from a rollout built without them.
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from scenes import curved_scene, road_plans

    from simbench.metrics import METRICS
    from simbench.metrics.rollout import STATE_METRICS
    from simbench.presets import preset

    cases = [(_busy_scene(), Trajectory(_plans()))]
    for seed in range(4):
        scene = curved_scene(num_agents=10, seed=seed)
        cases.append((scene, road_plans(scene, 24, seed=seed)))
    failed = dict.fromkeys(STATE_METRICS, 0)
    for scene, plans in cases:
        index = SceneIndex.build(scene)
        states = _simulate(index, [plans])
        for p in (preset("navsim-v1.1"), preset("navsim-v2.2")):
            names = frozenset(p.metric_names) & STATE_METRICS
            lk = "lk" in p.metric_names
            kwargs = dict(intersections=lk or p.ddc_skip_intersections, projection=lk)
            alone = EgoRollout.build(states, index, **kwargs)
            fused = EgoRollout.build(states, index, **kwargs, state_metrics=names,
                                     ddc_skip_intersections=p.ddc_skip_intersections)
            assert "dac" in fused._lazy and ("ddc", p.ddc_skip_intersections) in fused._lazy
            assert ("lk" in fused._lazy) == lk
            for name in names:
                want, got = METRICS[name](alone, index, p), METRICS[name](fused, index, p)
                assert np.array_equal(got.value, want.value) and np.array_equal(got.first_step, want.first_step), name
                failed[name] += int((want.value < 1).sum())
    assert all(failed.values()), failed  # every metric fails some plan: the comparisons are not all of ones
