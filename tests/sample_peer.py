"""The other process of the interface round-trip tests.

Publishes every sample message, serves every sample service (answering the sample response when
the request arrived intact, or naming the first differing field), and serves the sample action
(checks the goal, sends FEEDBACK_STEPS feedbacks, returns the sample result). Before any of that
it publishes the sample calibration once, latched (transient local), for a late subscriber.
"""

import time

import rclpy
from rclpy.action import ActionServer
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile

from osf_interfaces.action import PushToGoal

import ros_samples as samples
from ros_harness import message_differences


class SamplePeer(Node):
    def __init__(self):
        super().__init__("sample_peer")
        # Sent once, before the services exist: whoever sees a service ready subscribes late.
        self._latched = self.create_publisher(
            samples.MESSAGE_TYPES[samples.LATCHED_TOPIC], samples.LATCHED_TOPIC,
            QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL))
        self._latched.publish(samples.calibration())
        self._pubs = [(self.create_publisher(samples.MESSAGE_TYPES[t], t, 10), make)
                      for t, make in samples.MESSAGES.items()]
        self.create_timer(0.2, self._publish)
        for name, (srv_type, make_request, make_response) in samples.SERVICES.items():
            self.create_service(srv_type, name, self._answer(make_request, make_response))
        self._action = ActionServer(self, PushToGoal, samples.ACTION_NAME, self._execute)

    def _publish(self):
        for pub, make in self._pubs:
            pub.publish(make())

    def _answer(self, make_request, make_response):
        def callback(request, response):
            diffs = message_differences(make_request(), request)
            out = make_response()
            if diffs:
                out.success, out.message = False, "request differs: " + "; ".join(diffs)
            return out
        return callback

    def _execute(self, goal_handle):
        diffs = message_differences(samples.push_goal(), goal_handle.request)
        if diffs:
            goal_handle.abort()
            return PushToGoal.Result(success=False, message="goal differs: " + "; ".join(diffs))
        for step in range(1, samples.FEEDBACK_STEPS + 1):
            goal_handle.publish_feedback(samples.push_feedback(step))
            time.sleep(0.1)
        goal_handle.succeed()
        return samples.push_result()


def main():
    rclpy.init()
    node = SamplePeer()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
