"""The reward service over HTTP against in-process scoring, measured in the same run, on representative scenes.

Run: ``python benchmarks/bench_reward_http.py [--workers N] [--seconds S] [--json]``. It writes the 8
representative scenes of ``bench_rewards.representative_cache`` (``scenes.curved_scene``, 50 agents) to a
temporary cache, starts ``simbench serve rewards`` on it (a subprocess, ``--workers N``, default the CPU
count) and measures, each for ``--seconds``:

1. **G = 64**: trajectories/s of B = 8, G = 64 requests, ``--workers`` clients at once (msgpack bodies, then
   JSON), against in-process ``RewardScorer.score_batch`` of the same batch back to back (one process);
2. **G = 3**: trajectories/s and p50/p99 latency of B = 1, G = 3 requests from 16 concurrent clients, against
   in-process B = 1, G = 3 calls back to back. Two load generators: a lean one (raw HTTP/1.1 on asyncio
   streams, ~0.1 ms of CPU a request: the server's capacity) and ``AsyncRewardClient`` (httpx: end to end);
3. **HTTP share at G = 64**: HTTP requests (one client, one at a time) and in-process calls taken in turns,
   ``median(HTTP) / median(in-process) - 1``.

Every figure is printed as a ratio to its in-process twin measured in the same run. Each also comes with
the CPU time [ms] it cost the server (front end and workers) and the load generator (``/proc``), and the
capacity those imply on ``os.cpu_count()`` cores with nothing else running: on a shared machine the wall
figures move with the neighbours' load, the CPU costs much less. The clients run on the server's machine.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import msgpack
import numpy as np
import orjson

sys.path.insert(0, os.path.dirname(__file__))
from bench_rewards import representative_cache  # noqa: E402
from scenes import road_plans  # noqa: E402

from rewards.client import AsyncRewardClient, RewardClient  # noqa: E402
from rewards.protocol import encode_array, json_answer, parse_json_request, parse_msgpack_request, response_body  # noqa: E402

B, G_LARGE, G_GRPO, CLIENTS = 8, 64, 3, 16
NUMPY = orjson.OPT_SERIALIZE_NUMPY  # how RewardClient writes a JSON body
TICK = os.sysconf("SC_CLK_TCK")
_LENGTH = re.compile(rb"content-length:\s*(\d+)", re.I)


def plans_for(scorer, g: int, seed: int = 0) -> np.ndarray:
    return np.stack([road_plans(scorer.cache.load(i), g, seed + k).poses for k, i in enumerate(scorer.scene_ids)])


def timed(fn, seconds: float) -> list[float]:
    """Wall times [s] of back-to-back calls of ``fn`` for about ``seconds`` (at least 3)."""
    out, end = [], time.perf_counter() + seconds
    while time.perf_counter() < end or len(out) < 3:
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def cpu_s(pid: int) -> float:
    """User + system CPU time [s] of process ``pid`` so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


class Server:
    """``simbench serve rewards`` in a subprocess; ``cpu()`` is [front end, workers] CPU seconds so far."""

    def __init__(self, cache: Path, workers: int):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        code = "import sys; from rewards.server import main; sys.exit(main(sys.argv[1:]))"
        args = ["--cache", str(cache), "--port", str(self.port), "--workers", str(workers)]
        self.process = subprocess.Popen([sys.executable, "-c", code, *args], stderr=subprocess.DEVNULL)
        self.workers = workers

    def __enter__(self) -> Server:
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            try:
                health = httpx.get(self.url + "/health", timeout=2).json()
                if health.get("workers_ready", 0) >= max(1, self.workers):
                    return self
            except (httpx.HTTPError, ValueError):
                pass
            time.sleep(0.2)
        raise RuntimeError("the reward server did not start")

    def cpu(self) -> tuple[float, float, float]:
        """CPU seconds so far of the front end, of the workers, and of the workers inside ``score_batch`` (/metrics)."""
        pids = httpx.get(self.url + "/health").json()["worker_pids"]
        metrics = httpx.get(self.url + "/metrics").text
        scoring = sum(
            float(x.split()[1]) for x in metrics.splitlines() if x.startswith("simbench_reward_scoring_cpu_seconds_total ")
        )
        return cpu_s(self.process.pid), sum(cpu_s(p) for p in pids if p != self.process.pid), scoring

    def __exit__(self, *exc) -> None:
        self.process.terminate()
        self.process.wait(30)


class Costs:
    """CPU time of the server's front end, its workers and this process over a ``with`` block, per request."""

    def __init__(self, server: Server):
        self.server = server

    def __enter__(self) -> Costs:
        self.before, self.me = self.server.cpu(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        after = self.server.cpu()
        self.front, self.workers, self.scoring = (a - b for a, b in zip(after, self.before))
        self.client = time.process_time() - self.me

    def per_request_ms(self, requests: int) -> dict:
        return {k: 1e3 * getattr(self, k) / requests for k in ("front", "workers", "scoring", "client")}


def in_process(scorer, large: np.ndarray, small: np.ndarray, seconds: float) -> dict:
    ids = scorer.scene_ids
    scorer.score_batch(ids, large)  # prepare every scene: the steady state of a training run
    cpu0 = time.process_time()
    t_large = timed(lambda: scorer.score_batch(ids, large), seconds)
    cpu_large = (time.process_time() - cpu0) / len(t_large)
    calls = iter(range(10**9))

    def one_group():
        k = next(calls) % B
        scorer.score_batch(ids[k : k + 1], small[k : k + 1])

    cpu0 = time.process_time()
    t_small = timed(one_group, seconds)
    cpu_small = (time.process_time() - cpu0) / len(t_small)
    return {
        "large_traj_s": B * G_LARGE / np.median(t_large),
        "large_cpu_ms": 1e3 * cpu_large,
        "grpo_traj_s": G_GRPO / np.median(t_small),
        "grpo_ms": 1e3 * float(np.median(t_small)),
        "grpo_cpu_ms": 1e3 * cpu_small,
    }


def http_large(server: Server, ids: list[str], plans: np.ndarray, clients: int, seconds: float, binary: bool) -> dict:
    """B = 8, G = 64 requests from ``clients`` threads for ``seconds``: trajectories/s and CPU per request."""
    latencies, lock = [], threading.Lock()
    clients_ = [RewardClient(server.url, binary=binary) for _ in range(clients)]
    for c in clients_:
        c.rewards(ids, plans)  # warm the connection and every worker's scenes

    def run(c):
        mine = timed(lambda: c.rewards(ids, plans), seconds)
        with lock:
            latencies.extend(mine)

    threads = [threading.Thread(target=run, args=(c,)) for c in clients_]
    with Costs(server) as costs:
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        elapsed = time.perf_counter() - t0
    for c in clients_:
        c.close()
    n = len(latencies)
    return {"traj_s": n * B * G_LARGE / elapsed, "median_s": float(np.median(latencies)), "cpu_ms": costs.per_request_ms(n)}


def _raw_request(ids: list[str], plans: np.ndarray) -> bytes:
    body = msgpack.packb({"scene_ids": ids, "trajectories": encode_array(plans)})
    head = (
        "POST /v1/rewards HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/msgpack\r\n"
        f"Accept: application/msgpack\r\nContent-Length: {len(body)}\r\n\r\n"
    )
    return head.encode() + body


async def _lean_client(port: int, requests: list[bytes], seconds: float, latencies: list, statuses: list) -> None:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    end, k = time.perf_counter() + seconds, 0
    while time.perf_counter() < end:
        t0 = time.perf_counter()
        writer.write(requests[k % len(requests)])
        k += 1
        head = await reader.readuntil(b"\r\n\r\n")
        await reader.readexactly(int(_LENGTH.search(head).group(1)))
        latencies.append(time.perf_counter() - t0)
        statuses.append(int(head[9:12]))
    writer.close()


async def _httpx_client(client: AsyncRewardClient, ids, plans, seconds: float, latencies: list, statuses: list) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        t0 = time.perf_counter()
        await client.rewards(ids, plans)
        latencies.append(time.perf_counter() - t0)
        statuses.append(200)


async def _grpo(server: Server, ids: list[str], plans: np.ndarray, seconds: float, lean: bool) -> tuple[list, list, float]:
    latencies, statuses = [], []
    async with AsyncRewardClient(server.url, max_connections=CLIENTS) as client:

        def one(k: int, s: float):
            scene = k % B
            if lean:
                requests = [_raw_request(ids[j : j + 1], plans[j : j + 1]) for j in [scene, (scene + 1) % B]]
                return _lean_client(server.port, requests, s, latencies, statuses)
            return _httpx_client(client, ids[scene : scene + 1], plans[scene : scene + 1], s, latencies, statuses)

        await asyncio.gather(*(one(k, 0.5) for k in range(CLIENTS)))  # warm up
        latencies.clear()
        statuses.clear()
        t0 = time.perf_counter()
        await asyncio.gather(*(one(k, seconds) for k in range(CLIENTS)))
        return latencies, statuses, time.perf_counter() - t0


def http_grpo(server: Server, ids: list[str], plans: np.ndarray, seconds: float, lean: bool) -> dict:
    with Costs(server) as costs:
        latencies, statuses, elapsed = asyncio.run(_grpo(server, ids, plans, seconds, lean))
    return {
        "traj_s": sum(s == 200 for s in statuses) * G_GRPO / elapsed,
        "p50_ms": 1e3 * float(np.percentile(latencies, 50)),
        "p99_ms": 1e3 * float(np.percentile(latencies, 99)),
        "not_200": sum(s != 200 for s in statuses),
        "cpu_ms": costs.per_request_ms(len(latencies)),
    }


def http_share(server: Server, scorer, ids: list[str], plans: np.ndarray, seconds: float, binary: bool) -> float:
    """``median(one HTTP request) / median(one in-process call) - 1`` at B = 8, G = 64, the two taken in turns."""
    http, local = [], []
    with RewardClient(server.url, binary=binary) as client:
        client.rewards(ids, plans)
        end = time.perf_counter() + seconds
        while time.perf_counter() < end or len(http) < 3:
            t0 = time.perf_counter()
            client.rewards(ids, plans)
            t1 = time.perf_counter()
            scorer.score_batch(ids, plans)
            local += [time.perf_counter() - t1]
            http += [t1 - t0]
    return float(np.median(http) / np.median(local) - 1.0)


def serialisation_ms(scorer, plans: np.ndarray) -> dict:
    """Milliseconds to encode and parse one B = 8, G = 64 request and its answer, per body kind (this process)."""
    ids = scorer.scene_ids
    batch = scorer.score_batch(ids, plans)
    answer = response_body(batch.rewards, batch.advantages, batch.sub_scores, batch.first_violation_s)
    as_json = json.dumps({"scene_ids": ids, "trajectories": plans.tolist()}).encode()
    as_msgpack = msgpack.packb({"scene_ids": ids, "trajectories": encode_array(plans)})

    def ms(fn) -> float:
        return 1e3 * float(np.median(timed(fn, 0.3)))

    return {
        "json request encode": ms(lambda: orjson.dumps({"scene_ids": ids, "trajectories": plans}, option=NUMPY)),
        "json request parse": ms(lambda: parse_json_request(as_json, 10**6)),
        "json answer encode": ms(lambda: json_answer(batch.rewards, batch.advantages, batch.sub_scores, batch.first_violation_s)),
        "msgpack request encode": ms(lambda: msgpack.packb({"scene_ids": ids, "trajectories": encode_array(plans)})),
        "msgpack request parse": ms(lambda: parse_msgpack_request(as_msgpack, 10**6)),
        "msgpack answer encode": ms(lambda: msgpack.packb(answer)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seconds", type=float, default=5.0, help="per measurement (default %(default)s)")
    parser.add_argument("--json", action="store_true", help="also print every figure as one JSON object")
    args = parser.parse_args()
    out: dict = {"workers": args.workers, "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as d:
        scorer = representative_cache(Path(d))
        ids, large, small = scorer.scene_ids, plans_for(scorer, G_LARGE), plans_for(scorer, G_GRPO, seed=100)
        out["in_process"] = in_process(scorer, large, small, args.seconds)
        out["serialisation_ms"] = serialisation_ms(scorer, large)
        with Server(scorer.cache.folder, args.workers) as server:
            clients = max(1, args.workers)
            out["large_msgpack"] = http_large(server, ids, large, clients, args.seconds, binary=True)
            out["large_json"] = http_large(server, ids, large, clients, args.seconds, binary=False)
            out["grpo_lean"] = http_grpo(server, ids, small, args.seconds, lean=True)
            out["grpo_httpx"] = http_grpo(server, ids, small, args.seconds, lean=False)
            out["share_msgpack"] = http_share(server, scorer, ids, large, args.seconds, binary=True)
            out["share_json"] = http_share(server, scorer, ids, large, args.seconds, binary=False)
    report(out)
    if args.json:
        print(json.dumps(out))


def _capacity(cpu_ms: dict, per_request: int, with_client: bool) -> float:
    """Trajectories/s on every CPU of this machine with nothing else running, from the CPU cost per request."""
    cost = cpu_ms["front"] + cpu_ms["workers"] + (cpu_ms["client"] if with_client else 0.0)
    return (os.cpu_count() or 1) * 1e3 * per_request / cost


def report(out: dict) -> None:
    base = out["in_process"]
    print(f"representative scenes (8 x curved_scene, 50 agents); server --workers {out['workers']}; {out['cpus']} CPUs")
    print(
        f"in process: B=8 G=64 {base['large_traj_s']:.0f} traj/s ({base['large_cpu_ms'] / (B * G_LARGE) * 1e3:.0f} us CPU/traj);"
        f" B=1 G=3 {base['grpo_traj_s']:.0f} traj/s ({base['grpo_ms']:.2f} ms, {base['grpo_cpu_ms']:.2f} ms CPU per group)"
    )
    print(
        f"\n{'figure':44} {'value':>9} {'x in-proc':>10} {'target':>9}  CPU ms/request: front workers (scoring) client; capacity*"
    )
    rows = [
        ("B=8 G=64 msgpack, traj/s", out["large_msgpack"], "traj_s", base["large_traj_s"], ">= 5000", B * G_LARGE),
        ("B=8 G=64 JSON, traj/s", out["large_json"], "traj_s", base["large_traj_s"], ">= 5000", B * G_LARGE),
        ("G=3 x 16 clients (lean), traj/s", out["grpo_lean"], "traj_s", base["grpo_traj_s"], ">= 2000", G_GRPO),
        ("G=3 x 16 clients (lean), p99 ms", out["grpo_lean"], "p99_ms", base["grpo_ms"], "<= 25", G_GRPO),
        ("G=3 x 16 clients (lean), p50 ms", out["grpo_lean"], "p50_ms", base["grpo_ms"], "", G_GRPO),
        ("G=3 x 16 clients (AsyncRewardClient), traj/s", out["grpo_httpx"], "traj_s", base["grpo_traj_s"], ">= 2000", G_GRPO),
        ("G=3 x 16 clients (AsyncRewardClient), p99 ms", out["grpo_httpx"], "p99_ms", base["grpo_ms"], "<= 25", G_GRPO),
    ]
    for name, fig, key, twin, target, per_request in rows:
        cpu = fig["cpu_ms"]
        costs = f"{cpu['front']:7.2f} {cpu['workers']:7.2f} ({cpu['scoring']:6.2f}) {cpu['client']:6.2f}"
        capacity = (
            f"{_capacity(cpu, per_request, False):6.0f} ({_capacity(cpu, per_request, True):.0f})" if key == "traj_s" else ""
        )
        print(f"{name:44} {fig[key]:9.1f} {fig[key] / twin:10.3f} {target:>9}   {costs}  {capacity}")
    for kind in ("msgpack", "json"):
        print(f"{'HTTP + serialisation share, G=64, ' + kind:44} {out['share_' + kind]:9.3f} {'':>10} {'<= 0.30':>9}   (wall)")
        cpu = out["large_" + kind]["cpu_ms"]
        share = (cpu["front"] + cpu["workers"] + cpu["client"] - cpu["scoring"]) / cpu["scoring"]
        print(f"{'HTTP + serialisation share, G=64, ' + kind:44} {share:9.3f} {'':>10} {'<= 0.30':>9}   (CPU, all processes)")
    print(
        "\n* capacity: trajectories/s the CPU cost per request allows on all "
        f"{out['cpus']} CPUs with nothing else running: server only (server and load generator)"
    )
    print("per B=8 G=64 request in this process [ms]: " + ", ".join(f"{k} {v:.2f}" for k, v in out["serialisation_ms"].items()))


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"(total {time.perf_counter() - t0:.0f} s)")
