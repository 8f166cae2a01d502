"""The empty-table captures a node takes from the latched /cameras/<cam>/background topics."""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from sensor_msgs.msg import Image

from osf_interfaces import conversions as conv


def subscribe_backgrounds(node: Node, cameras, store: dict[str, np.ndarray]) -> None:
    """Keep each camera's capture in ``store`` (RGB) as it arrives; a bad one is logged."""
    latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)

    def keep(cam: str):
        def callback(msg: Image) -> None:
            try:
                store[cam] = conv.image_to_numpy(msg, "rgb8")
            except conv.ConversionError as err:
                node.get_logger().error(f"{cam}: empty-table capture refused: {err}")
                return
            node.get_logger().info(f"{cam}: empty-table capture received "
                                   f"({msg.width}x{msg.height})")
        return callback

    for cam in cameras:
        node.create_subscription(Image, f"/cameras/{cam}/background", keep(cam), latched)
