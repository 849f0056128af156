"""simbench's reward service: GRPO rewards of plan groups from the benchmark's own scorer.

In process: ``RewardScorer(cache).score_batch(scene_ids, trajectories (B, G, 8, 3), reward="pdms")``.
Rewards are presets of ``simbench.presets`` (``REWARDS``, ``reward_spec``); advantages are group-relative
(``group_advantages``). The HTTP server, client and trainer adapters build on these.
"""

import importlib

# Imported on first use (PEP 562), so that a trainer importing only ``rewards.client`` or an adapter does not
# load the scorer and all of simbench (about 3 s).
_WHERE = {
    "ADVANTAGES": "rewards.advantages",
    "group_advantages": "rewards.advantages",
    "RewardBatch": "rewards.batch",
    "RewardScorer": "rewards.batch",
    "score_batch": "rewards.batch",
    "RewardInputError": "rewards.errors",
    "UnknownScene": "rewards.errors",
    "REWARDS": "rewards.specs",
    "RewardSpec": "rewards.specs",
    "reward_spec": "rewards.specs",
}


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'rewards' has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name]), name)


__all__ = [
    "ADVANTAGES",
    "REWARDS",
    "RewardBatch",
    "RewardInputError",
    "RewardScorer",
    "RewardSpec",
    "UnknownScene",
    "group_advantages",
    "reward_spec",
    "score_batch",
]
