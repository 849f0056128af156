"""Remote: sends each Observation as JSON to an HTTP endpoint and reads back a Trajectory.

For planners that run in another process or on another machine. The endpoint receives
``POST`` JSON (``simbench.scene.observation_json``; ``{"reset": {...}}`` at episode start) and answers
``{"poses": [[x, y, heading], ...], "interval": 0.5}``. Configure with the options ``url`` (else
``SIMBENCH_REMOTE_URL``), ``timeout`` seconds (else ``SIMBENCH_REMOTE_TIMEOUT``, else 10) and ``raster`` (send the
BEV raster too).
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.request
from dataclasses import asdict, dataclass

from simbench import Observation, ScenarioInfo, Trajectory, observation_to_json, trajectory_from_json

DEFAULT_TIMEOUT = 10.0  # [s]


class RemotePolicyError(RuntimeError):
    pass


@dataclass(frozen=True, slots=True)
class RemoteOptions:
    url: str | None = None  # the endpoint; None: $SIMBENCH_REMOTE_URL
    timeout: float | None = None  # [s] per request; None: $SIMBENCH_REMOTE_TIMEOUT, else 10
    raster: bool = False  # send the observation's BEV raster too

    def __post_init__(self) -> None:
        if self.timeout is not None and not self.timeout > 0:
            raise ValueError(f"timeout: expected a positive number of seconds, got {self.timeout}")


class RemotePolicy:
    name = "remote"
    version = "1"
    Options = RemoteOptions

    def __init__(self, options: RemoteOptions | None = None):
        self.options = options if options is not None else RemoteOptions()
        self.url = self.options.url or os.environ.get("SIMBENCH_REMOTE_URL", "")
        if not self.url.startswith(("http://", "https://")):
            raise ValueError(f"remote policy: expected an http(s) URL in the url option or SIMBENCH_REMOTE_URL, got {self.url!r}")
        timeout = self.options.timeout
        self.timeout = float(timeout if timeout is not None else os.environ.get("SIMBENCH_REMOTE_TIMEOUT", DEFAULT_TIMEOUT))
        self.raster = self.options.raster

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
