"""``simbench run``: a policy through a suite, in worker processes, with results written as they finish."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from simbench.media.writer import check_record_mode, media_or_error, write_media
from simbench.policy import load_policy, make_policy, option_settings, options_from_json, options_to_json, parse_policy_options
from simbench.presets import preset as get_preset
from simbench.report.summary import summarise
from simbench.sim.episode import run_episode
from simbench.sim.episode_scoring import PLAN_PRESETS, REFERENCE_POLICY, episode_metrics, score_episode
from simbench.sim.suites import load_scenario, parse_scenario_id
from simbench.sim.sumo_build import BUILD_VERSION, build, default_cache_dir
from simbench.util.atomic_files import write_json_atomic
from simbench.util.jsonl import append_record, drop_torn_tail, read_records
from simbench.util.provenance import provenance, read_recorded_settings, refuse_other_run, scenario_set, setting_differences
from simbench.util.workers import WorkerPool


@dataclass(frozen=True, slots=True)
class RunConfig:
    policy: str
    suite: str  # the suite's name or file; for a one-scenario run (``--scenario``), the scenario id
    scenario_ids: tuple[str, ...]
    out: Path
    workers: int = 1
    resume: bool = False
    seed: int = 0  # passed to the policy's reset; scenarios keep their own seeds
    cache_dir: Path | None = None
    timeout: float = 900.0  # [s] per scenario
    record: str = "failures"  # rerun replays: "failures", "all" or "none" (simbench.media.writer)
    plan_references: bool = True  # each plan's EP against PDM-Closed from the same observation (False: faster, EP = 1)
    policy_options: tuple[str, ...] = ()  # KEY=VALUE texts for the policy's Options (``--policy-option``)

    def __post_init__(self) -> None:
        check_record_mode(self.record)


def reference_progress(scenario_id: str, cache_dir: Path) -> float:
    """Route progress [m] of the scenario's reference policy run, cached by scenario content hash, the build version
    (which a change to the drawn routes bumps) and the reference policy's name and version (a new PDM-Closed never
    reuses an old one's runs)."""
    spec, spec_dir = load_scenario(scenario_id)
    version = load_policy(spec.reference_policy).version
    name = f"{scenario_id}-{spec.content_hash()}-b{BUILD_VERSION}-{spec.reference_policy}-v{version}.json"
    path = cache_dir / "reference" / name
    if path.exists():
        return json.loads(path.read_text())["progress_m"]
    log = run_episode(build(spec, spec_dir, cache_dir), make_policy(spec.reference_policy))
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, {"scenario_id": scenario_id, "policy": spec.reference_policy, "progress_m": log.route_progress()})
    return log.route_progress()


def run_scenario(scenario_id: str, policy_name: str, cache_dir: str, policy_seed: int, out_dir: str | None = None,
                 record: str = "none", plan_references: bool = True, policy_options: dict | None = None) -> dict:
    """One scenario, end to end (worker side): build, reference run, the policy's episode, scores, and the
    replay and failure picture ``record`` asks for, written under ``out_dir``. ``policy_options``: the policy's
    options as :func:`~simbench.policy.options_to_json` writes them (None: its defaults)."""
    start = time.perf_counter()
    cache = Path(cache_dir)
    spec, spec_dir = load_scenario(scenario_id)
    built = build(spec, spec_dir, cache)
    own = is_reference_policy(policy_name, policy_options, spec.reference_policy)
    reference = None if own else reference_progress(scenario_id, cache)
    policy = make_policy(policy_name, options=policy_options)
    log = run_episode(built, policy, policy_seed=policy_seed)
    metrics = episode_metrics(log)
    result = score_episode(log, reference, metrics, plan_references=plan_references)
    media = media_or_error(write_media, log, result, metrics, Path(out_dir), record) if out_dir is not None else {}
    return {
        **result, **media, "termination": log.termination, "duration_s": log.duration, "plans": len(log.plans),
        "sumo_collisions": len({(c["collider"], c["victim"]) for c in log.collisions}), "wall_s": time.perf_counter() - start,
    }


def is_reference_policy(policy_name: str, policy_options: dict | None, reference_policy: str) -> bool:
    """Whether the policy under test is the scenario's reference policy with its default options: its own run is
    then its EP reference (another preset or proposal length is another planner, normalised by the reference's run)."""
    if policy_name != reference_policy:
        return False
    cls = load_policy(policy_name)
    return options_from_json(cls, policy_options or {}) == options_from_json(cls, {})


def resolved_options(config: RunConfig) -> dict:
    """The run's policy options, every one (defaults included), as config.json records them and the workers get them;
    a PolicyOptionError (ValueError) for an unknown or ill-typed one."""
    return options_to_json(parse_policy_options(load_policy(config.policy), config.policy_options))


def run_config_record(config: RunConfig, policy_version: str) -> dict:
    return {
        "kind": "run",
        "policy": config.policy,
        "policy_version": policy_version,
        "policy_options": resolved_options(config),
        "suite": config.suite,
        "seed": config.seed,
        "presets": [f"{name} ({get_preset(name).score_name.upper()})" for name in reversed(PLAN_PRESETS)],
        "scenarios": len(config.scenario_ids),
        "scenario_set": scenario_set(config.scenario_ids),
        "record": config.record,
        "plan_references": REFERENCE_POLICY if config.plan_references else "none",
        **provenance(),
        "config": {k: _json_value(v) for k, v in asdict(config).items() if k != "scenario_ids"},
    }


def _json_value(value):
    """A RunConfig value as JSON: paths as text; None, booleans, numbers and text as they are."""
    return str(value) if isinstance(value, Path) else value


def check_scenarios(scenario_ids: tuple[str, ...]) -> None:
    """Parse every scenario's spec, so that an unknown id or family, or a spec error, is a ValueError naming it
    before anything runs (and not one error record per scenario)."""
    for scenario_id in scenario_ids:
        load_scenario(scenario_id)


def _result_settings(record: dict) -> dict:
    """The settings of a run's config.json record that shape its results, by the name a refused resume shows."""
    settings = {
        "kind": record.get("kind"),
        "policy": record.get("policy"),
        "policy version": record.get("policy_version"),
        "suite": record.get("suite"),
        "scenarios": record.get("scenarios"),
        "scenario set": record.get("scenario_set"),  # not in the config.json of older runs
        "seed": record.get("seed"),
        "record mode": record.get("record"),
        "plan references": record.get("plan_references"),  # not in the config.json of older runs
        "presets": record.get("presets"),
    }
    return {k: v for k, v in settings.items() if v is not None} | option_settings(record.get("policy_options"))


def check_resume(config: RunConfig, policy_version: str) -> None:
    """Refuse (ValueError naming each difference) to resume into a folder that holds another run: another policy,
    version or policy option, suite, scenarios, seed, record mode or presets. Workers, timeout and the cache folder
    may differ."""
    old = _result_settings(read_recorded_settings(config.out / "config.json"))
    new = _result_settings(run_config_record(config, policy_version))
    if "suite" in old and old["suite"] != new["suite"]:  # other scenarios follow; the suite says it
        old = {k: v for k, v in old.items() if k not in ("scenarios", "scenario set")}
    refuse_other_run(config.out, setting_differences(old, new))


def run_suite(config: RunConfig, on_result=None, on_resume=None) -> tuple[list[dict], dict]:
    """Run (or resume) ``config``; returns every record of the run and the summary. Records are on disk as they finish.

    ``on_result(record)`` is called as each scenario finishes; ``on_resume(records)`` once, first, with the
    records a resumed run already has.
    """
    cls = load_policy(config.policy)  # fail fast, in the parent, on an unknown policy
    options = resolved_options(config)  # and on an unknown or ill-typed option
    out = config.out
    results_path = out / "results.jsonl"
    if results_path.exists() and not config.resume:
        raise FileExistsError(f"{results_path} exists; pass --resume to continue that run, or choose another --out")
    if config.resume:
        check_resume(config, getattr(cls, "version", ""))
    check_scenarios(config.scenario_ids)
    out.mkdir(parents=True, exist_ok=True)
    drop_torn_tail(results_path)
    wanted = set(config.scenario_ids)
    finished = [r for r in read_records(results_path) if r["scenario_id"] in wanted]
    done = {r["scenario_id"] for r in finished}
    todo = [s for s in config.scenario_ids if s not in done]
    if on_resume:
        on_resume(finished)
    write_json_atomic(out / "config.json", run_config_record(config, getattr(cls, "version", "")))
    cache = str(config.cache_dir or default_cache_dir())
    tasks = [(s, (s, config.policy, cache, config.seed, str(out), config.record, config.plan_references, options)) for s in todo]
    pool = WorkerPool(run_scenario, config.workers, timeout=config.timeout)
    for scenario_id, status, value in pool.run(tasks):
        family, seed = parse_scenario_id(scenario_id)
        record = {"scenario_id": scenario_id, "family": family, "seed": seed, "policy": config.policy, "status": status}
        if status == "ok":
            record.update(value)
        else:
            record["error"] = value
        append_record(results_path, record)
        if on_result:
            on_result(record)
    records = [r for r in read_records(results_path) if r["scenario_id"] in wanted]
    summary = summarise(records)
    write_json_atomic(out / "summary.json", summary)
    return records, summary


def default_out(policy: str, suite: str, resume: bool = False) -> Path:
    """``runs/POLICY-SUITE`` (``suite``: a name, a suite file or a scenario id); a new run beside an earlier one gets
    ``runs/POLICY-SUITE.2``, ... (``--resume`` takes the latest)."""
    base = Path("runs") / f"{policy.replace(':', '_').replace('/', '_')}-{Path(suite).stem}"
    candidates = [base] + [base.with_name(f"{base.name}.{k}") for k in range(2, 1000)]
    existing = [c for c in candidates if (c / "results.jsonl").exists()]
    if resume:
        return existing[-1] if existing else base
    return next(c for c in candidates if not (c / "results.jsonl").exists())


__all__ = ["RunConfig", "check_resume", "check_scenarios", "default_out", "is_reference_policy", "run_suite",
           "reference_progress", "resolved_options", "run_scenario"]
