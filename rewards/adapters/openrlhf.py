"""OpenRLHF's remote reward model: the server's ``POST /get_reward`` speaks it as is.

Point the trainer at the server (``recipe()`` prints the lines)::

    simbench serve rewards --cache cache/train --port 8100
    python -m openrlhf.cli.train_ppo_ray ... --remote_rm_url http://127.0.0.1:8100/get_reward --label_key scene_id

(newer releases call the flag ``--reward.remote_url`` and ``--data.label_key``). ``labels`` carry the scene
ids; the completion inside each ``query`` is WAM-Flow's ``x1,y1,...,x8,y8``. OpenRLHF sends no
``Authorization`` header: with a ``--token`` server, pass this file instead of the URL
(``--remote_rm_url /path/to/rewards/adapters/openrlhf.py``), whose :func:`reward_func` posts with
``$SIMBENCH_REWARD_TOKEN`` to ``$SIMBENCH_REWARD_URL``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from rewards.client import DEFAULT_URL, RewardClient


def get_reward_request(queries: Sequence[str], prompts: Sequence[str] | None, labels: Sequence[str]) -> dict:
    """The body OpenRLHF posts: ``{"query": [...], "prompts": [...], "labels": [...]}``."""
    body = {"query": list(queries), "labels": list(labels)}
    if prompts is not None:
        body["prompts"] = list(prompts)
    return body


def remote_rm_url(host: str = "127.0.0.1", port: int = 8100, reward: str = "pdms") -> str:
    """The ``--remote_rm_url`` value (the reward goes in the query string; pdms is the default)."""
    return f"http://{host}:{port}/get_reward" + (f"?reward={reward}" if reward != "pdms" else "")


def recipe(cache: str = "cache/train", host: str = "127.0.0.1", port: int = 8100, reward: str = "pdms") -> str:
    """The two command lines: the server, and the flags OpenRLHF needs."""
    return (
        f"simbench serve rewards --cache {cache} --host {host} --port {port}\n"
        f"python -m openrlhf.cli.train_ppo_ray ... --remote_rm_url {remote_rm_url(host, port, reward)} --label_key scene_id\n"
    )


def reward_func(queries: Sequence[str], prompts: Sequence[str], labels: Sequence[str], **kwargs) -> dict:
    """OpenRLHF's ``--remote_rm_url file.py`` form: the same answer as ``/get_reward``, as torch tensors."""
    import torch

    url = os.environ.get("SIMBENCH_REWARD_URL", DEFAULT_URL)
    client = _clients.get(url) or _clients.setdefault(
        url, RewardClient(url, token=os.environ.get("SIMBENCH_REWARD_TOKEN") or None)
    )
    params = {"reward": os.environ["SIMBENCH_REWARD"]} if os.environ.get("SIMBENCH_REWARD") else {}
    body = client.get_reward(queries, labels, prompts, **params)
    return {
        "rewards": torch.tensor(body["rewards"], dtype=torch.float32),
        "scores": torch.tensor(body["scores"], dtype=torch.float32),
        "extra_logs": {k: torch.tensor(v, dtype=torch.float32) for k, v in body["extra_logs"].items()},
    }


_clients: dict[str, RewardClient] = {}

__all__ = ["get_reward_request", "recipe", "remote_rm_url", "reward_func"]
