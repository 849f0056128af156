"""The reward service's wire format: request and answer models, the three request bodies, and their checks.

``POST /v1/rewards`` takes one request in any of three bodies:

- ``application/json``: :class:`RewardRequest`, trajectories as nested lists ``[B][G][8][3]``;
- ``application/msgpack``: the same map, with ``trajectories`` either the nested lists or an array
  ``{"dtype": "<f4" | "<f8" | ..., "shape": [B, G, 8, 3], "data": <bytes, C order>}`` (:func:`encode_array`);
- ``application/x-npy``: the trajectories as one ``.npy`` file (float, shape ``(B, G, 8, 3)``), the other
  fields in query parameters: ``scene_ids`` (repeated), ``reward``, ``weights`` (``ep:5,ttc:20,c:2``), ``advantage``.

Every body becomes one :class:`RewardQuery` or raises :class:`ProtocolError`, whose ``field`` names what is
wrong (``trajectories[0][1][7][2]``) and whose ``status`` is the HTTP answer (422, or 413 past a size cap).
JSON has no NaN or infinity, and neither do the binary bodies: they are refused the same way. This module
needs numpy, pydantic, orjson and msgpack only (no simbench), so that a trainer's client imports it cheaply.
"""

from __future__ import annotations

import functools
import io
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Literal

import msgpack
import numpy as np
import orjson
from pydantic import BaseModel, ConfigDict, Field, ValidationError

NUM_POSES = 8  # NAVSIM's plan: 8 rear-axle poses at 0.5 s
MAX_COORDINATE = 1e5  # [m] |x|, |y| bound of a pose: far past any 4 s plan, well inside float range
MAX_HEADING = 1e4  # [rad] |heading| bound
REWARD_NAMES = ("pdms", "epdms", "navsim-v1.1", "navsim-v2.2")  # rewards.REWARDS and the presets (a test keeps them equal)
ADVANTAGE_NAMES = ("mean", "std", "loo")  # rewards.ADVANTAGES
NPY = "application/x-npy"
MSGPACK = "application/msgpack"
JSON = "application/json"

Coordinate = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
Heading = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-MAX_HEADING, le=MAX_HEADING)]
Pose = tuple[Coordinate, Coordinate, Heading]
Plan = Annotated[list[Pose], Field(min_length=NUM_POSES, max_length=NUM_POSES)]
Weight = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1e6)]
SceneId = Annotated[str, Field(min_length=1, max_length=512)]
_LIMIT = np.array([MAX_COORDINATE, MAX_COORDINATE, MAX_HEADING])  # of a pose's |x|, |y|, |heading|
_NUMBER_CHARS = b"0123456789+-.eE"  # what a JSON number is made of
_JSON_SPACE = b" \t\n\r"  # JSON's whitespace
_BRACKETS_TO_SPACES = bytes.maketrans(b"[]", b"  ")


class ProtocolError(ValueError):
    """A request the service refuses: ``status`` (HTTP), ``kind`` (the metrics label), ``field``, ``detail``."""

    def __init__(self, field: str, detail: str, status: int = 422, kind: str = "invalid"):
        self.field, self.detail, self.status, self.kind = field, detail, status, kind
        super().__init__(f"{field}: {detail}")


class RewardOptions(BaseModel):
    """Everything of a reward request but its trajectories."""

    model_config = ConfigDict(extra="forbid")

    scene_ids: Annotated[list[SceneId], Field(min_length=1, description="one scene id of the cache per group (B)")]
    reward: Literal[REWARD_NAMES] = Field("pdms", description="pdms: NC*DAC*(5EP+5TTC+2C)/12 (NAVSIM v1.1); epdms: v2.2")
    weights: dict[str, Weight] | None = Field(
        None, description="weighted metrics and their weights in place of the reward's own, e.g. {ep: 5, ttc: 20, c: 2}"
    )
    advantage: Literal[ADVANTAGE_NAMES] = Field(
        "mean", description="group advantage: mean-centred, std-normalised, leave-one-out"
    )


class RewardRequest(RewardOptions):
    """``POST /v1/rewards`` as JSON. Poses are rear-axle (x [m], y [m], heading [rad]) in each scene's ego frame at t0."""

    trajectories: Annotated[
        list[Annotated[list[Plan], Field(min_length=1)]],
        Field(min_length=1, description="[B][G][8][3]: G plans of 8 poses at 0.5 s for each of the B scenes"),
    ]


class RewardResponse(BaseModel):
    """The answer: every array ``[B][G]``; ``first_violation_s`` is null where the metric has no violation."""

    rewards: list[list[float]]
    advantages: list[list[float]]
    sub_scores: dict[str, list[list[float]]]
    first_violation_s: dict[str, list[list[float | None]]]


class GetRewardRequest(BaseModel):
    """OpenRLHF's remote reward model: ``query`` is prompt plus completion, ``labels`` the scene ids."""

    query: list[str] = Field(max_length=4096)
    prompts: list[str] | None = Field(None, max_length=4096)
    labels: list[str] = Field(max_length=4096)


class GetRewardResponse(BaseModel):
    rewards: list[float]
    scores: list[float]
    extra_logs: dict[str, list[float]]


class ErrorBody(BaseModel):
    error: str = Field(description="the kind: invalid, unknown_scene, too_large, unauthorized, overloaded, worker_died, ...")
    field: str = Field(description="the request field (or header) at fault")
    detail: str


@dataclass(frozen=True, slots=True)
class RewardQuery:
    """One checked request: ``trajectories`` ``(B, G, 8, 3)`` float64, finite and in bounds, B = len(scene_ids)."""

    scene_ids: tuple[str, ...]
    trajectories: np.ndarray
    reward: str = "pdms"
    weights: tuple[tuple[str, float], ...] | None = None
    advantage: str = "mean"

    @property
    def group_size(self) -> int:
        return self.trajectories.shape[1]

    @property
    def size(self) -> int:
        """Trajectories in the request (B * G)."""
        return self.trajectories.shape[0] * self.trajectories.shape[1]


@dataclass(frozen=True, slots=True)
class RewardResult:
    """A client's view of the answer, shaped like ``rewards.RewardBatch``: every array ``(B, G)`` float64,
    ``first_violation_s`` NaN where there is no violation."""

    rewards: np.ndarray
    advantages: np.ndarray
    sub_scores: dict[str, np.ndarray]
    first_violation_s: dict[str, np.ndarray]


def field_path(loc: tuple) -> str:
    """A pydantic location as a field path: ``('trajectories', 0, 1)`` -> ``trajectories[0][1]``, dict keys quoted."""
    if not loc:
        return "body"
    out = str(loc[0]) if isinstance(loc[0], str) and loc[0].isidentifier() else f"body[{loc[0]!r}]"  # an unknown key "" too
    for part in loc[1:]:
        out += f"[{part}]" if isinstance(part, int) else f"[{part!r}]"
    return out


def validation_error(e: ValidationError, prefix: tuple = ()) -> ProtocolError:
    first = e.errors(include_url=False)[0]
    return ProtocolError(field_path(prefix + tuple(first["loc"])), first["msg"])


def parse_json_request(body: bytes, max_trajectories: int) -> RewardQuery:
    """A JSON body: orjson and numpy when pydantic would accept it as it is (:func:`_fast_json`), else pydantic, so
    that every refusal is pydantic's own: the same field path and message as before the fast path."""
    fast = _fast_json(body, max_trajectories)
    if fast is None:
        return parse_json_request_pydantic(body, max_trajectories)
    return _query(*fast, max_trajectories)


def parse_json_request_pydantic(body: bytes, max_trajectories: int) -> RewardQuery:
    """The reference JSON parse: pydantic checks every number of the trajectories and names the first at fault."""
    try:
        request = RewardRequest.model_validate_json(body)
    except ValidationError as e:
        raise validation_error(e) from None
    return _query_from_lists(request, request.trajectories, max_trajectories)


def parse_msgpack_request(body: bytes, max_trajectories: int) -> RewardQuery:
    try:
        obj = msgpack.unpackb(body, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated types on a malformed body
        raise ProtocolError("body", f"not a msgpack map ({type(e).__name__}: {str(e)[:120]})") from None
    if not isinstance(obj, dict):
        raise ProtocolError("body", f"expected a msgpack map, got {type(obj).__name__}")
    if isinstance(obj.get("trajectories"), dict):
        array = decode_array(obj["trajectories"], "trajectories")
        options = _validate(RewardOptions, {k: v for k, v in obj.items() if k != "trajectories"})
        return _query(options, array, max_trajectories)
    request = _validate(RewardRequest, obj)
    return _query_from_lists(request, request.trajectories, max_trajectories)


def parse_npy_request(body: bytes, params: Mapping[str, object], max_trajectories: int) -> RewardQuery:
    """An ``.npy`` body with the other fields from ``params`` (query parameters; ``scene_ids`` a list)."""
    if not body.startswith(b"\x93NUMPY"):  # np.load would also open .npz archives and text
        raise ProtocolError("body", f"not an .npy array (it starts {body[:8]!r}, not the .npy magic b'\\x93NUMPY')")
    try:
        array = np.load(io.BytesIO(body), allow_pickle=False)
    except Exception as e:  # ValueError, EOFError, OSError, UnicodeError: all mean "not an .npy file"
        raise ProtocolError("body", f"not an .npy array ({type(e).__name__}: {str(e)[:120]})") from None
    fields = {k: v for k, v in params.items() if v is not None}
    if "weights" in fields:
        fields["weights"] = parse_weights(str(fields["weights"]))
    options = _validate(RewardOptions, fields)
    return _query(options, _float_array(array, "body"), max_trajectories)


def parse_weights(text: str) -> dict[str, float]:
    """``ep:5,ttc:20,c:2`` -> ``{"ep": 5.0, "ttc": 20.0, "c": 2.0}`` (the query-parameter form of ``weights``)."""
    out: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = item.partition(":")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name.strip() or not math.isfinite(number):
            raise ProtocolError("weights", f"expected name:number pairs separated by commas (ep:5,ttc:20,c:2), got {item!r:.80}")
        out[name.strip()] = number
    if not out:
        raise ProtocolError("weights", "expected name:number pairs separated by commas (ep:5,ttc:20,c:2), got nothing")
    return out


def encode_array(a: np.ndarray) -> dict:
    """The msgpack form of an array: ``{"dtype", "shape", "data"}`` (C order)."""
    a = np.ascontiguousarray(a)
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}


def decode_array(obj: Mapping, field: str) -> np.ndarray:
    """The array of :func:`encode_array`; a float dtype only, and data that fills the shape exactly."""
    if set(obj) != {"dtype", "shape", "data"}:
        raise ProtocolError(field, f"expected an array map with keys dtype, shape, data, got keys {sorted(map(str, obj))}")
    dtype_name, shape, data = obj["dtype"], obj["shape"], obj["data"]
    try:
        dtype = np.dtype(dtype_name) if isinstance(dtype_name, str) else None
    except TypeError:
        dtype = None
    if dtype is None or dtype.kind != "f" or dtype.fields is not None or dtype.shape != ():
        raise ProtocolError(f"{field}.dtype", f"expected a float dtype such as '<f4' or '<f8', got {dtype_name!r:.40}")
    if not (isinstance(shape, list) and all(isinstance(n, int) and not isinstance(n, bool) and 0 <= n < 2**31 for n in shape)):
        raise ProtocolError(f"{field}.shape", f"expected a list of non-negative integers, got {shape!r:.80}")
    if not isinstance(data, bytes) or len(data) != math.prod(shape) * dtype.itemsize:
        given = f"{len(data)} bytes" if isinstance(data, bytes) else type(data).__name__
        raise ProtocolError(
            f"{field}.data", f"expected {math.prod(shape) * dtype.itemsize} bytes of {dtype.str} for shape {shape}, got {given}"
        )
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def check_trajectories(plans: np.ndarray, b: int, max_trajectories: int, field: str = "trajectories") -> np.ndarray:
    """``plans`` as float64 ``(b, G, 8, 3)``, finite, |x|, |y| <= MAX_COORDINATE, |heading| <= MAX_HEADING."""
    if plans.ndim != 4 or plans.shape[0] != b or plans.shape[1] < 1 or plans.shape[2:] != (NUM_POSES, 3):
        raise ProtocolError(field, f"expected shape ({b}, G, {NUM_POSES}, 3) for {b} scene ids, G >= 1; got {plans.shape}")
    if plans.shape[0] * plans.shape[1] > max_trajectories:
        raise ProtocolError(
            field,
            f"at most {max_trajectories} trajectories (B * G) per request, got {plans.shape[0] * plans.shape[1]}",
            413,
            "too_large",
        )
    plans = plans.astype(np.float64, copy=False)
    bad = ~(np.abs(plans) <= _LIMIT)  # NaN compares False: one pass finds both
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        value = plans[index]
        expected = "a finite number" if not np.isfinite(value) else f"|value| <= {_LIMIT[index[-1]]:g}"
        raise ProtocolError(f"{field}{_index(index)}", f"expected {expected}, got {value:g}")
    return plans


def response_body(rewards: np.ndarray, advantages: np.ndarray, sub_scores: Mapping, first_violation_s: Mapping) -> dict:
    """The answer as plain lists (for JSON or msgpack): NaN first-violation times become None."""
    return {
        "rewards": rewards.tolist(),
        "advantages": advantages.tolist(),
        "sub_scores": {k: v.tolist() for k, v in sub_scores.items()},
        "first_violation_s": {
            k: [[None if x != x else x for x in row] for row in v.tolist()] for k, v in first_violation_s.items()
        },
    }


def json_answer(rewards: np.ndarray, advantages: np.ndarray, sub_scores: Mapping, first_violation_s: Mapping) -> bytes:
    """:func:`response_body` as JSON bytes, the same numbers as ``json.dumps`` of it: orjson writes the float64 arrays
    itself (shortest round-trip form), and NaN first-violation times as null, as :func:`response_body` makes them.
    Any other NaN, or an infinity, is a scorer bug, refused with a ValueError as ``json.dumps(allow_nan=False)`` was."""
    for name, a in (("rewards", rewards), ("advantages", advantages), *sub_scores.items()):
        if not np.isfinite(a).all():
            raise ValueError(f"{name}: a NaN or infinite value in the answer")
    for name, a in first_violation_s.items():
        if np.isinf(a).any():
            raise ValueError(f"first_violation_s[{name!r}]: an infinite value in the answer")

    def arr(a: np.ndarray) -> np.ndarray:  # orjson takes C-contiguous native arrays only; float64 as tolist() would give
        return np.ascontiguousarray(a, dtype=np.float64)

    body = {
        "rewards": arr(rewards),
        "advantages": arr(advantages),
        "sub_scores": {k: arr(v) for k, v in sub_scores.items()},
        "first_violation_s": {k: arr(v) for k, v in first_violation_s.items()},
    }
    return orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY)


def result_from_body(body: Mapping) -> RewardResult:
    """The client side of :func:`response_body`: float64 arrays, None back to NaN."""

    def arr(x) -> np.ndarray:
        return np.array(x, dtype=np.float64)

    return RewardResult(
        arr(body["rewards"]),
        arr(body["advantages"]),
        {k: arr(v) for k, v in body["sub_scores"].items()},
        {k: arr(v) for k, v in body["first_violation_s"].items()},
    )


def _validate(model: type[BaseModel], obj: object) -> BaseModel:
    try:
        return model.model_validate(obj)
    except ValidationError as e:
        raise validation_error(e) from None


def _float_array(array: np.ndarray, field: str) -> np.ndarray:
    if array.dtype.kind not in "fiu" or array.dtype.fields is not None:
        raise ProtocolError(field, f"expected a float array, got dtype {array.dtype}")
    return array


def _fast_json(body: bytes, max_trajectories: int) -> tuple[RewardOptions, np.ndarray] | None:
    """The options and the ``(B, G, 8, 3)`` float64 trajectories of a JSON body that pydantic would accept as it is,
    or None: for anything else (malformed, NaN, ragged, out of bounds, a wrong type, pretty-printed) pydantic reads
    the body again.

    Pydantic validates the [B][G][8][3] numbers one Python object at a time (2.7 ms at B=8, G=64), and orjson plus
    np.array of the nested lists still cost 2 ms (4,600 lists made, then walked). Here the trajectories' text is
    checked in bulk instead: its brackets and commas must be exactly those of a (B, G, 8, 3) array, and orjson reads
    the numbers between them as one flat list; orjson and pydantic read the small fields, the array cut out. Bodies
    over ``max_trajectories`` and bodies with a repeated key (pydantic checks every value of a repeated key, orjson
    keeps the last) go to pydantic too."""
    span = _trajectories_span(body)
    if span is None:
        return None
    start, end = span
    try:
        # The cut follows a "trajectories" key: the top level's, or else the null left in its place (in weights,
        # the only map a request holds, or under a key ending in \"trajectories) fails RewardOptions below.
        rest = orjson.loads(body[:start] + b"null" + body[end:])
    except orjson.JSONDecodeError:
        return None
    if not isinstance(rest, dict) or rest.get("trajectories", 0) is not None or not isinstance(rest.get("scene_ids"), list):
        return None
    if _repeats_a_key(body[:start] + b"null" + body[end:]):
        return None
    del rest["trajectories"]
    plans = _plans_text(body[start:end], len(rest["scene_ids"]), max_trajectories)
    if plans is None or not (np.abs(plans) <= _LIMIT).all():
        return None
    try:
        return RewardOptions.model_validate(rest), plans
    except ValidationError:
        return None


def _trajectories_span(body: bytes) -> tuple[int, int] | None:
    """Where the array after the first ``"trajectories":`` starts, and where the body's last ``]]]]`` ends, or None.
    (Both searches are short for the usual body, trajectories last; a wrong cut fails the checks after it.)"""
    key = body.find(b'"trajectories"')
    start = body.find(b"[", key + 14) if key >= 0 else -1
    if start < 0 or body[key + 14 : start].strip(_JSON_SPACE) != b":":
        return None
    end = body.rfind(b"]]]]", start)
    return None if end < 0 else (start, end + 4)


def _plans_text(text: bytes, b: int, max_trajectories: int) -> np.ndarray | None:
    """The ``(b, G, 8, 3)`` float64 array that JSON ``text`` spells, or None if it spells anything else or more than
    ``max_trajectories`` plans (whose skeleton is not built: its size is the client's to choose)."""
    skeleton = text.translate(None, _NUMBER_CHARS + _JSON_SPACE)  # what is left of [[[[1, 2, 3], ...]]]]: [[[[,,],...]]]]
    g, extra = divmod(len(skeleton) - 1 - 2 * b, (5 * NUM_POSES + 2) * b) if b else (0, 1)
    if g < 1 or extra or b * g > max_trajectories or skeleton != _skeleton(b, g):
        return None
    try:  # every slot between those separators one JSON number (orjson refuses "", "1 2", ".5", "01", "1e", ...)
        numbers = orjson.loads(b"[" + text[1:-1].translate(_BRACKETS_TO_SPACES) + b"]")
    except orjson.JSONDecodeError:
        return None
    if len(numbers) != b * g * NUM_POSES * 3:  # cannot differ once the skeleton matched; a guard, not a check
        return None
    return np.fromiter(numbers, np.float64, len(numbers)).reshape(b, g, NUM_POSES, 3)


def _repeats_a_key(text: bytes) -> bool:
    """Whether any JSON object in ``text`` (a small body: the trajectories cut out) has a key twice."""
    repeated = False

    def pairs(items: list) -> dict:
        nonlocal repeated
        repeated = repeated or len({k for k, _ in items}) < len(items)
        return dict(items)

    try:
        json.loads(text, object_pairs_hook=pairs)
    except ValueError:  # orjson read it; should json not, pydantic decides
        return True
    return repeated


@functools.lru_cache(maxsize=64)
def _skeleton(b: int, g: int) -> bytes:
    """The brackets and commas of a compact JSON (b, g, 8, 3) array."""
    plan = b"[" + b",".join([b"[,,]"] * NUM_POSES) + b"]"
    group = b"[" + b",".join([plan] * g) + b"]"
    return b"[" + b",".join([group] * b) + b"]"


def _query_from_lists(options: RewardOptions, plans: list, max_trajectories: int) -> RewardQuery:
    """Nested lists whose pose lengths the schema fixed: only the groups can be ragged (the first that differs is named)."""
    ragged = next((k for k, group in enumerate(plans) if len(group) != len(plans[0])), None)
    if ragged is not None:
        raise ProtocolError(
            f"trajectories[{ragged}]", f"expected {len(plans[0])} plans like trajectories[0], got {len(plans[ragged])}"
        )
    return _query(options, np.array(plans, dtype=np.float64), max_trajectories)


def _query(options: RewardOptions, array: np.ndarray, max_trajectories: int) -> RewardQuery:
    plans = check_trajectories(array, len(options.scene_ids), max_trajectories)
    weights = None if options.weights is None else tuple(options.weights.items())
    return RewardQuery(tuple(options.scene_ids), plans, options.reward, weights, options.advantage)


def _index(index: tuple[int, ...]) -> str:
    return "".join(f"[{i}]" for i in index)


__all__ = [
    "ADVANTAGE_NAMES",
    "JSON",
    "MAX_COORDINATE",
    "MAX_HEADING",
    "MSGPACK",
    "NPY",
    "NUM_POSES",
    "REWARD_NAMES",
    "ErrorBody",
    "GetRewardRequest",
    "GetRewardResponse",
    "ProtocolError",
    "RewardOptions",
    "RewardQuery",
    "RewardRequest",
    "RewardResponse",
    "RewardResult",
    "check_trajectories",
    "decode_array",
    "encode_array",
    "field_path",
    "json_answer",
    "parse_json_request",
    "parse_json_request_pydantic",
    "parse_msgpack_request",
    "parse_npy_request",
    "parse_weights",
    "response_body",
    "result_from_body",
    "validation_error",
]
