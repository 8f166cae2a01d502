"""pybullet_bridge: the simulated robot and cameras, on the same topics as the real ones.

Lock-step mode (default): every /pusher/cmd_vel executes one action (50/240 s), then the bridge
publishes what the cameras see, the ground truth and the pusher state, all with one stamp.
While no command comes it re-publishes that state, with the same stamp, every republish_period:
a lost observation comes again, and the planner, seeing the world still at the state it
commanded from, knows its command was lost.
Continuous mode: commands are followed in real time; a command older than command_timeout stops
the pusher, and cameras publish at publish_rate at most, rendered in a process of their own
(``camera_process``) from a snapshot of the world, so physics and the arm's joint states keep
their rate however long the frames take; each frame, the ground truth and the pusher state of
one snapshot share its stamp. Bad commands are refused or clamped with a
warning; the node keeps serving. Each camera's empty-table capture (the table alone in the same
light, as a real rig takes one before objects are placed) is latched on
/cameras/<cam>/background, for background masks. Every reset (and the first scene) is
announced, latched, on /osf/episode: a header stamped with the new scene's first state, from
which the estimator starts afresh.

pusher: vx300s puts the simulated ViperX 300 in place of the floating cylinder (continuous mode
only): the bridge then plays the robot's ros2_control, taking /<robot>/arm_controller/
joint_trajectory and publishing /<robot>/joint_states, and the viperx_driver takes
/pusher/cmd_vel and publishes /pusher/state, as on the real rig.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import cv2
import numpy as np
from geometry_msgs.msg import PointStamped, TwistStamped
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from osf_common.nodes.parameters import declare_settings
from osf_common.nodes.runner import run_node
from osf_common.share import installed_file
from osf_common.task import TASK_OBJECTS
from osf_interfaces import conversions as conv
from osf_interfaces.calibration_file import CalibrationFileError, load_calibration
from osf_interfaces.msg import MaskLabels, PusherStatus, SceneState
from osf_interfaces.srv import ResetEpisode
from osf_sim_bridge.calibration_scene import calibration_shoot
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.camera_process import CameraProcessError
from osf_sim_bridge.realtime import RealTimeSteps
from osf_sim_bridge.rig import RigState, SimRig
from osf_sim_bridge.webcam import Webcam, WebcamConfig, still_picture
from osf_sim_bridge.world import ArmMount, WorldConfig
from osf_viperx.joint_trajectory import TrajectoryError
from osf_viperx.vx300s import JOINT_NAMES, PusherTool, load_mount

MODES = ("lockstep", "continuous")
PUSHERS = ("cylinder", "vx300s")


@dataclass(frozen=True)
class BridgeSettings:
    cameras_file: str = ""      # empty: the installed sim_default.yaml
    objects: tuple[str, ...] = TASK_OBJECTS
    seed: int = 0
    mode: str = "lockstep"
    max_speed: float = 0.5
    command_timeout: float = 0.5
    control_rate: float = 60.0
    publish_rate: float = 5.0
    render_width: int = 0       # 0: the calibration's native size
    render_height: int = 0
    settle_steps: int = 1000
    ycb_root: str = ""
    light_direction: tuple[float, float, float] = (0.3, -0.4, 0.85)
    shadow: bool = True
    pusher: str = "cylinder"
    mount_file: str = ""        # empty: the installed vx300s_mount.yaml
    robot_name: str = "vx300s"
    tool_offset: tuple[float, float, float] = PusherTool().offset
    arm_ready_xy: tuple[float, float] = (0.0, 0.15)
    republish_period: float = 2.0   # lock-step: s without a command before re-publishing; 0: off
    masks: bool = True
    calibration_shoot: str = ""     # empty: no board pictures
    board_image: str = ""           # empty: the installed calib/charuco_board.png
    board_size: tuple[float, float] = (0.28, 0.20)
    board_pose: tuple[float, ...] = (-0.14, 0.10, 0.0005, 1.0, 0.0, 0.0, 0.0)
    shoot_views: int = 6
    webcam_noise_std: float = 0.0           # the rest: osf_sim_bridge.webcam; all off here
    webcam_exposure_drift: float = 0.0
    webcam_white_balance_drift: float = 0.0
    webcam_drop_rate: float = 0.0
    webcam_latency: float = 0.0
    webcam_latency_jitter: float = 0.0

    def webcam(self) -> WebcamConfig:
        return WebcamConfig(self.webcam_noise_std, self.webcam_exposure_drift,
                            self.webcam_white_balance_drift, drop_rate=self.webcam_drop_rate,
                            latency=self.webcam_latency,
                            latency_jitter=self.webcam_latency_jitter, seed=self.seed)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.pusher not in PUSHERS:
            raise ValueError(f"pusher must be one of {PUSHERS}, got {self.pusher!r}")
        if self.pusher == "vx300s" and self.mode != "continuous":
            raise ValueError("the vx300s pusher moves in real time: set mode to continuous")
        for name in ("max_speed", "command_timeout", "control_rate", "publish_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.republish_period < 0:
            raise ValueError(f"republish_period must be >= 0, got {self.republish_period}")
        self.webcam()   # its own checks, named
        if (self.render_width == 0) != (self.render_height == 0) or min(
                self.render_width, self.render_height) < 0:
            raise ValueError("render_width and render_height are both 0 (native) or both > 0")


PARAMETERS = {
    "cameras_file": "calibration file of the simulated rig (calib/README.md format); empty = "
                    "the installed sim_default.yaml",
    "objects": "catalogue names placed at each reset unless the reset names its own",
    "seed": "seed of the first episode's scene",
    "mode": "lockstep: one action per command; continuous: follow commands in real time",
    "max_speed": "pusher speed limit, m/s; faster commands are scaled down",
    "command_timeout": "continuous mode: stop the pusher when the last command is older, s",
    "control_rate": "continuous mode: physics update rate, Hz",
    "publish_rate": "continuous mode: camera and state publishing rate, Hz",
    "render_width": "render width, px; 0 = the calibration's native size",
    "render_height": "render height, px; 0 = native",
    "settle_steps": "physics steps objects settle after a reset",
    "ycb_root": "folder of YCB meshes; empty = catalogue proxies",
    "light_direction": "direction toward the light, table frame",
    "shadow": "render shadows",
    "pusher": "cylinder: the velocity-driven floating pusher; vx300s: the simulated ViperX "
              "300, driven by joint trajectories (continuous mode)",
    "mount_file": "pusher vx300s: the arm's mount file; empty = the installed "
                  "vx300s_mount.yaml",
    "robot_name": "pusher vx300s: namespace of its arm_controller and joint_states",
    "tool_offset": "pusher vx300s: tip in the end-effector frame, m",
    "arm_ready_xy": "pusher vx300s: where the driver brings the pusher down (objects are "
                    "placed clear of it), m",
    "republish_period": "lockstep: re-publish the current state (same stamp) after this many "
                        "seconds without a command; 0 = never",
    "masks": "publish each camera's labelled object masks (false: raw frames only, as real "
             "cameras give)",
    "calibration_shoot": "folder where, at start, the rig's board pictures are rendered for "
                         "the calibrator (the board on the table, shoot_views hand-held "
                         "views, then <camera>.png per rig camera); empty = none",
    "board_image": "the printed board's picture (RGB, edge to edge); empty = the installed "
                   "calib/charuco_board.png (the calibrator's default board)",
    "board_size": "the printed board's width and height, m",
    "board_pose": "the board's top-left corner on the table [x, y, z, qx, qy, qz, qw]",
    "shoot_views": "hand-held views besides the rig cameras' in the calibration shoot",
    "webcam_noise_std": "webcams: Gaussian pixel noise, 8-bit levels (frames, empty-table "
                        "captures and board pictures)",
    "webcam_exposure_drift": "webcams: spread of each camera's exposure gain as it drifts "
                             "(0.05: about 5 %)",
    "webcam_white_balance_drift": "webcams: the same for each colour channel's gain",
    "webcam_drop_rate": "webcams: the chance a frame is lost",
    "webcam_latency": "webcams, continuous mode: s from a frame's exposure (its stamp) to its "
                      "publication",
    "webcam_latency_jitter": "webcams, continuous mode: spread of that latency, s "
                             "(half-normal, added)",
}


class PyBulletBridge(Node):
    def __init__(self):
        super().__init__("pybullet_bridge")
        s = declare_settings(self, BridgeSettings(), PARAMETERS)
        self.settings = s = replace(
            s, cameras_file=s.cameras_file or installed_file("osf_sim_bridge",
                                                             "calib/sim_default.yaml"),
            mount_file=s.mount_file or installed_file("osf_viperx", "calib/vx300s_mount.yaml"))
        rig_cameras = load_calibration(s.cameras_file)
        cams = [SimCamera.from_calibration(c) for c in rig_cameras]
        if s.render_width:
            cams = [c.scaled(s.render_width, s.render_height) for c in cams]
        arm = None
        if s.pusher == "vx300s":
            arm = ArmMount(load_mount(s.mount_file), PusherTool(offset=s.tool_offset))
        self.rig = SimRig(
            cams, WorldConfig(pusher_max_speed=s.max_speed, settle_steps=s.settle_steps),
            light=Light(direction=s.light_direction, shadow=s.shadow), ycb_root=s.ycb_root or None,
            arm=arm, keep_clear=[s.arm_ready_xy])

        self._cam_pubs = {
            c.name: (self.create_publisher(Image, f"/cameras/{c.name}/image_raw", 5),
                     self.create_publisher(CameraInfo, f"/cameras/{c.name}/camera_info", 5),
                     self.create_publisher(Image, f"/cameras/{c.name}/mask", 5),
                     self.create_publisher(MaskLabels, f"/cameras/{c.name}/mask_labels", 5))
            for c in cams}
        self._webcams = {c.name: Webcam(c.name, s.webcam()) for c in cams}
        self._late: list[tuple[float, int, tuple]] = []   # (due, order, frame) for latency
        latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        self._background_pubs = {c.name: self.create_publisher(
            Image, f"/cameras/{c.name}/background", latched) for c in cams}
        self._truth_pub = self.create_publisher(SceneState, "/sim/ground_truth", 10)
        self._episode_pub = self.create_publisher(Header, "/osf/episode", latched)
        self._pusher_pub = self._joints_pub = None
        self._refused = 0
        if arm is None:
            self._pusher_pub = self.create_publisher(PointStamped, "/pusher/state", 10)
            self._status_pub = self.create_publisher(PusherStatus, "/pusher/status", latched)
            self._status("")
            self.create_subscription(TwistStamped, "/pusher/cmd_vel", self._on_command, 10)
        else:  # the robot's side of ros2_control; the viperx_driver does the rest
            self._joints_pub = self.create_publisher(JointState, f"/{s.robot_name}/joint_states",
                                                     10)
            self.create_subscription(JointTrajectory,
                                     f"/{s.robot_name}/arm_controller/joint_trajectory",
                                     self._on_trajectory, 10)
        self.create_service(ResetEpisode, "/sim/reset_episode", self._on_reset)

        self._command = np.zeros(2)
        self._command_time = -math.inf
        self._last_tick = time.monotonic()
        world_config = self.rig.world.config
        self._steps = RealTimeSteps(world_config.time_step, 4 * world_config.action_steps)
        self._stamp = None          # of the state last published
        self._published = -math.inf
        self._apart = None           # continuous: the cameras' process
        self._frame_stamp = None     # of the frames it renders now
        self._requested = -math.inf
        if s.mode == "continuous":
            self._apart = self.rig.cameras_apart()
            self.create_timer(1.0 / s.control_rate, self._on_control_tick)
            self.create_timer(0.01, self._on_camera_tick)
        elif s.republish_period > 0:
            self.create_timer(min(0.25, s.republish_period / 4), self._republish_if_idle)

        self._publish_backgrounds()
        if s.calibration_shoot:
            self._shoot(rig_cameras)
        self.rig.reset(s.seed, list(s.objects))
        self.get_logger().info(
            f"{s.mode} bridge: {len(cams)} cameras from {s.cameras_file}, objects "
            f"{', '.join(s.objects)}, seed {s.seed}")
        self._new_episode(self._publish_observation())
        self._last_tick = time.monotonic()  # the set-up above is not time the world missed
        self._steps.restart()

    def on_shutdown(self) -> None:
        self.rig.close()

    def _shoot(self, rig) -> None:
        """The calibrator's board pictures, at the cameras' native size, in the room's light."""
        s = self.settings
        path = s.board_image or installed_file("osf_sim_bridge", "calib/charuco_board.png")
        board = cv2.imread(path, cv2.IMREAD_COLOR)
        if board is None:
            raise ValueError(f"board_image: cannot read a picture from {path}")
        t0 = time.monotonic()
        calibration_shoot([SimCamera.from_calibration(c) for c in rig], s.calibration_shoot,
                          cv2.cvtColor(board, cv2.COLOR_BGR2RGB), s.board_size, s.board_pose,
                          s.shoot_views, s.seed, self.rig.light,
                          s.webcam() if s.webcam().active else None)
        self.get_logger().info(f"board pictures of {len(rig)} cameras and {s.shoot_views} "
                               f"other views in {s.calibration_shoot} "
                               f"({time.monotonic() - t0:.1f} s)")

    # --- callbacks -------------------------------------------------------------------------
    def _on_reset(self, request: ResetEpisode.Request, response: ResetEpisode.Response):
        names = list(request.object_names) or list(self.settings.objects)
        try:
            poses = pusher = None
            if request.object_poses:
                poses = [conv.pose_to_array(p, f"object_poses[{i}]")
                         for i, p in enumerate(request.object_poses)]
                p = request.pusher_position
                pusher = [p.x, p.y]
            state = self.rig.reset(int(request.seed), names, poses, pusher)
        except (KeyError, ValueError, RuntimeError, conv.ConversionError) as err:
            response.success, response.message = False, str(err).strip("'\"")
            self.get_logger().warning(f"reset refused: {response.message}")
            return response
        self._command, self._command_time = np.zeros(2), -math.inf
        stamp = self._publish_observation()
        self._new_episode(stamp)
        if self.settings.mode == "lockstep":
            self._last_tick = time.monotonic()
        # Continuous: the world's clock runs on through a reset (the next tick catches up),
        # or an arm's trajectory in flight would lag the driver's plan by the reset's time.
        response.success, response.message = True, (
            "episode reset to the given arrangement" if request.object_poses
            else f"episode reset with seed {request.seed}")
        response.scene = self._scene_msg(state, stamp)
        return response

    def _on_command(self, msg: TwistStamped) -> None:
        try:
            v, not_planar = conv.twist_to_planar_velocity(msg)
        except conv.ConversionError as err:
            self.get_logger().warning(f"pusher command refused: {err}")
            self._status(f"command refused: {err}", refused=True)
            return
        if not_planar:
            self.get_logger().warning("pusher commands are planar: ignoring linear.z and "
                                      "angular components", throttle_duration_sec=5.0)
        speed = float(np.linalg.norm(v))
        if speed > self.settings.max_speed:
            self.get_logger().warning(f"pusher command {speed:.3f} m/s exceeds the "
                                      f"{self.settings.max_speed} m/s limit: clamped")
        if self.settings.mode == "lockstep":
            try:
                self.rig.act(v)
            except ValueError as err:  # the world's own check; never take the node down
                self.get_logger().error(f"pusher command refused: {err}")
                self._status(f"command refused: {err}", refused=True)
                return
            self._publish_observation()
        else:
            self._command, self._command_time = v, time.monotonic()

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            self.rig.world.send_arm_trajectory(
                *conv.joint_trajectory_to_arrays(msg),
                started_ago=conv.stamp_age(msg.header, self.get_clock().now().to_msg()))
        except (conv.ConversionError, TrajectoryError) as err:
            self.get_logger().warning(f"joint trajectory refused: {err}")

    def _on_control_tick(self) -> None:
        now = time.monotonic()
        elapsed, self._last_tick = now - self._last_tick, now
        world = self.rig.world
        if now - self._command_time > self.settings.command_timeout:
            self._command = np.zeros(2)
        substeps, dropped = self._steps.advance(elapsed)
        if dropped > 0:
            self.get_logger().warning(
                f"the simulation dropped {dropped:.2f} s of real time ({elapsed:.2f} s since "
                "the last control tick)", throttle_duration_sec=2.0)
        for _ in range(substeps):
            world.physics_step(self._command)
        if self._joints_pub is not None:
            self._joints_pub.publish(conv.arrays_to_joint_state(
                JOINT_NAMES, *world.arm_joint_state(), self.get_clock().now().to_msg()))

    def _on_camera_tick(self) -> None:
        """Continuous: publish the frames the camera process finished, and hand it the next
        snapshot once a frame period has passed."""
        try:
            self._publish_late()
            frames = self._apart.frames(0.0)
            if frames is not None:
                self._publish_frames(frames, self._frame_labels, self._frame_stamp)
            if not self._apart.busy and \
                    time.monotonic() - self._requested >= 1.0 / self.settings.publish_rate:
                self._publish_observation()
        except CameraProcessError as err:
            self.get_logger().error(f"no camera frames: {err}", throttle_duration_sec=10.0)

    # --- publishing ------------------------------------------------------------------------
    def _republish_if_idle(self) -> None:
        if time.monotonic() - self._published >= self.settings.republish_period:
            self._publish_observation(self._stamp)

    def _status(self, reason: str, refused: bool = False) -> None:
        """The floating pusher's /pusher/status: always ready; each refused command counted."""
        self._refused += int(refused)
        msg = PusherStatus(state="ready", reason=reason, refused=self._refused)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(msg)

    def _new_episode(self, stamp) -> None:
        """Latched: a new scene from ``stamp`` on, so perception estimates it afresh."""
        self._episode_pub.publish(Header(stamp=stamp, frame_id=conv.TABLE_FRAME))

    def _publish_backgrounds(self) -> None:
        stamp = self.get_clock().now().to_msg()
        for cam, rgb in self.rig.empty_table():
            rgb = still_picture(cam.name, self.settings.webcam(), rgb)
            self._background_pubs[cam.name].publish(conv.numpy_to_image(
                rgb, "rgb8", Header(stamp=stamp, frame_id=cam.name)))

    def _publish_observation(self, stamp=None):
        """Everything the world shows now, stamped ``stamp`` (default: now); in continuous
        mode the frames follow once the camera process has rendered them."""
        stamp = stamp or self.get_clock().now().to_msg()
        self._stamp, self._published = stamp, time.monotonic()
        if self._apart is not None:
            state, snapshot = self.rig.snapshot()
            self._publish_state(state, stamp)
            if self._apart.busy:       # a frame in flight (dropped after a reset): next tick
                self._requested = -math.inf
                return stamp
            self._requested = time.monotonic()
            self._frame_stamp, self._frame_labels = stamp, list(state.names)
            self._apart.request(snapshot)
            return stamp
        state = self.rig.state()
        views = self.rig.observe()
        self._publish_state(state, stamp)
        self._publish_frames(views, list(state.names), stamp)
        return stamp

    def _publish_state(self, state: RigState, stamp) -> None:
        # Small messages first: sent after the burst of images, one was often lost and only
        # repaired by the reliable writer's next heartbeat, seconds later.
        self._truth_pub.publish(self._scene_msg(state, stamp))
        if self._pusher_pub is not None:
            self._pusher_pub.publish(conv.array_to_pusher_state(state.pusher, stamp))

    def _publish_frames(self, views, labels: list[str], stamp) -> None:
        """Each camera's frame as its webcam delivers it: dropped, or now, or (continuous)
        its latency after the stamp, the stamp kept."""
        t = conv.time_to_seconds(stamp)
        now = time.monotonic()
        frames = []
        for cam, render in views:
            rgb, delay = self._webcams[cam.name].capture(render.rgb, t)
            if rgb is None:
                continue
            frame = (cam, rgb, render.labels, labels, stamp)
            if self._apart is not None and delay > 0:
                self._late.append((now + delay, len(self._late), frame))
            else:
                frames.append(frame)
        self._send_frames(frames)

    def _publish_late(self) -> None:
        now = time.monotonic()
        due = sorted((f for f in self._late if f[0] <= now), key=lambda f: f[:2])
        if due:
            self._late = [f for f in self._late if f[0] > now]
            self._send_frames([f[2] for f in due])

    def _send_frames(self, frames) -> None:
        for cam, _, _, labels, stamp in frames:
            _, info_pub, _, labels_pub = self._cam_pubs[cam.name]
            cam_header = Header(stamp=stamp, frame_id=cam.name)
            info_pub.publish(conv.intrinsics_to_camera_info(cam.intrinsics, cam_header))
            if self.settings.masks:
                labels_pub.publish(MaskLabels(header=cam_header, labels=labels))
        for cam, rgb, label_image, labels, stamp in frames:
            image_pub, _, mask_pub, _ = self._cam_pubs[cam.name]
            cam_header = Header(stamp=stamp, frame_id=cam.name)
            if self.settings.masks:
                mask_pub.publish(conv.numpy_to_mask(label_image, labels, cam_header))
            image_pub.publish(conv.numpy_to_image(rgb, "rgb8", cam_header))

    def _scene_msg(self, state: RigState, stamp) -> SceneState:
        arrays = conv.SceneArrays(state.names, state.poses, state.bbox_min, state.bbox_max,
                                  np.ones(len(state.names)), state.pusher, state.step)
        return conv.arrays_to_scene(arrays, stamp)


def main(args=None):
    run_node("pybullet_bridge", PyBulletBridge, args,
             startup_errors=(CalibrationFileError, ValueError, KeyError, RuntimeError))


if __name__ == "__main__":
    main()
