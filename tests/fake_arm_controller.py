"""A stand-in for the vx300s's ros2_control: joint_trajectory_controller semantics in front of
the simulated arm (osf_sim_bridge.sim_arm) in real time, publishing joint states.

Run: fake_arm_controller.py [--robot vx300s] [--rate 100] [--start q1 ... q6] [--drop-states]
(--drop-states stops publishing joint states after 3 s, to test the driver's watchdog on them).
"""

import argparse
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from osf_interfaces import conversions as conv
from osf_sim_bridge.arm_in_loop import SimulatedArm
from osf_viperx.joint_trajectory import TrajectoryError
from osf_viperx.vx300s import JOINT_NAMES, SLEEP_POSE, load_mount

from ros_harness import REPO


class FakeArmController(Node):
    def __init__(self, robot: str, rate: float, start, drop_after: float | None):
        super().__init__("fake_arm_controller")
        self.sim = SimulatedArm(load_mount(REPO / "calib" / "vx300s_mount.yaml"), q0=start)
        self.t0 = time.monotonic()
        self.drop_after = drop_after
        self.pub = self.create_publisher(JointState, f"/{robot}/joint_states", 10)
        self.create_subscription(JointTrajectory, f"/{robot}/arm_controller/joint_trajectory",
                                 self._on_trajectory, 10)
        self.create_timer(1.0 / rate, self._on_tick)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        self._catch_up()  # the simulated clock at the moment of receipt, for a stamped one
        try:
            self.sim.world.send_arm_trajectory(
                *conv.joint_trajectory_to_arrays(msg),
                started_ago=conv.stamp_age(msg.header, self.get_clock().now().to_msg()))
        except (conv.ConversionError, TrajectoryError) as err:
            self.get_logger().warning(f"trajectory refused: {err}")

    def _catch_up(self) -> None:
        now = time.monotonic() - self.t0
        while self.sim.time < now:
            self.sim.step()

    def _on_tick(self) -> None:
        self._catch_up()
        now = self.sim.time
        if self.drop_after is not None and now > self.drop_after:
            return
        self.pub.publish(conv.arrays_to_joint_state(JOINT_NAMES, *self.sim.joint_state(),
                                                    self.get_clock().now().to_msg()))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--robot", default="vx300s")
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--start", type=float, nargs=6, default=list(SLEEP_POSE))
    parser.add_argument("--drop-states", action="store_true")
    args = parser.parse_args()
    rclpy.init()
    node = None
    try:
        node = FakeArmController(args.robot, args.rate, np.array(args.start),
                                 3.0 if args.drop_states else None)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.sim.close()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
