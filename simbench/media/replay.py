"""Rerun recordings (``.rrd``) of executed episodes: map, boxes, plans, lights, metrics and events over time.

Entities (all positions in metres relative to the ego's start, z up; rerun stores float32, so a
local frame keeps centimetres):

- ``world/road`` (mesh), ``world/lanes`` (lane outlines), ``world/route`` (the route centreline): static;
- ``world/ego`` (a transform per frame: the rear axle) with ``world/ego/box``; ``world/path`` the executed path;
- ``world/agents``: every valid agent's box per frame, labelled with its id and speed;
- ``world/plan``: at each replan, the planned poses and the tracker's simulation of them;
- ``world/futures/<name>``: for eval scenes, the human and PDM-Closed futures (static);
- ``world/lights``: on-route signalised connectors, red or green per frame;
- ``metrics/<name>``: each run-level sub-metric as the episode goes (1 until the step it dropped),
  ``metrics/ep`` the progress so far over the reference's, ``metrics/plan_pdms`` / ``plan_epdms`` per plan;
- ``ego/speed``, ``ego/acceleration``; ``events`` (text log), ``summary`` (the scores, markdown).

Timelines: ``sim_time`` (seconds since the episode start) and ``frame`` (0.1 s steps). rerun is
imported here only, and this module only when a replay is written, so runs that record nothing never
load it.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from simbench.geometry import polyline_project, to_world
from simbench.media.events import Event, episode_events
from simbench.media.palette import AGENT_COLORS, EGO, FUTURE_COLORS, GREEN_LIGHT, LANE_EDGE, PATH, PLAN, RED_LIGHT, ROUTE, TRACKED
from simbench.media.road_mesh import road_surface
from simbench.presets import preset as get_preset
from simbench.records import METRIC_ORDER
from simbench.scene.record import AgentType
from simbench.sim.episode import EpisodeLog
from simbench.sim.episode_scoring import PLAN_PRESETS, PROGRESS_THRESHOLD, EpisodeMetrics, episode_metrics
from simbench.states import PACIFICA, STEP, StateIndex, rear_axle_to_center
from simbench.util.atomic_files import atomic_path

APPLICATION_ID = "simbench"
CLASSES = [(int(kind), kind.name.lower(), color) for kind, color in AGENT_COLORS.items()] + [(10, "ego", EGO)]
BOX_HEIGHT = {AgentType.VEHICLE: 1.6, AgentType.PEDESTRIAN: 1.8, AgentType.BICYCLE: 1.6, AgentType.STATIC: 1.0}
EGO_HEIGHT = 1.7  # [m]


def yaw_quaternions(heading: np.ndarray) -> np.ndarray:
    """Rotations about +z as rerun's (x, y, z, w) quaternions, ``(K, 4)`` from headings ``(K,)`` [rad]."""
    half = np.asarray(heading, dtype=np.float64) / 2
    return np.column_stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)])


def write_replay(log: EpisodeLog, result: dict, path: Path, metrics: EpisodeMetrics | None = None,
                 paths: dict[str, np.ndarray] | None = None, events: list[Event] | None = None) -> Path:
    """Write ``log`` (scored as ``result``, :func:`score_episode`'s dict) to ``path`` as an ``.rrd``; returns ``path``.

    ``metrics`` and ``events``: :func:`episode_metrics` and :func:`episode_events` of ``log`` when the
    caller has them. ``paths``: other futures to draw beside the plan (name -> world-frame points
    ``(K, 2)``), as ``world/futures/<name>``: an eval scene's human and PDM-Closed plans.
    """
    metrics = metrics or episode_metrics(log)
    events = episode_events(log, metrics) if events is None else events
    # A fresh recording id per file: two runs' replays of one scenario opened together stay two recordings.
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{log.scenario_id}-{log.policy}-{uuid.uuid4().hex[:8]}")
    with atomic_path(path) as tmp:
        rec.save(tmp, default_blueprint=blueprint())
        try:
            rec.set_log_time_enabled(False)
            origin = np.round(log.ego_states[0, :2])
            frames = np.arange(len(log.ego_states))
            _log_map(rec, log, origin)
            for k, (name, points) in enumerate((paths or {}).items()):
                rec.log(
                    f"world/futures/{name}",
                    rr.LineStrips3D(
                        [_xyz(points, origin, 0.1)], colors=[FUTURE_COLORS[k % len(FUTURE_COLORS)]], radii=0.12, labels=[name]
                    ),
                    static=True,
                )
            _log_ego(rec, log, origin, frames)
            _log_agents(rec, log, origin)
            _log_plans(rec, log, origin)
            _log_lights(rec, log, origin)
            _log_metrics(rec, log, result, metrics, frames)
            _log_events(rec, events)
            rec.log("summary", rr.TextDocument(summary_markdown(log, result), media_type=rr.MediaType.MARKDOWN), static=True)
        finally:
            rec.disconnect()  # flushes and closes the file, also when logging failed
    return path


def blueprint():
    """Top view following the ego (north up) on the left; the metric plots, ego plots, event log and summary on the right."""
    # Looking down from 80 m, a little south of the ego so that north is up (as in the failure pictures).
    eye = rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=[0.0, -12.0, 80.0],
        look_target=[0.0, 0.0, 0.0],
        eye_up=[0.0, 0.0, 1.0],
        tracking_entity="/world/ego",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="top view (follows the ego)", eye_controls=eye, background=[24, 26, 30]),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/metrics", name="sub-metrics"),
                rrb.TimeSeriesView(origin="/ego", name="ego speed [m/s] and acceleration [m/s²]"),
                rrb.TextLogView(origin="/events", name="events"),
                rrb.TextDocumentView(origin="/summary", name="scores"),
                row_shares=[3, 2, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _times(rr, steps: np.ndarray) -> list:
    steps = np.asarray(steps, dtype=np.int64)
    return [rr.TimeColumn("frame", sequence=steps), rr.TimeColumn("sim_time", duration=steps * STEP)]


def _xyz(points: np.ndarray, origin: np.ndarray, z: float = 0.0) -> np.ndarray:
    out = np.full((len(points), 3), z)
    out[:, :2] = points[:, :2] - origin
    return out


def _log_map(rec, log: EpisodeLog, origin: np.ndarray) -> None:
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world", rr.AnnotationContext(CLASSES), static=True)
    mesh = road_surface(log.map)
    rec.log(
        "world/road",
        rr.Mesh3D(
            vertex_positions=_xyz(mesh.vertices, origin, -0.02),
            triangle_indices=mesh.faces,
            vertex_normals=mesh.vertex_normals,
            albedo_factor=[70, 72, 78],
        ),
        static=True,
    )
    lanes = log.map.lanes
    outlines = [
        _xyz(np.vstack([lanes.polygons[i], lanes.polygons[i][:1]]), origin)
        for i in range(len(lanes.ids))
        if not lanes.is_connector[i]
    ]
    rec.log("world/lanes", rr.LineStrips3D(outlines, colors=[LANE_EDGE], radii=0.05), static=True)
    rec.log("world/route", rr.LineStrips3D([_xyz(log.map.centerline, origin, 0.01)], colors=[ROUTE], radii=0.08), static=True)


def _log_ego(rec, log: EpisodeLog, origin: np.ndarray, frames: np.ndarray) -> None:
    states = log.ego_states
    rec.send_columns(
        "world/ego",
        indexes=_times(rr, frames),
        columns=rr.Transform3D.columns(
            translation=_xyz(states, origin), quaternion=yaw_quaternions(states[:, StateIndex.HEADING])
        ),
    )
    v = PACIFICA
    rec.log(
        "world/ego/box",
        rr.Boxes3D(
            centers=[[v.rear_axle_to_center, 0.0, EGO_HEIGHT / 2]],
            half_sizes=[[v.length / 2, v.width / 2, EGO_HEIGHT / 2]],
            class_ids=[10],
            labels=[f"ego ({log.policy})"],
            fill_mode="solid",
        ),
        static=True,
    )
    rec.log("world/path", rr.LineStrips3D([_xyz(states, origin, 0.05)], colors=[PATH], radii=0.1), static=True)
    speed = np.hypot(states[:, StateIndex.VELOCITY_X], states[:, StateIndex.VELOCITY_Y])
    rec.send_columns("ego/speed", indexes=_times(rr, frames), columns=rr.Scalars.columns(scalars=speed))
    rec.send_columns(
        "ego/acceleration", indexes=_times(rr, frames), columns=rr.Scalars.columns(scalars=states[:, StateIndex.ACCELERATION_X])
    )


def _log_agents(rec, log: EpisodeLog, origin: np.ndarray) -> None:
    a = log.agents
    f, n = np.nonzero(a.valid)  # row-major: grouped by frame
    if len(f) == 0:
        return
    kind = a.kind[n]
    height = np.array([BOX_HEIGHT[AgentType(int(k))] for k in kind])
    centers = np.column_stack([a.center[f, n] - origin, height / 2])
    half = np.column_stack([a.length[n] / 2, a.width[n] / 2, height / 2])
    speed = np.hypot(a.velocity[f, n, 0], a.velocity[f, n, 1])
    labels = [f"{a.ids[i]} {s:.1f} m/s" for i, s in zip(n.tolist(), speed.tolist())]
    counts = np.bincount(f, minlength=a.num_frames)
    columns = rr.Boxes3D.columns(
        centers=centers,
        half_sizes=half,
        quaternions=yaw_quaternions(a.heading[f, n]),
        class_ids=kind.astype(np.uint16),
        labels=labels,
    )  # rerun shows labels while few are in view
    rec.send_columns("world/agents", indexes=_times(rr, np.arange(a.num_frames)), columns=columns.partition(counts))


def _log_plans(rec, log: EpisodeLog, origin: np.ndarray) -> None:
    if not log.plans:
        return
    strips, colors = [], []
    for plan in log.plans:
        start = log.ego_states[min(plan.step, len(log.ego_states) - 1), :3]
        planned = to_world(np.vstack([np.zeros(3), plan.poses]), start)
        strips += [_xyz(planned, origin, 0.15), _xyz(plan.states, origin, 0.12)]
        colors += [PLAN, TRACKED]
    steps = np.array([p.step for p in log.plans])
    columns = rr.LineStrips3D.columns(strips=strips, colors=colors, radii=np.tile([0.15, 0.08], len(log.plans)))
    rec.send_columns("world/plan", indexes=_times(rr, steps), columns=columns.partition(np.full(len(steps), 2)))


def _log_lights(rec, log: EpisodeLog, origin: np.ndarray) -> None:
    lights = log.red_lights
    count = len(lights.ids)
    if count == 0:
        return
    rings = [_xyz(np.vstack([lights.polygons[i], lights.polygons[i][:1]]), origin, 0.03) for i in range(count)]
    frames = lights.active.shape[0]
    colors = np.where(lights.active.reshape(-1, 1), np.array(RED_LIGHT), np.array(GREEN_LIGHT)).astype(np.uint8)
    columns = rr.LineStrips3D.columns(
        strips=rings * frames, colors=colors, radii=np.full(frames * count, 0.25), labels=list(lights.ids) * frames
    )
    rec.send_columns("world/lights", indexes=_times(rr, np.arange(frames)), columns=columns.partition(np.full(frames, count)))


def _log_metrics(rec, log: EpisodeLog, result: dict, metrics: EpisodeMetrics, frames: np.ndarray) -> None:
    for name, r in metrics.results.items():
        first, value = int(r.first_step[0]), float(r.value[0])
        series = np.ones(len(frames))
        if first >= 0:
            series[first:] = value
        rec.send_columns(f"metrics/{name}", indexes=_times(rr, frames), columns=rr.Scalars.columns(scalars=series))
    reference = result.get("reference_progress_m")
    if reference is not None and reference < PROGRESS_THRESHOLD:
        rec.send_columns("metrics/ep", indexes=_times(rr, frames), columns=rr.Scalars.columns(scalars=np.ones(len(frames))))
    elif reference:
        center = rear_axle_to_center(log.ego_states[:, :3], PACIFICA)
        arc, _ = polyline_project(center[:, :2], log.map.centerline)
        ep = np.clip((arc - arc[0]) / reference, 0.0, 1.0)
        rec.send_columns("metrics/ep", indexes=_times(rr, frames), columns=rr.Scalars.columns(scalars=ep))
    steps = np.array([p.step for p in log.plans], dtype=np.int64)
    for preset in PLAN_PRESETS:
        name = f"plan_{get_preset(preset).score_name}"
        values = result.get("plan_scores", {}).get(preset)
        if values:
            rec.send_columns(
                f"metrics/{name}",
                indexes=_times(rr, steps[: len(values)]),
                columns=rr.Scalars.columns(scalars=np.asarray(values)),
            )


def _log_events(rec, events: list[Event]) -> None:
    if not events:
        return
    rec.send_columns(
        "events",
        indexes=_times(rr, np.array([e.step for e in events])),
        columns=rr.TextLog.columns(text=[f"t={e.time:.1f} s  {e.text}" for e in events], level=[e.level for e in events]),
    )


def summary_markdown(log: EpisodeLog, result: dict) -> str:
    """The episode's scores as a markdown table, for the replay's side panel."""
    scores = result.get("scores", {})
    totals = ", ".join(f"{name.upper()} **{scores[name]:.3f}**" for name in ("epdms", "pdms") if name in scores)
    lines = [
        f"# {log.scenario_id} — {log.policy}",
        "",
        f"{totals}; ended by {log.termination} after {log.duration:.1f} s, "
        f"{result.get('progress_m', 0.0):.1f} m along the route.",
        "",
        "| metric | value | first drop [s] |",
        "|---|---|---|",
    ]
    first = result.get("first_violation_s", {})
    for name in METRIC_ORDER[2:12]:  # the sub-metrics, after the two totals
        if name in scores:
            lines.append(
                f"| {name.upper()} | {scores[name]:.3f} | {first[name]:.1f} |"
                if name in first
                else f"| {name.upper()} | {scores[name]:.3f} | |"
            )
    return "\n".join(lines) + "\n"


__all__ = ["blueprint", "summary_markdown", "write_replay", "yaw_quaternions"]
