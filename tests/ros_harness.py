"""Helpers for tests that need ROS: private contexts, node subprocesses, waiting on topics.

Each test gets its own rclpy Context on its own domain id, so tests never hear each other, and
multi-process tests start real executables with that domain id in their environment (forking
after DDS threads exist can hang, so processes are always spawned fresh).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from osf_common.nodes import replies

REPO = Path(__file__).resolve().parents[1]
INSTALL = REPO / "install"

# Domain ids 1..100 are safe for DDS port ranges; start from the pid so two pytest runs on one
# machine are unlikely to share one.
_domain_ids = itertools.count(os.getpid() % 50)


def next_domain_id() -> int:
    return 1 + next(_domain_ids) % 100


@contextlib.contextmanager
def private_context(domain_id: int | None = None):
    """An initialised rclpy Context on its own domain id; always shut down on exit."""
    domain_id = next_domain_id() if domain_id is None else domain_id
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context, domain_id
    finally:
        context.try_shutdown()


def executable(package: str, name: str) -> Path:
    """A console script installed by colcon, where `ros2 run` looks for it."""
    path = INSTALL / package / "lib" / package / name
    if not path.exists():
        raise FileNotFoundError(f"{path} is not installed; run 'make setup'")
    return path


class NodeProcess:
    """Runs a command (a node executable or a python script) on a domain id; stops it on exit."""

    def __init__(self, command: list[str], domain_id: int, env: dict[str, str] | None = None):
        self.command = [str(c) for c in command]
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "PYTHONUNBUFFERED": "1",
                    **(env or {})}
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> NodeProcess:
        # A file, not a pipe: a node that logs more than a pipe holds would block on a write
        # nobody reads until it stops, and then not stop.
        self._log = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(self.command, env=self.env, stdout=self._log,
                                     stderr=subprocess.STDOUT, text=True)
        return self

    def output(self) -> str:
        """Everything the process printed; only once it has stopped."""
        assert self.proc is not None
        if self.proc.poll() is None:
            return ""
        self._log.seek(0)
        return self._log.read()

    def so_far(self) -> str:
        """What the running process has printed yet. pread, not seek: the child writes
        through the same open file, and a seek here would move where it writes."""
        assert self.proc is not None
        fd = self._log.fileno()
        return os.pread(fd, os.fstat(fd).st_size, 0).decode(errors="replace")

    def stop(self, timeout: float = 10.0) -> int:
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def __exit__(self, *exc) -> None:
        self.stop()
        # OSF_TEST_NODE_LOGS=<folder> keeps each process's output there, to see after a run
        # where a graph test spent its time.
        if folder := os.environ.get("OSF_TEST_NODE_LOGS"):
            name = f"{Path(self.command[0]).name}-{self.proc.pid}.log"
            (Path(folder) / name).write_text(self.output())


def python_script(path: Path, *args) -> list[str]:
    return [sys.executable, str(path), *map(str, args)]


def spin_until(node: Node, predicate, timeout: float, what: str) -> None:
    """Spin ``node`` until ``predicate()`` holds; fail with ``what`` after ``timeout`` seconds."""
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def _executor(node: Node) -> SingleThreadedExecutor:
    return SingleThreadedExecutor(context=node.context)


def call_service(node: Node, client, request, timeout: float = 30.0, attempt: float = 5.0):
    """The answer to ``request`` (asked again while a reply is lost: ``replies.call_service``)."""
    spin_until(node, client.service_is_ready, timeout, f"the service {client.srv_name}")
    return replies.call_service(node, client, request, timeout=timeout, attempt=attempt,
                                executor=_executor(node))


def send_goal(node: Node, client, goal, feedback_callback=None, timeout: float = 30.0):
    """The goal handle, once the server answered (``replies.send_goal``)."""
    spin_until(node, client.server_is_ready, timeout, "the action server")
    return replies.send_goal(node, client, goal, feedback_callback=feedback_callback,
                             timeout=timeout, executor=_executor(node))


def action_result(node: Node, handle, timeout: float = 60.0):
    """The result of an accepted goal (``replies.action_result``)."""
    return replies.action_result(node, handle, timeout=timeout, executor=_executor(node))


def wait_for_message(node: Node, msg_type, topic: str, timeout: float = 20.0, qos=10):
    """The first message that arrives on ``topic``."""
    received = []
    sub = node.create_subscription(msg_type, topic, received.append, qos)
    try:
        spin_until(node, lambda: received, timeout, f"a message on {topic}")
    finally:
        node.destroy_subscription(sub)
    return received[0]


def message_differences(expected, actual, path: str = "") -> list[str]:
    """Every field where two ROS messages differ, walked field by field; empty when equal."""
    if hasattr(expected, "get_fields_and_field_types"):
        if type(expected) is not type(actual):
            return [f"{path or 'message'}: type {type(actual).__name__} != "
                    f"{type(expected).__name__}"]
        out = []
        for name in expected.get_fields_and_field_types():
            out += message_differences(getattr(expected, name), getattr(actual, name),
                                       f"{path}.{name}" if path else name)
        return out
    if isinstance(expected, (list, tuple)) or hasattr(expected, "__len__") and not isinstance(
            expected, (str, bytes)):
        expected, actual = list(expected), list(actual)
        if len(expected) != len(actual):
            return [f"{path}: length {len(actual)} != {len(expected)}"]
        if expected and hasattr(expected[0], "get_fields_and_field_types"):
            out = []
            for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
                out += message_differences(e, a, f"{path}[{i}]")
            return out
    return [] if expected == actual else [f"{path}: {actual!r} != {expected!r}"]
