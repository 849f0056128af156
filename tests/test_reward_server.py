"""The reward service over HTTP: both endpoints against in-process scoring, every refusal naming its field,
the bearer token, the binary bodies, /metrics, micro-batching, and each trainer adapter on a live loopback server.

The servers here score in-process (``workers=0``) so that the file stays fast; the process pool, the fuzz run,
saturation and kill -9 are in test_reward_server_load.py (slow).
"""

from __future__ import annotations

import asyncio
import dataclasses
import io
import json
import math
import sys
from pathlib import Path

import httpx
import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rewards
from rewards import protocol
from rewards.adapters import openrlhf as openrlhf_adapter
from rewards.adapters import verl as verl_adapter
from rewards.adapters.trl import TRLReward, async_trl_reward
from rewards.client import AsyncRewardClient, RewardClient, RewardServiceError
from rewards.completion import CompletionError, completion_text, parse_completion
from rewards.pool import PoolConfig, RewardPool, ServiceUnavailable
from rewards.protocol import (
    ADVANTAGE_NAMES,
    MAX_COORDINATE,
    MAX_HEADING,
    REWARD_NAMES,
    ProtocolError,
    RewardQuery,
    encode_array,
    json_answer,
    parse_json_request,
    parse_json_request_pydantic,
    response_body,
)
from rewards.server import BackgroundServer, ServerConfig, http_stack, main
from simbench import PRESETS, load_scene, write_scene_cache

EXAMPLE = Path(__file__).resolve().parents[1] / "scenarios" / "examples" / "lead_vehicle.json"
SCENES = ["scene-a", "scene-b", "scene-c"]  # three copies of the example scene
TOKEN = "s3cret"
WAMFLOW_ANSWER = "3.88,-0.06,7.50,-0.07,10.86,-0.10,13.95,-0.11,16.75,-0.13,19.29,-0.15,21.60,-0.12,23.67,-0.11"


def plan_groups(b: int, g: int, seed: int = 0) -> np.ndarray:
    """``(b, g, 8, 3)`` smooth plans ahead at 2-12 m/s with some drift left or right: they score differently."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, 9) * 0.5
    speed, drift = rng.uniform(2.0, 12.0, (b, g, 1)), rng.normal(0.0, 0.3, (b, g, 1))
    return np.stack([speed * t, drift * t**2, np.arctan2(2 * drift * t, speed)], axis=-1)


def write_reward_cache(folder: Path) -> Path:
    scene = load_scene(EXAMPLE)
    write_scene_cache(folder, [dataclasses.replace(scene, meta=dataclasses.replace(scene.meta, scene_id=s)) for s in SCENES])
    return folder


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return write_reward_cache(tmp_path_factory.mktemp("reward-cache") / "cache")


@pytest.fixture(scope="module")
def scorer(cache):
    return rewards.RewardScorer(cache)


@pytest.fixture(scope="module")
def server(cache):
    config = ServerConfig(cache, port=0, workers=0, max_body_mb=1.0, max_request_trajectories=100, batch_wait_ms=5.0)
    with BackgroundServer(config) as s:
        yield s


@pytest.fixture(scope="module")
def http(server):
    with httpx.Client(base_url=server.url, timeout=60) as c:
        yield c


def _json(ids, plans, **fields):
    return {"scene_ids": list(ids), "trajectories": np.asarray(plans).tolist(), **fields}


def _npy(plans) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(plans))
    return buf.getvalue()


def _same(answer: dict, batch) -> None:
    assert np.array_equal(np.array(answer["rewards"]), batch.rewards)
    assert np.array_equal(np.array(answer["advantages"]), batch.advantages)
    assert answer["sub_scores"].keys() == batch.sub_scores.keys()
    for k, v in batch.sub_scores.items():
        assert np.array_equal(np.array(answer["sub_scores"][k]), v)
    for k, v in batch.first_violation_s.items():
        assert np.array_equal(np.array(answer["first_violation_s"][k], dtype=float), v, equal_nan=True)


def test_json_answer_is_in_process_scoring_bit_for_bit(http, scorer):
    ids, plans = SCENES[:2], plan_groups(2, 3, seed=1)
    r = http.post("/v1/rewards", json=_json(ids, plans))
    assert r.status_code == 200, r.text
    _same(r.json(), scorer.score_batch(ids, plans))
    assert len({round(x, 12) for x in r.json()["rewards"][0]}) > 1  # the plans score differently: the test can fail


@pytest.mark.parametrize("advantage", ADVANTAGE_NAMES)
def test_weights_and_advantages_are_passed_through(http, scorer, advantage):
    ids, plans, weights = SCENES[:2], plan_groups(2, 4, seed=2), {"ep": 5.0, "ttc": 20.0, "c": 2.0}
    r = http.post("/v1/rewards", json=_json(ids, plans, reward="pdms", weights=weights, advantage=advantage))
    assert r.status_code == 200, r.text
    _same(r.json(), scorer.score_batch(ids, plans, "pdms", weights, advantage))


def test_binary_bodies_answer_as_json_does(http):
    ids, plans = SCENES, plan_groups(3, 2, seed=3)
    expected = http.post("/v1/rewards", json=_json(ids, plans, reward="epdms")).json()
    npy = http.post(
        "/v1/rewards",
        params={"scene_ids": ids, "reward": "epdms"},
        content=_npy(plans.astype(np.float64)),
        headers={"Content-Type": "application/x-npy"},
    )
    packed = msgpack.packb({"scene_ids": ids, "reward": "epdms", "trajectories": encode_array(plans)})
    as_array = http.post(
        "/v1/rewards", content=packed, headers={"Content-Type": "application/msgpack", "Accept": "application/msgpack"}
    )
    as_lists = http.post(
        "/v1/rewards", content=msgpack.packb(_json(ids, plans, reward="epdms")), headers={"Content-Type": "application/msgpack"}
    )
    assert npy.json() == expected
    assert msgpack.unpackb(as_array.content) == expected and as_array.headers["content-type"] == "application/msgpack"
    assert as_lists.json() == expected


GOOD = plan_groups(2, 3, seed=4)


def _npz() -> bytes:  # found by the fuzz run: np.load opens zip archives too
    buf = io.BytesIO()
    np.savez(buf, trajectories=GOOD[:1])
    return buf.getvalue()


def _nan_npy() -> bytes:
    bad = GOOD.copy()
    bad[1, 2, 7, 2] = np.nan
    return _npy(bad)


def _inf_msgpack() -> bytes:
    bad = GOOD.astype("<f4")
    bad[0, 1, 3, 0] = np.inf
    return msgpack.packb({"scene_ids": SCENES[:2], "trajectories": encode_array(bad)})


REFUSALS = [  # (what, request kwargs, status, field)
    ("a pose of 2 numbers", {"json": _json(SCENES[:1], [[[[1.0, 2.0]] * 8]])}, 422, "trajectories[0][0][0][2]"),
    ("7 poses", {"json": _json(SCENES[:1], [[[[1.0, 2.0, 0.0]] * 7]])}, 422, "trajectories[0][0]"),
    (
        "ragged groups",
        {"json": {"scene_ids": SCENES[:2], "trajectories": [GOOD[0].tolist(), GOOD[1, :2].tolist()]}},
        422,
        "trajectories[1]",
    ),
    ("more groups than scene ids", {"json": _json(SCENES[:1], GOOD)}, 422, "trajectories"),
    (
        "a NaN token in JSON",
        {"content": json.dumps(_json(SCENES[:1], np.zeros((1, 1, 8, 3)))).replace("0.0", "NaN", 1)},
        422,
        "trajectories[0][0][0][0]",
    ),
    (
        "an Infinity token in JSON",
        {"content": json.dumps(_json(SCENES[:1], np.zeros((1, 1, 8, 3)))).replace("0.0", "-Infinity", 5)},
        422,
        "trajectories[0][0][0][0]",
    ),
    ("a string for a number", {"json": _json(SCENES[:1], [[[["1", 2, 0]] * 8]])}, 422, "trajectories[0][0][0][0]"),
    (
        "a bool for a number",
        {"json": {"scene_ids": SCENES[:1], "trajectories": [[[[0, 2, 0]] * 7 + [[0, True, 0]]]]}},
        422,
        "trajectories[0][0][7][1]",
    ),
    (
        "null for a number",
        {"json": {"scene_ids": SCENES[:1], "trajectories": [[[[0, 2, 0]] * 7 + [[0, 0, None]]]]}},
        422,
        "trajectories[0][0][7][2]",
    ),
    (
        "a coordinate past the bound",
        {"json": _json(SCENES[:1], [[[[2 * MAX_COORDINATE, 0, 0]] * 8]])},
        422,
        "trajectories[0][0][0][0]",
    ),
    ("a scene id that is a number", {"json": _json([7], GOOD[:1])}, 422, "scene_ids[0]"),
    ("no scene ids", {"json": _json([], GOOD[:0])}, 422, "scene_ids"),
    ("an unknown reward", {"json": _json(SCENES[:2], GOOD, reward="pdmss")}, 422, "reward"),
    ("an unknown advantage", {"json": _json(SCENES[:2], GOOD, advantage="z")}, 422, "advantage"),
    ("an unknown metric weight", {"json": _json(SCENES[:2], GOOD, weights={"ep": 1.0, "speed": 1.0})}, 422, "weights['speed']"),
    ("a weight on a multiplier", {"json": _json(SCENES[:2], GOOD, weights={"nc": 1.0})}, 422, "weights['nc']"),
    ("a negative weight", {"json": _json(SCENES[:2], GOOD, weights={"ep": -1.0})}, 422, "weights['ep']"),
    ("an unknown field", {"json": _json(SCENES[:2], GOOD, weight={"ep": 1})}, 422, "weight"),
    ("an unknown field named ''", {"json": {"": 0, **_json(SCENES[:2], GOOD)}}, 422, "body['']"),  # found by the fuzz run
    ("not JSON", {"content": b"{nope"}, 422, "body"),
    (
        "a NaN in an .npy body",
        {"content": _nan_npy(), "params": {"scene_ids": SCENES[:2]}, "headers": {"Content-Type": "application/x-npy"}},
        422,
        "trajectories[1][2][7][2]",
    ),
    (
        "an .npy body that is not one",
        {"content": b"\x93NUMPY garbage", "params": {"scene_ids": SCENES[:2]}, "headers": {"Content-Type": "application/x-npy"}},
        422,
        "body",
    ),
    (
        "an .npz archive as an .npy body",
        {"content": _npz(), "params": {"scene_ids": SCENES[:1]}, "headers": {"Content-Type": "application/x-npy"}},
        422,
        "body",
    ),
    (
        "an .npy body without scene ids",
        {"content": _npy(GOOD), "headers": {"Content-Type": "application/x-npy"}},
        422,
        "scene_ids",
    ),
    (
        "an inf in a msgpack array",
        {"content": _inf_msgpack(), "headers": {"Content-Type": "application/msgpack"}},
        422,
        "trajectories[0][1][3][0]",
    ),
    (
        "a msgpack array with short data",
        {
            "content": msgpack.packb(
                {"scene_ids": SCENES[:1], "trajectories": {"dtype": "<f8", "shape": [1, 1, 8, 3], "data": b"\0" * 8}}
            ),
            "headers": {"Content-Type": "application/msgpack"},
        },
        422,
        "trajectories.data",
    ),
    (
        "a msgpack array of objects",
        {
            "content": msgpack.packb(
                {"scene_ids": SCENES[:1], "trajectories": {"dtype": "|O", "shape": [1, 1, 8, 3], "data": b""}}
            ),
            "headers": {"Content-Type": "application/msgpack"},
        },
        422,
        "trajectories.dtype",
    ),
    ("an unknown scene id", {"json": _json([SCENES[0], "no-such-scene"], GOOD)}, 404, "scene_ids[1]"),
    ("a body over --max-body-mb", {"content": b" " * (2**20 + 10)}, 413, "body"),
    ("more trajectories than a request may hold", {"json": _json(SCENES[:1], np.zeros((1, 101, 8, 3)))}, 413, "trajectories"),
    ("a text body", {"content": b"1,2,3", "headers": {"Content-Type": "text/plain"}}, 415, "Content-Type"),
]


@pytest.mark.parametrize("what, request_kwargs, status, field", REFUSALS, ids=[r[0] for r in REFUSALS])
def test_refusals_name_the_field(http, what, request_kwargs, status, field):
    r = http.post("/v1/rewards", **request_kwargs)
    assert r.status_code == status, r.text
    body = r.json()
    assert body["field"] == field and body["detail"] and body["error"]


def _parsed(parse, body: bytes) -> tuple:
    """What ``parse`` makes of a JSON body, comparable: the refusal's every attribute, or the query's every field."""
    try:
        q = parse(body, 100)
    except ProtocolError as e:
        return ("refused", e.field, e.detail, e.status, e.kind)
    plans = q.trajectories
    return ("ok", q.scene_ids, q.reward, q.weights, q.advantage, plans.dtype.str, plans.shape, plans.tobytes())


def _text(trajectories: str, head: str = '"scene_ids": ["scene-a"]') -> bytes:
    return f'{{{head}, "trajectories": {trajectories}}}'.encode()


POSE = "[1.5, -2, 0.25]"
PLAN = "[" + ", ".join([POSE] * 8) + "]"


def _one(*swaps: tuple[str, str]) -> str:
    """``[[PLAN]]`` (one scene, one plan) with each (old, new) of ``swaps`` swapped once, in turn."""
    plan = PLAN
    for old, new in swaps:
        plan = plan.replace(old, new, 1)
    return f"[[{plan}]]"


HARD_NUMBERS = [  # exponents, -0, a subnormal, and decimals whose rounding takes more than 17 digits
    ("1.5", "0.1000000000000000055511151231257827021181583404541015625"),
    ("1.5", "1E5"),
    ("-2", "2.2250738585072011e-308"),
    ("-2", "-0.0"),
    ("-2", "1e-320"),
    ("0.25", "9999.999999999998"),
    ("0.25", "4.35e-2"),
]
FAST_BODIES = [  # (what, body): bodies the orjson path reads itself
    ("floats", json.dumps(_json(SCENES[:2], GOOD)).encode()),
    ("options", json.dumps(_json(SCENES[:2], GOOD, reward="epdms", weights={"ep": 5, "ttc": 2.5}, advantage="loo")).encode()),
    ("integers", _text(_one(*[("1.5", "1")] * 8, *[("0.25", "0")] * 8))),
    ("exponents and hard roundings", _text(_one(*HARD_NUMBERS))),
    ("trajectories first", f'{{"trajectories": {_one()}, "scene_ids": ["scene-a"], "advantage": "std"}}'.encode()),
    ("true and false in a scene id", _text(_one(), '"scene_ids": ["true-false"]')),
    ("spaces between brackets", _text(_one().replace("[[", "[ \n[", 1).replace("], [", "] ,\t[", 1))),
]
PYDANTIC_BODIES = [  # (what, body): bodies the orjson path leaves to pydantic, which refuses or reads them the same way
    ("a NaN token", _text(_one(("1.5", "NaN")))),
    ("an Infinity token", _text(_one(("-2", "-Infinity")))),
    ("a number past float range", _text(_one(("0.25", "1e400")))),
    ("an integer past 64 bits", _text(_one(("-2", str(2**64))))),
    ("an integer past int64", _text(_one(("-2", str(2**63))))),
    ("a coordinate past the bound", _text(_one(("1.5", "100000.00000000001")))),
    ("a heading past the bound", _text(_one(("0.25", "-10001")))),
    ("a pose of 2 numbers", _text(_one((POSE, "[1, 2]")))),
    ("a pose of 4 numbers", _text(_one((POSE, "[1, 2, 3, 4]")))),
    ("7 poses", _text(_one((POSE + ", ", "")))),
    ("ragged groups", _text(f"[[{PLAN}], [{PLAN}, {PLAN}]]", '"scene_ids": ["scene-a", "scene-b"]')),
    ("a string for a number", _text(_one(("-2", '"-2"')))),
    ("true for a number", _text(_one(("-2", "true")))),
    ("null for a number", _text(_one(("-2", "null")))),
    ("a map for a pose", _text(_one((POSE, '{"x": 1}')))),
    ("a pose one level deeper", _text(_one(*[(POSE, "[[1], [2], [3]]")] * 8))),
    ("no groups", _text("[]")),
    ("an empty group", _text("[[]]")),
    ("no trajectories", b'{"scene_ids": ["scene-a"]}'),
    ("a list for a body", _one().encode()),
    ("a scene id that is a number", _text(_one(), '"scene_ids": [7]')),
    ("an unknown field named ''", _text(_one(), '"": 0, "scene_ids": ["scene-a"]')),
    ("an unknown field and a bad reward", _text(_one(), '"scene_ids": ["scene-a"], "extra": 1, "reward": 3')),
    ("a bool weight", _text(_one(), '"scene_ids": ["scene-a"], "weights": {"ep": true}')),
    ("a lone surrogate", _text(_one(), '"scene_ids": ["\\ud800"]')),
    ("a byte order mark", b"\xef\xbb\xbf" + _text(_one())),
    ("not JSON", b"{nope"),
    ("more groups than scene ids", _text(f"[[{PLAN}], [{PLAN}]]")),
    ("pretty-printed", json.dumps(_json(SCENES[:2], GOOD), indent=2).encode()),
    ("duplicate trajectories", _text(_one(), f'"scene_ids": ["scene-a"], "trajectories": {_one(("-2", "3"))}')),
    (
        "trajectories in weights",
        f'{{"scene_ids": ["scene-a"], "trajectories": null, "weights": {{"trajectories": {_one()}}}}}'.encode(),
    ),
    ('under a key ending in \\"trajectories', f'{{"scene_ids": ["scene-a"], "x\\"trajectories": {_one()}}}'.encode()),
    ("an escaped key", f'{{"scene_ids": ["scene-a"], "traj\\u0065ctories": {_one()}}}'.encode()),
    ("a scene id trajectories", _text(_one(), '"scene_ids": ["trajectories"]')),
    ("a scene id ]]]] after the trajectories", f'{{"trajectories": {_one()}, "scene_ids": ["]]]]"]}}'.encode()),
    ("a number between plans", _text(f"[[{PLAN}, 5 {PLAN}]]")),
    ("a number after a pose", _text(_one(("],", "] 5,")))),
    ("a leading plus", _text(_one(("1.5", "+1.5")))),
    ("a leading zero", _text(_one(("1.5", "01.5")))),
    ("a bare point", _text(_one(("1.5", "1.")))),
    ("an empty slot", _text(_one(("1.5", "")))),
    ("more trajectories than a request may hold", _text("[[" + ", ".join([PLAN] * 101) + "]]")),
    ("duplicate keys", _text(_one(), '"reward": "pdmss", "scene_ids": ["scene-a"], "reward": "epdms"')),
    ("a repeated trajectories key, null last", _text(_one()).replace(b"]]}", b']], "trajectories": null}')),
    ("a repeated escaped trajectories key", _text(_one()).replace(b"]]}", b']], "traj\\u0065ctories": null}')),
    ("a repeated weight", _text(_one(), '"scene_ids": ["scene-a"], "weights": {"ep": -1, "ep": 5}')),
]


@pytest.mark.parametrize("what, body", FAST_BODIES + PYDANTIC_BODIES, ids=[b[0] for b in FAST_BODIES + PYDANTIC_BODIES])
def test_json_parse_is_pydantic_s_own_answer(what, body):
    assert _parsed(parse_json_request, body) == _parsed(parse_json_request_pydantic, body)
    assert (protocol._fast_json(body, 100) is not None) == ((what, body) in FAST_BODIES)  # which path answered


def test_an_oversized_json_body_leaves_no_skeleton_behind():
    # The fast path's skeleton cache is keyed by the body's (B, G): a body past the trajectory limit must not add one.
    before = protocol._skeleton.cache_info().currsize
    for g in (300, 301, 302):
        body = _text("[[" + ", ".join([PLAN] * g) + "]]")
        assert _parsed(parse_json_request, body)[0] == "refused"
    assert protocol._skeleton.cache_info().currsize == before


_NUMBER = st.one_of(st.floats(-1e4, 1e4), st.integers(-(10**4), 10**4))  # in every bound
_LEAF = st.one_of(
    _NUMBER,
    st.floats(),  # NaN, infinities and numbers past the bounds
    st.integers(-(2**70), 2**70),
    st.booleans(),
    st.none(),
    st.text(max_size=2),
)


@st.composite
def _nested_trajectories(draw):
    """[B][G][poses][numbers] lists, now and then with a wrong length, a ragged group or a leaf of another kind."""
    b, g = draw(st.integers(1, 2)), draw(st.integers(1, 3))
    poses, width = draw(st.sampled_from([8] * 8 + [7, 9])), draw(st.sampled_from([3] * 8 + [2, 4]))
    leaf = draw(st.sampled_from([_NUMBER] * 3 + [_LEAF]))
    return [
        [
            [[draw(leaf) for _ in range(width)] for _ in range(poses)]
            for _ in range(g if k == 0 or draw(st.integers(0, 9)) else g + 1)
        ]
        for k in range(b)
    ]


@settings(max_examples=300, deadline=None)
@given(
    trajectories=_nested_trajectories(),
    first=st.booleans(),
    separators=st.sampled_from([(", ", ": "), (",", ":"), (" , ", " : ")]),
)
def test_json_parse_is_pydantic_s_own_answer_for_drawn_bodies(trajectories, first, separators):
    fields = {"scene_ids": SCENES[: len(trajectories)], "advantage": "loo"}
    fields = {"trajectories": trajectories} | fields if first else fields | {"trajectories": trajectories}
    body = json.dumps(fields, separators=separators).encode()
    assert _parsed(parse_json_request, body) == _parsed(parse_json_request_pydantic, body)


def test_json_answer_is_json_dumps_of_response_body(scorer):
    batch = scorer.score_batch(SCENES, plan_groups(3, 4, seed=7))
    parts = (batch.rewards, batch.advantages, batch.sub_scores, batch.first_violation_s)
    assert any(np.isnan(v).any() for v in batch.first_violation_s.values())  # null in the answer: the test can fail
    assert json.loads(json_answer(*parts)) == json.loads(json.dumps(response_body(*parts), allow_nan=False))
    with pytest.raises(ValueError, match="rewards"):  # a scorer bug stays a 500, as json.dumps(allow_nan=False) made it
        json_answer(np.full((1, 1), np.nan), *parts[1:])


def test_the_server_runs_on_httptools_and_uvloop(server, http):
    loop = "asyncio" if sys.platform == "win32" else "uvloop"
    assert http_stack() == f"httptools + {loop}"
    assert http.get("/health").status_code == 200  # the client keeps its connection: one of those below
    connections = server.server.server_state.connections
    assert connections and {type(c).__name__ for c in connections} == {"HttpToolsProtocol"}
    assert {type(c.loop).__module__.split(".")[0] for c in connections} == {loop}


def test_extreme_values_within_the_bounds_are_scored_not_failed(http):
    plans = np.zeros((1, 4, 8, 3))
    plans[0, 0, :, 0], plans[0, 1, :, 1], plans[0, 2, :, 2], plans[0, 3, :, 0] = (
        MAX_COORDINATE,
        -MAX_COORDINATE,
        MAX_HEADING,
        1e-300,
    )
    r = http.post("/v1/rewards", json=_json(SCENES[:1], plans))
    assert r.status_code == 200, r.text
    assert all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in r.json()["rewards"][0])


def test_get_reward_speaks_openrlhf(http, scorer):
    prompt = "User: drive\n\nAssistant:"
    query = [prompt + WAMFLOW_ANSWER + "<｜end▁of▁sentence｜>", prompt + "I would rather not.", "Assistant:" + WAMFLOW_ANSWER]
    labels = [SCENES[0], SCENES[1], json.dumps({"scene_id": SCENES[2]})]
    r = http.post("/get_reward", json={"query": query, "prompts": [prompt, prompt, "other prompt"], "labels": labels})
    assert r.status_code == 200, r.text
    body = r.json()
    alone = scorer.score_batch(SCENES[:1], parse_completion(WAMFLOW_ANSWER)[None, None]).rewards[0, 0]
    assert body["rewards"] == [alone, 0.0, alone] and body["scores"] == body["rewards"] and 0 < alone < 1
    assert body["extra_logs"]["unparsable"] == [0.0, 1.0, 0.0] and body["extra_logs"]["nc"] == [1.0, 0.0, 1.0]
    assert http.post("/get_reward", json={"query": [], "prompts": [], "labels": []}).json() == {
        "rewards": [],
        "scores": [],
        "extra_logs": {},
    }
    epdms = http.post("/get_reward", params={"reward": "epdms"}, json={"query": query[:1], "labels": labels[:1]}).json()[
        "rewards"
    ][0]
    assert epdms == scorer.score_batch(SCENES[:1], parse_completion(WAMFLOW_ANSWER)[None, None], "epdms").rewards[0, 0]


@pytest.mark.parametrize(
    "body, status, field",
    [
        ({"query": ["a", "b"], "labels": [SCENES[0]]}, 422, "labels"),
        ({"query": ["a"], "prompts": ["p", "q"], "labels": [SCENES[0]]}, 422, "prompts"),
        ({"query": ["Assistant:" + WAMFLOW_ANSWER], "labels": ["nowhere"]}, 404, "labels[0]"),
        ({"query": [1], "labels": [SCENES[0]]}, 422, "query[0]"),
        ({"labels": [SCENES[0]]}, 422, "query"),
    ],
)
def test_get_reward_refusals_name_the_field(http, body, status, field):
    r = http.post("/get_reward", json=body)
    assert r.status_code == status and r.json()["field"] == field, r.text


def test_a_completion_scores_as_the_wamflow_policy_plans_it():
    from policies.wamflow.features import poses_from_codes
    from policies.wamflow.tokenizer import encode

    xy = np.array([[0.02, 0.0], [0.03, 0.01], [1.5, 0.2], [3.0, 0.6], [4.4, 1.2], [5.7, 2.0], [6.8, 3.0], [7.7, 4.1]])
    planned = poses_from_codes(encode(xy.reshape(1, 16)).codes)[0]
    parsed = parse_completion(",".join(f"{v:.2f}" for v in planned[:, :2].ravel()))
    assert np.array_equal(parsed, planned)


def test_completion_text_is_read_strictly():
    plan = parse_completion(WAMFLOW_ANSWER)
    assert plan.shape == (8, 3) and plan[0, 0] == 3.88 and plan[7, 1] == -0.11
    assert np.all(np.abs(plan[:, 2]) < 0.02)  # nearly straight ahead
    assert np.array_equal(parse_completion(f"Trajectory: {WAMFLOW_ANSWER} Driving decision: keep lane 2"), plan)
    left = parse_completion(",".join(f"{x:.2f},{y:.2f}" for x, y in [(2 * k, 0.2 * k * k) for k in range(1, 9)]))
    assert np.all(np.diff(left[:, 2]) > 0) and left[0, 2] == pytest.approx(math.atan2(0.2, 2.0))  # from the origin
    stopped = parse_completion(",".join(["1.00,1.00"] + ["1.00,1.00"] * 7))
    assert np.all(stopped[:, 2] == stopped[0, 2])  # a stopped ego keeps its heading
    assert completion_text("Q Assistant: A", "Q") == " Assistant: A" and completion_text("x Assistant: 1,2") == " 1,2"
    for bad in ["", "1,2,3", WAMFLOW_ANSWER + ",1.0", "<extra_id_7>" + WAMFLOW_ANSWER.rsplit(",", 1)[0]]:
        with pytest.raises(CompletionError, match="expected 16 numbers"):
            parse_completion(bad)


def test_token_guards_every_endpoint_but_health(cache):
    with (
        BackgroundServer(ServerConfig(cache, port=0, workers=0, token=TOKEN, warmup=False)) as s,
        httpx.Client(base_url=s.url) as c,
    ):
        body = _json(SCENES[:1], GOOD[:1])
        for path, method in [
            ("/v1/rewards", "POST"),
            ("/get_reward", "POST"),
            ("/v1/scenes", "GET"),
            ("/metrics", "GET"),
            ("/docs", "GET"),
        ]:
            for headers in ({}, {"Authorization": "Bearer wrong"}):
                r = c.request(method, path, json=body if method == "POST" else None, headers=headers)
                assert r.status_code == 401 and r.json()["field"] == "Authorization", (path, r.text)
        assert c.get("/health").status_code == 200
        assert c.post("/v1/rewards", json=body, headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
        assert RewardClient(s.url, token=TOKEN).rewards(SCENES[:1], GOOD[:1]).rewards.shape == (1, 3)


def _counter(text: str, name: str) -> float:
    return sum(
        float(line.rsplit(" ", 1)[1]) for line in text.splitlines() if line.startswith(name + "{") or line.startswith(name + " ")
    )


def test_metrics_count_requests_trajectories_and_errors(http):
    before = http.get("/metrics").text
    for _ in range(3):
        http.post("/v1/rewards", json=_json(SCENES[:2], GOOD))
    http.post("/v1/rewards", json=_json(["no-such-scene"], GOOD[:1]))
    after = http.get("/metrics").text
    ok = 'simbench_reward_requests_total{endpoint="/v1/rewards",status="200"}'
    assert _counter(after, ok) - _counter(before, ok) == 3
    assert (
        _counter(after, "simbench_reward_trajectories_scored_total")
        - _counter(before, "simbench_reward_trajectories_scored_total")
        == 18
    )
    unknown = 'simbench_reward_errors_total{kind="unknown_scene"}'
    assert _counter(after, unknown) - _counter(before, unknown) == 1
    latency = 'simbench_reward_request_seconds_count{endpoint="/v1/rewards"}'
    assert _counter(after, latency) - _counter(before, latency) == 4
    assert "# TYPE simbench_reward_request_seconds histogram" in after and 'le="+Inf"' in after


def test_concurrent_small_requests_share_batches_and_get_their_own_answers(server, http, scorer):
    groups = [plan_groups(1, 3, seed=100 + k) for k in range(24)]

    async def burst():
        async with AsyncRewardClient(server.url) as c:
            return await asyncio.gather(*(c.rewards([SCENES[k % 3]], g) for k, g in enumerate(groups)))

    batches = "simbench_reward_batch_trajectories_count"
    before = _counter(http.get("/metrics").text, batches)
    answers = asyncio.run(burst())
    sent = _counter(http.get("/metrics").text, batches) - before
    assert sent < len(groups)  # some requests shared a batch
    for k, (g, a) in enumerate(zip(groups, answers)):
        assert np.array_equal(a.rewards, scorer.score_batch([SCENES[k % 3]], g).rewards)


def test_health_scenes_and_docs(http):
    health = http.get("/health").json()
    assert health["status"] == "ok" and health["workers_ready"] == 1 and health["scenes"] == 3
    assert http.get("/v1/scenes", params={"offset": 1, "limit": 1}).json() == {
        "scene_ids": [SCENES[1]],
        "total": 3,
        "offset": 1,
        "limit": 1,
    }
    schema = http.get("/openapi.json").json()
    assert {"/v1/rewards", "/get_reward", "/v1/scenes", "/health", "/metrics"} <= schema["paths"].keys()
    assert {"application/json", "application/msgpack", "application/x-npy"} <= schema["paths"]["/v1/rewards"]["post"][
        "requestBody"
    ]["content"].keys()
    assert http.get("/docs").status_code == 200


def test_client_retries_503_and_reports_4xx():
    calls = []

    def handler(request):
        calls.append(request)
        if len(calls) < 3:
            return httpx.Response(
                503, json={"error": "overloaded", "field": "service", "detail": "busy"}, headers={"Retry-After": "0"}
            )
        if len(calls) == 3:
            return httpx.Response(
                200, json={"rewards": [[0.5]], "advantages": [[0.0]], "sub_scores": {}, "first_violation_s": {"nc": [[None]]}}
            )
        return httpx.Response(404, json={"error": "unknown_scene", "field": "scene_ids[0]", "detail": "unknown scene id 'x'"})

    client = RewardClient("http://reward.test", backoff=0.0)
    client.http = httpx.Client(base_url="http://reward.test", transport=httpx.MockTransport(handler))
    result = client.rewards(["a"], np.zeros((1, 1, 8, 3)))
    assert len(calls) == 3 and result.rewards.tolist() == [[0.5]] and np.isnan(result.first_violation_s["nc"][0, 0])
    with pytest.raises(RewardServiceError, match=r"404: scene_ids\[0\]: unknown scene id 'x'") as e:
        client.rewards(["x"], np.zeros((1, 1, 8, 3)))
    assert e.value.status == 404 and len(calls) == 4  # no retry on a 4xx

    calls.clear()
    aclient = AsyncRewardClient("http://reward.test", backoff=0.0, binary=False)
    aclient.http = httpx.AsyncClient(base_url="http://reward.test", transport=httpx.MockTransport(handler))
    assert asyncio.run(aclient.rewards(["a"], np.zeros((1, 1, 8, 3)))).rewards.tolist() == [[0.5]] and len(calls) == 3
    assert calls[0].headers["content-type"] == "application/json" and json.loads(calls[0].content)["scene_ids"] == ["a"]


def test_trl_adapter_against_the_live_server(server, scorer):
    prompts = ["p0", "p1", "p2"]
    completions = [WAMFLOW_ANSWER, "no plan here", [{"role": "assistant", "content": WAMFLOW_ANSWER}]]
    ids = [SCENES[0], SCENES[1], SCENES[2]]
    expected = scorer.score_batch(SCENES[:1], parse_completion(WAMFLOW_ANSWER)[None, None]).rewards[0, 0]
    reward = TRLReward(server.url)
    assert reward.__name__ == "simbench_pdms"
    assert reward(prompts, completions, scene_id=ids, completion_ids=None, trainer_state=None) == [expected, 0.0, expected]
    async_reward = async_trl_reward(server.url, scene_column="scenario")
    assert asyncio.run(async_reward(prompts, completions, scenario=ids)) == [expected, 0.0, expected]
    with pytest.raises(ValueError, match="no 'scene_id' column"):
        reward(prompts, completions, scenario=ids)


def test_verl_adapter_against_the_live_server(server, scorer, monkeypatch):
    monkeypatch.setenv("SIMBENCH_REWARD_URL", server.url)
    monkeypatch.setenv("SIMBENCH_REWARD", "epdms")
    expected = scorer.score_batch(SCENES[1:2], parse_completion(WAMFLOW_ANSWER)[None, None], "epdms")
    got = verl_adapter.compute_score("simbench", WAMFLOW_ANSWER, SCENES[1], extra_info={"index": 0})
    assert got["score"] == expected.rewards[0, 0] and got["unparsable"] == 0.0
    assert all(got[k] == v[0, 0] for k, v in expected.sub_scores.items())
    batch = verl_adapter.compute_score_batch(
        ["simbench"] * 2, ["garbage", WAMFLOW_ANSWER], [{"scene_id": SCENES[2]}, SCENES[1]], [None, None]
    )
    assert batch[1] == got and batch[0]["score"] == 0.0 and batch[0]["unparsable"] == 1.0 and batch[0].keys() == got.keys()
    only_garbage = verl_adapter.compute_score("simbench", "garbage", SCENES[0])
    assert only_garbage.keys() == got.keys() and only_garbage["score"] == 0.0


def test_openrlhf_recipe_and_request_against_the_live_server(server, scorer):
    host, port = server.url.removeprefix("http://").split(":")
    url = openrlhf_adapter.remote_rm_url(host, int(port))
    assert url == f"{server.url}/get_reward" and f"--remote_rm_url {url}" in openrlhf_adapter.recipe(
        "cache/train", host, int(port)
    )
    body = openrlhf_adapter.get_reward_request(["Assistant:" + WAMFLOW_ANSWER], ["Assistant:"], [SCENES[2]])
    answer = httpx.post(url, json=body).json()  # exactly what OpenRLHF posts: no client library, no token
    assert answer["rewards"] == [scorer.score_batch(SCENES[2:], parse_completion(WAMFLOW_ANSWER)[None, None]).rewards[0, 0]]


def test_a_timed_out_batch_is_answered_503_once_and_its_late_result_is_dropped(cache, scorer):
    async def run():
        pool = RewardPool(PoolConfig(cache, workers=0, timeout_s=0.001, warmup=False))
        await pool.start()
        big = RewardQuery(tuple(SCENES), plan_groups(3, 200, seed=5))
        with pytest.raises(ServiceUnavailable, match="timeout"):
            await pool.score(big)
        small = RewardQuery(SCENES[:1], plan_groups(1, 2, seed=6))
        pool.config = dataclasses.replace(pool.config, timeout_s=60.0)
        answer = await pool.score(small)  # waits for the thread to finish the late batch, then gets its own rows
        await pool.close()
        return answer

    answer = asyncio.run(run())
    assert np.array_equal(answer.rewards, scorer.score_batch(SCENES[:1], plan_groups(1, 2, seed=6)).rewards)


def test_protocol_names_are_the_rewards_and_advantages():
    assert set(REWARD_NAMES) == set(rewards.REWARDS) | set(PRESETS)
    assert ADVANTAGE_NAMES == rewards.ADVANTAGES


def test_serve_refuses_a_missing_cache_with_exit_2(tmp_path, capsys):
    assert main(["--cache", str(tmp_path / "nowhere")]) == 2
    assert "not a scene cache" in capsys.readouterr().err
    assert main(["--cache", str(tmp_path), "--workers", "-1"]) == 2


def test_past_the_queue_limit_requests_are_refused_503_at_once(cache):
    async def run():
        pool = RewardPool(PoolConfig(cache, workers=0, batch_wait_s=0.0, max_queued_trajectories=3, warmup=False))
        await pool.start()
        busy, queued, refused = (RewardQuery(SCENES[:1], plan_groups(1, 3, seed=k)) for k in range(3))
        outcomes = await asyncio.gather(pool.score(busy), pool.score(queued), pool.score(refused), return_exceptions=True)
        await pool.close()
        return outcomes

    busy, queued, refused = asyncio.run(run())
    assert busy.rewards.shape == queued.rewards.shape == (1, 3)  # the first scores, the second waits its turn
    assert isinstance(refused, ServiceUnavailable) and refused.kind == "overloaded"


def test_fast_path_answers_json_and_msgpack_posts_and_leaves_the_rest_to_the_app():
    import asyncio

    from rewards.metrics import ServerMetrics
    from rewards.middleware import FastPath
    from rewards.pool import ServiceUnavailable

    seen = []

    async def app(scope, receive, send):  # stands for FastAPI
        seen.append((scope["method"], scope["path"]))
        await send({"type": "http.response.start", "status": 299, "headers": []})
        await send({"type": "http.response.body", "body": b"app"})

    async def answer(body, kind, accept):
        if body == b"busy":
            raise ServiceUnavailable("overloaded", "queue full", 2.0)
        return body[::-1], kind

    metrics = ServerMetrics(queue=lambda: 0, workers=lambda: 1)
    fast = FastPath(app, "/v1/rewards", ("application/json", "application/msgpack"), answer, metrics)

    def call(method, path, content_type, body):
        sent, chunks = [], [{"type": "http.request", "body": body[:2], "more_body": True},
                            {"type": "http.request", "body": body[2:], "more_body": False}]

        async def receive():
            return chunks.pop(0)

        async def send(message):
            sent.append(message)

        headers = [] if content_type is None else [(b"content-type", content_type)]
        asyncio.run(fast({"type": "http", "method": method, "path": path, "headers": headers}, receive, send))
        return sent[0]["status"], dict(sent[0]["headers"]), sent[1]["body"]

    status, headers, body = call("POST", "/v1/rewards", b"application/json; charset=utf-8", b"abcdef")
    assert (status, body, headers[b"content-type"], headers[b"content-length"]) == (200, b"fedcba", b"application/json", b"6")
    assert call("POST", "/v1/rewards", b"application/x-msgpack", b"xyz")[:1] == (200,)
    assert call("POST", "/v1/rewards", None, b"json")[2] == b"nosj"  # no Content-Type: JSON, as the route reads it
    status, headers, body = call("POST", "/v1/rewards", b"application/json", b"busy")
    assert status == 503 and headers[b"retry-after"] == b"2" and json.loads(body)["error"] == "overloaded"
    assert not seen
    for method, path, kind in (("POST", "/v1/rewards", b"application/x-npy"), ("GET", "/v1/rewards", b"application/json"),
                               ("POST", "/get_reward", b"application/json")):
        assert call(method, path, kind, b"body") == (299, {}, b"app")
    assert seen == [("POST", "/v1/rewards"), ("GET", "/v1/rewards"), ("POST", "/get_reward")]


def test_the_json_client_sends_non_finite_numbers_as_the_server_refuses_them(http):
    from rewards.client import RewardClient as Client

    plans = plan_groups(1, 1, seed=5)
    plans[0, 0, 3, 1] = np.inf
    body, headers = Client("http://reward.test", binary=False)._request(SCENES[:1], plans, "pdms", None, "mean")
    answer = http.post("/v1/rewards", content=body, headers=headers)
    assert answer.status_code == 422 and answer.json()["field"] == "trajectories[0][0][3][1]"
    assert "finite" in answer.json()["detail"]
    fast, _ = Client("http://reward.test", binary=False)._request(SCENES[:1], plan_groups(1, 1, seed=5), "pdms", None, "mean")
    assert b" " not in fast  # orjson's compact body, which the server's fast path reads
