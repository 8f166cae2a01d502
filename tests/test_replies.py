"""A lost service or goal reply is asked for again; a goal whose answer was lost is cancelled."""

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Future

from osf_common.nodes import replies


class LosingClient:
    """Stands in for a client whose first ``lose`` replies DDS dropped."""

    srv_name = "/lossy"

    def __init__(self, lose: int):
        self.lose = lose
        self.sent, self.cancelled, self.forgotten = [], [], []

    def _reply(self, answer):
        future = Future()
        if len(self.sent) > self.lose:
            future.set_result(answer)
        return future

    def call_async(self, request):
        self.sent.append(request)
        return self._reply(f"answer {len(self.sent)}")

    def remove_pending_request(self, future):
        self.forgotten.append(future)

    def send_goal_async(self, goal, feedback_callback=None, goal_uuid=None):
        self.sent.append(bytes(goal_uuid.uuid))
        return self._reply(f"handle {len(self.sent)}")

    def _cancel_goal_async(self, handle):
        self.cancelled.append(bytes(handle.goal_id.uuid))
        return Future()


@pytest.fixture
def node(ros_context):
    context, _ = ros_context
    node = rclpy.create_node("replies_test", context=context)
    yield node
    node.destroy_node()


def test_a_service_call_is_sent_again_while_its_answer_is_lost(node):
    client = LosingClient(lose=2)
    answer = replies.call_service(node, client, "reset", timeout=5, attempt=0.2,
                                  executor=SingleThreadedExecutor(context=node.context))
    assert answer == "answer 3"
    assert client.sent == ["reset"] * 3 and len(client.forgotten) == 2


def test_a_goal_without_an_answer_is_cancelled_by_its_id_and_sent_under_a_new_one(node):
    client = LosingClient(lose=1)
    handle = replies.send_goal(node, client, "goal", timeout=5, attempt=0.2,
                               executor=SingleThreadedExecutor(context=node.context))
    assert handle == "handle 2"
    first, second = client.sent
    assert first != second and client.cancelled == [first]


def test_no_answer_at_all_is_a_clear_error(node):
    client = LosingClient(lose=100)
    with pytest.raises(replies.NoReply, match="/lossy within 1 s"):
        replies.call_service(node, client, "reset", timeout=1, attempt=0.3,
                             executor=SingleThreadedExecutor(context=node.context))
