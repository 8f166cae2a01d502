"""What an operator does with the arm's driver before an episode, from any client node."""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.executors import Executor
from rclpy.node import Node
from std_srvs.srv import Trigger

from osf_common.nodes import replies


def ready_arm(node: Node, settle: Callable[[float], None], timeout: float = 120.0,
              executor: Executor | None = None) -> None:
    """Resume ``viperx_driver`` until it answers that the arm is ready; ``settle(s)`` spins the
    node meanwhile. The driver halts on a late joint state (a world's reset can be one) and
    then refuses every command until resumed, and at start it is ready only once its start-up
    move has ended: a world reset before then places objects in the path of the arm's links.
    Resume is a no-op on a ready arm. ``executor``: for a node outside the default context."""
    client = node.create_client(Trigger, "/viperx_driver/resume")
    deadline = time.monotonic() + timeout
    message = "no answer"
    try:
        while time.monotonic() < deadline:
            try:
                answer = replies.call_service(node, client, Trigger.Request(), timeout=5,
                                              attempt=2, executor=executor)
                message = answer.message
                if answer.success and message.endswith("is ready"):
                    return
            except replies.NoReply as err:
                message = str(err)
            settle(0.5)
    finally:
        node.destroy_client(client)
    raise RuntimeError(f"the arm driver did not become ready within {timeout:.0f} s: {message}")
