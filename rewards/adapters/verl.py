"""verl's custom reward function: ``compute_score(data_source, solution_str, ground_truth, extra_info=None)``.

    custom_reward_function.path=$(python -c "import rewards.adapters.verl as m; print(m.__file__)")
    custom_reward_function.name=compute_score        # or compute_score_batch with reward_model.reward_manager=batch

``ground_truth`` (the parquet's ``reward_model.ground_truth``) is the scene id, or a JSON object or dict
with ``scene_id``. The server is ``$SIMBENCH_REWARD_URL`` (default http://127.0.0.1:8100), with
``$SIMBENCH_REWARD_TOKEN`` and the reward ``$SIMBENCH_REWARD`` (default pdms). The answer is a dict:
``score`` plus every sub-score and ``unparsable`` (1.0 for a completion that holds no plan, whose score
and sub-scores are 0), the same keys for every sample, as verl's ``reward_extra_info`` needs.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping, Sequence

import numpy as np

from rewards.adapters import plans_of
from rewards.client import DEFAULT_URL, RewardClient
from rewards.completion import scene_id_of_label


@functools.lru_cache(maxsize=4)
def _client(url: str, token: str | None) -> RewardClient:
    return RewardClient(url, token=token)


def _settings() -> tuple[RewardClient, str]:
    url = os.environ.get("SIMBENCH_REWARD_URL", DEFAULT_URL)
    return _client(url, os.environ.get("SIMBENCH_REWARD_TOKEN") or None), os.environ.get("SIMBENCH_REWARD", "pdms")


def _scene_id(ground_truth) -> str:
    if isinstance(ground_truth, Mapping):
        return str(ground_truth["scene_id"])
    return scene_id_of_label(str(ground_truth))


@functools.lru_cache(maxsize=16)
def _sub_score_names(client: RewardClient, reward: str, scene_id: str) -> tuple[str, ...]:
    """The reward's sub-score names, asked once with a standing-still plan (for answers that hold no plan)."""
    return tuple(client.rewards([scene_id], np.zeros((1, 1, 8, 3)), reward).sub_scores)


def compute_score_batch(
    data_sources: Sequence[str],
    solution_strs: Sequence[str],
    ground_truths: Sequence,
    extra_infos: Sequence | None = None,
    **kwargs,
) -> list[dict]:
    """verl's batch reward manager: every sample in one request."""
    client, reward = _settings()
    ids = [_scene_id(g) for g in ground_truths]
    plans, parsed = plans_of(list(solution_strs))
    if parsed.any():
        chosen = [i for i, ok in zip(ids, parsed) if ok]
        result = client.rewards(chosen, plans[parsed][:, None], reward)
        scores, subs = result.rewards[:, 0], {k: v[:, 0] for k, v in result.sub_scores.items()}
    else:
        scores, subs = np.zeros(0), {k: np.zeros(0) for k in _sub_score_names(client, reward, ids[0])} if ids else {}
    out, row = [], 0
    for ok in parsed:
        record = {"score": float(scores[row]) if ok else 0.0}
        record.update({k: float(v[row]) if ok else 0.0 for k, v in subs.items()})
        record["unparsable"] = 0.0 if ok else 1.0
        out.append(record)
        row += int(ok)
    return out


def compute_score(data_source: str, solution_str: str, ground_truth, extra_info: dict | None = None, **kwargs) -> dict:
    """verl's naive and prime reward managers: one sample."""
    return compute_score_batch([data_source], [solution_str], [ground_truth], [extra_info])[0]


__all__ = ["compute_score", "compute_score_batch"]
