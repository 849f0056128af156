"""What a run keeps of an episode besides its record: the rerun replay and, for a failure, a picture of its moment.

``--record failures`` (the default) writes a replay for failed scenarios only, ``all`` for every
scenario, ``none`` for none. A failed scenario (a multiplier below 1, see
:func:`simbench.results.failed_metrics`) always gets its picture: the report shows it.
"""

from __future__ import annotations

from pathlib import Path

from simbench.episode import EpisodeLog
from simbench.episode_events import contact_events, failure_step, metric_events
from simbench.episode_scoring import EpisodeMetrics
from simbench.results import failed_metrics

RECORD_MODES = ("failures", "all", "none")


def check_record_mode(mode: str) -> str:
    if mode not in RECORD_MODES:
        raise ValueError(f"record: expected one of {', '.join(RECORD_MODES)}, got {mode!r}")
    return mode


def file_stem(scenario_id: str) -> str:
    """A file name for a scenario id (ids are FAMILY-SEED; anything path-like is replaced)."""
    return "".join(c if c.isalnum() or c in "-_.@" else "_" for c in scenario_id)


def write_episode_media(log: EpisodeLog, result: dict, metrics: EpisodeMetrics, out_dir: Path, record: str) -> dict:
    """Write the replay and the failure picture that ``record`` asks for under ``out_dir``.

    Returns ``{"replay": path or None, "picture": path or None}``, paths relative to ``out_dir``.
    """
    check_record_mode(record)
    failed = failed_metrics({"scores": result["scores"]})
    stem = file_stem(log.scenario_id)
    media = {"replay": None, "picture": None}
    if record == "all" or (record == "failures" and failed):
        from simbench.replay import write_replay

        write_replay(log, result, out_dir / "replays" / f"{stem}.rrd", metrics)
        media["replay"] = f"replays/{stem}.rrd"
    if failed:
        from simbench.top_view import draw_top_view

        step = failure_step(metrics)
        step = step if step is not None else len(log.ego_states) - 1
        title, agent = failure_caption(log, metrics, step)
        draw_top_view(log, step, out_dir / "pictures" / f"{stem}.png", title, highlight=agent)
        media["picture"] = f"pictures/{stem}.png"
    return media


def failure_caption(log: EpisodeLog, metrics: EpisodeMetrics, step: int) -> tuple[str, str | None]:
    """What went wrong at ``step``: the metric drops there, and the contact with an agent if there was one."""
    drops = [e.text for e in metric_events(metrics) if e.step == step and e.level == "ERROR"]
    contacts = [e for e in contact_events(log, metrics) if e.step == step]
    text = "; ".join(drops + [e.text for e in contacts[:1]])
    return text, (contacts[0].agent if contacts else None)


__all__ = ["RECORD_MODES", "check_record_mode", "failure_caption", "file_stem", "write_episode_media"]
