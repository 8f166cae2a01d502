"""Nodes as processes (there is no ``ros2 launch`` on PyPI): find an installed executable the way
``ros2 run`` does, start each with its log file, and stop them all with SIGINT, then SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path


def executable(package: str, name: str) -> str:
    """<prefix>/lib/<package>/<name> on AMENT_PREFIX_PATH, where colcon installs nodes."""
    for root in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(root) / "lib" / package / name
        if root and candidate.exists():
            return str(candidate)
    raise FileNotFoundError(f"{package}/{name} is not installed (source tools/env.sh)")


class NodeProcesses:
    """Named node processes, each writing stdout and stderr to ``<logs>/<name>.log``."""

    def __init__(self, commands: dict[str, list[str]], logs: Path, env: dict[str, str]):
        self.logs = Path(logs)
        self.logs.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        try:
            for name, command in commands.items():
                with open(self.logs / f"{name}.log", "w") as log:
                    self.procs[name] = subprocess.Popen(command, env=env, stdout=log,
                                                        stderr=subprocess.STDOUT)
        except BaseException:
            self.stop()
            raise

    def dead(self) -> list[str]:
        """Names of the nodes whose process has ended."""
        return [name for name, p in self.procs.items() if p.poll() is not None]

    def stop(self, timeout: float = 10.0) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def __enter__(self) -> NodeProcesses:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
