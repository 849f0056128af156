"""The reward service under fire (slow; CI's slow step): a schemathesis fuzz run against the OpenAPI schema,
saturation at twice the measured capacity, and a worker killed with kill -9 mid-load, each bounded.

The counts and durations are environment variables, so that CI runs a smaller fuzz than the 10,000 requests
measured once (docs/reward-api.md): ``SIMBENCH_FUZZ_REQUESTS`` (default 1,000), ``SIMBENCH_SATURATION_S``
(default 60). The servers run as ``simbench serve rewards`` subprocesses with a process pool, except the
fuzz run's, which is in this process so that hypothesis and the server share one interpreter.
"""

from __future__ import annotations

import asyncio
import collections
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import msgpack
import numpy as np
import pytest
from test_reward_server import SCENES, WAMFLOW_ANSWER, plan_groups, write_reward_cache

import rewards
from rewards.pool import PoolConfig, RewardPool, ServiceUnavailable
from rewards.protocol import RewardQuery, encode_array
from rewards.server import BackgroundServer, ServerConfig

pytestmark = pytest.mark.slow

FUZZ_REQUESTS = int(os.environ.get("SIMBENCH_FUZZ_REQUESTS", "1000"))
SATURATION_S = float(os.environ.get("SIMBENCH_SATURATION_S", "60"))
FUZZ_MAX_ITEMS = 4  # the fuzz run draws B and G of at most this: generating larger bodies costs seconds each


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return write_reward_cache(tmp_path_factory.mktemp("reward-load") / "cache")


@pytest.fixture(scope="module")
def scorer(cache):
    return rewards.RewardScorer(cache)


class ServerProcess:
    """``simbench serve rewards`` in a subprocess on a free loopback port; ``pids()`` are the server's and its workers'."""

    def __init__(self, cache: Path, *args: str):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        code = "import sys; from rewards.server import main; sys.exit(main(sys.argv[1:]))"
        command = [sys.executable, "-c", code, "--cache", str(cache), "--port", str(self.port), *args]
        self.process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def __enter__(self) -> ServerProcess:
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"the server exited: {self.process.stderr.read()[-2000:]}")
            try:
                if (
                    httpx.get(self.url + "/health", timeout=2).status_code == 200
                    and len(self.health()["worker_pids"]) == self.workers
                ):
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError("the server did not start within 600 s")

    @property
    def workers(self) -> int:
        args = self.process.args
        return int(args[args.index("--workers") + 1])

    def health(self) -> dict:
        return httpx.get(self.url + "/health", timeout=10).json()

    def rss_mib(self) -> float:
        """Resident memory of the server and its workers [MiB] (Linux /proc)."""
        total = 0
        for pid in [self.process.pid, *self.health()["worker_pids"]]:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        return total / 1024

    def __exit__(self, *exc) -> None:
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(10)


def _counter(text: str, name: str) -> float:
    return sum(float(line.rsplit(" ", 1)[1]) for line in text.splitlines() if line.split("{")[0].split(" ")[0] == name)


# -- fuzz ------------------------------------------------------------------------------------------------


def _narrowed(schema: dict) -> dict:
    """The server's own schema with B and G drawn from 1..FUZZ_MAX_ITEMS (so that hypothesis draws bodies fast)."""
    body = schema["paths"]["/v1/rewards"]["post"]["requestBody"]["content"]
    for media in body.values():
        props = media["schema"].get("properties", {})
        if "trajectories" in props:
            props["scene_ids"]["maxItems"] = FUZZ_MAX_ITEMS
            props["trajectories"]["maxItems"] = FUZZ_MAX_ITEMS
            props["trajectories"]["items"]["maxItems"] = FUZZ_MAX_ITEMS
    return schema


def _packable(value):
    """``value`` with integers past msgpack's 64 bits as floats (hypothesis draws them; msgpack cannot pack them)."""
    if isinstance(value, dict):
        return {_packable(k): _packable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_packable(v) for v in value]
    if isinstance(value, int) and not isinstance(value, bool) and not -(2**63) <= value < 2**64:
        return float(value) if abs(value) < 2**1000 else float("inf")
    return value


def test_fuzz_against_the_openapi_schema_gets_no_5xx_and_every_4xx_names_its_field(cache):
    import requests
    import schemathesis
    from hypothesis import HealthCheck, given, settings

    @schemathesis.serializer("application/msgpack")
    def to_msgpack(ctx, value):
        return value if isinstance(value, bytes) else msgpack.packb(_packable(value))

    schemathesis.serializer.alias("application/x-npy", "application/octet-stream")
    shares = {"/v1/rewards": 0.55, "/get_reward": 0.25, "/v1/scenes": 0.2, "/health": 0.0, "/metrics": 0.0}
    seen: collections.Counter = collections.Counter()
    failures: list[str] = []
    config = ServerConfig(cache, port=0, workers=1, max_body_mb=4.0, timeout_s=120.0)
    with BackgroundServer(config) as server, requests.Session() as session:
        schema = schemathesis.openapi.from_dict(_narrowed(httpx.get(server.url + "/openapi.json").json()))
        for result in schema.get_all_operations():
            operation = result.ok()
            for mode in schemathesis.GenerationMode:
                examples = max(2, round(FUZZ_REQUESTS * shares[operation.path] / 2))
                if mode.value == "negative" and not shares[operation.path]:
                    continue  # /health and /metrics take nothing that could be wrong

                @settings(max_examples=examples, deadline=None, database=None, suppress_health_check=list(HealthCheck))
                @given(operation.as_strategy(generation_mode=mode))
                def call(case):
                    if (
                        mode.value == "positive"
                        and isinstance(case.body, dict)
                        and isinstance(case.body.get("trajectories"), list)
                    ):
                        if seen[operation.path] % 2 == 0:  # every other one on scenes that exist: scored, not only checked
                            case.body["scene_ids"] = [SCENES[k % 3] for k in range(len(case.body["trajectories"]))]
                    response = case.call(base_url=server.url, session=session, timeout=120)
                    seen[operation.path] += 1
                    seen[response.status_code] += 1
                    seen[case.media_type] += 1
                    if response.status_code >= 500:
                        failures.append(f"{response.status_code} {case.as_curl_command()[:400]} -> {response.text[:300]}")
                    elif response.status_code >= 400:
                        body = response.json()
                        if not (isinstance(body, dict) and body.get("field") and body.get("detail")):
                            failures.append(f"{response.status_code} without a field: {response.text[:300]}")

                call()
    total = sum(seen[p] for p in shares)
    print(f"\nfuzz: {total} requests, by path and status: {dict(seen)}")
    assert not failures, "\n".join(failures[:10])
    assert total >= FUZZ_REQUESTS and seen[200] > 0.05 * total  # a share was scored, not all refused
    assert min(seen["application/msgpack"], seen["application/x-npy"]) > 0.05 * seen["/v1/rewards"]  # every body kind


# -- saturation --------------------------------------------------------------------------------------------


_LENGTH = re.compile(rb"content-length:\s*(\d+)", re.I)


def _raw_request(scene_id: str, plans: np.ndarray) -> bytes:
    """A whole HTTP/1.1 request for one G = 3 group, as msgpack: the load generator writes it as is."""
    body = msgpack.packb({"scene_ids": [scene_id], "trajectories": encode_array(plans)})
    head = "POST /v1/rewards HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/msgpack\r\n"
    head += f"Content-Length: {len(body)}\r\n\r\n"
    return head.encode() + body


async def _load(port: int, connections: int, seconds: float, rate: float | None = None) -> collections.Counter:
    """G = 3 requests over ``connections`` keep-alive connections (a raw HTTP/1.1 client: ~0.1 ms of CPU a request,
    so that the generator does not starve the server it measures) for ``seconds``: back to back (``rate`` None), or
    one every 1 / ``rate`` s whatever the answers, each connection taking the next due one when it is free."""
    requests = [_raw_request(SCENES[k % 3], plan_groups(1, 3, seed=k)) for k in range(8)]
    outcomes, start, sent = collections.Counter(), time.monotonic(), [0]

    async def connection():
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        while time.monotonic() - start < seconds:
            k = sent[0]
            sent[0] += 1
            if rate is not None:
                await asyncio.sleep(max(0.0, start + k / rate - time.monotonic()))
            writer.write(requests[k % len(requests)])
            try:
                head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 120)
                await reader.readexactly(int(_LENGTH.search(head).group(1)))
                outcomes[int(head[9:12])] += 1
            except (asyncio.IncompleteReadError, TimeoutError, ConnectionError) as e:
                outcomes[type(e).__name__] += 1
                return
        writer.close()

    await asyncio.gather(*(connection() for _ in range(connections)))
    return outcomes


def test_saturation_at_twice_capacity_answers_every_request_and_keeps_memory_flat(cache):
    with ServerProcess(cache, "--workers", "2") as server:
        warm = asyncio.run(_load(server.port, 16, 5.0))  # 16 clients back to back: the capacity; warms every worker
        capacity = warm[200] / 5.0
        asyncio.run(_load(server.port, 512, 5.0, rate=2 * capacity))  # 512 connections opened: memory measured from here
        before = server.rss_mib()
        outcomes = asyncio.run(_load(server.port, 512, SATURATION_S, rate=2 * capacity))
        after = server.rss_mib()
        health = server.health()
    offered = sum(outcomes.values()) / SATURATION_S
    rates = f"offered {2 * capacity:.0f} req/s, sent {offered:.0f}"
    print(f"\nsaturation: capacity {capacity:.0f} req/s (G = 3); {SATURATION_S:g} s, {rates}: {dict(outcomes)}")
    print(f"resident memory (server + workers): {before:.0f} MiB before, {after:.0f} MiB after")
    assert set(outcomes) <= {200, 503}, outcomes  # every request answered: scored, or refused with a reason
    assert outcomes[200] > 0 and health["status"] == "ok"
    assert after < 1.2 * before + 50, (before, after)


# -- kill -9 -------------------------------------------------------------------------------------------------


def test_a_worker_killed_mid_load_is_replaced_and_no_answered_result_is_wrong_or_lost(cache, scorer):
    answers: dict[int, tuple[int, object]] = {}
    plans = plan_groups(400, 3, seed=9)
    with ServerProcess(cache, "--workers", "2") as server:
        victim = server.health()["worker_pids"][0]
        counter = iter(range(len(plans)))
        lock = threading.Lock()

        def client():
            with httpx.Client(base_url=server.url, timeout=120) as http:
                while True:
                    with lock:
                        k = next(counter, None)
                    if k is None:
                        return
                    r = http.post("/v1/rewards", json={"scene_ids": [SCENES[k % 3]], "trajectories": plans[k : k + 1].tolist()})
                    answers[k] = (r.status_code, r.json())

        threads = [threading.Thread(target=client) for _ in range(8)]
        for t in threads:
            t.start()
        while len(answers) < 40:
            time.sleep(0.01)
        os.kill(victim, signal.SIGKILL)
        for t in threads:
            t.join(600)
        deadline = time.monotonic() + 300
        while len(server.health()["worker_pids"]) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        health = server.health()
        metrics = httpx.get(server.url + "/metrics").text
        after = httpx.post(server.url + "/v1/rewards", json={"scene_ids": SCENES[:1], "trajectories": plans[:1].tolist()})
    statuses = collections.Counter(status for status, _ in answers.values())
    print(f"\nkill -9 of worker {victim} mid-load: {dict(statuses)}; workers now {health['worker_pids']}")
    assert len(answers) == len(plans) and set(statuses) <= {200, 503}, statuses
    assert all(body["error"] == "worker_died" for status, body in answers.values() if status == 503)
    for k, (status, body) in answers.items():  # every acknowledged result is its own request's, exactly
        if status == 200:
            assert np.array_equal(np.array(body["rewards"]), scorer.score_batch([SCENES[k % 3]], plans[k : k + 1]).rewards), k
    assert victim not in health["worker_pids"] and len(health["worker_pids"]) == 2
    assert _counter(metrics, "simbench_reward_worker_restarts_total") == 1
    assert _counter(metrics, "simbench_reward_trajectories_scored_total") == 3 * statuses[200]  # answered once each
    assert after.status_code == 200


def test_openrlhf_reward_func_file_posts_with_the_token(cache, monkeypatch):
    from rewards.adapters import openrlhf

    with ServerProcess(cache, "--workers", "1", "--token", "t0k3n") as server:
        monkeypatch.setenv("SIMBENCH_REWARD_URL", server.url)
        monkeypatch.setenv("SIMBENCH_REWARD_TOKEN", "t0k3n")
        out = openrlhf.reward_func(["Assistant:" + WAMFLOW_ANSWER, "Assistant: no"], ["Assistant:", "Assistant:"], SCENES[:2])
        assert out["rewards"].shape == (2,) and 0 < float(out["rewards"][0]) < 1 and float(out["rewards"][1]) == 0.0
        assert out["extra_logs"]["unparsable"].tolist() == [0.0, 1.0]
        assert httpx.post(server.url + "/get_reward", json={"query": [], "labels": []}).status_code == 401


def test_a_process_pool_on_uvloop_sends_batches_and_answers_past_the_socket_buffer(cache, scorer):
    """uvloop's add_reader makes a descriptor non-blocking: on the worker pipe it once failed these half-way."""
    uvloop = pytest.importorskip("uvloop")
    big, small = plan_groups(3, 1000, seed=11), plan_groups(1, 3, seed=12)  # a 0.6 MB batch, a 0.5 MB answer

    async def run():
        pool = RewardPool(PoolConfig(cache, workers=2, max_batch_trajectories=4096, warmup=False))
        await pool.start()
        try:
            queries = [RewardQuery(tuple(SCENES), big)] * 2 + [RewardQuery(SCENES[:1], small)] * 20
            return type(asyncio.get_running_loop()).__module__, await asyncio.gather(*map(pool.score, queries))
        finally:
            await pool.close()

    loop, answers = uvloop.run(run())
    assert loop.startswith("uvloop") and len(answers) == 22
    expected = [scorer.score_batch(SCENES, big)] * 2 + [scorer.score_batch(SCENES[:1], small)] * 20
    for answer, alone in zip(answers, expected):
        assert np.array_equal(answer.rewards, alone.rewards)
        assert all(np.array_equal(answer.sub_scores[k], v) for k, v in alone.sub_scores.items())


def test_closing_the_pool_mid_batch_stops_its_worker_cleanly(cache):
    """A worker whose server end closes while it scores (the pool closing) exits 0, not on a broken pipe."""
    big = plan_groups(3, 1000, seed=13)

    async def run():
        pool = RewardPool(PoolConfig(cache, workers=1, max_batch_trajectories=4096, warmup=False))
        await pool.start()
        worker = pool._workers[0]
        pending = asyncio.ensure_future(pool.score(RewardQuery(tuple(SCENES), big)))
        await asyncio.sleep(0.3)  # the worker is scoring
        await pool.close()
        with pytest.raises(ServiceUnavailable, match="shutting_down"):
            await pending
        return worker.process.exitcode

    assert asyncio.run(run()) == 0
