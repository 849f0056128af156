"""A top-view picture (PNG) of an episode at one step: the road, the agents, the ego, its plan and the red lights,
with a legend (bottom left) naming each coloured line and outline the picture holds.

Drawn with Pillow (rerun-sdk's own dependency) so that the report needs neither a display nor a
GPU: the native rerun viewer needs a display and a Vulkan or GL adapter (headless only under Xvfb with a
software Vulkan driver such as mesa's lavapipe).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from simbench.geometry import box_corners, to_world
from simbench.media.palette import (
    AGENT_COLORS,
    BACKGROUND,
    BICYCLE_MARK,
    CONNECTOR,
    EGO,
    FUTURE_COLORS,
    HIGHLIGHT,
    LANE_EDGE,
    LEGEND_BACKGROUND,
    LEGEND_TEXT,
    PATH,
    PLAN,
    RED_LIGHT,
    ROAD,
    ROUTE,
)
from simbench.scene.record import AgentType
from simbench.sim.episode import EpisodeLog
from simbench.states import PACIFICA, STEP, rear_axle_to_center
from simbench.util.atomic_files import atomic_path

PIXELS_PER_METRE = 8.0
SIZE = (800, 560)  # [px] 100 m x 70 m
LEGEND_MARGIN = 8  # [px] from the picture's left and bottom edges to the legend box
LEGEND_PAD = 6  # [px] inside the legend box
LEGEND_ROW = 16  # [px] one entry
SWATCH = (22, 10)  # [px] width, height of an entry's swatch
PEDESTRIAN_RADIUS = 0.4  # [m] smallest disc drawn for a pedestrian
FUTURE_LABELS = {"human": "human future", "pdm_closed": "PDM-Closed future"}  # ``paths`` names -> legend text


@dataclass(frozen=True, slots=True)
class LegendEntry:
    """One legend line: ``label`` beside a swatch of ``color``, drawn as a line (``"line"``) or an outline (``"outline"``)."""

    label: str
    color: tuple[int, int, int]
    swatch: str


def legend_swatches(count: int, size: tuple[int, int] = SIZE) -> list[tuple[int, int, int, int]]:
    """[px] The swatch box ``(left, top, right, bottom)`` of each of ``count`` legend entries, top entry first."""
    top = size[1] - LEGEND_MARGIN - LEGEND_PAD - count * LEGEND_ROW
    left = LEGEND_MARGIN + LEGEND_PAD
    boxes = []
    for i in range(count):
        middle = top + i * LEGEND_ROW + LEGEND_ROW // 2
        boxes.append((left, middle - SWATCH[1] // 2, left + SWATCH[0], middle + SWATCH[1] // 2))
    return boxes


def _draw_legend(draw: ImageDraw.ImageDraw, entries: list[LegendEntry], font: ImageFont.ImageFont) -> None:
    if not entries:
        return
    boxes = legend_swatches(len(entries))
    text_left = boxes[0][2] + LEGEND_PAD
    right = text_left + max(draw.textlength(e.label, font=font) for e in entries) + LEGEND_PAD
    draw.rectangle([LEGEND_MARGIN, boxes[0][1] - (LEGEND_ROW - SWATCH[1]) // 2 - LEGEND_PAD,
                    right, SIZE[1] - LEGEND_MARGIN], fill=LEGEND_BACKGROUND)
    for entry, (x0, y0, x1, y1) in zip(entries, boxes):
        if entry.swatch == "line":
            draw.line([(x0, (y0 + y1) / 2), (x1, (y0 + y1) / 2)], fill=entry.color, width=3)
        else:
            draw.rectangle([x0, y0, x1, y1], outline=entry.color, width=2)
        _, top, _, bottom = draw.textbbox((0, 0), entry.label, font=font)
        draw.text((text_left, (y0 + y1 - top - bottom) / 2), entry.label, fill=LEGEND_TEXT, font=font)


def _on_picture(points: list[tuple[float, float]]) -> bool:
    """Whether the bounding box of ``points`` [px] overlaps the picture."""
    xs, ys = [x for x, _ in points], [y for _, y in points]
    return bool(points) and max(xs) >= 0 and min(xs) < SIZE[0] and max(ys) >= 0 and min(ys) < SIZE[1]


def _draw_agent(draw: ImageDraw.ImageDraw, kind: AgentType, box: list[tuple[float, float]], center: tuple[float, float],
                marked: bool) -> None:
    """One agent in its kind's colour and shape: a box (vehicles, static objects), a box with a line from its centre to
    its front (bicycles), or a disc at least PEDESTRIAN_RADIUS across (pedestrians, whose boxes are a few pixels)."""
    outline, width = (HIGHLIGHT, 3) if marked else (None, 1)
    color = AGENT_COLORS[kind]
    if kind == AgentType.PEDESTRIAN:
        r = max(PEDESTRIAN_RADIUS * PIXELS_PER_METRE, max(np.hypot(x - center[0], y - center[1]) for x, y in box))
        draw.ellipse([center[0] - r, center[1] - r, center[0] + r, center[1] + r], fill=color, outline=outline, width=width)
        return
    draw.polygon(box, fill=color, outline=outline, width=width)
    if kind == AgentType.BICYCLE:  # corners 0 and 3 are the front ones (box_corners)
        front = ((box[0][0] + box[3][0]) / 2, (box[0][1] + box[3][1]) / 2)
        draw.line([center, front], fill=BICYCLE_MARK, width=2)


def draw_top_view(log: EpisodeLog, step: int, path: Path, title: str = "", highlight: str | None = None,
                  paths: dict[str, np.ndarray] | None = None) -> Path:
    """Write the picture of ``log`` at ``step`` (centred on the ego) to ``path``; ``highlight`` outlines that agent id.

    ``paths``: other futures to draw (name -> world-frame points ``(K, 2)``), labelled at their ends. The legend
    names what was drawn, in this order: the plan, the executed path, the route, each future, a red light, the
    highlighted agent.
    """
    step = int(np.clip(step, 0, len(log.ego_states) - 1))
    ego = log.ego_states[step]
    ego_center = rear_axle_to_center(ego[None, :3], PACIFICA)[0]
    image = Image.new("RGB", SIZE, BACKGROUND)
    draw = ImageDraw.Draw(image)

    def px(points: np.ndarray) -> list[tuple[float, float]]:
        d = (np.asarray(points)[..., :2] - ego_center[:2]) * PIXELS_PER_METRE
        return [(SIZE[0] / 2 + x, SIZE[1] / 2 - y) for x, y in d.reshape(-1, 2)]  # image y points down

    areas = log.map.areas.polygons
    for i in range(len(areas)):
        if len(areas[i]) >= 3:
            draw.polygon(px(areas[i]), fill=CONNECTOR)
    lanes = log.map.lanes
    for i in range(len(lanes.ids)):
        ring = lanes.polygons[i]
        if len(ring) >= 3:
            draw.polygon(
                px(ring), fill=CONNECTOR if lanes.is_connector[i] else ROAD, outline=None if lanes.is_connector[i] else LANE_EDGE
            )
    lights = log.red_lights
    drawn: dict[str, LegendEntry] = {}  # what the legend names, by kind of line
    if len(lights.ids):
        frame = min(step, lights.active.shape[0] - 1)
        for r in np.flatnonzero(lights.active[frame]):
            ring = px(lights.polygons[int(r)])
            draw.polygon(ring, outline=RED_LIGHT, width=3)
            if _on_picture(ring):
                drawn["red light"] = LegendEntry("red light", RED_LIGHT, "outline")
    if len(log.map.centerline) >= 2:
        draw.line(px(log.map.centerline), fill=ROUTE, width=2)
        drawn["route"] = LegendEntry("route", ROUTE, "line")
    if step >= 1:
        draw.line(px(log.ego_states[: step + 1, :2]), fill=PATH, width=2)
        drawn["path"] = LegendEntry("executed path", PATH, "line")
    font = ImageFont.load_default(size=12)
    futures = []
    for k, (name, points) in enumerate((paths or {}).items()):
        color = FUTURE_COLORS[k % len(FUTURE_COLORS)]
        draw.line(px(points), fill=color, width=2)
        draw.text(px(points[-1])[0], name, fill=color, font=font)
        futures.append(LegendEntry(FUTURE_LABELS.get(name, name), color, "line"))
    plan = next((p for p in reversed(log.plans) if p.step <= step), None)
    if plan is not None:
        start = log.ego_states[plan.step, :3]
        draw.line(px(to_world(np.vstack([np.zeros(3), plan.poses]), start)), fill=PLAN, width=3)
        drawn["plan"] = LegendEntry("plan", PLAN, "line")
    agents = log.agents
    if agents.num_frames:
        frame = min(step, agents.num_frames - 1)
        valid = np.flatnonzero(agents.valid[frame])
        corners = box_corners(
            agents.center[frame, valid], agents.heading[frame, valid], agents.length[valid], agents.width[valid]
        )
        for k, n in enumerate(valid.tolist()):
            marked = agents.ids[n] == highlight
            box = px(corners[k])
            _draw_agent(draw, AgentType(int(agents.kind[n])), box, px(agents.center[frame, n])[0], marked)
            if marked and _on_picture(box):
                drawn["hit"] = LegendEntry("agent hit", HIGHLIGHT, "outline")
            x, y = px(agents.center[frame, n])[0]
            if 0 <= x < SIZE[0] and 0 <= y < SIZE[1]:
                speed = float(np.hypot(*agents.velocity[frame, n]))
                draw.text((x + 6, y - 14), f"{agents.ids[n]} {speed:.1f} m/s", fill=(235, 235, 235), font=font)
    ego_box = box_corners(ego_center[:2], ego_center[2], PACIFICA.length, PACIFICA.width)
    draw.polygon(px(ego_box), fill=EGO, outline=(255, 255, 255))
    speed = float(np.hypot(ego[3], ego[4]))
    header = f"{log.scenario_id}  {log.policy}  t = {step * STEP:.1f} s  ego {speed:.1f} m/s"
    draw.rectangle([0, 0, SIZE[0], 40 if title else 22], fill=(0, 0, 0))
    draw.text((8, 4), header, fill=(255, 255, 255), font=ImageFont.load_default(size=14))
    if title:
        draw.text((8, 22), title, fill=(255, 190, 90), font=font)
    draw.line([(SIZE[0] - 18 - 10 * PIXELS_PER_METRE, SIZE[1] - 16), (SIZE[0] - 18, SIZE[1] - 16)], fill=(255, 255, 255), width=2)
    draw.text((SIZE[0] - 18 - 10 * PIXELS_PER_METRE, SIZE[1] - 32), "10 m", fill=(255, 255, 255), font=font)
    legend = [drawn[k] for k in ("plan", "path", "route") if k in drawn] + futures
    _draw_legend(draw, legend + [drawn[k] for k in ("red light", "hit") if k in drawn], font)
    with atomic_path(path) as tmp:
        image.save(tmp, format="PNG")
    return path


__all__ = ["FUTURE_LABELS", "LegendEntry", "draw_top_view", "legend_swatches"]
