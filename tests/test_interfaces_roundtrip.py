"""Every own message, service and action crosses a process boundary intact."""

from pathlib import Path

import pytest
from rclpy.action import ActionClient
from rclpy.qos import QoSDurabilityPolicy, QoSProfile

from osf_interfaces.action import PushToGoal

import ros_samples as samples
from ros_harness import (
    NodeProcess,
    action_result,
    call_service,
    message_differences,
    python_script,
    send_goal,
    spin_until,
    wait_for_message,
)

PEER = Path(__file__).with_name("sample_peer.py")


@pytest.fixture
def peer_node(ros_context):
    """A node in this process, and the sample peer running in another on the same domain."""
    context, domain_id = ros_context
    import rclpy

    node = rclpy.create_node("roundtrip_test", context=context)
    with NodeProcess(python_script(PEER), domain_id) as peer:
        try:
            yield node
        finally:
            node.destroy_node()
            if peer.proc.poll() is not None:
                pytest.fail(f"sample peer died:\n{peer.output()}")


def test_every_message_type_arrives_field_by_field(peer_node):
    for topic, make in samples.MESSAGES.items():
        received = wait_for_message(peer_node, samples.MESSAGE_TYPES[topic], topic, timeout=30)
        assert message_differences(make(), received) == [], topic


def test_every_service_round_trips(peer_node):
    for name, (srv_type, make_request, make_response) in samples.SERVICES.items():
        client = peer_node.create_client(srv_type, name)
        answer = call_service(peer_node, client, make_request())
        assert message_differences(make_response(), answer) == [], name


def test_action_goal_feedback_result_round_trip(peer_node):
    client = ActionClient(peer_node, PushToGoal, samples.ACTION_NAME)
    feedback = []
    handle = send_goal(peer_node, client, samples.push_goal(),
                       feedback_callback=lambda fb: feedback.append(fb.feedback))
    assert handle.accepted
    result = action_result(peer_node, handle, 30)
    assert message_differences(samples.push_result(), result.result) == []
    assert [message_differences(samples.push_feedback(i + 1), fb) for i, fb in
            enumerate(feedback)] == [[]] * samples.FEEDBACK_STEPS


def test_transient_local_reaches_a_late_subscriber(peer_node):
    """The calibration is latched: a node that subscribes after another process sent it (once,
    before its services came up) still gets it."""
    name, (srv_type, _, _) = next(iter(samples.SERVICES.items()))
    client = peer_node.create_client(srv_type, name)
    spin_until(peer_node, client.service_is_ready, 30.0, "the sample peer's services")
    received = wait_for_message(peer_node, samples.MESSAGE_TYPES[samples.LATCHED_TOPIC],
                                samples.LATCHED_TOPIC, qos=QoSProfile(
                                    depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL))
    assert message_differences(samples.calibration(), received) == []
