"""Trainer adapters of the reward service: TRL (``trl``), verl (``verl``) and OpenRLHF (``openrlhf``).

Each turns a trainer's completions (WAM-Flow's ``x1,y1,...,x8,y8`` text) and scene ids into one request
to the server, one row per completion (G = 1: the trainer forms its own groups and advantages). A
completion that holds no plan gets ``unparsable`` (0.0 by default) and is never sent.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rewards.completion import CompletionError, parse_completion


def plans_of(texts: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """The plans ``(n, 8, 3)`` of ``texts`` (zeros where unparsable) and which parsed ``(n,)`` bool."""
    plans, parsed = np.zeros((len(texts), 8, 3)), np.zeros(len(texts), dtype=bool)
    for k, text in enumerate(texts):
        try:
            plans[k] = parse_completion(text)
            parsed[k] = True
        except CompletionError:
            pass
    return plans, parsed


__all__ = ["plans_of"]
