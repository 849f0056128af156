"""Progress of long commands (run, eval, cache build): done, failures so far, the running mean score, time left."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeRemainingColumn

from simbench.records import is_failure, record_score


@dataclass
class Tally:
    """Failures, errors and the mean score of the records seen so far (mutable: it accumulates)."""

    score_name: str  # what the mean is of: "EPDMS", "score", ...
    failures: int = 0  # errors, and records with a multiplier below 1
    errors: int = 0
    scores: list[float] = field(default_factory=list)

    def add(self, record: dict) -> None:
        """Count one record: a closed-loop scenario (EPDMS in ``scores``) or an eval scene (``score``)."""
        if "group" in record:  # a two-stage group: its score is a different quantity, summarised apart
            return
        self.failures += is_failure(record)
        self.errors += record["status"] != "ok"
        score = record_score(record)
        if score is not None:
            self.scores.append(score)

    def info(self) -> str:
        mean = f"  mean {self.score_name} {sum(self.scores) / len(self.scores):.3f}" if self.scores else ""
        return f"failures {self.failures} (errors {self.errors}){mean}"


@contextmanager
def progress_bar(description: str, total: int, console: Console | None = None):
    """A rich progress bar (done/total, an info text, time left) on stderr; yields ``(progress, task)``."""
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console or Console(stderr=True)) as progress:
        task: TaskID = progress.add_task(description, total=total, info="")
        yield progress, task


__all__ = ["Tally", "progress_bar"]
