"""Service calls and action goals that survive a lost reply.

A DDS service reply is dropped when the server's reply writer has not yet matched the client's
reply reader, although the request got through: rmw_fastrtps waits only 100 ms for that match
(ros2/rmw_fastrtps#390, #467), and on a loaded machine discovery takes longer. The client then
waits forever. Actions are services underneath (goal, cancel, result), so the same holds for
goal acceptance and results. Each helper here asks again after ``attempt`` seconds without an
answer, until ``timeout``.
"""

from __future__ import annotations

import time
import uuid

import rclpy
from rclpy.action.client import ActionClient, ClientGoalHandle
from rclpy.executors import Executor
from rclpy.node import Node
from unique_identifier_msgs.msg import UUID


class NoReply(TimeoutError):
    """No answer came in time, although the request was sent again."""


def _wait(node: Node, future, seconds: float, executor: Executor | None) -> bool:
    rclpy.spin_until_future_complete(node, future, executor=executor,
                                     timeout_sec=max(0.01, seconds))
    return future.done()


def _attempts(timeout: float, attempt: float):
    """The time each try may take, until ``timeout`` is spent."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        yield min(attempt, left)


def call_service(node: Node, client, request, *, timeout: float = 30.0, attempt: float = 5.0,
                 executor: Executor | None = None):
    """The answer to ``request``, sent again while none comes. Only for requests that may run
    twice with the same effect (a reset to a seed, a query)."""
    for seconds in _attempts(timeout, attempt):
        future = client.call_async(request)
        if _wait(node, future, seconds, executor):
            return future.result()
        client.remove_pending_request(future)
    raise NoReply(f"no answer from {client.srv_name} within {timeout:.0f} s")


def send_goal(node: Node, client: ActionClient, goal, *, feedback_callback=None,
              timeout: float = 30.0, attempt: float = 5.0,
              executor: Executor | None = None) -> ClientGoalHandle:
    """The server's handle of ``goal`` once it answered (accepted or rejected).

    A goal whose answer did not come is cancelled by its id before the goal is sent again
    under a new one, so a server that got it but whose answer was lost does not run it too."""
    for seconds in _attempts(timeout, attempt):
        goal_id = UUID(uuid=list(uuid.uuid4().bytes))
        future = client.send_goal_async(goal, feedback_callback=feedback_callback,
                                        goal_uuid=goal_id)
        if _wait(node, future, seconds, executor):
            return future.result()
        future.cancel()   # forgets the pending request
        ClientGoalHandle(client, goal_id, None).cancel_goal_async()
    raise NoReply(f"the action server did not answer the goal within {timeout:.0f} s")


def action_result(node: Node, handle: ClientGoalHandle, *, timeout: float = 60.0,
                  attempt: float = 5.0, executor: Executor | None = None):
    """The result of an accepted goal (the response, with ``.status`` and ``.result``), asked
    again while none comes; asking twice for a result is harmless."""
    for seconds in _attempts(timeout, attempt):
        future = handle.get_result_async()
        if _wait(node, future, seconds, executor):
            return future.result()
    raise NoReply(f"the action server did not give the result within {timeout:.0f} s")
