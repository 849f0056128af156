"""``simbench replay``: find a run's recordings and open them in the rerun viewer (native or web)."""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from simbench.episode_media import file_stem
from simbench.results import read_records, sub_scores

WEB_VIEWER_PORT = 9090
GRPC_PORT = 9876


@dataclass(frozen=True, slots=True)
class ViewerCommand:
    argv: tuple[str, ...]
    url: str | None = None  # the web viewer's address, for --web

    def shell(self) -> str:
        return shlex.join(self.argv)


def find_replays(run_dir: Path, scenario: str | None = None) -> list[Path]:
    """The run's ``.rrd`` files: the one of ``scenario``, or all of them, lowest score first."""
    run_dir = Path(run_dir)
    folder = run_dir / "replays"
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run folder")
    if scenario is not None:
        path = folder / f"{file_stem(scenario)}.rrd"
        if not path.exists():
            recorded = sorted(p.stem for p in folder.glob("*.rrd"))
            hint = f"recorded: {', '.join(recorded)}" if recorded else "the run recorded none (simbench run --record all records every scenario)"
            raise FileNotFoundError(f"{path}: no replay of {scenario!r} in {run_dir}; {hint}")
        return [path]
    files = sorted(folder.glob("*.rrd"))
    if not files:
        raise FileNotFoundError(f"{folder}: no replays (the run's --record was none, or nothing failed; rerun with --record all)")
    key = "scene_id" if any("scene_id" in r for r in read_records(run_dir / "results.jsonl")) else "scenario_id"
    score = {file_stem(r[key]): sub_scores(r).get("epdms", r.get("score", 1.0)) for r in read_records(run_dir / "results.jsonl", key)}
    return sorted(files, key=lambda p: (score.get(p.stem, 1.0), p.name))


def rerun_binary() -> str:
    """The rerun CLI binary shipped in the rerun-sdk wheel (the ``rerun`` script is a wrapper that outlives a kill)."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).parent / "rerun"
        if binary.exists():
            return str(binary)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the rerun viewer is not installed: pip install rerun-sdk==0.41.0")
    return found


def viewer_command(files: list[Path], web: bool = False, port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT) -> ViewerCommand:
    """The native viewer on ``files``, or (``web``) the web viewer on localhost:``port`` fed by a gRPC server on ``grpc_port``."""
    binary = rerun_binary()
    paths = [str(f) for f in files]
    if not web:
        return ViewerCommand((binary, *paths))
    argv = (binary, "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(port), "--port", str(grpc_port), *paths)
    return ViewerCommand(argv, f"http://127.0.0.1:{port}")


def has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run_viewer(command: ViewerCommand) -> int:
    """Run the viewer in the foreground; Ctrl-C stops it and everything it started."""
    process = subprocess.Popen(command.argv, start_new_session=True)
    try:
        return process.wait()
    except KeyboardInterrupt:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=10)
        return 130


__all__ = ["ViewerCommand", "find_replays", "has_display", "rerun_binary", "run_viewer", "viewer_command"]
