"""Remote: sends each Observation as JSON to an HTTP endpoint and reads back a Trajectory.

For planners that run in another process or on another machine. The endpoint receives
``POST`` JSON (``simbench.scene.observation_json``; ``{"reset": {...}}`` at episode start) and answers
``{"poses": [[x, y, heading], ...], "interval": 0.5}``. Configure with ``SIMBENCH_REMOTE_URL`` (or
``url=``) and ``SIMBENCH_REMOTE_TIMEOUT`` seconds (default 10).
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.request
from dataclasses import asdict

from simbench import Observation, ScenarioInfo, Trajectory, observation_to_json, trajectory_from_json


class RemotePolicyError(RuntimeError):
    pass


class RemotePolicy:
    name = "remote"
    version = "1"

    def __init__(self, url: str | None = None, timeout: float | None = None, raster: bool = False):
        self.url = url or os.environ.get("SIMBENCH_REMOTE_URL", "")
        if not self.url.startswith(("http://", "https://")):
            raise ValueError(f"remote policy: expected an http(s) URL in url= or SIMBENCH_REMOTE_URL, got {self.url!r}")
        self.timeout = float(timeout if timeout is not None else os.environ.get("SIMBENCH_REMOTE_TIMEOUT", 10.0))
        self.raster = raster

    def _post(self, payload: dict) -> dict:
        request = urllib.request.Request(
            self.url, data=json.dumps(payload).encode(), headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as response:
                body = response.read()
        except urllib.error.HTTPError as e:
            raise RemotePolicyError(f"remote policy {self.url}: HTTP {e.code} {e.reason}: {e.read()[:200]!r}") from None
        except (urllib.error.URLError, TimeoutError, OSError) as e:
            reason = getattr(e, "reason", e)
            raise RemotePolicyError(f"remote policy {self.url}: no answer within {self.timeout:g} s ({reason})") from None
        try:
            return json.loads(body)
        except json.JSONDecodeError:
            raise RemotePolicyError(f"remote policy {self.url}: the answer is not JSON: {body[:120]!r}") from None

    def reset(self, scenario: ScenarioInfo) -> None:
        self._post({"reset": asdict(scenario)})

    def plan(self, observation: Observation) -> Trajectory:
        answer = self._post({"observation": observation_to_json(observation, self.raster)})
        try:
            return trajectory_from_json(answer, f"remote policy {self.url}")
        except ValueError as e:
            raise RemotePolicyError(str(e)) from None
