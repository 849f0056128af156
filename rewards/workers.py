"""The reward pool's workers: spawn-context processes (``ProcessWorker``) or one thread in the server (``ThreadWorker``).

A process worker opens the scene cache with its own :class:`rewards.RewardScorer`, says ``ready`` and then
scores each batch that arrives on its pipe (``worker_main``, a blocking ``multiprocessing`` Connection); the
server's end of that socket pair is an asyncio transport on the event loop (:class:`_Frames`), so a dead
worker reads as EOF there, with no thread to wake, and no read or write ever blocks the loop. A thread worker cannot be
killed: a batch past its timeout is failed and the thread's late answer dropped.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import pickle
import signal
import socket
import struct
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from multiprocessing.connection import Connection

import numpy as np


def fail(future: asyncio.Future, error: Exception) -> None:
    """Fail ``future`` with ``error`` unless it is already answered (or cancelled: its client left)."""
    if not future.done():
        future.set_exception(error)


@dataclass(eq=False)
class Worker:
    """What the pool holds of one worker: its batch in flight (one at most), whether it is ready, its pid."""

    pool: object  # the RewardPool, whose _on_ready, _on_result and _on_exit this calls on the event loop
    index: int
    batch: object | None = None
    ready: bool = False
    was_ready: bool = False
    pid: int | None = None
    loop: asyncio.AbstractEventLoop = field(init=False)

    def __post_init__(self):
        self.loop = self.pool._loop

    def fail_batch(self, error: Exception) -> None:
        batch, self.batch = self.batch, None
        if batch is not None:
            if batch.timer is not None:
                batch.timer.cancel()
            for item in batch.items:
                fail(item.future, error)

    def detach(self) -> None:
        """Stop listening to the worker (the pool is closing)."""

    def mark_ready(self, pid: int) -> None:
        self.ready = self.was_ready = True
        self.pid = pid
        self.pool._on_ready(self)


class ProcessWorker(Worker):
    """One spawn-context process reached through a socket pair, its end here an asyncio transport (no reader thread)."""

    def start(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        mine, theirs = socket.socketpair()
        child = Connection(theirs.detach())  # the worker reads and writes it as multiprocessing's pipe end
        c = self.pool.config
        args = (child, str(c.cache), c.max_scenes, c.warmup)
        self.process = ctx.Process(target=worker_main, args=args, name=f"simbench-reward-worker-{self.index}", daemon=True)
        self.process.start()
        child.close()  # so that the worker's death reads as EOF here
        self.failure = ""
        self.transport: asyncio.Transport | None = None
        self.gone = self.detached = False
        self.sock = mine
        self.connecting = self.loop.create_task(self._connect())
        self.connecting.add_done_callback(self._connected)

    def _connected(self, task: asyncio.Task) -> None:
        if not task.cancelled() and task.exception() is not None:  # no transport: treat the worker as lost
            self.failure = f"no connection to the worker: {task.exception()!r}"
            self.lost()

    async def _connect(self) -> None:
        # A transport, not add_reader and Connection.recv: uvloop's add_reader makes the fd non-blocking, so a
        # blocking recv or send of a message past the socket buffer (a B=8, G=64 batch or answer) failed half-way.
        self.sock.setblocking(False)
        self.transport, _ = await self.loop.connect_accepted_socket(lambda: _Frames(self), sock=self.sock)

    def submit(self, batch) -> None:
        self.batch = batch
        if self.transport is not None and not self.transport.is_closing():  # else the worker is gone: its EOF fails the batch
            self.transport.write(frame(batch.message()))

    def received(self, message: tuple) -> None:
        if message[0] == "ready":
            self.mark_ready(message[1])
        elif message[0] == "failed":
            self.failure = message[1]
        else:
            self.pool._on_result(self, message[1], (message[0], *message[2:]))

    def lost(self) -> None:
        """The worker's end closed (it died) or sent what does not unpickle: kill it (a no-op if dead) and report its exit,
        once; after :meth:`detach`, :meth:`stop` sees to it."""
        if self.gone or self.detached:
            return
        self.gone = True
        self.ready = False  # no batch goes to it while its exit is reported
        self.pool._forget_idle(self)
        if self.transport is not None:
            self.transport.abort()
        self.process.kill()
        self.loop.run_in_executor(None, self._reap)

    def detach(self) -> None:
        """Stop listening to the worker (the pool is closing) and ask it to stop."""
        self.detached = True
        if self.transport is None:
            self.connecting.cancel()
            self.sock.close()
        elif not self.transport.is_closing():
            self.transport.write(frame(("stop",)))
            self.transport.close()  # once the stop message is sent

    def _reap(self) -> None:
        self.process.join(10.0)
        reason = f"worker {self.index} (pid {self.process.pid}) exited with code {self.process.exitcode}"
        reason += f": {self.failure}" if self.failure else ""
        try:
            self.loop.call_soon_threadsafe(self.pool._on_exit, self, reason)
        except RuntimeError:  # the loop is closed: the server has stopped
            pass

    def abandon(self) -> None:
        self.process.kill()

    def stop(self) -> None:
        """Wait for the worker to stop (after :meth:`detach`), killing it past 5 s. Runs in a thread."""
        self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5.0)


class _Frames(asyncio.Protocol):
    """The server's end of a worker's socket: multiprocessing.Connection's frames, each a pickled message."""

    def __init__(self, worker: ProcessWorker):
        self.worker, self.buffer = worker, bytearray()

    def data_received(self, data: bytes) -> None:
        self.buffer += data
        while (message := self._next()) is not None:
            self.worker.received(message)

    def _next(self) -> tuple | None:
        """The first whole message of the buffer (taken out of it), or None until one has arrived."""
        size = _frame_size(self.buffer)
        if size is None or len(self.buffer) < size[0] + size[1]:
            return None
        header, n = size
        try:
            with memoryview(self.buffer) as view:
                message = pickle.loads(view[header : header + n])
        except Exception:  # a garbled stream: the worker goes, as a dead one does
            self.buffer.clear()
            self.worker.lost()
            return None
        del self.buffer[: header + n]
        return message

    def connection_lost(self, exc: Exception | None) -> None:
        self.worker.lost()


def frame(message: tuple) -> bytes:
    """``message`` as one frame of multiprocessing.Connection (``send_bytes`` of its pickle): what ``recv`` reads."""
    payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    if len(payload) > 0x7FFFFFFF:
        return struct.pack("!iQ", -1, len(payload)) + payload
    return struct.pack("!i", len(payload)) + payload


def _frame_size(buffer: bytearray) -> tuple[int, int] | None:
    """(header bytes, payload bytes) of the frame at the start of ``buffer``, or None before its header has arrived."""
    if len(buffer) < 4:
        return None
    (n,) = struct.unpack_from("!i", buffer)
    if n != -1:
        return 4, n
    return None if len(buffer) < 12 else (12, struct.unpack_from("!Q", buffer, 4)[0])


class ThreadWorker(Worker):
    """The scorer in this process, one thread; a batch past its timeout is failed and its late result dropped."""

    def start(self) -> None:
        self.executor = ThreadPoolExecutor(1, thread_name_prefix="reward-scorer")
        c = self.pool.config
        future = self.executor.submit(_open_scorer, c.cache, c.max_scenes, c.warmup)
        future.add_done_callback(lambda f: self.loop.call_soon_threadsafe(self._opened, f))

    def _opened(self, future) -> None:
        if future.exception() is not None:
            self.pool._on_exit(self, f"the in-process scorer could not start: {future.exception()}")
            return
        self.scorer = future.result()
        self.mark_ready(os.getpid())

    def submit(self, batch) -> None:
        self.batch = batch
        _, batch_id, *args = batch.message()
        future = self.executor.submit(_score, self.scorer, *args)
        future.add_done_callback(lambda f: self.loop.call_soon_threadsafe(self._done, batch_id, f))

    def _done(self, batch_id: int, future) -> None:
        if self.pool._closing:
            return
        if self.batch is None and self in self.pool._workers and self not in self.pool._idle:  # its batch timed out
            self.pool._idle.append(self)
            self.pool._dispatch()
            return
        self.pool._on_result(self, batch_id, future.result())

    def abandon(self) -> None:  # a thread cannot be killed: it stays busy until its late result arrives
        pass

    def stop(self) -> None:
        self.executor.shutdown(wait=True, cancel_futures=True)


def _open_scorer(cache, max_scenes: int, warmup: bool):
    from rewards.batch import RewardScorer

    scorer = RewardScorer(cache, max_scenes)
    if warmup and scorer.scene_ids:
        _warm_up(scorer)
    return scorer


def _warm_up(scorer) -> None:
    plan = np.zeros((1, 1, 8, 3))
    plan[..., 0] = np.arange(1, 9) * 2.0  # 4 m/s straight ahead
    scorer.score_batch(scorer.scene_ids[:1], plan)


def _score(scorer, scene_ids, plans, reward, weights, advantage) -> tuple:
    """A worker's outcome: ("ok", rewards, advantages, sub_scores, first_violation_s, scoring CPU [s]) or ("error", message)."""
    cpu = time.thread_time()
    try:
        b = scorer.score_batch(scene_ids, plans, reward, dict(weights) if weights else None, advantage)
    except Exception as e:  # reported to the server as a failed batch (a 500 with this message), never a dead worker
        return ("error", f"{type(e).__name__}: {e}")
    return ("ok", b.rewards, b.advantages, b.sub_scores, b.first_violation_s, time.thread_time() - cpu)


def worker_main(conn, cache: str, max_scenes: int, warmup: bool) -> None:
    """A worker process: open the cache, say ready, then score each batch that arrives until EOF or "stop"."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the server, which stops its workers
    try:
        scorer = _open_scorer(cache, max_scenes, warmup)
    except Exception as e:
        try:
            conn.send(("failed", f"{type(e).__name__}: {e}"))
        except OSError:  # the server is gone
            pass
        return
    try:
        conn.send(("ready", os.getpid()))
        while True:
            message = conn.recv()
            if message[0] == "stop":
                return
            _, batch_id, *args = message
            outcome = _score(scorer, *args)
            conn.send_bytes(pickle.dumps((outcome[0], batch_id, *outcome[1:]), protocol=pickle.HIGHEST_PROTOCOL))
    except (EOFError, OSError):  # the server is gone or closing (its end closed after "stop", mid-batch)
        return


__all__ = ["ProcessWorker", "ThreadWorker", "Worker", "fail", "worker_main"]
