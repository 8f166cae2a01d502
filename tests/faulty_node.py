"""A node run by the project's node runner whose callback fails on request: on /faulty/in, the
text "boom" raises inside the callback; any other text is echoed on /faulty/out."""

import sys

from rclpy.node import Node
from std_msgs.msg import String

from osf_common.nodes.runner import run_node


class Faulty(Node):
    def __init__(self):
        super().__init__("faulty")
        if "--bad-start" in sys.argv:
            raise ValueError("bad parameter on purpose")
        self.out = self.create_publisher(String, "/faulty/out", 10)
        self.create_subscription(String, "/faulty/in", self._on_text, 10)

    def _on_text(self, msg: String) -> None:
        if msg.data == "boom":
            raise RuntimeError("boom inside the callback")
        self.out.publish(String(data=msg.data))


if __name__ == "__main__":
    run_node("faulty", Faulty)
