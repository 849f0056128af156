"""``simbench train wamflow`` end to end on a tiny hand-built cache: checkpoint, curves, determinism, resume, errors."""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

from policies.wamflow import curves, train
from policies.wamflow.checkpoint import load_checkpoint
from policies.wamflow.data import DataError, FeatureConfig, load_training_set, slowing_rows, validation_mask
from policies.wamflow.optimization import batch_rows, lr_at
from policies.wamflow.train import main
from simbench import SceneMeta, Trajectory, load_scene
from simbench.scene.binary_form import save_scene_binary
from simbench.scene.cache import CacheEntry, CacheOptions, init_cache, record_scenario

EXAMPLE = Path(__file__).resolve().parents[1] / "scenarios" / "examples" / "lead_vehicle.json"
TINY = ["--raster-size", "24", "--raster-resolution", "4", "--patch", "12", "--d-model", "32", "--layers", "1",
        "--heads", "2", "--embed-dim", "16", "--batch-size", "8", "--workers", "0", "--threads", "1"]
TIMES = 0.5 * np.arange(1, 9)


def _scene(scenario: int, k: int):
    """The example scene with the ego at speed v and the human driving straight on at v: scenario ``s<scenario>``."""
    base = load_scene(EXAMPLE)
    v = 4.0 + scenario + 0.5 * k
    human = np.zeros((1, 8, 3))
    human[0, :, 0] = v * TIMES
    ego = replace(base.ego, velocity=np.array([v, 0.0]))
    meta = SceneMeta(f"s{scenario}@{k:04d}", f"s{scenario}", scenario, 0.5 * k)
    return replace(base, meta=meta, ego=ego, human=Trajectory(human, 0.5))


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    """6 scenarios x 3 scenes: a cache as ``simbench cache build`` lays it out."""
    return _build_cache(tmp_path_factory.mktemp("tiny-cache"), _scene)


def _build_cache(folder: Path, make_scene) -> Path:
    init_cache(folder, CacheOptions(reference_policy="given", reference_preset=""), resume=False)
    for scenario in range(6):
        entries = []
        for k in range(3):
            scene = make_scene(scenario, k)
            relative = f"scenes/s{scenario}/{5 * k:04d}.bin"
            save_scene_binary(scene.validate(), folder / relative)
            entry = CacheEntry(scene.meta.scene_id, f"s{scenario}", "straight", scenario, "train", 5 * k, relative)
            entries.append(asdict(entry))
        record_scenario(folder, f"s{scenario}", "ok", entries)
    return folder


def _train(cache: Path, out: Path, *extra: str) -> int:
    argv = ["--cache", str(cache), "--out", str(out), "--features", str(cache.parent / "features"), *TINY,
            "--stage1-steps", "3", "--steps", "3", "--checkpoint-every", "6", "--val-every", "6", "--val-scenes", "2",
            "--val-steps", "2", "--log-every", "1", "--warmup", "2", "--val-fraction", "0.2", *extra]
    return main(argv)


def _weights(out: Path) -> dict[str, np.ndarray]:
    return load_file(str(out / "model.safetensors"))


def _losses(out: Path) -> list[tuple]:
    return [(r["step"], r["stage"], r["loss"], r["ce"], r["l_num"], r["lr"]) for r in curves.read_rows(out / "curves.csv")]


@pytest.fixture(scope="module")
def straight(cache, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "straight"
    assert _train(cache, out) == 0
    return out


def test_training_writes_a_loadable_checkpoint_curves_and_a_plot(straight, cache):
    model, config = load_checkpoint(straight)
    assert config["steps"] == 6 and config["objective"] == "dfm" and config["embedding"] == "metric"
    assert config["model"]["d_model"] == 32 and config["data_hash"] == load_training_set(
        cache, FeatureConfig(24, 4.0, agent_past=config["model"]["agent_past"]), cache.parent / "features").data_hash
    trained = config["trained"]
    assert trained["data"]["scenes"] == 18 and 0 < trained["data"]["val_scenes"] < 18
    assert 0.0 <= trained["final"]["val_pdms"] <= 1.0 and trained["final"]["val_l2"] >= 0.0
    assert {"platform", "cpu_count", "torch"} <= set(trained["machine"])
    rows = curves.read_rows(straight / "curves.csv")
    assert [r["step"] for r in rows] == [1, 2, 3, 4, 5, 6]
    assert [r["stage"] for r in rows] == ["stage1"] * 3 + ["sft"] * 3
    assert all(r["l_num"] is not None for r in rows[:3]) and all(r["l_num"] is None for r in rows[3:])
    assert [r["val_pdms"] is not None for r in rows] == [False] * 5 + [True]
    assert (straight / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_same_seed_gives_the_same_weights_and_another_seed_others(straight, cache, tmp_path):
    again, other = tmp_path / "again", tmp_path / "other"
    assert _train(cache, again) == 0 and _train(cache, other, "--seed", "1") == 0
    w, w_again, w_other = _weights(straight), _weights(again), _weights(other)
    assert all(np.array_equal(w[k], w_again[k]) for k in w)
    assert not all(np.array_equal(w[k], w_other[k]) for k in w)
    assert _losses(straight) == _losses(again)


def test_resume_continues_exactly_where_a_stopped_run_left_off(straight, cache, tmp_path, monkeypatch):
    out = tmp_path / "halves"
    assert _train(cache, out, "--stop-at", "4") == 0  # one SFT step in, the numeric table frozen since step 3
    assert load_checkpoint(out)[1]["steps"] == 4 and [r["step"] for r in curves.read_rows(out / "curves.csv")][-1] == 4
    at_4 = _weights(out)
    # the resumed run keeps its recorded validation scenarios, whatever the held-out rule says now
    monkeypatch.setattr(train, "validation_mask", lambda scenario_ids, fraction: scenario_ids == "s0")
    assert _train(cache, out, "--resume") == 0
    w, w_resumed = _weights(straight), _weights(out)
    assert all(np.array_equal(w[k], w_resumed[k]) for k in w)
    assert _losses(straight) == _losses(out)
    # SFT leaves the numeric table (the metric) as stage 1 left it, and trains the rest
    assert np.array_equal(at_4["numeric.weight"], w["numeric.weight"])
    assert not np.array_equal(at_4["head.weight"], w["head.weight"])


def _state_tensors(out: Path, prefix: str) -> dict[str, np.ndarray]:
    return {k[len(prefix):]: v for k, v in load_file(str(out / "trainer_state.safetensors")).items() if k.startswith(prefix)}


def test_ema_ships_the_moving_average_of_the_weights_step_by_step_and_resumes_exactly(straight, cache, tmp_path):
    decay, out = 0.75, tmp_path / "ema"
    raw, average = [], []
    for step in range(1, 7):  # one step a session: the raw weights and the average after each step
        assert _train(cache, out, "--ema", str(decay), "--stop-at", str(step), *(["--resume"] if step > 1 else [])) == 0
        raw.append(_state_tensors(out, "model."))
        average.append(_state_tensors(out, "ema.module."))
        assert int(_state_tensors(out, "ema.")["n_averaged"]) == step
    # the raw weights are exactly the run without --ema: the average only reads them
    assert all(np.array_equal(raw[-1][k], v) for k, v in _weights(straight).items())
    for k in raw[0]:
        np.testing.assert_array_equal(average[0][k], raw[0][k])  # the first update copies the weights
        expected = raw[0][k].astype(np.float64)
        for r in raw[1:]:
            expected = decay * expected + (1 - decay) * r[k]
        np.testing.assert_allclose(average[-1][k], expected, rtol=1e-5, atol=1e-6)
    shipped = _weights(out)
    assert all(np.array_equal(shipped[k], average[-1][k]) for k in shipped)  # the checkpoint is the average
    assert not np.array_equal(shipped["head.weight"], raw[-1]["head.weight"])
    config = load_checkpoint(out)[1]
    assert config["trained"]["ema"] == decay and config["trained"]["settings"]["ema"] == decay
    straight_ema = tmp_path / "ema-straight"  # six steps in one session: the same average, bit for bit
    assert _train(cache, straight_ema, "--ema", str(decay)) == 0
    assert all(np.array_equal(_weights(straight_ema)[k], v) for k, v in shipped.items())


def test_ema_is_a_weight_setting_and_must_be_a_decay(straight, cache, tmp_path, capsys):
    capsys.readouterr()
    assert _train(cache, straight, "--resume", "--ema", "0.9") == 2
    assert "--ema None there, 0.9 now" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.build_parser().parse_args(["--cache", "c", "--out", "o", "--ema", "1"])
    assert "expected a decay in [0, 1), got 1" in capsys.readouterr().err


def test_a_spent_wall_budget_stops_cleanly_with_a_checkpoint(cache, tmp_path, capsys):
    out = tmp_path / "budget"
    assert _train(cache, out, "--max-minutes", "1e-9") == 0
    assert load_checkpoint(out)[1]["steps"] == 1 and (out / "trainer_state.safetensors").exists()
    assert "--resume" in capsys.readouterr().err


@pytest.mark.parametrize("variant", [["--objective", "ar"], ["--embedding", "plain"]], ids=["ar", "plain"])
def test_the_ar_twin_and_the_plain_ablation_train_without_l_num(variant, cache, tmp_path):
    out = tmp_path / variant[1]
    assert _train(cache, out, *variant, "--stage1-steps", "1", "--steps", "1") == 0
    model, config = load_checkpoint(out)
    assert config["objective"] == model.config.objective == ("ar" if "ar" in variant else "dfm")
    assert config["embedding"] == "plain" and config["steps"] == 2
    rows = curves.read_rows(out / "curves.csv")
    assert all(r["l_num"] is None for r in rows) and rows[-1]["val_pdms"] is not None
    assert [r["stage"] for r in rows] == (["ar", "ar"] if "ar" in variant else ["stage1", "sft"])


def test_resume_with_another_setting_is_refused_naming_it(straight, cache, capsys):
    capsys.readouterr()
    assert _train(cache, straight, "--resume", "--lr", "0.01") == 2
    err = capsys.readouterr().err
    assert "--lr 0.001 there, 0.01 now" in err and str(straight) in err


def test_a_new_run_into_a_trained_folder_and_a_resume_of_nothing_are_refused(straight, cache, tmp_path, capsys):
    capsys.readouterr()
    assert _train(cache, straight) == 2
    assert "already holds a checkpoint" in capsys.readouterr().err
    assert _train(cache, tmp_path / "empty", "--resume") == 2
    assert "holds no run to resume" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["missing", "not a cache"])
def test_a_missing_or_non_cache_folder_is_a_clear_error(kind, tmp_path, capsys):
    folder = tmp_path / "nothing"
    if kind == "not a cache":
        folder.mkdir()
        (folder / "readme.txt").write_text("hello")
    assert main(["--cache", str(folder), "--out", str(tmp_path / "out"), *TINY]) == 2
    err = capsys.readouterr().err
    assert str(folder) in err and "Traceback" not in err


def test_validation_holds_out_whole_scenarios():
    scenarios = np.array([f"s{i // 4}" for i in range(80)])  # 20 scenarios of 4 scenes
    held = validation_mask(scenarios, 0.3)
    assert held.any() and not held.all()
    for name in set(scenarios):
        assert len(set(held[scenarios == name])) == 1  # a scenario is all in or all out
    assert np.array_equal(validation_mask(scenarios[::-1], 0.3), held[::-1])  # order does not matter
    assert validation_mask(scenarios[:8], 0.01).sum() == 4 and not validation_mask(scenarios, 0.0).any()


def test_batches_visit_every_row_once_per_epoch_and_the_schedule_warms_up_then_decays():
    rows = np.concatenate([batch_rows(10, 4, s, seed=3) for s in range(5)])  # 20 draws = 2 epochs
    assert sorted(rows[:10]) == list(range(10)) and sorted(rows[10:]) == list(range(10))
    assert np.array_equal(batch_rows(10, 4, 2, seed=3), batch_rows(10, 4, 2, seed=3))
    lrs = [lr_at(s, 100, 1e-3, 10) for s in range(100)]
    assert lrs[0] == pytest.approx(1e-4) and lrs[9] == pytest.approx(1e-3)
    assert all(a >= b for a, b in zip(lrs[9:], lrs[10:])) and lrs[-1] == pytest.approx(1e-4, rel=0.05)


def test_the_features_are_stored_once_and_read_back_equal(cache, tmp_path):
    config = FeatureConfig(24, 4.0)
    first = load_training_set(cache, config, tmp_path)
    (stored,) = tmp_path.glob("*.npz")
    mtime = stored.stat().st_mtime_ns
    again = load_training_set(cache, config, tmp_path)
    assert stored.stat().st_mtime_ns == mtime
    assert np.array_equal(first.raster_bits, again.raster_bits) and np.array_equal(first.target, again.target)
    inputs = again.inputs(np.arange(3))
    assert inputs.raster.shape == (3, 5, 24, 24) and set(np.unique(inputs.raster)) <= {0, 1}
    assert again.target[0, 0] == 10000 + 200  # scene s0@0000: x1 = 4 m/s x 0.5 s = 2.00 m
    assert json.dumps(again.clip_report())


@pytest.fixture(scope="module")
def on_policy_cache(tmp_path_factory) -> Path:
    """The first 4 scenarios of ``cache`` as an on-policy cache: the logged future drives on at v, the reference
    plan (0.1 s) brakes to a stop at 1 m/s^2: the label to learn."""
    folder = tmp_path_factory.mktemp("tiny-on-policy")
    init_cache(folder, CacheOptions(reference_policy="given", reference_preset="", driver="idm"), resume=False)
    t = 0.1 * np.arange(1, 41)
    for scenario in range(4):
        entries = []
        for k in range(3):
            scene = _scene(scenario, k)
            v = float(scene.ego.velocity[0])
            braking = np.zeros((1, 40, 3))
            braking[0, :, 0] = np.where(t < v, v * t - 0.5 * t**2, 0.5 * v * v)
            scene = replace(scene, reference=Trajectory(braking, 0.1))
            relative = f"scenes/s{scenario}/{5 * k:04d}.bin"
            save_scene_binary(scene.validate(), folder / relative)
            entries.append(asdict(CacheEntry(scene.meta.scene_id, f"s{scenario}", "straight", scenario, "train", 5 * k,
                                             relative)))
        record_scenario(folder, f"s{scenario}", "ok", entries)
    return folder


def test_an_on_policy_cache_trains_on_its_reference_plans_at_half_seconds(on_policy_cache, tmp_path):
    data = load_training_set(on_policy_cache, FeatureConfig(24, 4.0), tmp_path)
    row = int(np.flatnonzero(data.scene_ids == "s0@0000")[0])  # v = 4 m/s: x(t) = 4t - t^2/2 until t = 4 s
    x = (data.target[row, 0::2] - 10000) / 100.0
    assert x == pytest.approx(4 * TIMES - 0.5 * TIMES**2, abs=0.005)
    assert np.all(data.target[:, 1::2] == 10000)


def test_extra_caches_train_with_the_main_one_and_are_never_validated_on(straight, cache, on_policy_cache, tmp_path):
    out = tmp_path / "with-extra"
    assert _train(cache, out, "--extra-cache", str(on_policy_cache)) == 0
    config = json.loads((out / "config.json").read_text())
    data = config["trained"]["data"]
    assert data["extra_caches"] == [str(on_policy_cache)] and data["scenes"] == 18 + 12
    assert data["train_scenes"] + data["val_scenes"] == 30
    # one validation split by scenario over both caches: a held-out scenario is held out of both
    ids = np.array([f"s{s}" for s in range(6)] * 3 + [f"s{s}" for s in range(4)] * 3)
    assert data["val_scenes"] == int(validation_mask(ids, 0.2).sum())
    assert config["data_hash"] != json.loads((straight / "config.json").read_text())["data_hash"]
    assert not np.array_equal(_weights(out)["head.weight"], _weights(straight)["head.weight"])


def test_init_starts_from_a_checkpoints_weights_and_config(straight, cache, tmp_path, capsys):
    out = tmp_path / "fine-tuned"
    # the size flags of _train's TINY set d_model 32; --init's checkpoint decides, and lr 1e-12 leaves its weights
    assert _train(cache, out, "--init", str(straight), "--stage1-steps", "0", "--steps", "1", "--lr", "1e-12",
                  "--d-model", "64") == 0
    model, config = load_checkpoint(out)
    assert model.config == load_checkpoint(straight)[0].config
    base = json.loads((straight / "config.json").read_text())
    assert config["trained"]["init"] == {"path": str(straight), "weights_sha256": base["weights_sha256"], "steps": 6,
                                         "git_revision": base["git_revision"]}
    assert config["trained"]["settings"]["init"] == str(straight)
    assert "--d-model" not in config["trained"]["command"] and f"--init {straight}" in config["trained"]["command"]
    for name, want in _weights(straight).items():
        assert np.allclose(_weights(out)[name], want, atol=1e-6), name
    assert _train(cache, tmp_path / "ar", "--init", str(straight), "--objective", "ar") == 2
    assert "a 'dfm' checkpoint, not --objective 'ar'" in capsys.readouterr().err
    assert _train(cache, tmp_path / "none", "--init", str(tmp_path / "missing")) == 2
    assert "no such checkpoint folder" in capsys.readouterr().err


def test_targets_can_be_every_scenes_reference_plan_under_another_data_hash(cache, on_policy_cache, tmp_path):
    config = FeatureConfig(24, 4.0)
    own = load_training_set(on_policy_cache, config, tmp_path)
    human = load_training_set(on_policy_cache, config, tmp_path, target="human")
    assert own.data_hash != human.data_hash and not np.array_equal(own.target, human.target)
    row = int(np.flatnonzero(human.scene_ids == "s0@0000")[0])  # the logged future drives on at 4 m/s
    assert (human.target[row, 0::2] - 10000) / 100.0 == pytest.approx(4 * TIMES, abs=0.005)
    expert, reference = load_training_set(cache, config, tmp_path), load_training_set(cache, config, tmp_path, target="reference")
    assert reference.data_hash != expert.data_hash
    assert load_training_set(cache, config, tmp_path, target="human").data_hash == expert.data_hash  # the cache's own
    with pytest.raises(DataError, match="target: expected one of"):
        load_training_set(cache, config, tmp_path, target="plan")


def test_perturbed_copies_train_beside_the_scenes_they_copy(straight, cache, on_policy_cache, tmp_path, capsys):
    out = tmp_path / "perturbed"
    assert _train(cache, out, "--perturbed-copies", "2") == 0
    config = json.loads((out / "config.json").read_text())
    assert config["trained"]["data"]["scenes"] == 18 * 3 and config["trained"]["settings"]["perturbed_copies"] == 2
    # held out by scenario: the copies of a held-out scene are held out with it
    alone = json.loads((straight / "config.json").read_text())["trained"]["data"]
    assert config["trained"]["data"]["val_scenes"] == 3 * alone["val_scenes"]
    copies = load_training_set(cache, FeatureConfig(24, 4.0), tmp_path, perturbations=train.Perturbations(copies=2))
    assert len(copies) == 36 and copies.scene_ids[0] == "s0@0000~p0" and copies.scene_ids[1] == "s0@0000~p1"
    assert not np.array_equal(copies.raster_bits[0], copies.raster_bits[1])  # drawn from the moved ego
    with pytest.raises(DataError, match="perturbed copies recover to the human future"):
        load_training_set(on_policy_cache, FeatureConfig(24, 4.0), tmp_path, perturbations=train.Perturbations())


def test_a_slowing_weight_repeats_the_scenes_whose_human_future_slows_down(cache, tmp_path):
    def braking(scenario: int, k: int):
        """Scenarios 0 and 3 brake: the human covers 60 % of the constant-speed distance (below the 75 % bar)."""
        scene = _scene(scenario, k)
        if scenario % 3:
            return scene
        human = scene.human.poses.copy()
        human[0, :, 0] *= 0.6
        return replace(scene, human=Trajectory(human, 0.5))

    folder = _build_cache(tmp_path / "braking-cache", braking)
    data = load_training_set(folder, FeatureConfig(24, 4.0), tmp_path / "features")
    expected = np.array([s.split("@")[0] in ("s0", "s3") for s in data.scene_ids])
    np.testing.assert_array_equal(slowing_rows(data), expected)
    # (its own features folder: the data hash covers the cache's index, which the two caches share, not its scenes)
    assert not slowing_rows(load_training_set(cache, FeatureConfig(24, 4.0), tmp_path / "cruising")).any()
    plain, weighted = tmp_path / "plain", tmp_path / "weighted"
    assert _train(folder, plain) == 0 and _train(folder, weighted, "--slowing-weight", "3") == 0
    record = json.loads((weighted / "config.json").read_text())["trained"]
    held = validation_mask(data.scenario_ids, 0.2)
    assert record["data"]["train_scenes"] == int((~held).sum())
    assert record["data"]["train_rows_per_epoch"] == int((~held).sum() + 2 * (expected & ~held).sum())
    assert record["settings"]["slowing_weight"] == 3
    assert json.loads((plain / "config.json").read_text())["trained"]["settings"]["slowing_weight"] is None
    assert any(not np.array_equal(a, b) for a, b in zip(_weights(plain).values(), _weights(weighted).values()))
