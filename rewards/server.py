"""The reward service over HTTP: ``simbench serve rewards --cache DIR``, a FastAPI app on uvicorn.

Endpoints (docs/reward-api.md has the schema, the error codes and the trainer recipes):

- ``POST /v1/rewards``: B scenes x G plans -> rewards, group advantages, sub-scores, first violations;
- ``POST /get_reward``: OpenRLHF's remote reward model (completion text in, ``{rewards, scores, extra_logs}`` out);
- ``GET /v1/scenes``, ``GET /health``, ``GET /metrics`` (Prometheus text), ``GET /docs`` (OpenAPI).

Every request is checked here, in the server process, before it is queued: a worker only ever sees
requests it can score, so client input never reaches a 5xx. It binds to loopback unless told otherwise;
with a token every endpoint but ``/health`` needs ``Authorization: Bearer TOKEN``.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import os
import socket
import sys
import threading
import time
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import msgpack
import numpy as np
from fastapi import FastAPI, Query, Request
from fastapi.responses import JSONResponse, Response
from starlette.datastructures import QueryParams

from rewards.completion import CompletionError, completion_text, parse_completion, scene_id_of_label
from rewards.errors import RewardInputError
from rewards.metrics import CONTENT_TYPE, ServerMetrics
from rewards.middleware import FastPath, Guard, add_error_handlers, media_type
from rewards.pool import PoolConfig, RewardPool
from rewards.protocol import (
    JSON,
    MSGPACK,
    NPY,
    REWARD_NAMES,
    ErrorBody,
    GetRewardRequest,
    GetRewardResponse,
    ProtocolError,
    RewardQuery,
    RewardRequest,
    RewardResponse,
    json_answer,
    parse_json_request,
    parse_msgpack_request,
    parse_npy_request,
    parse_weights,
    response_body,
)
from rewards.specs import reward_spec
from simbench import SceneCache

# uvicorn's C HTTP parser and libuv event loop where httptools and uvloop are installed (they are dependencies), its
# pure-Python h11 and asyncio's loop otherwise; both places that start uvicorn pass these.
UVICORN = {"http": "auto", "loop": "auto"}


@dataclass(frozen=True, slots=True)
class ServerConfig:
    """How ``simbench serve rewards`` runs. Every limit is checked here with an error naming the field."""

    cache: Path
    host: str = "127.0.0.1"
    port: int = 8100
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)  # 0: score in the server process (threads)
    token: str | None = None
    max_body_mb: float = 32.0  # [MiB] larger bodies get 413
    batch_wait_ms: float = 2.0  # [ms] longest a request waits to share a batch
    max_batch_trajectories: int = 512
    max_request_trajectories: int = 4096  # B * G of one request; more gets 413
    max_queued_trajectories: int = 8192  # past this, new requests get 503 overloaded (about a second of work)
    timeout_s: float = 60.0  # [s] per request (below OpenRLHF's 180 s)
    max_scenes: int = 256  # prepared scenes per worker (LRU)
    warmup: bool = True

    def __post_init__(self) -> None:
        for name in (
            "workers",
            "port",
            "max_batch_trajectories",
            "max_request_trajectories",
            "max_queued_trajectories",
            "max_scenes",
        ):
            value = getattr(self, name)
            low = 0 if name in ("workers", "port") else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
        for name in ("max_body_mb", "batch_wait_ms", "timeout_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not (value >= 0 if name == "batch_wait_ms" else value > 0):
                raise ValueError(
                    f"{name}: expected a {'non-negative' if name == 'batch_wait_ms' else 'positive'} number, got {value!r}"
                )
        if self.token is not None and not self.token:
            raise ValueError("token: expected a non-empty string")

    @property
    def max_body_bytes(self) -> int:
        return int(self.max_body_mb * 2**20)

    def pool_config(self) -> PoolConfig:
        return PoolConfig(
            Path(self.cache),
            workers=self.workers,
            batch_wait_s=self.batch_wait_ms / 1000.0,
            max_batch_trajectories=self.max_batch_trajectories,
            max_queued_trajectories=max(self.max_queued_trajectories, self.max_request_trajectories),
            timeout_s=self.timeout_s,
            max_scenes=self.max_scenes,
            warmup=self.warmup,
        )


def create_app(config: ServerConfig) -> FastAPI:
    """The app over ``config.cache`` (a :class:`simbench.SceneCache`; a CacheError, a ValueError, if it is not one).
    Its workers start with the app's lifespan (``with TestClient(app)``, or uvicorn)."""
    cache = SceneCache(config.cache)
    scene_ids = [e.scene_id for e in cache.entries]
    known = frozenset(scene_ids)
    metrics = ServerMetrics(queue=lambda: pool.queued_trajectories, workers=lambda: pool.ready_workers)
    pool = RewardPool(
        config.pool_config(),
        on_batch=metrics.batch_size.observe,
        on_restart=metrics.worker_restarts.inc,
        on_scored=metrics.scoring_cpu.inc,
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        await pool.start()
        yield
        await pool.close()

    app = FastAPI(
        title="simbench reward service",
        version="1",
        description="GRPO rewards of plan groups, scored with simbench's NAVSIM-style scorer (docs/reward-api.md).",
        lifespan=lifespan,
    )
    app.state.pool, app.state.metrics, app.state.config = pool, metrics, config
    add_error_handlers(app, metrics)

    def check_ids(ids, field: str) -> None:
        for k, scene_id in enumerate(ids):
            if scene_id not in known:
                raise ProtocolError(
                    f"{field}[{k}]",
                    f"unknown scene id {scene_id!r} ({len(known)} scenes in the cache; GET /v1/scenes)",
                    404,
                    "unknown_scene",
                )

    async def score(query: RewardQuery):
        check_ids(query.scene_ids, "scene_ids")
        _check_reward(query.reward, query.weights)
        result = await pool.score(query)
        metrics.trajectories.inc(query.size)
        return result

    async def answer_rewards(body: bytes, kind: str, accept: str, params: QueryParams | None = None) -> tuple[bytes, str]:
        """The answer body and its media type to a /v1/rewards request (``params``: the query, for .npy bodies)."""
        limit = config.max_request_trajectories
        if kind == NPY:
            q = QueryParams() if params is None else params
            fields = {"scene_ids": q.getlist("scene_ids") or None, **{k: q.get(k) for k in ("reward", "weights", "advantage")}}
            query = parse_npy_request(body, fields, limit)
        elif kind == MSGPACK:
            query = parse_msgpack_request(body, limit)
        elif kind == JSON:
            query = parse_json_request(body, limit)
        else:
            raise ProtocolError(
                "Content-Type", f"expected {JSON}, {MSGPACK} or {NPY}, got {kind!r:.80}", 415, "unsupported_media_type"
            )
        result = await score(query)
        parts = (result.rewards, result.advantages, result.sub_scores, result.first_violation_s)
        if MSGPACK in accept:
            return msgpack.packb(response_body(*parts)), MSGPACK
        return json_answer(*parts), JSON

    @app.post(
        "/v1/rewards",
        summary="Rewards and group advantages of B scenes x G plans",
        response_model=RewardResponse,
        responses=_ERRORS | {200: {"model": RewardResponse, "content": {MSGPACK: {}}}},
        openapi_extra=_REWARDS_BODY,
    )
    async def rewards(request: Request):
        # JSON and msgpack bodies are answered by the FastPath middleware before they get here; this route
        # answers .npy bodies (whose query parameters are read by hand and declared in _REWARDS_BODY) and
        # refuses other media types, and it is what /docs describes.
        body = await request.body()
        answer, kind = await answer_rewards(body, media_type(request.headers.get("content-type")),
                                            request.headers.get("accept", ""), request.query_params)
        return Response(answer, media_type=kind)

    app.add_middleware(FastPath, path="/v1/rewards", media_types=(JSON, MSGPACK), answer=answer_rewards, metrics=metrics)
    app.add_middleware(Guard, token=config.token, max_body=config.max_body_bytes, metrics=metrics)

    @app.post("/get_reward", summary="OpenRLHF's remote reward model", response_model=GetRewardResponse, responses=_ERRORS)
    async def get_reward(
        body: GetRewardRequest,
        reward: Literal[REWARD_NAMES] = Query("pdms", description="the reward every completion gets"),
        weights: str | None = Query(None, description="weights in place of the reward's own: ep:5,ttc:20,c:2"),
    ):
        return await _get_reward(body, reward, weights, check_ids, score, metrics, config.max_request_trajectories)

    @app.get("/v1/scenes", summary="The scene ids of the cache")
    async def scenes(offset: int = Query(0, ge=0), limit: int = Query(1000, ge=1, le=100_000)):
        return {"scene_ids": scene_ids[offset : offset + limit], "total": len(scene_ids), "offset": offset, "limit": limit}

    @app.get("/health", summary="Liveness: 200 when a worker is ready, 503 before")
    async def health():
        ready = pool.ready_workers
        body = {
            "status": "ok" if ready else "starting",
            "workers_ready": ready,
            "workers": max(1, config.workers),
            "worker_pids": pool.worker_pids,
            "scenes": len(scene_ids),
            "queued_trajectories": pool.queued_trajectories,
        }
        return JSONResponse(body, status_code=200 if ready else 503)

    @app.get("/metrics", summary="Prometheus metrics (text format 0.0.4)")
    async def prometheus():
        return Response(metrics.render(), media_type=CONTENT_TYPE)

    return app


async def _get_reward(body: GetRewardRequest, reward: str, weights: str | None, check_ids, score, metrics, limit: int) -> dict:
    """OpenRLHF's shapes: one reward per query (0 for a completion that holds no plan), sub-scores in extra_logs."""
    n = len(body.query)
    for name, given in (("labels", body.labels), ("prompts", body.prompts)):
        if given is not None and len(given) != n:
            raise ProtocolError(name, f"expected {n} {name} (one per query), got {len(given)}")
    if n > limit:
        raise ProtocolError("query", f"at most {limit} completions per request, got {n}", 413, "too_large")
    w = None if weights is None else tuple(parse_weights(weights).items())
    _check_reward(reward, w)
    ids = [scene_id_of_label(label) for label in body.labels]
    check_ids(ids, "labels")
    if n == 0:  # OpenRLHF sends empty lists to the extra servers of a sharded URL list
        return {"rewards": [], "scores": [], "extra_logs": {}}
    prompts = body.prompts or [None] * n
    plans, rows, failed = [], [], np.zeros(n)
    for k, (query, prompt) in enumerate(zip(body.query, prompts)):
        try:
            plans.append(parse_completion(completion_text(query, prompt)))
            rows.append(k)
        except CompletionError:
            failed[k] = 1.0
    metrics.unparsable.inc(float(failed.sum()))
    rewards, logs = np.zeros(n), {}
    if rows:
        result = await score(RewardQuery(tuple(ids[k] for k in rows), np.stack(plans)[:, None], reward, w))
        rewards[rows] = result.rewards[:, 0]
        for name, values in result.sub_scores.items():
            logs[name] = np.zeros(n)
            logs[name][rows] = values[:, 0]
    logs["unparsable"] = failed
    return {"rewards": rewards.tolist(), "scores": rewards.tolist(), "extra_logs": {k: v.tolist() for k, v in logs.items()}}


@functools.lru_cache(maxsize=256)
def _check_reward(reward: str, weights: tuple | None) -> None:
    try:
        reward_spec(reward, None if weights is None else dict(weights))
    except RewardInputError as e:
        field, _, detail = str(e).partition(": ")
        raise ProtocolError(field, detail or str(e)) from None


_ERRORS = {
    status: {"model": ErrorBody, "description": what}
    for status, what in (
        (401, "no or wrong bearer token"),
        (404, "an unknown scene id (field names it)"),
        (413, "the body or the trajectory count is over the limit"),
        (415, "a body that is not JSON, msgpack or .npy"),
        (422, "a malformed field (field names it)"),
        (503, "not scored: overloaded, timed out, or its worker died (Retry-After)"),
    )
}
_NPY_ONLY = "application/x-npy bodies only: "
_REWARDS_BODY = {
    "parameters": [
        {
            "name": "scene_ids",
            "in": "query",
            "required": False,
            "description": _NPY_ONLY + "one scene id per group, repeated",
            "schema": {"type": "array", "items": {"type": "string"}},
            "style": "form",
            "explode": True,
        },
        {
            "name": "reward",
            "in": "query",
            "required": False,
            "description": _NPY_ONLY + ", ".join(REWARD_NAMES),
            "schema": {"type": "string"},
        },
        {
            "name": "weights",
            "in": "query",
            "required": False,
            "description": _NPY_ONLY + "ep:5,ttc:20,c:2",
            "schema": {"type": "string"},
        },
        {
            "name": "advantage",
            "in": "query",
            "required": False,
            "description": _NPY_ONLY + "mean, std or loo",
            "schema": {"type": "string"},
        },
    ],
    "requestBody": {
        "required": True,
        "content": {
            JSON: {"schema": RewardRequest.model_json_schema()},
            MSGPACK: {
                "schema": RewardRequest.model_json_schema() | {"description": "the JSON map; trajectories may be an array map"}
            },
            NPY: {
                "schema": {
                    "type": "string",
                    "format": "binary",
                    "description": "trajectories (B, G, 8, 3) as .npy; other fields in the query",
                }
            },
        },
    },
}


class BackgroundServer:
    """The server on a free loopback port in a thread of this process: ``with BackgroundServer(config) as s: s.url``.

    For tests, notebooks and trainers that start their own reward service."""

    def __init__(self, config: ServerConfig, start_timeout_s: float = 300.0):
        import uvicorn

        self.socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.socket.bind((config.host, config.port if config.port else 0))
        self.url = f"http://{config.host}:{self.socket.getsockname()[1]}"
        self.app = create_app(config)
        self.server = uvicorn.Server(uvicorn.Config(self.app, log_level="warning", access_log=False, lifespan="on", **UVICORN))
        self.start_timeout_s = start_timeout_s
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.socket]}, daemon=True)

    def __enter__(self) -> BackgroundServer:
        self.thread.start()
        deadline = time.monotonic() + self.start_timeout_s
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"the reward server at {self.url} did not start")
            time.sleep(0.01)
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(60.0)
        self.socket.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simbench serve rewards", description="Serve GRPO rewards over HTTP (docs/reward-api.md).")
    d = ServerConfig(Path("."))
    p.add_argument("--cache", required=True, type=Path, help="scene cache folder (simbench cache build)")
    p.add_argument("--host", default=d.host, help=f"interface to bind (default {d.host}: loopback only)")
    p.add_argument("--port", type=int, default=d.port, help=f"(default {d.port})")
    p.add_argument(
        "--workers", type=int, default=d.workers, help=f"scoring processes (default {d.workers}: the CPUs); 0: in-process"
    )
    p.add_argument("--token", default=os.environ.get("SIMBENCH_REWARD_TOKEN"), help="require 'Authorization: Bearer TOKEN'")
    p.add_argument(
        "--max-body-mb", type=float, default=d.max_body_mb, help=f"largest request body (default {d.max_body_mb:g} MiB)"
    )
    p.add_argument(
        "--batch-wait-ms", type=float, default=d.batch_wait_ms, help=f"micro-batch wait (default {d.batch_wait_ms:g} ms)"
    )
    p.add_argument("--max-batch", type=int, default=d.max_batch_trajectories, help="trajectories per micro-batch")
    p.add_argument("--timeout-s", type=float, default=d.timeout_s, help=f"per request (default {d.timeout_s:g} s)")
    p.add_argument("--access-log", action="store_true", help="log every request (costs throughput)")
    return p


def main(argv: list[str] | None = None) -> int:
    """``simbench serve rewards ...``: exit 2 on a bad option or a missing cache, else serve until stopped."""
    args = build_parser().parse_args(argv)
    try:
        config = ServerConfig(
            cache=args.cache,
            host=args.host,
            port=args.port,
            workers=args.workers,
            token=args.token,
            max_body_mb=args.max_body_mb,
            batch_wait_ms=args.batch_wait_ms,
            max_batch_trajectories=args.max_batch,
            timeout_s=args.timeout_s,
        )
        app = create_app(config)
    except ValueError as e:  # CacheError included
        print(f"simbench serve rewards: {e}", file=sys.stderr)
        return 2
    import uvicorn

    if config.host not in ("127.0.0.1", "localhost", "::1") and not config.token:
        print(f"simbench serve rewards: warning: listening on {config.host} without --token", file=sys.stderr)
    print(
        f"simbench reward service on http://{config.host}:{config.port} ({config.workers} workers, {http_stack()}); API at /docs",
        file=sys.stderr,
    )
    uvicorn.run(app, host=config.host, port=config.port, log_level="info", access_log=args.access_log, **UVICORN)
    return 0


def http_stack() -> str:
    """What uvicorn's ``UVICORN`` choices pick on this machine: ``httptools + uvloop``, or ``h11 + asyncio`` where those
    two are not installed (pure Python, which costs the front end more CPU per request)."""
    from uvicorn.protocols.http.auto import AutoHTTPProtocol

    http = AutoHTTPProtocol.__module__.rsplit(".", 1)[-1].removesuffix("_impl")
    return f"{http} + {'uvloop' if importlib.util.find_spec('uvloop') else 'asyncio'}"


__all__ = ["BackgroundServer", "ServerConfig", "create_app", "http_stack", "main"]
