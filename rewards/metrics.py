"""Prometheus metrics of the reward server, written in the text exposition format (version 0.0.4) by hand.

prometheus_client is not a dependency: three metric types and a renderer are all the server needs.
Counters and histograms take label values as keyword arguments; gauges read a function at render time.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Callable

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"
LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)  # [s]
BATCH_BUCKETS = (1, 3, 8, 16, 32, 64, 128, 256, 512, 1024, 4096)  # trajectories per worker batch


def _labels(names: tuple[str, ...], values: tuple[str, ...], extra: str = "") -> str:
    parts = [f'{n}="{_escape(v)}"' for n, v in zip(names, values)] + ([extra] if extra else [])
    return "{" + ",".join(parts) + "}" if parts else ""


def _escape(value: str) -> str:
    return str(value).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def _number(x: float) -> str:
    if math.isinf(x):
        return "+Inf" if x > 0 else "-Inf"
    return repr(float(x)) if not float(x).is_integer() else str(int(x))


class Counter:
    def __init__(self, name: str, help: str, labels: tuple[str, ...] = ()):
        self.name, self.help, self.label_names = name, help, labels
        self._values: dict[tuple[str, ...], float] = {}
        self._lock = threading.Lock()

    def inc(self, amount: float = 1.0, **labels: str) -> None:
        key = tuple(str(labels[n]) for n in self.label_names)
        with self._lock:
            self._values[key] = self._values.get(key, 0.0) + amount

    def value(self, **labels: str) -> float:
        return self._values.get(tuple(str(labels[n]) for n in self.label_names), 0.0)

    def render(self) -> list[str]:
        lines = [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} counter"]
        with self._lock:
            items = sorted(self._values.items())
        return lines + [f"{self.name}{_labels(self.label_names, k)} {_number(v)}" for k, v in items]


class Gauge:
    def __init__(self, name: str, help: str, read: Callable[[], float]):
        self.name, self.help, self.read = name, help, read

    def render(self) -> list[str]:
        return [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} gauge", f"{self.name} {_number(self.read())}"]


class Histogram:
    def __init__(self, name: str, help: str, buckets: tuple[float, ...], labels: tuple[str, ...] = ()):
        self.name, self.help, self.buckets, self.label_names = name, help, tuple(buckets), labels
        self._series: dict[tuple[str, ...], list] = {}  # labels -> [per-bucket counts (last: +Inf), sum]
        self._lock = threading.Lock()

    def observe(self, value: float, **labels: str) -> None:
        key = tuple(str(labels[n]) for n in self.label_names)
        slot = bisect.bisect_left(self.buckets, value)
        with self._lock:
            series = self._series.setdefault(key, [[0] * (len(self.buckets) + 1), 0.0])
            series[0][slot] += 1
            series[1] += value

    def count(self, **labels: str) -> int:
        series = self._series.get(tuple(str(labels[n]) for n in self.label_names))
        return sum(series[0]) if series else 0

    def render(self) -> list[str]:
        lines = [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} histogram"]
        with self._lock:
            items = sorted((k, (list(v[0]), v[1])) for k, v in self._series.items())
        for key, (counts, total) in items:
            running = 0
            for bound, n in zip((*self.buckets, math.inf), counts):
                running += n
                le = 'le="' + _number(bound) + '"'
                lines.append(f"{self.name}_bucket{_labels(self.label_names, key, le)} {running}")
            lines.append(f"{self.name}_sum{_labels(self.label_names, key)} {_number(total)}")
            lines.append(f"{self.name}_count{_labels(self.label_names, key)} {running}")
        return lines


class ServerMetrics:
    """The reward server's metrics. ``queue`` and ``workers`` are read from the pool at render time."""

    def __init__(self, queue: Callable[[], float] = lambda: 0, workers: Callable[[], float] = lambda: 0):
        p = "simbench_reward"
        self.requests = Counter(f"{p}_requests_total", "HTTP requests by endpoint and status code", ("endpoint", "status"))
        self.latency = Histogram(f"{p}_request_seconds", "HTTP request latency [s] by endpoint", LATENCY_BUCKETS, ("endpoint",))
        self.trajectories = Counter(f"{p}_trajectories_scored_total", "trajectories scored and answered")
        self.errors = Counter(f"{p}_errors_total", "refused or failed requests by kind", ("kind",))
        self.batch_size = Histogram(f"{p}_batch_trajectories", "trajectories per micro-batch sent to a worker", BATCH_BUCKETS)
        self.scoring_cpu = Counter(f"{p}_scoring_cpu_seconds_total", "CPU seconds the workers spent in RewardScorer.score_batch")
        self.worker_restarts = Counter(f"{p}_worker_restarts_total", "worker processes replaced after they died")
        self.unparsable = Counter(f"{p}_unparsable_completions_total", "/get_reward completions that held no plan (reward 0)")
        self._all = [
            self.requests,
            self.latency,
            self.trajectories,
            self.errors,
            self.batch_size,
            self.scoring_cpu,
            self.worker_restarts,
            self.unparsable,
            Gauge(f"{p}_queued_trajectories", "trajectories waiting for a worker", queue),
            Gauge(f"{p}_workers_ready", "worker processes ready to score", workers),
        ]

    def render(self) -> str:
        return "\n".join(line for metric in self._all for line in metric.render()) + "\n"


__all__ = ["CONTENT_TYPE", "Counter", "Gauge", "Histogram", "ServerMetrics"]
