"""``--resume`` continues only the run its folder holds; interrupted runs (kill -9) leave quiet workers and resume
with a count; unknown or broken scenarios are usage errors before anything runs; config.json holds typed values."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import pytest
from fixture_scenarios import FIXTURES

from policies.pdm_closed import PDMClosed
from simbench.cli import main
from simbench.eval.cache_build import build_cache
from simbench.eval.closed_loop import RunConfig, run_config_record, run_suite
from simbench.eval.open_loop import evaluate
from simbench.scene.cache import VERSION, CacheError, CacheOptions, init_cache, write_scene_cache
from simbench.scene.files import load_scene
from simbench.sim.suites import load_suite
from simbench.sim.sumo_build import BUILD_VERSION, sumo_version

EXAMPLES = Path(__file__).resolve().parents[1] / "scenarios" / "examples"
FIXTURE_IDS = ("follow_stop-0001", "parked_ahead-0001", "curve-0001")  # the fixtures suite


def _run_folder(folder: Path, config: RunConfig, policy_version: str = "1", *, records: tuple[str, ...] = ()) -> None:
    """A run folder as ``simbench run`` leaves it: config.json, and an error record for each of ``records``
    (so that a resume into it has nothing left to run, or what is not in ``records``)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(json.dumps(run_config_record(config, policy_version)))
    lines = [{"scenario_id": s, "family": s.rsplit("-", 1)[0], "seed": 1, "policy": config.policy, "status": "error",
              "error": "stand-in"} for s in records]
    (folder / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))


# --- simbench run --resume ------------------------------------------------------------------------


def test_resume_with_another_policy_is_refused_naming_it_and_leaves_the_folder_alone(fixture_scenarios, tmp_path, capsys):
    out = tmp_path / "run"
    _run_folder(out, RunConfig("idm", "fixtures", FIXTURE_IDS, out), records=FIXTURE_IDS[:1])
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    code = main(["run", "--policy", "constant_velocity", "--suite", "fixtures", "--out", str(out), "--resume"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"--resume: {out} was made with policy 'idm', not 'constant_velocity'" in err
    assert len(err.strip().splitlines()[-1:]) == 1 and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # config.json and the records untouched


def test_resume_with_another_suite_or_seed_or_record_mode_names_each_difference(fixture_scenarios, tmp_path):
    out = tmp_path / "run"
    _run_folder(out, RunConfig("idm", "fixtures", FIXTURE_IDS, out), records=FIXTURE_IDS[:1])
    with pytest.raises(ValueError, match=r"suite 'fixtures', not 'curve-0002'; seed 0, not 3; record mode 'failures', not 'all'"):
        run_suite(RunConfig("idm", "curve-0002", ("curve-0002",), out, resume=True, seed=3, record="all"))


def test_resume_with_another_policy_version_is_refused(fixture_scenarios, tmp_path):
    out = tmp_path / "run"
    _run_folder(out, RunConfig("idm", "fixtures", FIXTURE_IDS, out), policy_version="0", records=FIXTURE_IDS[:1])
    with pytest.raises(ValueError, match=r"policy version '0', not '1'"):
        run_suite(RunConfig("idm", "fixtures", FIXTURE_IDS, out, resume=True))


def test_a_test_suite_resume_on_a_smoke_folder_is_refused_and_appends_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    smoke = load_suite("smoke").scenario_ids
    _run_folder(out, RunConfig("idm", "smoke", smoke, out), records=smoke[:2])
    written = (out / "results.jsonl").read_bytes()
    assert main(["run", "--policy", "idm", "--suite", "test", "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert f"--resume: {out} was made with suite 'smoke', not 'test'" in err
    assert "scenario set" not in err  # the suite says it
    assert (out / "results.jsonl").read_bytes() == written


def test_a_suite_file_whose_scenarios_changed_is_refused(fixture_scenarios, tmp_path):
    out = tmp_path / "run"
    _run_folder(out, RunConfig("idm", "fixtures", FIXTURE_IDS[:2], out), records=FIXTURE_IDS[:1])
    digest = "'[0-9a-f]{16}'"
    with pytest.raises(ValueError, match=rf"was made with scenarios 2, not 3; scenario set {digest}, not {digest}; resume"):
        run_suite(RunConfig("idm", "fixtures", FIXTURE_IDS, out, resume=True))


def test_workers_timeout_out_and_cache_folder_may_differ_on_resume(fixture_scenarios, tmp_path):
    out = tmp_path / "run"
    _run_folder(out, RunConfig("idm", "fixtures", FIXTURE_IDS, tmp_path / "elsewhere", workers=4), records=FIXTURE_IDS)
    records, _ = run_suite(
        RunConfig("idm", "fixtures", FIXTURE_IDS, out, workers=1, resume=True, timeout=5.0, cache_dir=tmp_path / "c")
    )
    assert [r["scenario_id"] for r in records] == list(FIXTURE_IDS)  # nothing left to run: the stand-in records


def test_an_old_config_json_of_strings_is_compared_by_its_values(fixture_scenarios, tmp_path):
    """config.json as simbench wrote it before typed values: ``"config"`` held every option as text."""
    out = tmp_path / "run"
    config = RunConfig("idm", "fixtures", FIXTURE_IDS, out)
    _run_folder(out, config, records=FIXTURE_IDS)
    old = json.loads((out / "config.json").read_text())
    old["config"] = {k: str(v) for k, v in asdict(config).items() if k != "scenario_ids"}
    del old["scenario_set"]
    (out / "config.json").write_text(json.dumps(old))
    records, _ = run_suite(RunConfig("idm", "fixtures", FIXTURE_IDS, out, resume=True))  # the same run: accepted
    assert len(records) == len(FIXTURE_IDS)
    (out / "config.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match=r"policy 'idm', not 'constant_velocity'; seed 0, not 2"):
        run_suite(RunConfig("constant_velocity", "fixtures", FIXTURE_IDS, out, resume=True, seed=2))


def test_records_without_a_config_json_are_not_resumed(fixture_scenarios, tmp_path):
    out = tmp_path / "run"
    _run_folder(out, RunConfig("idm", "fixtures", FIXTURE_IDS, out), records=FIXTURE_IDS[:1])
    (out / "config.json").unlink()
    with pytest.raises(ValueError, match=r"results.jsonl has no config.json beside it"):
        run_suite(RunConfig("idm", "fixtures", FIXTURE_IDS, out, resume=True))


# --- config.json ------------------------------------------------------------------------------------


def test_config_json_stores_typed_values(tmp_path):
    record = run_config_record(RunConfig("idm", "smoke", ("curve-0001",), tmp_path / "run"), "1")
    options = json.loads(json.dumps(record))["config"]
    assert options["resume"] is False and options["cache_dir"] is None
    assert options["out"] == str(tmp_path / "run") and options["workers"] == 1 and options["seed"] == 0
    assert options["timeout"] == 900.0 and options["record"] == "failures"
    assert record["scenarios"] == 1 and len(record["scenario_set"]) == 16  # what the run covers, not a list of 600 ids


# --- simbench eval --resume -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scene_cache(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("cache") / "example"
    write_scene_cache(folder, [load_scene(EXAMPLES / "lead_vehicle.json")])
    return folder


@pytest.fixture(scope="module")
def eval_folder(scene_cache, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "cv"
    evaluate("constant_velocity", scene_cache, "navsim-v1.1", out, workers=1, record="none")
    return out


def test_an_eval_resume_with_another_policy_or_preset_is_refused(scene_cache, eval_folder, capsys):
    written = {p.name: p.read_bytes() for p in eval_folder.iterdir() if p.is_file()}
    with pytest.raises(ValueError, match=rf"--resume: {eval_folder} was made with policy 'constant_velocity', not 'idm'"):
        evaluate("idm", scene_cache, "navsim-v1.1", eval_folder, resume=True, record="none")
    code = main(["eval", "--policy", "constant_velocity", "--cache", str(scene_cache), "--preset", "navsim-v2.2",
                 "--out", str(eval_folder), "--resume", "--record", "none"])
    assert code == 2
    assert "preset 'navsim-v1.1', not 'navsim-v2.2'" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in eval_folder.iterdir() if p.is_file()} == written


def test_an_eval_resume_with_other_workers_and_the_cache_path_written_otherwise_goes_on(
    scene_cache, eval_folder, capsys, monkeypatch, tmp_path
):
    out = tmp_path / "cv"
    shutil.copytree(eval_folder, out)
    monkeypatch.chdir(scene_cache.parent)
    code = main(["eval", "--policy", "constant_velocity", "--cache", scene_cache.name, "--workers", "3",
                 "--out", str(out), "--resume", "--record", "none"])
    assert code == 0
    assert f"resuming {out}: 1 of 1 scenarios already done (skipped), 0 left" in capsys.readouterr().err


def test_an_eval_resume_on_another_cache_or_one_grown_since_is_refused(scene_cache, eval_folder, tmp_path):
    other = write_scene_cache(tmp_path / "other", [load_scene(EXAMPLES / "lead_vehicle.json")])
    with pytest.raises(ValueError, match=r"was made with cache '.*/example', not '.*/other'; resume"):
        evaluate("constant_velocity", other.folder, "navsim-v1.1", eval_folder, resume=True, record="none")
    out = tmp_path / "cv"
    shutil.copytree(eval_folder, out)
    config = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps(config | {"scenes": 0}))  # the cache had fewer scenes then
    with pytest.raises(ValueError, match=r"was made with scenes 0, not 1; resume"):
        evaluate("constant_velocity", scene_cache, "navsim-v1.1", out, resume=True, record="none")


# --- simbench cache build --resume ------------------------------------------------------------------


def test_a_cache_build_resume_with_other_options_or_suite_names_each_difference(tmp_path):
    init_cache(tmp_path / "c", CacheOptions(), False, "smoke", ("curve-0001",))
    with pytest.raises(CacheError, match=r"was made with native_10hz False, not True; suite 'smoke', not 'test'; resume"):
        init_cache(tmp_path / "c", CacheOptions(native_10hz=True), True, "test", ("curve-0002",))
    init_cache(tmp_path / "c", CacheOptions(), True, "smoke", ("curve-0001",))  # the same build goes on


def test_a_cache_build_of_another_suite_into_a_cache_is_refused_by_the_cli(fixture_scenarios, tmp_path, capsys):
    out = tmp_path / "cache"
    init_cache(out, CacheOptions(reference_version=PDMClosed.version), False, "fixtures", FIXTURE_IDS)  # as a build records it
    (tmp_path / "other.yaml").write_text("scenarios: [curve-0002]\n")
    assert main(["cache", "build", "--suite", str(tmp_path / "other.yaml"), "--out", str(out), "--resume"]) == 2
    assert f"--resume: {out} was made with suite 'fixtures', not 'other'; resume" in capsys.readouterr().err
    assert not (out / "scenes").exists()


def test_a_cache_build_resume_under_another_build_version_is_refused_by_the_cli(fixture_scenarios, tmp_path, capsys):
    out = tmp_path / "cache"
    old = CacheOptions(reference_version=PDMClosed.version, build_version=f"{BUILD_VERSION - 1} (SUMO {sumo_version()})")
    init_cache(out, old, False, "fixtures", FIXTURE_IDS)  # as the previous build version recorded it
    assert main(["cache", "build", "--suite", "fixtures", "--out", str(out), "--resume"]) == 2
    want = f"build_version '{BUILD_VERSION - 1} (SUMO {sumo_version()})', not '{BUILD_VERSION} (SUMO {sumo_version()})'"
    assert want in capsys.readouterr().err
    assert not (out / "scenes").exists()


def test_a_cache_of_an_older_simbench_without_a_suite_still_resumes(tmp_path):
    (tmp_path / "c").mkdir()
    meta = {"format": "simbench-scene-cache", "version": VERSION, "options": asdict(CacheOptions())}
    (tmp_path / "c" / "cache.json").write_text(json.dumps(meta))
    init_cache(tmp_path / "c", CacheOptions(), True, "smoke", ("curve-0001",))
    with pytest.raises(CacheError, match="two_stage_every 0.0, not 1.0"):
        init_cache(tmp_path / "c", CacheOptions(two_stage_every=1.0), True, "smoke", ("curve-0001",))


# --- unknown or broken scenarios ----------------------------------------------------------------------


def test_an_unknown_scenario_is_a_usage_error_and_makes_no_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--policy", "idm", "--scenario", "nosuch-0001"]) == 2
    assert "scenario 'nosuch-0001': unknown family 'nosuch'" in capsys.readouterr().err
    assert main(["run", "--policy", "idm", "--scenario", "curve"]) == 2
    assert "scenario id 'curve': expected FAMILY-SEED" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_a_spec_error_in_a_requested_family_stops_the_run_before_it_starts(tmp_path, monkeypatch, capsys):
    root = tmp_path / "scenarios"
    (root / "families").mkdir(parents=True)
    (root / "suites").mkdir()
    for name in ("curve", "follow_stop"):
        (root / "families" / f"{name}.yaml").write_text((FIXTURES / "families" / f"{name}.yaml").read_text())
    broken = (FIXTURES / "families" / "parked_ahead.yaml").read_text().replace("duration:", "durration:")
    (root / "families" / "parked_ahead.yaml").write_text(broken)
    (root / "suites" / "mine.yaml").write_text("families: [curve, parked_ahead, follow_stop]\nseeds: [1]\n")
    monkeypatch.setenv("SIMBENCH_SCENARIOS", str(root))
    out = tmp_path / "run"
    assert main(["run", "--policy", "idm", "--suite", "mine", "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "parked_ahead.yaml" in err and "durration" in err
    assert not out.exists()
    with pytest.raises(ValueError, match="durration"):
        build_cache(load_suite("mine").scenario_ids, "mine", tmp_path / "cache", CacheOptions())
    assert not (tmp_path / "cache").exists()


def test_a_one_scenario_run_is_labelled_and_named_by_its_scenario(fixture_scenarios, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--policy", "constant_velocity", "--scenario", "follow_stop-0001", "--workers", "1",
                 "--record", "none"]) == 0
    folder = tmp_path / "runs" / "constant_velocity-follow_stop-0001"
    assert json.loads((folder / "config.json").read_text())["suite"] == "follow_stop-0001"
    printed = capsys.readouterr()
    assert "on smoke" not in printed.out + printed.err
    assert "constant_velocity on follow_stop-0001" in (folder / "report.md").read_text()
    assert not (tmp_path / "runs" / "constant_velocity-smoke").exists()


# --- interrupted runs -------------------------------------------------------------------------------


def _children(pid: int) -> list[int]:
    """The live child processes of ``pid`` (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except OSError:
        return False


def _wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up after {seconds:.0f} s waiting for {what}")
        time.sleep(0.2)


def _kill_and_wait_for_workers(parent: subprocess.Popen, workers: list[int], seconds: float) -> None:
    """``kill -9`` the parent; its ``workers`` must then exit within ``seconds``."""
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=30)
    _wait_for(lambda: not any(_alive(w) for w in workers), seconds, "the workers to exit after their parent was killed")


def _kill_all(pids: list[int]) -> None:
    """What a failed test leaves running, killed."""
    for pid in pids:
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds the workers in /proc")
def test_workers_of_a_killed_run_exit_quietly_and_resume_says_what_is_left(fixture_scenarios, tmp_path, capsys):
    out = tmp_path / "run"
    stderr = tmp_path / "stderr.txt"
    command = [sys.executable, "-m", "simbench.cli", "run", "--policy", "idm", "--suite", "fixtures", "--workers", "2",
               "--out", str(out), "--record", "none"]
    with open(stderr, "w") as err:
        parent = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    workers: list[int] = []
    try:
        _wait_for(lambda: len(_children(parent.pid)) >= 2, 120, "two worker processes")
        workers = _children(parent.pid)
        results = out / "results.jsonl"
        _wait_for(lambda: results.exists() and results.read_text().count("\n") >= 1, 300, "the first result")
        _kill_and_wait_for_workers(parent, workers, 120)
    finally:
        _kill_all([parent.pid, *workers])
    text = stderr.read_text()
    assert "Traceback" not in text and "BrokenPipeError" not in text and "EOFError" not in text, text

    done = len([line for line in (out / "results.jsonl").read_text().splitlines() if line.strip()])
    assert 1 <= done <= len(FIXTURE_IDS)
    capsys.readouterr()
    assert main(["run", "--policy", "idm", "--suite", "fixtures", "--workers", "2", "--out", str(out), "--resume",
                 "--record", "none"]) == 0
    left = len(FIXTURE_IDS) - done
    assert f"resuming {out}: {done} of 3 scenarios already done (skipped), {left} left" in capsys.readouterr().err
    assert sorted(json.loads(line)["scenario_id"] for line in (out / "results.jsonl").read_text().splitlines()) == sorted(
        FIXTURE_IDS
    )


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds the workers in /proc")
def test_pool_workers_with_exit_with_parent_end_when_their_parent_is_killed(tmp_path):
    # What `simbench train`'s feature workers do: a ProcessPoolExecutor with the initializer. Without it, a killed
    # parent's idle workers waited for good (each holds a write end of its task queue, so it never reads EOF).
    script = tmp_path / "parent.py"
    script.write_text(
        "import time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from multiprocessing import get_context\n"
        "import simbench\n"
        "if __name__ == '__main__':\n"
        "    pool = ProcessPoolExecutor(2, mp_context=get_context('spawn'), initializer=simbench.exit_with_parent)\n"
        "    list(pool.map(abs, [1, 2, 3, 4]))\n"
        "    print('ready', flush=True)\n"
        "    time.sleep(600)\n"
    )
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, start_new_session=True)
    workers: list[int] = []
    try:
        assert parent.stdout.readline().strip() == "ready"
        _wait_for(lambda: len(_children(parent.pid)) >= 2, 60, "the pool's workers")
        workers = _children(parent.pid)  # the two workers (and the resource tracker)
        _kill_and_wait_for_workers(parent, workers, 60)
    finally:
        _kill_all([parent.pid, *workers])
