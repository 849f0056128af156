"""WAM-Flow features, model, checkpoint and policy adapters, on a tiny config and hand-built straight-road scenes.

One DFM model is trained here (module fixture, 150 Adam steps on 4 straight-road scenes, a few seconds): it is
the overfitting test and the trained policy of the lane test. Everything else uses untrained tiny models.
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from policies.wamflow.checkpoint import CONFIG, WEIGHTS, CheckpointError, load_checkpoint, save_checkpoint
from policies.wamflow.features import (
    ModelInputs,
    inputs_from_observations,
    poses_from_codes,
    target_codes,
    targets_from_scenes,
)
from policies.wamflow.model import ModelConfig, WamFlowModel
from policies.wamflow.path import MetricPath
from policies.wamflow.policy import WamFlow, WamFlowAR, WamFlowAROptions, WamFlowOptions, plan_seed
from policies.wamflow.tokenizer import NUM_CODES, Special, encode
from simbench import ScenarioInfo, Trajectory, observation_from_scene
from simbench.scene.builder import constant_speed_plan, make_scene, straight_road

TINY = dict(d_model=32, layers=1, heads=2, embed_dim=16, raster_size=24, raster_resolution=4.0, patch=12)
META = dict(data_hash="test", git_revision="test", steps=0, embedding="metric")
TRAIN_SPEEDS = (0.0, 4.0, 8.0, 12.0)  # [m/s]


def _scene(speed: float, scene_id: str = "hand-built"):
    """Ego at the origin heading east on a 2-lane straight road; the human drives on at ``speed``, in lane."""
    return make_scene(straight_road(lanes=2), ego_speed=speed, human=constant_speed_plan(speed), scene_id=scene_id)


def _observation(speed: float):
    return observation_from_scene(_scene(speed))


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """Tiny models run fastest on one thread (and the CI machine's cores are shared)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _new_model(objective: str, seed: int = 0) -> WamFlowModel:
    torch.manual_seed(seed)
    return WamFlowModel(ModelConfig(objective=objective, **TINY))


@functools.cache
def _tiny(objective: str, seed: int = 0) -> WamFlowModel:
    """An untrained tiny model in eval mode, built once (building the numeric table costs a little): do not modify it."""
    return _new_model(objective, seed).eval()


def _inputs(model: WamFlowModel, speeds) -> ModelInputs:
    return inputs_from_observations([_observation(v) for v in speeds], model.config)[0]


@pytest.fixture(scope="module")
def trained_dfm(tmp_path_factory):
    """(checkpoint folder, CE losses): a tiny DFM model fitted to 4 straight-road scenes, x_t drawn from the metric path."""
    scenes = [_scene(v) for v in TRAIN_SPEEDS]
    model = _new_model("dfm").train()
    inputs = inputs_from_observations([observation_from_scene(s) for s in scenes], model.config)[0].to_torch()
    x_1 = torch.from_numpy(targets_from_scenes(scenes)[0])
    path, g = MetricPath(model.numeric), torch.Generator().manual_seed(0)
    table = [model.numeric.weight]
    rest = [p for n, p in model.named_parameters() if n != "numeric.weight"]
    optimiser = torch.optim.Adam([{"params": rest}, {"params": table, "lr": 3e-2}], lr=1e-2)
    losses = []
    for _ in range(150):
        t = torch.rand(len(x_1), generator=g) * 0.999
        logits = model(inputs, path.sample(x_1, t, g))
        loss = F.cross_entropy(logits.flatten(0, 1), x_1.flatten())
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    folder = tmp_path_factory.mktemp("wamflow") / "dfm"
    save_checkpoint(folder, model.eval(), {**META, "steps": 150})
    return folder, losses


@pytest.fixture(scope="module")
def untrained_ar(tmp_path_factory):
    folder = tmp_path_factory.mktemp("wamflow") / "ar"
    save_checkpoint(folder, _tiny("ar"), META)
    return folder


# --- features ---------------------------------------------------------------------------------------------------

def test_inputs_hold_raster_command_and_ego_codes():
    config = ModelConfig(**TINY)
    obs = [_observation(8.0), _observation(150.0)]  # 150 m/s lies outside the codebook
    inputs, clipped = inputs_from_observations(obs, config)
    assert inputs.raster.shape == (2, 5, 24, 24) and inputs.raster.dtype == np.uint8
    assert set(np.unique(inputs.raster)) <= {0, 1} and inputs.raster[:, 0].any()  # the road is drivable
    assert inputs.command.tolist() == [Special.CMD_STRAIGHT] * 2
    assert inputs.ego[0].tolist() == encode(np.array([8.0, 0.0, 0.0, 0.0])).codes.tolist()
    assert inputs.ego[1, 0] == NUM_CODES - 1 and clipped == 1


def test_the_past_boxes_channel_shows_where_the_agents_were_and_tells_parked_from_moving():
    from dataclasses import replace as with_fields

    from simbench.scene.builder import agent, agent_tracks
    # 16 past frames at 0.1 s, the last one t0: a car driving at 5 m/s ahead in lane, one parked in the left lane
    past = agent_tracks([agent("moving", 5.0, speed=5.0), agent("parked", 20.0, y=3.5)], num_frames=16)
    obs = with_fields(_observation(8.0), agents=past)
    config = ModelConfig(**(TINY | dict(raster_size=48, raster_resolution=1.0, patch=12)), agent_past=10)
    now, before = obs.agent_boxes(0, 48, 1.0), obs.agent_boxes(10, 48, 1.0)
    np.testing.assert_array_equal(now, obs.raster(48, 1.0)[3])  # the raster's own agent channel
    rows = lambda grid, col: np.flatnonzero(grid[:, col])  # noqa: E731  rows (x = 24 - row - 0.5) of one column
    lane, left = 24, 24 - 4  # columns at y = -0.5 m and y = 3.5 m
    # the moving car's centre at 12.5 m now and at 7.5 m 1 s before (5 m/s), 4.5 m long: cells at 14.5 ... 10.5 m, then
    # 9.5 ... 5.5 m
    assert rows(now, lane).tolist() == list(range(9, 14)) and rows(before, lane).tolist() == list(range(14, 19))
    np.testing.assert_array_equal(now[:, left], before[:, left])  # parked: the same cells
    inputs, _ = inputs_from_observations([obs], config)
    assert inputs.raster.shape == (1, 6, 48, 48) and (inputs.raster[0, 5] == before).all()
    model = WamFlowModel(config)
    assert model(inputs.to_torch(), torch.zeros(1, 16, dtype=torch.int64)).shape == (1, 16, NUM_CODES)
    short = with_fields(obs, agents=agent_tracks([agent("moving", 5.0, speed=5.0)], num_frames=4))
    np.testing.assert_array_equal(short.agent_boxes(10, 48, 1.0), short.agent_boxes(3, 48, 1.0))  # the oldest frame
    with pytest.raises(ValueError, match="frames_ago: expected an integer >= 0, got -1"):
        obs.agent_boxes(-1)
    with pytest.raises(ValueError, match=r"ModelConfig.agent_past: expected an integer .* in \[0, 16\)"):
        ModelConfig(agent_past=16)


def test_a_margin_draws_agents_narrower_than_a_cell():
    from dataclasses import replace as with_fields

    from simbench import AgentType
    from simbench.scene.builder import agent, agent_tracks
    # a bicycle (1.75 m x 0.65 m) at y = -1 m, its centre 17.5 m ahead now (10 m 1.5 s before, at 5 m/s): at 1 m
    # cells no cell centre (0.5 m to each side of y = -1) lies inside it
    bicycle = agent("bicycle", 10.0, y=-1.0, speed=5.0, kind=AgentType.BICYCLE, length=1.75, width=0.65)
    obs = with_fields(_observation(8.0), agents=agent_tracks([bicycle], num_frames=16))
    assert obs.agent_boxes(0, 48, 1.0).sum() == 0 and obs.raster(48, 1.0)[3].sum() == 0
    grown = obs.agent_boxes(0, 48, 1.0, margin=0.5)
    assert np.argwhere(grown).tolist() == [[i, j] for i in (5, 6, 7) for j in (24, 25)]  # x 18.5 ... 16.5, y -0.5 / -1.5
    np.testing.assert_array_equal(obs.raster(48, 1.0, agent_margin=0.5)[3], grown)
    config = ModelConfig(**(TINY | dict(raster_size=48, raster_resolution=1.0, patch=12)), agent_past=10, agent_margin=0.5)
    inputs, _ = inputs_from_observations([obs], config)
    np.testing.assert_array_equal(inputs.raster[0, 3], grown)
    np.testing.assert_array_equal(inputs.raster[0, 5], obs.agent_boxes(10, 48, 1.0, margin=0.5))
    with pytest.raises(ValueError, match="margin: expected a finite number of metres >= 0, got -0.1"):
        obs.agent_boxes(0, 48, 1.0, margin=-0.1)
    with pytest.raises(ValueError, match=r"ModelConfig.agent_margin: expected metres in \[0, 2\], got 3.0"):
        ModelConfig(agent_margin=3.0)


def test_route_points_give_the_lateral_offset_and_heading_error_the_raster_rounds_away():
    from dataclasses import replace as with_fields

    from policies.wamflow.features import route_ahead
    # the ego 0.4 m left of its lane's centre (the route, y = 0), turned 0.05 rad to the left: at 1 m cells the lane
    # centreline still draws in the cell column just right of the ego's axis, as it does for an offset of 0.1 m
    moved = observation_from_scene(make_scene(straight_road(lanes=2), ego_y=0.4, ego_heading=0.05, ego_speed=8.0))
    barely = observation_from_scene(make_scene(straight_road(lanes=2), ego_y=0.1, ego_speed=8.0))
    np.testing.assert_array_equal(moved.raster(96, 1.0)[2, 40:56], barely.raster(96, 1.0)[2, 40:56])
    points = route_ahead(moved, 4, 6.0)
    assert points.shape == (4, 2) and points.dtype == np.float32
    c, s = np.cos(0.05), np.sin(0.05)
    world = np.array([[6.0 * k, 0.0] for k in range(4)])  # from the ego's foot on the route, (0, 0), k * 6 m on
    expected = np.column_stack([c * world[:, 0] + s * (world[:, 1] - 0.4), -s * world[:, 0] + c * (world[:, 1] - 0.4)])
    np.testing.assert_allclose(points, expected, atol=1e-5)
    assert points[0, 1] == pytest.approx(-0.4 * c, abs=1e-5) and points[3, 1] < points[0, 1]  # right, and turning away
    # past the route's end the last segment goes on; a route of one point gives the points straight ahead
    end = with_fields(moved, route_centerline=np.array([[-5.0, 0.0], [6.0, 0.0]]))
    np.testing.assert_allclose(route_ahead(end, 4, 6.0), expected, atol=1e-5)
    np.testing.assert_allclose(route_ahead(with_fields(moved, route_centerline=np.zeros((1, 2))), 3, 6.0),
                               [[0, 0], [6, 0], [12, 0]])
    # a route that comes back past the ego (its return leg 1 m to the right, nearer) is met on the leg it drives
    loop = np.array([[-20.0, 0.0], [40.0, 0.0], [40.0, -1.0], [-20.0, -1.0]])
    looped = observation_from_scene(make_scene(straight_road(lanes=2), ego_y=-0.6, ego_speed=8.0))
    np.testing.assert_allclose(route_ahead(with_fields(looped, route_centerline=loop), 2, 6.0), [[0, 0.6], [6, 0.6]],
                               atol=1e-6)
    # in the model: R tokens after the ego's, and they change its answer
    config = ModelConfig(**TINY, route_points=4)
    inputs, _ = inputs_from_observations([moved, barely], config)
    np.testing.assert_array_equal(inputs.route[0], points)
    torch.manual_seed(0)
    model = WamFlowModel(config).eval()
    assert model.config.context_length == _tiny("dfm").config.context_length + 4
    x = torch.zeros(2, 16, dtype=torch.long)
    with torch.inference_mode():
        logits = model(inputs.to_torch(), x)
        # the first observation's raster, command and ego with the second's route points, then with its own
        swapped = model(ModelInputs(inputs.raster[[0, 0]], inputs.command[[0, 0]], inputs.ego[[0, 0]],
                                    inputs.route[[1, 0]]).to_torch(), x)
    assert not torch.allclose(swapped[0], logits[0]) and torch.allclose(swapped[1], logits[0], atol=1e-5)
    with pytest.raises(ValueError, match=r"inputs.route: expected \(2, 4, 2\)"):
        model(ModelInputs(inputs.raster, inputs.command, inputs.ego).to_torch(), x)
    with pytest.raises(ValueError, match=r"ModelConfig.route_points: expected an integer in \[0, 32\]"):
        ModelConfig(route_points=-1)
    with pytest.raises(ValueError, match=r"ModelConfig.route_spacing: expected metres in \(0, 50\]"):
        ModelConfig(route_spacing=0.0)


def test_target_codes_are_the_human_future_in_order():
    codes, clipped = target_codes(_scene(4.0))
    assert clipped == 0
    np.testing.assert_allclose(np.asarray(codes[0::2]) / 100 - 100, 2.0 * np.arange(1, 9))  # x1 ... x8 [m]
    assert (codes[1::2] == 10000).all()  # y = 0
    with pytest.raises(ValueError, match="human is None"):
        target_codes(make_scene(straight_road(), ego_speed=4.0))


def test_poses_from_codes_heading_by_finite_differences():
    xy = np.zeros((3, 8, 2))
    xy[0, :, 0] = np.arange(1, 9)  # straight ahead
    xy[1, :, :] = 0.02 * np.array([1.0, 1.0])  # standing, on rounding noise: must not spin
    xy[2, :, 0], xy[2, :, 1] = np.arange(1, 9), np.r_[0, 0, 0, 1, 2, 3, 3.02, 3.02]  # a lane change, then creeping
    poses = poses_from_codes(encode(xy.reshape(3, 16)).codes)
    np.testing.assert_allclose(poses[..., :2], xy, atol=1e-9)
    np.testing.assert_allclose(poses[0, :, 2], 0.0)
    np.testing.assert_allclose(poses[1, :, 2], 0.0)  # every step shorter than 0.05 m: the t0 heading is kept
    np.testing.assert_allclose(poses[2, :, 2], [0, 0, 0, np.pi / 4, np.pi / 4, np.pi / 4, np.arctan2(0.02, 1), 0.0])
    with pytest.raises(ValueError, match="codes"):
        poses_from_codes(np.full((1, 16), NUM_CODES))


# --- model ------------------------------------------------------------------------------------------------------

def test_model_overfits_a_tiny_dataset(trained_dfm):
    _, losses = trained_dfm
    assert losses[0] > 5.0  # ln(20001) = 9.9 at chance
    assert np.mean(losses[-10:]) < 0.15, losses[-10:]


def test_rows_of_a_batch_are_independent():
    """WAM-Flow's released forward keeps only the last sample's image (MultiModalityCausalLM.forward in WAM-Flow's
    modeling_vlm.py); here each row is its own."""
    model = _tiny("dfm")
    inputs = _inputs(model, (0.0, 8.0, 12.0)).to_torch()
    x = torch.randint(0, NUM_CODES, (3, 16), generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        batched = model(inputs, x)
        alone = [model(type(inputs)(inputs.raster[i:i + 1], inputs.command[i:i + 1], inputs.ego[i:i + 1]), x[i:i + 1])
                 for i in range(3)]
    torch.testing.assert_close(batched, torch.cat(alone), rtol=0, atol=1e-5)
    assert not torch.allclose(batched[0], batched[1])


def test_dfm_attends_both_ways_and_ar_only_back():
    x = torch.randint(0, NUM_CODES, (2, 16), generator=torch.Generator().manual_seed(2))
    changed = x.clone()
    changed[:, 10] = (changed[:, 10] + 5000) % NUM_CODES
    for objective in ("dfm", "ar"):
        model = _tiny(objective)
        inputs = _inputs(model, (4.0, 8.0)).to_torch()
        with torch.inference_mode():
            a, b = model(inputs, x), model(inputs, changed)
        same = (a - b).abs().amax(dim=(0, 2)) < 1e-6  # (16,) positions whose logits did not move
        if objective == "dfm":
            assert not same.any()
        else:  # position i reads x[:, :i] (BOS-shifted): changing x[:, 10] moves positions 11 ... 15 only
            assert same[:11].all() and not same[11:].any()


def test_ar_kv_cache_decoding_matches_teacher_forcing():
    model = _tiny("ar")
    inputs = _inputs(model, (0.0, 4.0, 12.0)).to_torch()
    for temperature in (0.0, 1.0):
        generators = [torch.Generator().manual_seed(k) for k in range(3)]
        decoded = model.decode(inputs, generators, temperature, keep_logits=True)
        with torch.inference_mode():
            forced = model(inputs, decoded.codes)
        torch.testing.assert_close(decoded.logits, forced, rtol=0, atol=1e-4)
        log_p = torch.log_softmax(forced / (temperature or 1.0), -1).gather(2, decoded.codes[..., None])[..., 0]
        torch.testing.assert_close(decoded.log_probs, log_p, rtol=0, atol=1e-4)
    greedy = model.generate(inputs)
    assert torch.equal(greedy, model.generate(inputs))  # greedy: deterministic, no generators needed
    assert torch.equal(greedy, model.decode(inputs, keep_logits=True).logits.argmax(-1))
    with pytest.raises(ValueError, match="'ar' model"):
        _tiny("dfm").generate(inputs)


def test_model_config_errors_name_the_field():
    with pytest.raises(ValueError, match="objective"):
        ModelConfig(objective="diffusion")
    with pytest.raises(ValueError, match="raster_size: expected a multiple of patch"):
        ModelConfig(raster_size=100)
    with pytest.raises(ValueError, match="d_model: expected a multiple of heads"):
        ModelConfig(d_model=30, heads=4)
    with pytest.raises(ValueError, match=r"x: expected \(B, 16\)"):
        _tiny("dfm")(_inputs(_tiny("dfm"), (4.0,)).to_torch(), torch.zeros(1, 8, dtype=torch.long))


# --- checkpoint -------------------------------------------------------------------------------------------------

def test_checkpoint_round_trips(tmp_path):
    model = _tiny("ar", seed=3)
    save_checkpoint(tmp_path / "ck", model, {**META, "trained": {"wall_s": 1.5}})
    state = torch.random.get_rng_state()
    loaded, meta = load_checkpoint(tmp_path / "ck")
    assert torch.equal(torch.random.get_rng_state(), state)  # loading does not move the caller's RNG
    assert loaded.config == model.config and meta["trained"] == {"wall_s": 1.5} and meta["objective"] == "ar"
    assert meta["format"] == 1 and meta["tokenizer_version"] == "1" and meta["weights_dtype"] == "float32"
    inputs = _inputs(model, (4.0, 8.0)).to_torch()
    x = torch.randint(0, NUM_CODES, (2, 16), generator=torch.Generator().manual_seed(4))
    with torch.inference_mode():
        assert torch.equal(model(inputs, x), loaded(inputs, x))
    assert not list(tmp_path.glob("ck/*.tmp"))
    with pytest.raises(ValueError, match=r"meta lacks \['data_hash'"):
        save_checkpoint(tmp_path / "other", model, {"steps": 1})


def _edit_config(folder: Path, **changes) -> None:
    config = json.loads((folder / CONFIG).read_text())
    for key, value in changes.items():
        if key.startswith("model."):
            config["model"][key[6:]] = value
        else:
            config[key] = value
    (folder / CONFIG).write_text(json.dumps(config))


def _garbage_weights(folder: Path) -> None:
    (folder / WEIGHTS).write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00not json")
    _edit_config(folder, weights_sha256=hashlib.sha256((folder / WEIGHTS).read_bytes()).hexdigest())


BAD_CHECKPOINTS = {
    "no folder": (shutil.rmtree, "no such checkpoint folder", ""),
    "no config": (lambda f: (f / CONFIG).unlink(), "missing", CONFIG),
    "no weights": (lambda f: (f / WEIGHTS).unlink(), "missing", WEIGHTS),
    "config not JSON": (lambda f: (f / CONFIG).write_text("{"), "not JSON", CONFIG),
    "truncated weights": (lambda f: (f / WEIGHTS).write_bytes((f / WEIGHTS).read_bytes()[:1000]), "sha256", WEIGHTS),
    "garbage weights": (_garbage_weights, "not a readable safetensors file", WEIGHTS),
    "other format": (lambda f: _edit_config(f, format=2), "format 2", CONFIG),
    "other tokenizer": (lambda f: _edit_config(f, tokenizer_version="0"), "tokenizer version '0'", CONFIG),
    "config not the weights'": (lambda f: _edit_config(f, **{"model.embed_dim": 8}), r"numeric.weight has shape", WEIGHTS),
    "unknown config key": (lambda f: _edit_config(f, **{"model.width": 3}), r"unknown keys \['width'\]", CONFIG),
    "objective mismatch": (lambda f: _edit_config(f, objective="dfm"), "objective 'dfm' differs", CONFIG),
}


@pytest.mark.parametrize("case", BAD_CHECKPOINTS)
def test_bad_checkpoints_name_the_file_and_what_differs(tmp_path, case):
    folder = tmp_path / "ck"
    save_checkpoint(folder, _tiny("ar"), META)
    spoil, message, file = BAD_CHECKPOINTS[case]
    spoil(folder)
    with pytest.raises(CheckpointError, match=message) as error:
        load_checkpoint(folder)
    assert str(folder / file).rstrip("/") in str(error.value)


# --- policy -----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["dfm", "ar"])
def test_plan_batch_equals_plan(kind, trained_dfm, untrained_ar):
    if kind == "dfm":
        policy = WamFlow(WamFlowOptions(checkpoint=str(trained_dfm[0]), steps=3, batch_size=2))
    else:
        policy = WamFlowAR(WamFlowAROptions(checkpoint=str(untrained_ar), batch_size=2))
    observations = [_observation(v) for v in (0.0, 6.0, 12.0)] + [replace(_observation(6.0), time=1.0)]
    batched = policy.plan_batch(observations)  # chunks of 2
    for obs, plan in zip(observations, batched):
        single = policy.plan(obs)
        assert isinstance(plan, Trajectory) and plan.poses.shape == (1, 8, 3) and plan.interval == 0.5
        np.testing.assert_array_equal(plan.poses, single.poses)


@pytest.mark.parametrize("kind", ["dfm", "ar"])
def test_the_same_seed_gives_the_same_plan(kind, untrained_ar, tmp_path):
    if kind == "dfm":
        save_checkpoint(tmp_path / "dfm", _tiny("dfm"), META)
        make = lambda: WamFlow(WamFlowOptions(checkpoint=str(tmp_path / "dfm"), steps=2, temperature=1.0))  # noqa: E731
    else:
        make = lambda: WamFlowAR(WamFlowAROptions(checkpoint=str(untrained_ar), temperature=1.0))  # noqa: E731
    obs = _observation(8.0)
    plans = {}
    for seed in (0, 1, 0):
        policy = make()
        policy.reset(ScenarioInfo("hand-built", "straight", 0, 0.5, policy_seed=seed))
        plans.setdefault(seed, []).append(policy.plan(obs).poses)
    np.testing.assert_array_equal(plans[0][0], plans[0][1])
    assert not np.array_equal(plans[0][0], plans[1][0])  # an untrained model at T = 1 is far from deterministic


def test_plan_seed_is_stable_across_processes():
    assert plan_seed(0, "s", 1.5) == plan_seed(0, "s", 0.5 * 3) == 1108621910161405739
    assert len({plan_seed(0, "s", 1.5), plan_seed(1, "s", 1.5), plan_seed(0, "t", 1.5), plan_seed(0, "s", 2.0)}) == 4


def test_trained_policy_stays_in_its_lane_on_a_straight_empty_road(trained_dfm):
    policy = WamFlow(WamFlowOptions(checkpoint=str(trained_dfm[0]), steps=5))
    policy.reset(ScenarioInfo("hand-built", "straight", 0, 0.5))
    poses = policy.plan(_observation(8.0)).poses[0]  # a training speed
    assert np.abs(poses[:, 1]).max() <= 0.5, poses  # the rear axle within 0.5 m of the lane centre (half width 1.75)
    assert np.abs(poses[:, 2]).max() <= 0.1, poses
    np.testing.assert_allclose(poses[:, 0], 4.0 * np.arange(1, 9), atol=0.5)
    # Between two training speeds the 4-scene model may mix its two neighbours' x per position, but every
    # training plan keeps the lane, and so must this one.
    poses = policy.plan(_observation(6.0)).poses[0]
    assert np.abs(poses[:, 1]).max() <= 0.5 and poses[-1, 0] > 10.0, poses


def test_options_errors_name_the_field():
    for field, value in (("steps", 0), ("steps", 11), ("temperature", -1.0), ("batch_size", 0), ("threads", -1),
                         ("device", "warp-drive"), ("steps", True), ("decode", "median"), ("window", 0),
                         ("quantile", 1.0)):
        with pytest.raises(ValueError, match=f"WamFlowOptions.{field}"):
            WamFlowOptions(**{field: value})
    assert not hasattr(WamFlowAROptions(), "steps")
    with pytest.raises(TypeError, match="options: expected WamFlowAROptions"):
        WamFlowAR(WamFlowOptions())


def test_a_missing_checkpoint_says_how_to_train_one(tmp_path, trained_dfm):
    with pytest.raises(CheckpointError, match=r"no checkpoint at .*nowhere.*simbench train wamflow --cache cache/train --out"):
        WamFlow(WamFlowOptions(checkpoint=str(tmp_path / "nowhere"))).plan(_observation(4.0))
    with pytest.raises(CheckpointError, match="--objective ar"):
        WamFlowAR(WamFlowAROptions(checkpoint=str(tmp_path / "nowhere"))).plan(_observation(4.0))
    with pytest.raises(CheckpointError, match="use --policy wamflow for this checkpoint"):
        WamFlowAR(WamFlowAROptions(checkpoint=str(trained_dfm[0]))).plan(_observation(4.0))


def test_torch_threads_in_worker_and_main_processes(untrained_ar, monkeypatch):
    import policies.wamflow.policy as module

    calls = []
    monkeypatch.setattr(module.torch, "set_num_threads", calls.append)
    for parent, threads, expected in ((None, 0, []), (object(), 0, [1]), (object(), 3, [3]), (None, 2, [2])):
        monkeypatch.setattr(module.multiprocessing, "parent_process", lambda parent=parent: parent)
        calls.clear()
        WamFlowAR(WamFlowAROptions(checkpoint=str(untrained_ar), threads=threads)).reset(ScenarioInfo("s", "f", 0, 0.5))
        assert calls == expected, (parent, threads)


def test_the_posterior_with_its_context_made_once_is_forward():
    model = _tiny("dfm")
    inputs = _inputs(model, (0.0, 7.0)).to_torch()
    posterior = model.posterior(inputs)
    with torch.inference_mode():
        for seed in (0, 1):
            x = torch.randint(0, NUM_CODES, (2, 16), generator=torch.Generator().manual_seed(seed))
            assert torch.equal(posterior(x, 0.5), model(inputs, x))


def test_ar_generate_is_decode_without_log_probs():
    model = _tiny("ar")
    inputs = _inputs(model, (0.0, 7.0)).to_torch()
    full = model.decode(inputs)
    fast = model.decode(inputs, log_probs=False)
    assert torch.equal(model.generate(inputs), full.codes) and torch.equal(fast.codes, full.codes)
    assert fast.log_probs is None and full.log_probs.shape == (2, 16)


def test_decode_option_reaches_the_plan(trained_dfm):
    """decode=window is the sampler's window decode of the same run (and the parsed option of --policy-option)."""
    from simbench.policy import make_policy, parse_policy_options

    options = parse_policy_options(WamFlow, ["decode=window", "window=20", f"checkpoint={trained_dfm[0]}", "steps=2"])
    assert options == WamFlowOptions(checkpoint=str(trained_dfm[0]), steps=2, decode="window", window=20)
    obs = _observation(5.0)
    plans = {}
    assert WamFlowOptions().decode == "cautious"  # the default (docs/wamflow.md: it drives better than the argmax)
    for decode in ("argmax", "window", "mean", "smooth", "cautious"):
        policy = make_policy("wamflow", options={"checkpoint": str(trained_dfm[0]), "steps": 2, "decode": decode,
                                                 "window": 20})
        policy.reset(ScenarioInfo("hand-built", "straight", 0, 0.5))
        plans[decode] = policy.plan(obs).poses
        model = policy.model
        inputs = inputs_from_observations([obs], model.config)[0].to_torch()
        with torch.inference_mode():
            expected = policy._sampler.sample(lambda x_t, t: model(inputs, x_t), 1, 16, 2, [policy._generator(obs)],
                                              decode=decode, window=20).codes
        np.testing.assert_array_equal(plans[decode], poses_from_codes(expected))
    assert not np.array_equal(plans["argmax"], plans["mean"])
    assert not np.array_equal(plans["argmax"], plans["smooth"])
    assert not np.array_equal(plans["smooth"], plans["cautious"])
    default = make_policy("wamflow", options={"checkpoint": str(trained_dfm[0]), "steps": 2, "window": 20})
    default.reset(ScenarioInfo("hand-built", "straight", 0, 0.5))
    np.testing.assert_array_equal(default.plan(obs).poses, plans["cautious"])
