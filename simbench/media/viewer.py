"""``simbench replay``: find a run's recordings and open them in the rerun viewer (native or web)."""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

from simbench.report.folder import load_results_folder

WEB_VIEWER_PORT = 9090
GRPC_PORT = 9876


@dataclass(frozen=True, slots=True)
class ViewerCommand:
    argv: tuple[str, ...]
    url: str | None = None  # the web viewer's address, for --web

    def shell(self) -> str:
        return shlex.join(self.argv)


def find_replays(run_dir: Path, scenario: str | None = None) -> list[Path]:
    """The run's ``.rrd`` files, as its records name them: the one of ``scenario``, or all of them, lowest score first."""
    run = load_results_folder(Path(run_dir))
    recorded = [r for r in run.scenes if r.get("replay") and (run.path / r["replay"]).is_file()]
    if scenario is not None:
        found = [r for r in recorded if r[run.key] == scenario]
        if not found:
            names = sorted(str(r[run.key]) for r in recorded)
            hint = (
                f"recorded: {', '.join(names)}"
                if names
                else "the run recorded none (simbench run --record all records every scenario)"
            )
            raise FileNotFoundError(f"{run.path}: no replay of {scenario!r}; {hint}")
        return [run.path / found[0]["replay"]]
    if not recorded:
        raise FileNotFoundError(
            f"{run.path}: no replays (the run's --record was none, or nothing failed; rerun with --record all)"
        )
    recorded.sort(key=lambda r: (run.score(r) if run.score(r) is not None else -1.0, str(r[run.key])))
    return [run.path / r["replay"] for r in recorded]


def rerun_binary() -> str:
    """The rerun CLI binary shipped in the rerun-sdk wheel (the ``rerun`` script is a wrapper that outlives a kill)."""
    try:  # deliberately lazy: the viewer's binary package is looked up only to open a replay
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


def viewer_command(
    files: list[Path], web: bool = False, port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT
) -> ViewerCommand:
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
    """Run the viewer in the foreground; Ctrl-C (SIGINT) stops it and everything it started, also where this process
    began with SIGINT ignored (started by a parent that ignores it, such as a background job or a pool worker:
    Python then installs no KeyboardInterrupt handler, and the viewer could not be stopped but by a kill)."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    process = subprocess.Popen(command.argv, start_new_session=True)
    try:
        return process.wait()
    except KeyboardInterrupt:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=10)
        return 130


__all__ = ["ViewerCommand", "find_replays", "has_display", "rerun_binary", "run_viewer", "viewer_command"]
