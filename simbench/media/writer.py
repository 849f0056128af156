"""What a run keeps of an episode besides its record: the rerun replay and, for a failure, a picture of its moment.

``--record failures`` (the default) writes a replay for failed scenarios only, ``all`` for every
scenario, ``none`` for none. A failed scenario (a multiplier below 1, see
:func:`simbench.records.failed_metrics`) always gets its picture: the report shows it.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from simbench.media.events import Event, episode_events, failure_step
from simbench.media.top_view import draw_top_view
from simbench.records import failed_metrics
from simbench.sim.episode import EpisodeLog
from simbench.sim.episode_scoring import EpisodeMetrics

RECORD_MODES = ("failures", "all", "none")


def check_record_mode(mode: str) -> str:
    if mode not in RECORD_MODES:
        raise ValueError(f"record: expected one of {', '.join(RECORD_MODES)}, got {mode!r}")
    return mode


def file_stem(scenario_id: str) -> str:
    """A file name for a scenario or scene id: the id itself when it is file-safe, else a cleaned id and a short hash
    (so that two ids that clean to the same name still get two files)."""
    clean = "".join(c if c.isalnum() or c in "-_.@" else "_" for c in scenario_id)
    if clean == scenario_id:
        return clean
    return f"{clean}-{hashlib.sha1(scenario_id.encode()).hexdigest()[:8]}"


def wants_media(result: dict, record: str) -> bool:
    """Whether ``record`` asks for anything of a scored episode: a replay (``all``) or a failure's picture."""
    return record == "all" or bool(failed_metrics(result))


def write_media(log: EpisodeLog, result: dict, metrics: EpisodeMetrics, out_dir: Path, record: str,
                paths: dict[str, np.ndarray] | None = None) -> dict:
    """Write the replay and the failure picture that ``record`` asks for under ``out_dir``.

    ``result`` holds the scores (``scores``, or an eval scene's ``filtered``) that decide whether the
    episode failed. ``paths``: other futures to draw (see :func:`simbench.media.replay.write_replay`).
    Returns ``{"replay": path or None, "picture": path or None}``, paths relative to ``out_dir``.
    """
    check_record_mode(record)
    media = {"replay": None, "picture": None}
    if not wants_media(result, record):
        return media
    failed = bool(failed_metrics(result))
    stem = file_stem(log.scenario_id)
    events = episode_events(log, metrics)
    if record != "none":  # "all", or "failures" and this one failed
        # Deliberately lazy: the replay writer imports rerun (0.3-0.5 s per worker), which a run that records
        # nothing never loads (tests/test_replay.py checks it in a subprocess).
        from simbench.media.replay import write_replay

        write_replay(log, result, out_dir / "replays" / f"{stem}.rrd", metrics, paths, events)
        media["replay"] = f"replays/{stem}.rrd"
    if failed:
        step = failure_step(metrics)
        step = step if step is not None else len(log.ego_states) - 1
        caption, agent = failure_caption(events, step)
        draw_top_view(log, step, out_dir / "pictures" / f"{stem}.png", caption, highlight=agent, paths=paths)
        media["picture"] = f"pictures/{stem}.png"
    return media


def media_or_error(write, *args, **kwargs) -> dict:
    """``write(*args, **kwargs)``, or, when drawing fails, a note on the record: a picture never costs a computed score."""
    try:
        return write(*args, **kwargs)
    except Exception as e:  # noqa: BLE001 - any failure here must leave the scores intact
        return {"replay": None, "picture": None, "media_error": f"{type(e).__name__}: {e}"}


def failure_caption(events: list[Event], step: int) -> tuple[str, str | None]:
    """What went wrong at ``step``: the multiplier drops there, and the contact (at fault first) if there was one."""
    drops = [e.text for e in events if e.step == step and e.kind == "metric" and e.level == "ERROR"]
    contacts = sorted((e for e in events if e.step == step and e.kind == "contact"), key=lambda e: not e.at_fault)
    text = "; ".join(drops + [e.text for e in contacts[:1]])
    return text, (contacts[0].agent if contacts else None)


__all__ = ["RECORD_MODES", "check_record_mode", "failure_caption", "file_stem", "media_or_error", "wants_media", "write_media"]
