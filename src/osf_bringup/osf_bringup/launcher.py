"""Run a graph file's nodes as processes, as ``ros2 launch`` would: each node's output goes to
``<logs>/<node>.log`` (and, prefixed with its name, to the terminal when asked), a node marked
``respawn`` is restarted when it ends, and the end of a required node stops the whole graph
with its name and log. Ctrl-C stops every node with one SIGINT each (they run in their own
sessions, so the terminal's SIGINT does not reach them twice), then SIGKILL after a timeout;
SIGTERM and SIGHUP stop the graph the same way. A runner killed outright (SIGKILL) cannot: its
nodes notice they lost their parent (``osf_common.nodes.runner.watch_parent``) and stop.

Console script ``run_graph GRAPH.yaml [node.parameter:=value ...]``.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from osf_bringup.graph import GraphError, GraphFile, NodeSpec, parse_overrides
from osf_common.nodes.runner import PARENT_ENV
from osf_common.share import installed_file


def executable(package: str, name: str) -> str:
    """<prefix>/lib/<package>/<name> on AMENT_PREFIX_PATH, where colcon installs nodes."""
    for root in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(root) / "lib" / package / name
        if root and candidate.exists():
            return str(candidate)
    raise FileNotFoundError(f"{package}/{name} is not installed (source tools/env.sh)")


class GraphStopped(RuntimeError):
    """A required node ended: the text names it, its exit code and its log."""


@dataclass
class _Running:
    spec: NodeSpec
    proc: subprocess.Popen
    reader: threading.Thread
    starts: int


class Launcher:
    def __init__(self, graph: GraphFile, logs: str | Path, env: dict[str, str] | None = None,
                 echo: bool = False):
        self.graph, self.logs, self.echo = graph, Path(logs), echo
        self.env = {**os.environ, **graph.env, **(env or {})}
        # Transports sized for the cameras' frames, unless the caller chose a profile.
        self.env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                            installed_file("osf_common", "config/fastdds.xml"))
        self.logs.mkdir(parents=True, exist_ok=True)
        self.running: dict[str, _Running] = {}
        self._restart_at: dict[str, float] = {}
        self._print = threading.Lock()

    def log_path(self, name: str) -> Path:
        return self.logs / f"{name}.log"

    # --- processes ---------------------------------------------------------------------------
    def start(self) -> Launcher:
        if self.running:
            raise RuntimeError("this graph is already running")
        try:
            for spec in self.graph.nodes:
                self._start(spec, starts=1)
        except BaseException:
            self.stop()
            raise
        return self

    def _start(self, spec: NodeSpec, starts: int) -> None:
        command = [executable(spec.package, spec.executable), *spec.arguments()]
        path = self.log_path(spec.name)
        # The node writes its log file itself, so its last words are kept even when this
        # runner is killed; the terminal gets a copy, read back from the file.
        with open(path, "a" if starts > 1 else "w") as log:
            if starts > 1:
                log.write(f"--- restart {starts - 1} ---\n")
                log.flush()
            offset = log.tell()
            proc = subprocess.Popen(command, env={**self.env, PARENT_ENV: str(os.getpid())},
                                    stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        reader = threading.Thread(target=self._echo, args=(spec.name, proc, path, offset),
                                  daemon=True)
        reader.start()
        self.running[spec.name] = _Running(spec, proc, reader, starts)

    def _echo(self, name: str, proc: subprocess.Popen, path: Path, offset: int) -> None:
        """Until the node ends, copy its new log lines to the terminal, prefixed."""
        if not self.echo:
            return
        with open(path) as log:
            log.seek(offset)
            partial = ""
            while True:
                ended = proc.poll() is not None
                chunk = log.read()
                lines = (partial + chunk).split("\n")
                partial = lines.pop()
                with self._print:
                    for line in lines:
                        sys.stdout.write(f"[{name}] {line}\n")
                    sys.stdout.flush()
                if ended:
                    if partial:
                        with self._print:
                            sys.stdout.write(f"[{name}] {partial}\n")
                    return
                time.sleep(0.1)

    def pid(self, name: str) -> int:
        return self.running[name].proc.pid

    def dead(self) -> list[str]:
        """Nodes whose process has ended (and is not yet restarted)."""
        return [n for n, r in self.running.items() if r.proc.poll() is not None]

    def poll(self) -> list[str]:
        """Restart ended ``respawn`` nodes (after their delay); raise ``GraphStopped`` when a
        required one ended. Returns what happened, as lines for the user."""
        events, now = [], time.monotonic()
        for name in self.dead():
            run = self.running[name]
            code = run.proc.returncode
            if run.spec.respawn:
                due = self._restart_at.get(name)
                if due is None:
                    self._restart_at[name] = now + run.spec.respawn_delay
                    events.append(f"{name} ended (exit code {code}); restarting in "
                                  f"{run.spec.respawn_delay:.1f} s (log {self.log_path(name)})")
                elif now >= due:
                    del self._restart_at[name]
                    run.reader.join(timeout=5)
                    self._start(run.spec, run.starts + 1)
                    events.append(f"{name} restarted")
            elif run.spec.required:
                raise GraphStopped(f"required node {name} ended with exit code {code}; its "
                                   f"log: {self.log_path(name)}")
        return events

    def stop(self, timeout: float = 30.0) -> dict[str, int]:
        """SIGINT to every node, SIGKILL to those still running after ``timeout``; their exit
        codes."""
        self._restart_at.clear()
        for run in self.running.values():
            if run.proc.poll() is None:
                run.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for run in self.running.values():
            try:
                run.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                run.proc.kill()
                run.proc.wait()
        for run in self.running.values():
            run.reader.join(timeout=5)
        return {n: r.proc.returncode for n, r in self.running.items()}

    def __enter__(self) -> Launcher:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("graph", help="graph file (YAML), e.g. share/osf_bringup/graphs/*.yaml")
    p.add_argument("overrides", nargs="*", help="node.parameter:=value, after the file's")
    p.add_argument("--logs", default="graph_logs", help="folder for the nodes' logs")
    p.add_argument("--quiet", action="store_true", help="logs only, nothing on the terminal")
    args = p.parse_args(argv)

    def interrupt(signum, frame):
        raise KeyboardInterrupt
    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        return _run(args)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run(args) -> int:
    try:
        graph = GraphFile.load(args.graph, parse_overrides(args.overrides))
        launcher = Launcher(graph, args.logs, echo=not args.quiet).start()
    except (GraphError, FileNotFoundError) as err:
        print(f"run_graph: {err}", file=sys.stderr)
        return 2
    print(f"run_graph: {', '.join(n.name for n in graph.nodes)} running; logs in "
          f"{launcher.logs}/ (Ctrl-C stops the graph)", flush=True)
    status = 0
    try:
        while True:
            for event in launcher.poll():
                print(f"run_graph: {event}", flush=True)
            time.sleep(0.2)
    except GraphStopped as err:
        print(f"run_graph: {err}; stopping the graph", file=sys.stderr, flush=True)
        status = 1
    except KeyboardInterrupt:
        print("run_graph: stopping the graph", flush=True)
    finally:
        codes = launcher.stop()
    print("run_graph: stopped (" + ", ".join(f"{n} {c}" for n, c in codes.items()) + ")")
    return status


if __name__ == "__main__":
    sys.exit(main())
