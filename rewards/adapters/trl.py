"""TRL's GRPOTrainer: a ``reward_funcs`` entry that scores completions on the reward server.

    from rewards.adapters.trl import TRLReward
    trainer = GRPOTrainer(model, reward_funcs=[TRLReward("http://127.0.0.1:8100")], train_dataset=ds, ...)

The dataset needs a ``scene_id`` column (``scene_column=`` names another): TRL passes every extra column
as a keyword argument, aligned with the completions. Completions are strings, or message lists
(conversational datasets), whose last message's ``content`` is read. ``async_trl_reward`` is the
``async def`` form, which TRL gathers concurrently with its other asynchronous reward functions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from rewards.adapters import plans_of
from rewards.client import DEFAULT_URL, AsyncRewardClient, RewardClient


def completion_texts(completions: Sequence) -> list[str]:
    """TRL completions as text: a string as is, a conversation by its last message's content."""
    out = []
    for c in completions:
        if isinstance(c, str):
            out.append(c)
        elif isinstance(c, Sequence) and c and isinstance(c[-1], Mapping):
            out.append(str(c[-1].get("content", "")))
        else:
            out.append("")
    return out


def _scene_ids(kwargs: Mapping, column: str, n: int) -> list[str]:
    if column not in kwargs:
        raise ValueError(f"simbench reward: the dataset has no {column!r} column (known: {sorted(kwargs)}); pass scene_column=")
    ids = [str(i) for i in kwargs[column]]
    if len(ids) != n:
        raise ValueError(f"simbench reward: {len(ids)} {column} values for {n} completions")
    return ids


class TRLReward:
    """``reward(prompts, completions, **dataset_columns) -> list[float]``, one reward per completion."""

    def __init__(
        self,
        url: str = DEFAULT_URL,
        scene_column: str = "scene_id",
        reward: str = "pdms",
        weights: Mapping[str, float] | None = None,
        token: str | None = None,
        unparsable: float = 0.0,
        client: RewardClient | None = None,
    ):
        self.client = client or RewardClient(url, token=token)
        self.scene_column, self.reward, self.weights, self.unparsable = scene_column, reward, weights, unparsable
        self.__name__ = f"simbench_{reward}"  # TRL logs each reward function under its __name__

    def __call__(self, prompts: Sequence, completions: Sequence, **kwargs) -> list[float]:
        ids = _scene_ids(kwargs, self.scene_column, len(completions))
        plans, parsed = plans_of(completion_texts(completions))
        out = np.full(len(ids), float(self.unparsable))
        if parsed.any():
            chosen = [i for i, ok in zip(ids, parsed) if ok]
            out[parsed] = self.client.rewards(chosen, plans[parsed][:, None], self.reward, self.weights).rewards[:, 0]
        return out.tolist()


def async_trl_reward(
    url: str = DEFAULT_URL,
    scene_column: str = "scene_id",
    reward: str = "pdms",
    weights: Mapping[str, float] | None = None,
    token: str | None = None,
    unparsable: float = 0.0,
):
    """:class:`TRLReward` as an ``async def`` function (TRL awaits these concurrently)."""
    client = AsyncRewardClient(url, token=token)

    async def simbench_reward(prompts: Sequence, completions: Sequence, **kwargs) -> list[float]:
        ids = _scene_ids(kwargs, scene_column, len(completions))
        plans, parsed = plans_of(completion_texts(completions))
        out = np.full(len(ids), float(unparsable))
        if parsed.any():
            chosen = [i for i, ok in zip(ids, parsed) if ok]
            out[parsed] = (await client.rewards(chosen, plans[parsed][:, None], reward, weights)).rewards[:, 0]
        return out.tolist()

    simbench_reward.__name__ = f"simbench_{reward}"
    simbench_reward.client = client
    return simbench_reward


__all__ = ["TRLReward", "async_trl_reward", "completion_texts"]
