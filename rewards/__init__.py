"""simbench's reward service: GRPO rewards of plan groups from the benchmark's own scorer.

In process: ``RewardScorer(cache).score_batch(scene_ids, trajectories (B, G, 8, 3), reward="pdms")``.
Rewards are presets of ``simbench.presets`` (``REWARDS``, ``reward_spec``); advantages are group-relative
(``group_advantages``). The HTTP server, client and trainer adapters build on these.
"""

from rewards.advantages import ADVANTAGES, group_advantages
from rewards.batch import RewardBatch, RewardScorer, score_batch
from rewards.errors import RewardInputError, UnknownScene
from rewards.specs import REWARDS, RewardSpec, reward_spec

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
