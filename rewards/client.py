"""Clients of the reward service: :class:`RewardClient` (sync) and :class:`AsyncRewardClient` (asyncio), on httpx.

``client.rewards(scene_ids, trajectories (B, G, 8, 3))`` returns a :class:`rewards.protocol.RewardResult`
(numpy arrays, shaped like ``rewards.RewardBatch``). Requests go as msgpack with the trajectories as raw
float64 bytes (``binary=False``: JSON). A 503 (overloaded, a worker replaced) or a refused connection is
retried with exponential back-off, at most ``retries`` times (scoring is a pure function, so a retry is
safe); a 4xx raises :class:`RewardServiceError` with the server's field and message at once.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Mapping, Sequence

import httpx
import msgpack
import numpy as np
import orjson

from rewards.protocol import JSON, MSGPACK, RewardResult, encode_array, result_from_body

DEFAULT_URL = "http://127.0.0.1:8100"
RETRY_STATUS = (502, 503, 504)


class RewardServiceError(RuntimeError):
    """The service refused a request: ``status``, and the ``field`` and ``detail`` of its answer."""

    def __init__(self, status: int, field: str, detail: str, url: str = ""):
        self.status, self.field, self.detail = status, field, detail
        super().__init__(f"{url}: HTTP {status}: {field}: {detail}")


class _Base:
    def __init__(self, url: str, token: str | None, timeout: float, retries: int, backoff: float, binary: bool):
        if not url.startswith(("http://", "https://")):
            raise ValueError(f"url: expected an http(s) URL such as {DEFAULT_URL}, got {url!r}")
        if retries < 0 or backoff < 0:
            raise ValueError(f"retries, backoff: expected non-negative numbers, got {retries!r}, {backoff!r}")
        self.url, self.retries, self.backoff, self.binary = url.rstrip("/"), retries, backoff, binary
        self.headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.timeout = timeout

    def _request(self, scene_ids, trajectories, reward, weights, advantage) -> tuple[bytes, dict]:
        plans = np.asarray(trajectories, dtype=np.float64)
        fields = {"scene_ids": list(scene_ids), "reward": reward, "advantage": advantage}
        if weights is not None:
            fields["weights"] = {str(k): float(v) for k, v in weights.items()}
        if self.binary:
            body = msgpack.packb(fields | {"trajectories": encode_array(plans)})
            return body, {"Content-Type": MSGPACK, "Accept": MSGPACK}
        if np.isfinite(plans).all() and all(math.isfinite(w) for w in fields.get("weights", {}).values()):
            # orjson writes the array itself: json.dumps of plans.tolist() costs ~9 ms at B = 8, G = 64, orjson ~0.3 ms.
            body = orjson.dumps(fields | {"trajectories": np.ascontiguousarray(plans)}, option=orjson.OPT_SERIALIZE_NUMPY)
        else:  # json's NaN / Infinity tokens (orjson would write null), which the server refuses as non-finite
            body = json.dumps(fields | {"trajectories": plans.tolist()}).encode()
        return body, {"Content-Type": JSON}

    def _delay(self, attempt: int, response: httpx.Response | None) -> float:
        after = response.headers.get("retry-after", "") if response is not None else ""
        base = self.backoff * 2**attempt
        return min(max(base, float(after)) if after.replace(".", "", 1).isdigit() else base, 30.0)

    def _result(self, response: httpx.Response, path: str) -> RewardResult | dict:
        if response.status_code >= 400:
            raise _error(response, self.url + path)
        if response.headers.get("content-type", "").startswith(MSGPACK):
            body = msgpack.unpackb(response.content)
        else:
            body = orjson.loads(response.content)
        return result_from_body(body) if path == "/v1/rewards" else body


def _error(response: httpx.Response, url: str) -> RewardServiceError:
    try:
        body = response.json()
        return RewardServiceError(response.status_code, str(body.get("field", "")), str(body.get("detail", body)), url)
    except (ValueError, AttributeError):
        return RewardServiceError(response.status_code, "", response.text[:200], url)


class RewardClient(_Base):
    """A synchronous client. ``with RewardClient(url, token=...) as c: c.rewards(ids, plans)``."""

    def __init__(
        self,
        url: str = DEFAULT_URL,
        token: str | None = None,
        timeout: float = 120.0,
        retries: int = 5,
        backoff: float = 0.2,
        binary: bool = True,
    ):
        super().__init__(url, token, timeout, retries, backoff, binary)
        self.http = httpx.Client(base_url=self.url, headers=self.headers, timeout=timeout)

    def rewards(
        self,
        scene_ids: Sequence[str],
        trajectories: np.ndarray,
        reward: str = "pdms",
        weights: Mapping[str, float] | None = None,
        advantage: str = "mean",
    ) -> RewardResult:
        """Rewards of ``trajectories`` ``(B, G, 8, 3)`` (rear axle, each scene's ego frame at t0) on ``scene_ids`` (B)."""
        body, headers = self._request(scene_ids, trajectories, reward, weights, advantage)
        return self._post("/v1/rewards", body, headers)

    def get_reward(self, query: Sequence[str], labels: Sequence[str], prompts: Sequence[str] | None = None, **params) -> dict:
        """``POST /get_reward`` (OpenRLHF's shapes); ``params`` go in the query string (``reward``, ``weights``)."""
        payload = {"query": list(query), "labels": list(labels)} | ({"prompts": list(prompts)} if prompts is not None else {})
        return self._post("/get_reward", json.dumps(payload).encode(), {"Content-Type": JSON}, params)

    def scene_ids(self) -> list[str]:
        out: list[str] = []
        while True:
            page = self._get("/v1/scenes", {"offset": len(out), "limit": 100_000})
            out += page["scene_ids"]
            if len(out) >= page["total"] or not page["scene_ids"]:
                return out

    def health(self) -> dict:
        return self.http.get("/health").json()

    def _get(self, path: str, params: dict) -> dict:
        return self._send(lambda: self.http.get(path, params=params), path)

    def _post(self, path: str, body: bytes, headers: dict, params: dict | None = None):
        return self._send(lambda: self.http.post(path, content=body, headers=headers, params=params), path)

    def _send(self, call, path: str):
        for attempt in range(self.retries + 1):
            try:
                response = call()
            except (httpx.ConnectError, httpx.RemoteProtocolError, httpx.ReadError) as e:
                if attempt == self.retries:
                    raise RewardServiceError(0, "connection", f"{type(e).__name__}: {e}", self.url + path) from None
                time.sleep(self._delay(attempt, None))
                continue
            if response.status_code not in RETRY_STATUS or attempt == self.retries:
                return self._result(response, path)
            time.sleep(self._delay(attempt, response))

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> RewardClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class AsyncRewardClient(_Base):
    """The asyncio twin of :class:`RewardClient`: ``await client.rewards(...)``; ``async with`` closes it."""

    def __init__(
        self,
        url: str = DEFAULT_URL,
        token: str | None = None,
        timeout: float = 120.0,
        retries: int = 5,
        backoff: float = 0.2,
        binary: bool = True,
        max_connections: int = 64,
    ):
        super().__init__(url, token, timeout, retries, backoff, binary)
        limits = httpx.Limits(max_connections=max_connections, max_keepalive_connections=max_connections)
        self.http = httpx.AsyncClient(base_url=self.url, headers=self.headers, timeout=timeout, limits=limits)

    async def rewards(
        self,
        scene_ids: Sequence[str],
        trajectories: np.ndarray,
        reward: str = "pdms",
        weights: Mapping[str, float] | None = None,
        advantage: str = "mean",
    ) -> RewardResult:
        body, headers = self._request(scene_ids, trajectories, reward, weights, advantage)
        return await self._post("/v1/rewards", body, headers)

    async def get_reward(
        self, query: Sequence[str], labels: Sequence[str], prompts: Sequence[str] | None = None, **params
    ) -> dict:
        payload = {"query": list(query), "labels": list(labels)} | ({"prompts": list(prompts)} if prompts is not None else {})
        return await self._post("/get_reward", json.dumps(payload).encode(), {"Content-Type": JSON}, params)

    async def _post(self, path: str, body: bytes, headers: dict, params: dict | None = None):
        for attempt in range(self.retries + 1):
            try:
                response = await self.http.post(path, content=body, headers=headers, params=params)
            except (httpx.ConnectError, httpx.RemoteProtocolError, httpx.ReadError) as e:
                if attempt == self.retries:
                    raise RewardServiceError(0, "connection", f"{type(e).__name__}: {e}", self.url + path) from None
                await asyncio.sleep(self._delay(attempt, None))
                continue
            if response.status_code not in RETRY_STATUS or attempt == self.retries:
                return self._result(response, path)
            await asyncio.sleep(self._delay(attempt, response))

    async def aclose(self) -> None:
        await self.http.aclose()

    async def __aenter__(self) -> AsyncRewardClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.aclose()


__all__ = ["DEFAULT_URL", "AsyncRewardClient", "RewardClient", "RewardServiceError"]
