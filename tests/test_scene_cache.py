"""The scene cache: exact round trip, memory-mapped loading, references and human futures, the 2 Hz
actor model, resumable builds, clear errors on bad input, evaluation results that survive, and splits.

The cache is built once per module from two fixture scenarios: ``brake_lead-0001`` (the car ahead
brakes hard at 3 s, so its positions are not linear between 2 Hz samples) and ``parked_ahead-0001``.
"""

from __future__ import annotations

import json
import mmap
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from policies.pdm_closed import PDMClosed
from simbench.eval.cache_build import build_cache
from simbench.eval.open_loop import evaluate
from simbench.policy import make_policy
from simbench.scene.binary_form import scene_to_arrays
from simbench.scene.cache import CacheError, CacheOptions, SceneCache, read_index
from simbench.scoring import score_trajectories
from simbench.sim.episode import run_episode
from simbench.sim.log_scenes import SUBSAMPLE, scene_from_log, scene_steps, with_reference
from simbench.sim.suites import load_scenario, load_suite, parse_scenario_id
from simbench.sim.sumo_build import BUILD_VERSION, build, sumo_version

FIXTURES = Path(__file__).parent / "scenarios"
BUILTIN = Path(__file__).resolve().parent.parent / "scenarios"
SCENARIOS = ("brake_lead-0001", "parked_ahead-0001")
NATIVE = ("brake_lead-0001",)


@pytest.fixture(scope="module", autouse=True)
def fixture_scenarios(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SIMBENCH_SCENARIOS", str(FIXTURES))
        mp.setenv("SIMBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "sumo-cache"))
        yield


def _build(folder: Path, ids: tuple[str, ...], options: CacheOptions, **kwargs) -> dict:
    summary = build_cache(ids, "test", folder, options, **kwargs)
    if summary["errors"]:
        pytest.fail(f"cache build failed: {(folder / 'scenarios.jsonl').read_text()}")
    return summary


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("scene-cache") / "cache"
    _build(folder, SCENARIOS, CacheOptions(), workers=2)
    return folder


@pytest.fixture(scope="module")
def native_cache_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("scene-cache-10hz") / "cache"
    _build(folder, NATIVE, CacheOptions(native_10hz=True))
    return folder


@pytest.fixture(scope="module")
def expert_logs():
    """The expert runs the caches were cut from (the closed loop is deterministic)."""
    logs = {}
    for scenario_id in SCENARIOS:
        spec, folder = load_scenario(scenario_id)
        logs[scenario_id] = run_episode(build(spec, folder), make_policy("expert"))
    return logs


def _assert_same_arrays(a: dict, b: dict, where: str) -> None:
    assert sorted(a) == sorted(b), where
    for name in a:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        assert x.dtype == y.dtype and x.shape == y.shape, f"{where}: {name}: {x.dtype}{x.shape} != {y.dtype}{y.shape}"
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f"{where}: {name} differs"


def _mapping(a: np.ndarray):
    """The object at the bottom of an array's base chain (a memory map for a zero-copy view of a file)."""
    base = a
    while isinstance(base, np.ndarray) and base.base is not None:
        base = base.base
    return base.obj if isinstance(base, memoryview) else base


# --- round trip and loading ---------------------------------------------------------------------


def test_the_cache_holds_exactly_the_scenes_of_the_expert_logs(cache_dir, expert_logs):
    cache = SceneCache(cache_dir)
    options = cache.options
    # the build records the planner's version, simbench's build version and SUMO's
    assert options == replace(CacheOptions(), reference_version=PDMClosed.version,
                              build_version=f"{BUILD_VERSION} (SUMO {sumo_version()})")
    expected = {f"{s}@{k:04d}" for s, log in expert_logs.items() for k in scene_steps(log, options.warmup, options.interval)}
    assert {e.scene_id for e in cache.entries} == expected and len(cache) == len(expected)
    for e in cache.entries:
        family, seed = parse_scenario_id(e.scenario_id)
        assert (e.family, e.seed, e.split) == (family, seed, "test")
        assert e.scene_id == f"{e.scenario_id}@{e.step:04d}" and (cache_dir / e.file).is_file()
    assert cache.counts() == {("test", "brake_lead"): sum(e.family == "brake_lead" for e in cache.entries),
                              ("test", "parked_ahead"): sum(e.family == "parked_ahead" for e in cache.entries)}


def test_a_cached_scene_equals_the_scene_cut_from_the_log(cache_dir, expert_logs):
    cache = SceneCache(cache_dir)
    options = cache.options
    reference = make_policy(options.reference_policy, preset=options.reference_preset)
    for e in cache.entries:
        cut = with_reference(scene_from_log(expert_logs[e.scenario_id], e.step, options.native_10hz), reference).validate()
        loaded = cache.load(e.scene_id)
        (cut_arrays, cut_meta), (loaded_arrays, loaded_meta) = scene_to_arrays(cut), scene_to_arrays(loaded)
        _assert_same_arrays(cut_arrays, loaded_arrays, e.scene_id)
        assert cut_meta == loaded_meta, e.scene_id
        assert loaded.reference is not None and loaded.human is not None and loaded.past_agents is not None


def test_loading_maps_the_file_read_only_without_copying(cache_dir):
    cache = SceneCache(cache_dir)
    for _ in range(3):  # loading in a loop, as an evaluation does
        for e in cache.entries:
            arrays, _ = scene_to_arrays(cache.load(e.scene_id))
            mappings = set()
            for name, a in arrays.items():
                a = np.asarray(a)
                assert not a.flags.writeable, f"{e.scene_id}: {name} is writeable"
                target = _mapping(a)
                assert isinstance(target, mmap.mmap), (
                    f"{e.scene_id}: {name} is not a view of the mapped file ({type(target).__name__})"
                )
                mappings.add(id(target))
                if a.size:
                    with pytest.raises(ValueError, match="read-only"):
                        a[(0,) * a.ndim] = a[(0,) * a.ndim]
            assert len(mappings) == 1  # every array of the scene is a view into one mapping of its file


# --- scoring cached scenes ----------------------------------------------------------------------


def test_the_reference_scored_against_itself_has_ep_1(cache_dir):
    cache = SceneCache(cache_dir)
    clean = 0
    for e in cache.entries:
        scene = cache.load(e.scene_id)
        v22 = score_trajectories(scene, scene.reference, "navsim-v2.2")
        assert v22.raw["ep"][0] == 1.0, e.scene_id
        v11 = score_trajectories(scene, scene.reference, "navsim-v1.1")
        if v11.raw["nc"][0] * v11.raw["dac"][0] == 1.0:
            assert v11.raw["ep"][0] == 1.0, e.scene_id
            clean += 1
        else:  # NAVSIM v1.1 masks progress with NC*DAC: a failing reference has EP 0 against itself
            assert v11.raw["ep"][0] == 0.0, e.scene_id
    assert clean >= len(cache) // 2  # most references are clean: the check above is not vacuous


def test_the_human_future_scores_near_perfect(cache_dir):
    cache = SceneCache(cache_dir)
    pdms, epdms = [], []
    for e in cache.entries:
        scene = cache.load(e.scene_id)
        v11 = score_trajectories(scene, scene.human, "navsim-v1.1")
        assert v11.raw["nc"][0] == 1.0 and v11.raw["dac"][0] == 1.0, (e.scene_id, v11.rows())
        v22 = score_trajectories(scene, scene.human, "navsim-v2.2")
        assert all(v22.raw[m][0] == 1.0 for m in ("nc", "dac", "ddc", "tlc")), (e.scene_id, v22.rows())
        pdms.append(v11.score[0])
        epdms.append(v22.score[0])
    assert np.mean(pdms) > 0.9, pdms
    assert np.mean(epdms) > 0.9, epdms


# --- the 2 Hz actor model -----------------------------------------------------------------------


def test_2hz_actors_equal_the_log_at_every_5th_frame_and_are_linear_in_between(cache_dir, expert_logs):
    cache = SceneCache(cache_dir)
    assert not cache.options.native_10hz
    keys_checked = between_checked = 0
    largest_gap = 0.0  # how far the interpolation departs from the 10 Hz log (it must, for the braking car)
    for e in cache.entries:
        scene, log = cache.load(e.scene_id), expert_logs[e.scenario_id]
        a = scene.agents
        for n, agent_id in enumerate(a.ids):
            m = log.agents.ids.index(agent_id)
            for k in range(0, a.num_frames - SUBSAMPLE, SUBSAMPLE):
                t0, t1 = e.step + k, e.step + k + SUBSAMPLE
                if t1 >= log.agents.num_frames or not (log.agents.valid[t0, m] and log.agents.valid[t1, m]):
                    continue
                for field in ("center", "velocity"):
                    ours, logged = getattr(a, field)[:, n], getattr(log.agents, field)[:, m]
                    np.testing.assert_allclose(
                        ours[k], logged[t0], rtol=0, atol=1e-9, err_msg=f"{e.scene_id} {agent_id} {field} frame {k}"
                    )
                    for j in range(1, SUBSAMPLE):
                        expected = logged[t0] + (logged[t1] - logged[t0]) * j / SUBSAMPLE
                        np.testing.assert_allclose(
                            ours[k + j], expected, rtol=0, atol=1e-9, err_msg=f"{e.scene_id} {agent_id} {field} frame {k + j}"
                        )
                        if field == "center":
                            largest_gap = max(largest_gap, float(np.linalg.norm(ours[k + j] - logged[e.step + k + j])))
                assert a.valid[k : k + SUBSAMPLE + 1, n].all()
                keys_checked += 1
                between_checked += SUBSAMPLE - 1
    assert keys_checked > 50 and between_checked > 200
    assert largest_gap > 0.01  # the interpolated positions really are not the 10 Hz log's


def test_native_10hz_actors_equal_the_log_at_every_frame(native_cache_dir, expert_logs):
    cache = SceneCache(native_cache_dir)
    assert cache.options.native_10hz and len(cache) > 0
    checked = 0
    for e in cache.entries:
        scene, log = cache.load(e.scene_id), expert_logs[e.scenario_id]
        a = scene.agents
        for n, agent_id in enumerate(a.ids):
            m = log.agents.ids.index(agent_id)
            for k in range(a.num_frames):
                t = e.step + k
                logged = t < log.agents.num_frames and log.agents.valid[t, m]
                assert a.valid[k, n] == logged, (e.scene_id, agent_id, k)
                if logged:
                    assert np.array_equal(a.center[k, n], log.agents.center[t, m]), (e.scene_id, agent_id, k)
                    assert np.array_equal(a.velocity[k, n], log.agents.velocity[t, m]), (e.scene_id, agent_id, k)
                    assert a.heading[k, n] == log.agents.heading[t, m], (e.scene_id, agent_id, k)
                    checked += 1
    assert checked > 200


# --- resume -------------------------------------------------------------------------------------


def test_an_interrupted_build_resumes_to_the_same_index_and_scenes(cache_dir, tmp_path):
    part = tmp_path / "cache"
    shutil.copytree(cache_dir, part)
    status_lines = (part / "scenarios.jsonl").read_text().splitlines(keepends=True)
    last = json.loads(status_lines[-1])["scenario_id"]
    (part / "scenarios.jsonl").write_text("".join(status_lines[:-1]))  # the last scenario never finished ...
    index_lines = (part / "index.jsonl").read_text().splitlines(keepends=True)
    of_last = [i for i, line in enumerate(index_lines) if json.loads(line)["scenario_id"] == last]
    assert len(of_last) >= 2
    cut = of_last[1]  # ... and was writing its second index line when the build stopped
    (part / "index.jsonl").write_text("".join(index_lines[:cut]) + index_lines[cut][: len(index_lines[cut]) // 2])
    for e in SceneCache(part).entries:  # the torn cache still opens (the torn line is skipped)
        assert e.scenario_id != last or e.scene_id == json.loads(index_lines[of_last[0]])["scene_id"]

    with pytest.raises(FileExistsError, match="--resume"):
        build_cache(SCENARIOS, "test", part, CacheOptions())
    with pytest.raises(CacheError, match="native_10hz False, not True"):
        build_cache(SCENARIOS, "test", part, CacheOptions(native_10hz=True), resume=True)
    rebuilt = []
    summary = build_cache(
        SCENARIOS, "test", part, CacheOptions(), resume=True, on_result=lambda s, status, v: rebuilt.append((s, status))
    )
    assert rebuilt == [(last, "ok")]  # only the unfinished scenario was built again
    original = read_index(cache_dir / "index.jsonl")
    assert summary == {"scenarios": len(SCENARIOS), "errors": 0, "scenes": len(original)}
    key = lambda r: r["scene_id"]  # noqa: E731
    assert sorted(read_index(part / "index.jsonl"), key=key) == sorted(original, key=key)
    for name in ("index.jsonl", "scenarios.jsonl"):  # the torn line was cut, not left glued to the next record
        for line in (part / name).read_text().splitlines():
            json.loads(line)
    done, full = SceneCache(part), SceneCache(cache_dir)
    for e in full.entries:
        _assert_same_arrays(scene_to_arrays(done.load(e.scene_id))[0], scene_to_arrays(full.load(e.scene_id))[0], e.scene_id)


# --- bad input ----------------------------------------------------------------------------------


def test_an_unknown_scene_id_is_a_clear_error(cache_dir):
    with pytest.raises(CacheError, match=r"unknown scene id 'no_such-0001@0020' \(\d+ scenes in the cache\)"):
        SceneCache(cache_dir).load("no_such-0001@0020")


def test_a_missing_cache_folder_is_a_clear_error(tmp_path):
    with pytest.raises(CacheError, match=r"not a scene cache \(no cache\.json\)") as error:
        SceneCache(tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(error.value)


def test_a_corrupt_cache_json_is_a_clear_error(cache_dir, tmp_path):
    folder = tmp_path / "cache"
    shutil.copytree(cache_dir, folder)
    (folder / "cache.json").write_text('{"format": "simbench-scene-cache", "vers')
    with pytest.raises(CacheError, match=r"cache\.json: corrupt") as error:
        SceneCache(folder)
    assert str(folder / "cache.json") in str(error.value)


def test_a_cache_of_another_format_version_is_a_clear_error(cache_dir, tmp_path):
    folder = tmp_path / "cache"
    shutil.copytree(cache_dir, folder)
    meta = json.loads((folder / "cache.json").read_text())
    (folder / "cache.json").write_text(json.dumps({**meta, "version": meta["version"] + 1}))
    with pytest.raises(
        CacheError,
        match=rf"cache format version {meta['version'] + 1}; this simbench reads version {meta['version']}: rebuild it",
    ):
        SceneCache(folder)
    (folder / "cache.json").write_text(json.dumps({**meta, "format": "something-else"}))
    with pytest.raises(CacheError, match="expected format 'simbench-scene-cache', got 'something-else'"):
        SceneCache(folder)


def test_a_missing_scene_file_is_a_clear_error(cache_dir, tmp_path):
    folder = tmp_path / "cache"
    shutil.copytree(cache_dir, folder)
    entry = SceneCache(folder).entries[0]
    (folder / entry.file).unlink()
    with pytest.raises(CacheError, match=rf"scene file {entry.file} is missing .*--resume"):
        SceneCache(folder).load(entry.scene_id)


def test_written_evaluation_results_survive_failing_later_calls(cache_dir, tmp_path):
    out = tmp_path / "eval"
    records, summary = evaluate("constant_velocity", cache_dir, "navsim-v1.1", out)
    cache = SceneCache(cache_dir)
    assert {r["scene_id"] for r in records} == {e.scene_id for e in cache.entries}
    assert all(r["status"] == "ok" for r in records) and summary["overall"]["ok"] == len(cache)
    results = out / "results.jsonl"
    written = results.read_bytes()

    with pytest.raises(FileExistsError, match="--resume"):  # a second run without resume
        evaluate("constant_velocity", cache_dir, "navsim-v1.1", out)
    with pytest.raises(ValueError, match="unknown policy"):
        evaluate("no_such_policy", cache_dir, "navsim-v1.1", out, resume=True)
    with pytest.raises(CacheError, match="not a scene cache"):
        evaluate("constant_velocity", tmp_path / "no-cache", "navsim-v1.1", out, resume=True)
    assert results.read_bytes() == written

    # An interrupted evaluation: the first scenario's records, then a torn line. Resuming keeps them.
    lines = written.decode().splitlines(keepends=True)
    first = json.loads(lines[0])["scenario_id"]
    kept = [line for line in lines if json.loads(line)["scenario_id"] == first]
    assert 0 < len(kept) < len(lines)
    results.write_text("".join(kept) + lines[len(kept)][:20])
    resumed, resumed_summary = evaluate("constant_velocity", cache_dir, "navsim-v1.1", out, resume=True)
    assert results.read_text().startswith("".join(kept))
    assert len(results.read_text().splitlines()) == len(lines)
    by_id = lambda rows: {r["scene_id"]: r for r in rows}  # noqa: E731
    assert by_id(resumed) == by_id(records)
    assert resumed_summary == summary


# --- splits -------------------------------------------------------------------------------------


def test_the_built_in_splits_never_share_a_scenario_seed():
    seeds = {}
    for name in ("train", "test", "smoke"):
        ids = load_suite(name, root=BUILTIN).scenario_ids
        assert ids, name
        seeds[name] = {parse_scenario_id(s)[1] for s in ids}
    assert not seeds["train"] & seeds["test"], seeds["train"] & seeds["test"]
    assert not seeds["train"] & seeds["smoke"], seeds["train"] & seeds["smoke"]
    assert not seeds["test"] & seeds["smoke"], seeds["test"] & seeds["smoke"]


# --- eval recordings ----------------------------------------------------------------------------


def test_eval_records_exactly_the_failed_scenes_with_their_futures(cache_dir, tmp_path):
    rr = pytest.importorskip("rerun")
    from simbench.media.writer import file_stem
    from simbench.records import is_failure

    for mode in ("failures", "none"):
        out = tmp_path / mode
        records, _ = evaluate("constant_velocity", cache_dir, "navsim-v2.2", out, record=mode)
        scenes = [r for r in records if "group" not in r]
        failed = {r["scene_id"] for r in scenes if is_failure(r)}
        assert failed and len(failed) < len(scenes), "constant velocity should fail some fixture scenes, not all"
        pictures = {p.name for p in (out / "pictures").glob("*.png")}
        assert pictures == {f"{file_stem(s)}.png" for s in failed}
        replays = {p.name for p in (out / "replays").glob("*.rrd")} if (out / "replays").exists() else set()
        assert replays == ({f"{file_stem(s)}.rrd" for s in failed} if mode == "failures" else set())
        assert json.loads((out / "config.json").read_text())["kind"] == "eval"
    one = next(r for r in records if is_failure(r) and r["filtered"]["nc"] == 0.0)
    path = tmp_path / "failures" / "replays" / f"{file_stem(one['scene_id'])}.rrd"
    found = {}
    for chunk in rr.chunk.RrdReader(path).store().stream().to_chunks():
        found.setdefault(chunk.entity_path, []).append(chunk)
    assert {"/world/futures/human", "/world/futures/pdm_closed", "/world/plan", "/world/agents", "/events"} <= set(found)
    texts = [t for c in found["/events"] for row in c.to_record_batch().column("TextLog:text").to_pylist() for t in row]
    assert any("collision with" in t and "ego at fault" in t for t in texts), texts
    ego_frames = sum(c.num_rows for c in found["/world/ego"])
    assert ego_frames == 41  # the plan simulated for 4 s at 0.1 s


def test_the_report_of_an_eval_links_each_failed_scene_to_its_files(cache_dir, tmp_path):
    import re
    from urllib.parse import unquote

    from simbench.report.pages import write_report

    out = tmp_path / "eval"
    records, _ = evaluate("constant_velocity", cache_dir, "navsim-v2.2", out)
    html, md = write_report(out)
    page = html.read_text()
    links = {unquote(v) for v in re.findall(r'(?:href|src)="([^"#]+)"', page)}
    assert links and all((out / link).exists() for link in links)
    from simbench.records import is_failure

    failed = [r for r in records if "group" not in r and is_failure(r)]
    assert failed and all(r["picture"] in links and r["replay"] in links for r in failed)
    families = {r["family"] for r in records}
    assert all(f'data-family="{f}"' in page for f in families)
    assert "navsim-v2.2" in page and "navsim-v2.2" in md.read_text()


def test_scene_metrics_follow_the_human_filter(cache_dir):
    from simbench.media.scene_episode import scores_as_episode_metrics
    from simbench.scene.index import SceneIndex
    from simbench.scoring import Scores, score_trajectories

    cache = SceneCache(cache_dir)
    scene = cache.load(cache.entries[0].scene_id)
    index = SceneIndex.build(scene)
    scores = score_trajectories(index, scene.human, "navsim-v2.2")
    # As if the human filter had reset a DAC violation at state 12: no drop, no failure moment.
    faked = Scores(
        scores.preset,
        {**scores.raw, "dac": np.zeros(1)},
        {**scores.filtered, "dac": np.ones(1)},
        {**scores.first_step, "dac": np.array([12])},
        scores.score,
        scores.progress,
        scores.states,
    )
    metrics = scores_as_episode_metrics(index, faked)
    assert metrics.results["dac"].value[0] == 1.0 and metrics.results["dac"].first_step[0] == -1
    assert faked.filtered_first_step()["dac"][0] == -1


def test_an_on_policy_cache_holds_the_drivers_closed_loop_labelled_by_pdm_closed(cache_dir, tmp_path):
    """``driver``: the scenes are cut from that policy's closed loop (DAgger's states), their references planned
    from the state it reached; the expert cache of the same scenario holds other futures."""
    folder = tmp_path / "constant-velocity"
    _build(folder, NATIVE, CacheOptions(driver="constant_velocity"))
    cache, expert = SceneCache(folder), SceneCache(cache_dir)
    assert cache.options.driver == "constant_velocity" and cache.options.on_policy and not expert.options.on_policy
    spec, spec_dir = load_scenario(NATIVE[0])
    log = run_episode(build(spec, spec_dir), make_policy("constant_velocity"))
    reference = make_policy("pdm_closed", preset="navsim-v1.1")
    assert [e.step for e in cache.entries] == scene_steps(log)
    differs = 0
    for entry in cache.entries:
        scene = cache.load(entry.scene_id)
        want = with_reference(scene_from_log(log, entry.step), reference)
        assert np.array_equal(scene.human.poses, want.human.poses), entry.scene_id
        assert np.array_equal(scene.reference.poses, want.reference.poses), entry.scene_id
        differs += not np.allclose(scene.human.poses, expert.load(entry.scene_id).human.poses, atol=0.1)
    assert differs > len(cache.entries) // 2, "constant velocity does not brake for the lead as the expert does"


def test_a_bad_driver_or_driver_option_fails_before_any_scenario_is_built(tmp_path):
    from simbench.policy import PolicyOptionError

    with pytest.raises(PolicyOptionError, match="unknown option 'nope'"):
        build_cache(NATIVE, "test", tmp_path / "a", CacheOptions(driver="idm", driver_options=("nope=1",)))
    with pytest.raises(ValueError, match="no_such_policy"):
        build_cache(NATIVE, "test", tmp_path / "b", CacheOptions(driver="no_such_policy"))
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
