"""A pool of worker processes in which a crash costs one task, never the run.

libsumo holds one simulation per process and a fatal error inside it kills the process, so each
worker is a separate (spawned) process that runs tasks one by one. When a worker dies mid-task
the task gets an error result and a fresh worker takes the next one. When the parent dies (``kill -9``)
its workers exit at once, quietly; Ctrl-C is the parent's to handle, never the workers'.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Callable, Iterator


def _serve(fn: Callable, conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's (see _sigint_ignored)
    exit_with_parent()
    while True:
        try:
            task = conn.recv()
        except EOFError:  # the parent is gone
            return
        if task is None:
            return
        key, args = task
        try:
            result = (key, "ok", fn(*args))
        except Exception as e:  # reported per task; the worker lives on
            result = (key, "error", f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=8)}")
        try:
            conn.send(result)
        except OSError:  # BrokenPipeError: the parent is gone, and nobody is left to read a traceback
            return


def exit_with_parent() -> None:
    """Make this process, a ``multiprocessing`` child, end quietly as soon as its parent is gone (a no-op in a process
    that is no such child). For a worker pool's initializer (``ProcessPoolExecutor(initializer=exit_with_parent)``):
    a parent killed with ``kill -9`` or SIGTERM cannot tell its workers, a worker may be in a task that runs for
    minutes, and an idle one waits forever (it holds a write end of its own task queue, so it never reads EOF)."""
    parent = mp.parent_process()
    if parent is not None:
        threading.Thread(target=_exit_when_gone, args=(parent,), daemon=True, name="exit-with-parent").start()


def _exit_when_gone(parent) -> None:
    parent.join()  # returns when the parent's end of the spawn pipe closes, i.e. when the parent exits
    os._exit(0)


@contextmanager
def _sigint_ignored():
    """Ctrl-C ignored while a worker starts, so that the worker inherits that from its first instruction: Ctrl-C
    reaches the whole process group, and it is the parent's to handle (it stops the pool, whose workers then end)."""
    if threading.current_thread() is not threading.main_thread():  # only the main thread may set handlers
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass
class _Worker:
    process: mp.Process
    conn: object
    task: tuple | None = None
    started: float = 0.0


class WorkerPool:
    """Runs ``fn(*args)`` for tasks ``(key, args)`` on ``size`` processes; yields ``(key, status, value)``.

    ``status`` is ``"ok"`` (value = the return value) or ``"error"`` (value = a message): an
    exception in ``fn``, the worker process dying, or ``timeout`` seconds passing.
    """

    def __init__(self, fn: Callable, size: int, timeout: float | None = None):
        self.fn, self.size, self.timeout = fn, max(size, 1), timeout
        self._ctx = mp.get_context("spawn")
        self._workers: list[_Worker] = []

    def _spawn(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        process = self._ctx.Process(target=_serve, args=(self.fn, child), daemon=True)
        with _sigint_ignored():
            process.start()
        child.close()
        return _Worker(process, parent)

    def run(self, tasks: list[tuple]) -> Iterator[tuple]:
        pending = list(reversed(tasks))
        self._workers = [self._spawn() for _ in range(min(self.size, len(tasks)))]
        try:
            while pending or any(w.task for w in self._workers):
                for w in self._workers:
                    if w.task is None and pending:
                        w.task, w.started = pending.pop(), time.monotonic()
                        w.conn.send(w.task)
                busy = [w for w in self._workers if w.task is not None]
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=1.0)
                for w in busy:
                    if w.conn in ready:
                        try:
                            key, status, value = w.conn.recv()
                        except (EOFError, OSError):
                            yield from self._replace(w, "worker process died")
                            continue
                        w.task = None
                        yield key, status, value
                    elif w.process.sentinel in ready or not w.process.is_alive():
                        yield from self._replace(w, f"worker process died (exit code {w.process.exitcode})")
                    elif self.timeout and time.monotonic() - w.started > self.timeout:
                        w.process.kill()
                        yield from self._replace(w, f"timed out after {self.timeout:.0f} s")
        finally:
            self.close()

    def _replace(self, w: _Worker, reason: str) -> Iterator[tuple]:
        key = w.task[0]
        w.process.join(timeout=5)
        index = self._workers.index(w)
        self._workers[index] = self._spawn()
        yield key, "error", reason

    def close(self) -> None:
        for w in self._workers:
            try:
                w.conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        for w in self._workers:
            w.process.join(timeout=2)
            if w.process.is_alive():
                w.process.kill()
        self._workers = []
