"""viperx_driver: /pusher/cmd_vel in, joint trajectories to the vx300s's arm_controller out.

The real-world twin of the pybullet bridge: the same /pusher/cmd_vel in and /pusher/state out
(the tip, by forward kinematics of /<robot>/joint_states), and /pusher/body: the arm's links as
capsules (visualization_msgs markers, for RViz and for camera_ingest, which keeps them out of
background masks). On the first joint state it moves the
arm slowly to the sleep pose and on to the ready pose, then takes commands; on shut-down it
parks the arm in the sleep pose and exits when the move should be done: from anywhere in the
default workspace that move takes at most 6.5 s at the default transit_speed, and the wait is
capped by ``park_timeout`` (10 s), so a stopped node exits within about that plus a second,
loaded machine or not (the wait is on the clock, not on callbacks). Bad commands are refused
with a logged reason, malformed joint states are ignored with a warning, and the node keeps
serving; ~/stop halts the arm and refuses commands until ~/resume; ~/sleep parks it. Its
state, the reason for it and every refused command go out latched on /pusher/status, so the
planner ends an episode the arm no longer executes instead of counting refused commands.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

from geometry_msgs.msg import PointStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from osf_common.nodes.parameters import declare_settings
from osf_common.nodes.runner import run_node
from osf_common.share import installed_file
from osf_interfaces import conversions as conv
from osf_interfaces.calibration_file import CalibrationFileError
from osf_interfaces.msg import PusherStatus
from osf_viperx.joint_trajectory import JointPath
from osf_viperx.pusher_driver import (
    ASLEEP,
    CommandExpired,
    CommandRefused,
    DriverConfig,
    DriverError,
    PusherDriver,
)
from osf_viperx.vx300s import JOINT_NAMES, PusherKinematics, PusherTool, load_mount


@dataclass(frozen=True)
class DriverNodeSettings:
    robot_name: str = "vx300s"
    mount_file: str = ""            # empty: the installed vx300s_mount.yaml
    trajectory_topic: str = ""      # empty: /<robot_name>/arm_controller/joint_trajectory
    joint_states_topic: str = ""    # empty: /<robot_name>/joint_states
    control_rate: float = 50.0
    start_on_launch: bool = True
    sleep_on_shutdown: bool = True
    park_timeout: float = 10.0      # s; the longest wait for the park on shut-down
    body_rate: float = 10.0         # Hz of /pusher/body (2.4 ms a message)
    stamp_trajectories: bool = True  # the controller shares this clock (see NODE_PARAMETERS)
    tool_offset: tuple[float, float, float] = PusherTool().offset

    def __post_init__(self):
        for rate in ("control_rate", "body_rate"):
            if not getattr(self, rate) > 0:
                raise ValueError(f"{rate} must be positive, got {getattr(self, rate)}")
        if not self.park_timeout >= 0:
            raise ValueError(f"park_timeout must be >= 0, got {self.park_timeout}")


NODE_PARAMETERS = {
    "robot_name": "Interbotix robot name: the namespace of its arm_controller and joint_states",
    "mount_file": "robot mount file (calib/README.md); empty = the installed vx300s_mount.yaml",
    "trajectory_topic": "empty = /<robot_name>/arm_controller/joint_trajectory",
    "joint_states_topic": "empty = /<robot_name>/joint_states",
    "control_rate": "Hz of the watchdog and of continuous-mode path updates",
    "start_on_launch": "on the first joint state, move to sleep and then to the ready pose",
    "sleep_on_shutdown": "park the arm in the sleep pose when the node is stopped",
    "park_timeout": "on shut-down, wait at most this long (s) for the park before exiting "
                    "(the trajectory was sent; the controller finishes it)",
    "tool_offset": "pusher tip in the end-effector frame, m (the pusher runs along the "
                   "end-effector's x axis)",
    "stamp_trajectories": "stamp each trajectory with the time its points count from, so the "
                          "controller follows the plan however late it arrives (a path that "
                          "replaces one in flight then joins it without a jump); false: a "
                          "zero stamp, start on receipt, for a controller on another clock",
    "body_rate": "Hz at most of /pusher/body, the arm's links as capsules (each message costs "
                 "about 2.4 ms; at every 100 Hz joint state they delayed commands under load)",
}
DRIVER_PARAMETERS = {
    "mode": "action: each command is one action of action_duration, then hold; continuous: "
            "follow the latest command",
    "action_duration": "s",
    "command_timeout": "continuous mode: stop when the last command is older, s",
    "horizon": "continuous mode: path length sent ahead, s",
    "waypoint_dt": "s between trajectory points",
    "plan_lead": "s from a command to the start of its push: the time to plan it (about 30 ms) "
                 "and send it; a push planned later than that is started late, never with a "
                 "jump",
    "max_speed": "pusher speed limit, m/s; faster commands are refused",
    "max_joint_speed": "rad/s, at most pi",
    "workspace": "tip box in the table frame, [x_min, x_max, y_min, y_max], m",
    "push_height": "tip above the table while pushing, m",
    "approach_height": "tip height of moves to and from pushing, m",
    "transit_speed": "fastest joint on sleep and ready moves, rad/s",
    "ready_xy": "where pushing starts, table frame, m",
    "max_tracking_error": "halt when the tip is this far from the plan, m",
    "joint_state_timeout": "halt when joint states are older, s",
}


class ViperXDriver(Node):
    def __init__(self):
        super().__init__("viperx_driver")
        s = declare_settings(self, DriverNodeSettings(), NODE_PARAMETERS)
        self.settings = s = replace(s, mount_file=s.mount_file or installed_file(
            "osf_viperx", "calib/vx300s_mount.yaml"))
        config = declare_settings(self, DriverConfig(), DRIVER_PARAMETERS)
        kinematics = PusherKinematics(load_mount(s.mount_file), PusherTool(offset=s.tool_offset))
        self.driver = PusherDriver(kinematics, config, log=self._log)
        self.driver.check_workspace()
        robot = s.robot_name
        self.trajectory_pub = self.create_publisher(
            JointTrajectory, s.trajectory_topic or f"/{robot}/arm_controller/joint_trajectory",
            10)
        self.state_pub = self.create_publisher(PointStamped, "/pusher/state", 10)
        self.body_pub = self.create_publisher(MarkerArray, "/pusher/body", 10)
        self.status_pub = self.create_publisher(PusherStatus, "/pusher/status", QoSProfile(
            depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL))
        self._refused, self._reported = 0, None
        self.create_subscription(JointState, s.joint_states_topic or f"/{robot}/joint_states",
                                 self._on_joint_state, 10)
        self.create_subscription(TwistStamped, "/pusher/cmd_vel", self._on_command, 10)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_service(Trigger, "~/resume", self._on_resume)
        self.create_service(Trigger, "~/sleep", self._on_sleep)
        self.create_timer(1.0 / s.control_rate, self._on_tick)
        self._started = False
        self._body_sent = -float("inf")
        self.get_logger().info(
            f"{config.mode} driver for {robot} (mount {s.mount_file}), workspace "
            f"{config.workspace}, waiting for joint states")

    def _log(self, level: str, text: str) -> None:
        # One call per severity: rclpy refuses one call site logging at several.
        if level == "error":
            self.get_logger().error(text)
        elif level == "warning":
            self.get_logger().warning(text, throttle_duration_sec=1.0)
        else:
            self.get_logger().info(text)

    # --- publishing ------------------------------------------------------------------------
    def _send(self, path: JointPath | None) -> None:
        if path is None:
            return
        now = time.monotonic()
        path = self.driver.on_time(path, now)
        stamp = self.get_clock().now().to_msg() if self.settings.stamp_trajectories else None
        times, positions = path.points_after(now, self.driver.config.waypoint_dt)
        self.trajectory_pub.publish(conv.arrays_to_joint_trajectory(JOINT_NAMES, times,
                                                                    positions, stamp))

    # --- callbacks -------------------------------------------------------------------------
    def _on_joint_state(self, msg: JointState) -> None:
        try:
            q = conv.joint_state_to_array(msg, JOINT_NAMES)
            now = time.monotonic()
            age = conv.stamp_age(msg.header, self.get_clock().now().to_msg())
            self._send(self.driver.joint_state(q, now, age))
        except (conv.ConversionError, CommandRefused) as err:
            self.get_logger().warning(f"ignoring joint state: {err}", throttle_duration_sec=2.0)
            return
        if not self._started and self.settings.start_on_launch:
            self._started = True
            self._try(lambda: self.driver.start(now), "start-up move")
        # The tip as of the measurement (a state read late from the queue is not newer), unless
        # the arm's clock is apart from this one.
        plausible = age is not None and 0.0 <= age <= self.driver.config.joint_state_timeout
        stamp = msg.header.stamp if plausible else self.get_clock().now().to_msg()
        self.state_pub.publish(conv.array_to_pusher_state(self.driver.tip(), stamp))
        if now - self._body_sent >= 1.0 / self.settings.body_rate:
            self._body_sent = now
            self.body_pub.publish(conv.capsules_to_markers(*self.driver.kin.body(q), stamp,
                                                           self.settings.robot_name))

    def _on_command(self, msg: TwistStamped) -> None:
        try:
            v, not_planar = conv.twist_to_planar_velocity(msg)
            if not_planar:
                self.get_logger().warning("pusher commands are planar: ignoring linear.z and "
                                          "angular components", throttle_duration_sec=5.0)
            age = conv.stamp_age(msg.header, self.get_clock().now().to_msg())
            self._send(self.driver.command(v, time.monotonic(), age))
        except CommandExpired as err:
            self.get_logger().warning(f"command dropped: {err}", throttle_duration_sec=1.0)
        except (conv.ConversionError, CommandRefused) as err:
            self.get_logger().warning(f"command refused: {err}", throttle_duration_sec=1.0)
            self._report(refused=f"command refused: {err}")
        except DriverError as err:
            self.get_logger().error(f"command not executed: {err}")
            self._report(refused=f"command not executed: {err}")

    def _on_tick(self) -> None:
        try:
            self._send(self.driver.tick(time.monotonic()))
        except DriverError as err:
            self.get_logger().error(f"{err}: halting the arm")
            self._send(self.driver.stop(time.monotonic(), str(err)))
        self._report()

    def _report(self, refused: str | None = None) -> None:
        """/pusher/status when the state or its reason changed, or a command was refused."""
        if refused is not None:
            self._refused += 1
        reason = refused or self.driver.reason
        now = (self.driver.state, reason, self._refused)
        if now == self._reported:
            return
        self._reported = now
        msg = PusherStatus(state=self.driver.state, reason=reason, refused=self._refused)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(msg)

    def _try(self, make_path, what: str) -> bool:
        try:
            self._send(make_path())
            return True
        except DriverError as err:
            self.get_logger().error(f"{what} refused: {err}")
            return False

    def _service(self, response: Trigger.Response, make_path, what: str):
        response.success = self._try(make_path, what)
        response.message = f"{what}: the arm is {self.driver.state}" if response.success else \
            f"{what} refused; see the log"
        return response

    def _on_stop(self, request, response):
        return self._service(response, lambda: self.driver.stop(time.monotonic()), "stop")

    def _on_resume(self, request, response):
        return self._service(response, lambda: self.driver.resume(time.monotonic()), "resume")

    def _on_sleep(self, request, response):
        return self._service(response, lambda: self.driver.sleep(time.monotonic()), "sleep")

    # --- shut-down -------------------------------------------------------------------------
    def park(self, timeout: float) -> None:
        """Send the arm to the sleep pose and wait (spinning, so /pusher/state and the
        tracking check go on) until it should be there, or ``timeout`` s."""
        if self.driver.measured is None or self.driver.state == ASLEEP:
            return
        if not self._try(lambda: self.driver.sleep(time.monotonic()), "shut-down move"):
            return
        self.get_logger().info("parking the arm in the sleep pose")
        deadline = min(self.driver.plan.end, time.monotonic() + timeout)
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        while time.monotonic() < deadline and self.context.ok():
            executor.spin_once(timeout_sec=0.05)
        executor.remove_node(self)


    def on_shutdown(self) -> None:
        if self.settings.sleep_on_shutdown and self.context.ok():
            self.park(self.settings.park_timeout)


def main(args=None):
    # park_on_interrupt: the context must outlive Ctrl-C so the arm can be parked.
    run_node("viperx_driver", ViperXDriver, args, park_on_interrupt=True,
             startup_errors=(CalibrationFileError, DriverError, ValueError, KeyError))


if __name__ == "__main__":
    main()
