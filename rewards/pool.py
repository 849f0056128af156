"""A persistent pool of scoring workers behind a micro-batcher, for the reward server's event loop.

Requests queue by what must match to share a scorer call: (reward, weights, advantage, G). A queue is
sent to an idle worker as one batch when it holds ``max_batch_trajectories`` or its oldest request has
waited ``batch_wait_s`` (split evenly when several workers are idle, so that none of them waits); while
every worker is busy, requests gather on their own. The batch's rows are
the requests' groups stacked along B, so each answer is exactly what its request would get alone
(advantages are per group, EP pairwise), and the answers are split back by row.

Workers (:mod:`rewards.workers`) are spawn-context processes, each with its own :class:`rewards.RewardScorer`
over the memory-mapped scene cache. A worker that dies (``kill -9``, a crash) or passes ``timeout_s`` on a batch (it is killed) is
replaced; the requests of its batch get :class:`ServiceUnavailable` (HTTP 503) with the reason, and nothing
else: a batch is answered once, by the worker it was sent to, or failed once. With ``workers=0`` one
thread in this process scores (for tests and debugging).
"""

from __future__ import annotations

import asyncio
import itertools
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rewards.protocol import RewardQuery, RewardResult
from rewards.workers import ProcessWorker, ThreadWorker, Worker, fail


class ServiceUnavailable(RuntimeError):
    """The request was not scored (HTTP 503): ``kind`` overloaded, timeout, worker_died, no_workers or shutting_down."""

    def __init__(self, kind: str, detail: str, retry_after: float = 1.0):
        self.kind, self.detail, self.retry_after = kind, detail, retry_after
        super().__init__(f"{kind}: {detail}")


class ScoringFailed(RuntimeError):
    """A worker raised while scoring a batch the server had checked (HTTP 500: a bug, never the client's input)."""


@dataclass(frozen=True, slots=True)
class PoolConfig:
    cache: Path
    workers: int = 1  # 0: score in this process, in one thread
    batch_wait_s: float = 0.002  # [s] longest a request waits for others to share its batch
    max_batch_trajectories: int = 512  # a batch closes when it holds this many trajectories
    max_queued_trajectories: int = 16384  # past this, new requests get 503 overloaded at once
    timeout_s: float = 60.0  # [s] a request not answered by then gets 503; a batch past it kills its worker
    max_scenes: int = 256  # prepared scenes each worker keeps (LRU)
    start_timeout_s: float = 300.0  # [s] for the first worker to be ready
    warmup: bool = True  # score one plan at start, so that no request pays for compilation


@dataclass(slots=True)
class _Item:
    query: RewardQuery
    future: asyncio.Future
    arrived: float


@dataclass(slots=True)
class _Queue:
    """Requests that can share a batch, oldest first, and how many trajectories they hold."""

    items: deque = field(default_factory=deque)
    size: int = 0


@dataclass(slots=True)
class _Batch:
    id: int
    items: list[_Item]
    timer: asyncio.TimerHandle | None = None

    @property
    def size(self) -> int:
        return sum(i.query.size for i in self.items)

    def message(self) -> tuple:
        q = self.items[0].query
        ids = [s for i in self.items for s in i.query.scene_ids]
        plans = np.concatenate([i.query.trajectories for i in self.items]) if len(self.items) > 1 else q.trajectories
        return ("score", self.id, ids, plans, q.reward, q.weights, q.advantage)


def _batch_key(q: RewardQuery) -> tuple:
    return (q.reward, q.weights, q.advantage, q.group_size)


class RewardPool:
    """Score :class:`RewardQuery` objects with ``await pool.score(query)``; ``await start()`` first, ``close()`` last."""

    def __init__(self, config: PoolConfig, on_batch=None, on_restart=None, on_scored=None):
        self.config = config
        self._on_batch = on_batch or (lambda size: None)  # metrics hooks: trajectories per batch sent,
        self._on_restart = on_restart or (lambda: None)  # a worker replaced,
        self._on_scored = on_scored or (lambda cpu_s: None)  # the scorer's CPU seconds on a batch
        self._queues: dict[tuple, _Queue] = {}
        self._queued = 0
        self._workers: list[Worker] = []
        self._idle: list[Worker] = []
        self._ids = itertools.count()
        self._timer: asyncio.TimerHandle | None = None
        self._closing = False
        self._start_failures = 0
        self._last_failure = ""
        self._ready = asyncio.Event()
        self._failed = asyncio.Event()  # every worker failed to start
        self._loop: asyncio.AbstractEventLoop | None = None

    # -- lifecycle -------------------------------------------------------------------------------------
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        count = max(1, self.config.workers)
        for index in range(count):
            self._spawn(index)
        waits = [asyncio.ensure_future(e.wait()) for e in (self._ready, self._failed)]
        await asyncio.wait(waits, timeout=self.config.start_timeout_s, return_when=asyncio.FIRST_COMPLETED)
        for w in waits:
            w.cancel()
        if not self._ready.is_set():
            await self.close()
            why = self._last_failure or f"none was ready within {self.config.start_timeout_s:g} s"
            raise RuntimeError(f"the reward workers could not start: {why}")

    async def close(self) -> None:
        self._closing = True
        for queue in self._queues.values():
            for item in queue.items:
                fail(item.future, ServiceUnavailable("shutting_down", "the server is stopping"))
        self._queues.clear()
        self._queued = 0
        for w in list(self._workers):
            w.fail_batch(ServiceUnavailable("shutting_down", "the server is stopping"))
            w.detach()
            await asyncio.to_thread(w.stop)

    # -- what the server reads -------------------------------------------------------------------------
    @property
    def queued_trajectories(self) -> int:
        return self._queued

    @property
    def ready_workers(self) -> int:
        return sum(w.ready for w in self._workers)

    @property
    def worker_pids(self) -> list[int]:
        return [w.pid for w in self._workers if w.ready and w.pid is not None]

    # -- scoring ---------------------------------------------------------------------------------------
    async def score(self, query: RewardQuery) -> RewardResult:
        if self._closing:
            raise ServiceUnavailable("shutting_down", "the server is stopping")
        if not self.ready_workers and self._start_failures:
            raise ServiceUnavailable("no_workers", f"no reward worker is running ({self._last_failure})", 5.0)
        if self._queued and self._queued + query.size > self.config.max_queued_trajectories:
            raise ServiceUnavailable(
                "overloaded", f"{self._queued} trajectories are queued (limit {self.config.max_queued_trajectories}); retry later"
            )
        future = self._loop.create_future()
        queue = self._queues.setdefault(_batch_key(query), _Queue())
        queue.items.append(_Item(query, future, self._loop.time()))
        queue.size += query.size
        self._queued += query.size
        self._dispatch()
        timer = self._loop.call_later(self.config.timeout_s, self._time_out, future)  # asyncio.wait_for costs twice as much
        try:
            return await future
        finally:
            timer.cancel()

    def _time_out(self, future: asyncio.Future) -> None:
        fail(future, ServiceUnavailable("timeout", f"not answered within {self.config.timeout_s:g} s (the server is saturated)"))

    def _dispatch(self) -> None:
        """Send every batch that is due to an idle worker; otherwise wake up when the oldest one falls due."""
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        while self._idle and self._queued:
            key, due = self._due_queue(self._loop.time())
            if key is None:
                self._timer = self._loop.call_at(due, self._dispatch)
                return
            share = -(-self._queues[key].size // len(self._idle))  # split among the idle workers, so that none idles
            batch = _Batch(next(self._ids), self._take(key, min(self.config.max_batch_trajectories, share)))
            if batch.items:
                self._send(self._idle.pop(), batch)

    def _due_queue(self, now: float) -> tuple[tuple | None, float]:
        """The key of the queue to send now (oldest first), or None and the time the next one falls due."""
        soonest = float("inf")
        for key, queue in sorted(self._queues.items(), key=lambda kv: kv[1].items[0].arrived):
            due = queue.items[0].arrived + self.config.batch_wait_s
            if now >= due or queue.size >= self.config.max_batch_trajectories:
                return key, now
            soonest = min(soonest, due)
        return None, soonest

    def _take(self, key: tuple, limit: int) -> list[_Item]:
        """The oldest requests of queue ``key`` up to ``limit`` trajectories (at least one request)."""
        queue, items, size = self._queues[key], [], 0
        while queue.items and (not items or size + queue.items[0].query.size <= limit):
            item = queue.items.popleft()
            queue.size -= item.query.size
            self._queued -= item.query.size
            if not item.future.done():  # a request that timed out or whose client left is dropped here
                items.append(item)
                size += item.query.size
        if not queue.items:
            del self._queues[key]
        return items

    def _send(self, worker: Worker, batch: _Batch) -> None:
        self._on_batch(batch.size)
        batch.timer = self._loop.call_later(self.config.timeout_s, self._on_timeout, worker, batch)
        worker.submit(batch)

    # -- worker events (on the event loop) --------------------------------------------------------------
    def _on_ready(self, worker: Worker) -> None:
        self._start_failures = 0
        self._idle.append(worker)
        self._ready.set()
        self._dispatch()

    def _on_result(self, worker: Worker, batch_id: int, outcome: tuple) -> None:
        batch = worker.batch
        if batch is None or batch.id != batch_id:  # a batch already failed by its timeout: never answered twice
            return
        worker.batch = None
        batch.timer.cancel()
        if outcome[0] == "ok":
            _answer(batch, *outcome[1:5])
            self._on_scored(outcome[5])
        else:
            for item in batch.items:
                fail(item.future, ScoringFailed(f"the worker could not score a checked batch: {outcome[1]}"))
        self._idle.append(worker)
        self._dispatch()

    def _on_timeout(self, worker: Worker, batch: _Batch) -> None:
        if worker.batch is batch:
            worker.fail_batch(
                ServiceUnavailable("timeout", f"worker {worker.index} took over {self.config.timeout_s:g} s; it is replaced")
            )
            worker.abandon()

    def _forget_idle(self, worker: Worker) -> None:
        """Take a worker that is found dead off the idle list at once (its exit is reported later)."""
        if worker in self._idle:
            self._idle.remove(worker)

    def _on_exit(self, worker: Worker, reason: str) -> None:
        if worker not in self._workers:
            return
        self._workers.remove(worker)
        if worker in self._idle:
            self._idle.remove(worker)
        died = ServiceUnavailable("worker_died", f"{reason} while scoring this request; it was not scored: retry")
        worker.fail_batch(died)
        if self._closing:
            return
        if not worker.was_ready:
            self._start_failures += 1
            self._last_failure = reason
            if self._start_failures >= max(1, self.config.workers) and not self.ready_workers:
                self._failed.set()
        self._on_restart()
        delay = min(30.0, 0.5 * 2 ** max(0, self._start_failures - 1)) if self._start_failures else 0.0
        self._loop.call_later(delay, self._respawn, worker.index)

    def _respawn(self, index: int) -> None:
        if not self._closing:
            self._spawn(index)

    def _spawn(self, index: int) -> None:
        worker = ThreadWorker(self, index) if self.config.workers == 0 else ProcessWorker(self, index)
        self._workers.append(worker)
        worker.start()


def _answer(batch: _Batch, rewards, advantages, sub_scores, first_violation_s) -> None:
    row = 0
    for item in batch.items:
        rows = slice(row, row + len(item.query.scene_ids))
        row = rows.stop
        if not item.future.done():
            result = RewardResult(
                rewards[rows],
                advantages[rows],
                {k: v[rows] for k, v in sub_scores.items()},
                {k: v[rows] for k, v in first_violation_s.items()},
            )
            item.future.set_result(result)


__all__ = ["PoolConfig", "RewardPool", "ScoringFailed", "ServiceUnavailable"]
