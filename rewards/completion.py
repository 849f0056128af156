"""A language model's completion text as a plan: WAM-Flow's output format ``x1,y1,x2,y2,...,x8,y8``.

WAM-Flow answers 16 comma-separated numbers: the ego-frame (x forward, y left) positions [m] at
t = 0.5 ... 4.0 s. The reward reads them strictly: special tokens (``<...>``) are dropped, a
``Trajectory: ... Driving decision:`` wrapper is unwrapped, and then exactly 16 finite numbers within
``MAX_COORDINATE`` must remain, or the completion is unparsable (:class:`CompletionError`). WAM-Flow's
own inference parser pads a short answer; a reward must not, or it would pay for a malformed one.

Headings [rad] come from ``simbench.waypoint_headings``, the rule the ``wamflow`` policy plans with (each
step's direction, the first from the origin; a step under ``MIN_STEP`` keeps the previous heading), so a
completion is scored as the policy would have driven it.
"""

from __future__ import annotations

import json
import re

import numpy as np

from rewards.protocol import MAX_COORDINATE, NUM_POSES
from simbench import waypoint_headings

NUM_NUMBERS = 2 * NUM_POSES
MIN_STEP = 0.05  # [m] a step shorter than this keeps the previous heading (the wamflow policy's value)
ASSISTANT = "Assistant:"  # WAM-Flow's (FUDOKI's) template: the answer follows the last one
_SPECIAL_TOKEN = re.compile(r"<[^<>\n]{1,80}>")
_NUMBER = re.compile(r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?")


class CompletionError(ValueError):
    """A completion that does not hold one plan; the message says why."""


def completion_text(query: str, prompt: str | None = None) -> str:
    """The completion inside OpenRLHF's ``query`` (prompt + completion): what follows ``prompt`` when the query
    starts with it, else what follows the last ``Assistant:``, else the whole query."""
    if prompt and query.startswith(prompt):
        return query[len(prompt) :]
    head, sep, tail = query.rpartition(ASSISTANT)
    return tail if sep else query


def parse_completion(text: str) -> np.ndarray:
    """The plan ``(8, 3)`` float64 (rear-axle x, y [m], heading [rad], ego frame at t0) written in ``text``."""
    if not isinstance(text, str):
        raise CompletionError(f"expected text, got {type(text).__name__}")
    body = _SPECIAL_TOKEN.sub(" ", text)
    if "Trajectory:" in body:
        body = body.split("Trajectory:", 1)[1].split("Driving decision:", 1)[0]
    numbers = _NUMBER.findall(body)
    if len(numbers) != NUM_NUMBERS:
        raise CompletionError(f"expected {NUM_NUMBERS} numbers x1,y1,...,x8,y8, found {len(numbers)}")
    xy = np.array([float(n) for n in numbers]).reshape(NUM_POSES, 2)
    if not np.all(np.isfinite(xy)) or np.abs(xy).max() > MAX_COORDINATE:
        raise CompletionError(f"expected finite positions within {MAX_COORDINATE:g} m, got {np.abs(xy).max():g}")
    return np.concatenate([xy, headings(xy)[:, None]], axis=1)


def headings(xy: np.ndarray) -> np.ndarray:
    """Headings ``(K,)`` [rad] of positions ``(K, 2)`` that start after the origin (see the module docstring)."""
    return waypoint_headings(xy, MIN_STEP)


def scene_id_of_label(label: str) -> str:
    """A label's scene id: the label itself, or the ``scene_id`` of a label written as a JSON object."""
    text = label.strip()
    if text.startswith("{"):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError:
            return label
        if isinstance(obj, dict) and isinstance(obj.get("scene_id"), str):
            return obj["scene_id"]
    return label


__all__ = ["CompletionError", "completion_text", "headings", "parse_completion", "scene_id_of_label"]
