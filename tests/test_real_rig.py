"""The real rig's graph, ``graphs/real_rig.yaml``, through the graph runner end to end with what
a real rig gives: image folders as its three cameras (frames rendered here at 640x480, with
shadows and without names), empty-table captures for background masks, the calibrator's
COLMAP + PnP on a folder of board pictures, the estimator, the planner in continuous timing and
the ViperX driver in front of the fake arm controller. Judged on the scene the images were
rendered from: the calibration, the estimated poses and names, and joint trajectories out that
move the arm's tip."""

import os
import time

import cv2
import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PointStamped, TwistStamped
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from scipy.spatial.transform import Rotation
from trajectory_msgs.msg import JointTrajectory

from osf_bringup.graph import GraphFile
from osf_bringup.launcher import Launcher
from osf_bringup.nodes.operator import ready_arm
from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.calibration_file import load_calibration
from osf_interfaces.msg import SceneState
from osf_interfaces.srv import Calibrate
from osf_perception.calibration.board import CharucoTarget
from osf_sim_bridge.calibration_scene import build_scene, extra_views, shoot
from osf_sim_bridge.camera import Light, SimCamera
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

from ros_harness import (
    REPO,
    NodeProcess,
    call_service,
    executable,
    python_script,
    send_goal,
    spin_until,
)

NAMES = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]
RIG = load_calibration(REPO / "calib" / "sim_default.yaml")
READY_XY = (0.0, 0.15)      # viperx_driver.yaml's ready_xy: where the pusher waits
FRAMES = 1000               # per camera; at 2 Hz longer than the test runs
FAKE_CONTROLLER = REPO / "tests" / "fake_arm_controller.py"


def write_rgb(path, rgb):
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


@pytest.fixture(scope="module")
def rig_folders(tmp_path_factory):
    """(folders, true camera poses, true object poses): board pictures for the calibrator, a
    folder of frames per camera of one scene (seed 4, the pusher at the driver's ready
    position) and the empty-table captures, all at the cameras' native 640x480."""
    root = tmp_path_factory.mktemp("real-rig")
    target = CharucoTarget()
    with World() as world:
        build_scene(world, target.image(), target.size, np.array(target.table_from_board))
        cameras = shoot(world, [SimCamera.from_calibration(c) for c in RIG]
                        + extra_views(6, RIG[0].intrinsics), root / "board")
    layout = sample_scene(np.random.default_rng(4), [object_spec(n) for n in NAMES],
                          keep_clear=[READY_XY])
    light = Light()
    (root / "backgrounds").mkdir()
    with World() as world:
        world.reset([], np.zeros((0, 7)))
        for cam in RIG:
            write_rgb(root / "backgrounds" / f"{cam.name}.png",
                      world.render(SimCamera.from_calibration(cam), light).rgb)
        world.reset(NAMES, layout.poses, layout.pusher_xy)
        truth = world.object_poses()
        for cam in RIG:
            folder = root / "frames" / cam.name
            folder.mkdir(parents=True)
            write_rgb(folder / "frame_0000.png",
                      world.render(SimCamera.from_calibration(cam), light).rgb)
            for i in range(1, FRAMES):   # a still scene: the same picture, linked
                os.symlink(folder / "frame_0000.png", folder / f"frame_{i:04d}.png")
    return root, cameras, truth


def graph(tmp_path, root, shipped_models, dynamics_path):
    """The shipped real-rig graph with the folders as its cameras and captures, the shipped
    models, its outputs under ``tmp_path``; the light search cut (the appendix's 7-D spotlight
    model still, 12 x 2) and MPPI cut as in the simulated graph's test."""
    overrides = {
        "calibrator": {"output_file": str(tmp_path / "rig.yaml"),
                       "intrinsics_file": str(REPO / "calib" / "sim_default.yaml")},
        "camera_ingest": {"opencv_sources": [str(root / "frames" / c.name) for c in RIG],
                          "background_dir": str(root / "backgrounds"), "opencv_rate": 2.0},
        "estimator": {"model_dir": str(shipped_models.cache / "kiloosf"),
                      "preset": shipped_models.preset,
                      "background_dir": str(root / "backgrounds"),
                      "light.population": 12, "light.iterations": 2, "torch_threads": 1,
                      "state_file": str(tmp_path / "last_scene.json")},
        "planner": {"model_path": str(dynamics_path), "samples": 200, "horizon": 10},
    }
    return GraphFile.load(REPO / "src/osf_bringup/graphs/real_rig.yaml", overrides)


def spin_for(node, seconds: float) -> None:
    end = time.monotonic() + seconds
    spin_until(node, lambda: time.monotonic() >= end, seconds + 5, "time to pass")


def watch(launcher) -> bool:
    """False, after letting the runner restart what died (and raise if a required node did)."""
    launcher.poll()
    return False


class Recorder:
    """What comes out of the graph: scenes, pusher commands, the driver's joint trajectories
    and its pusher states."""

    def __init__(self, node):
        self.scenes, self.commands, self.trajectories, self.tips = [], [], [], []
        node.create_subscription(SceneState, "/osf/scene", self.scenes.append, 10)
        node.create_subscription(TwistStamped, "/pusher/cmd_vel", self.commands.append, 50)
        node.create_subscription(JointTrajectory, "/vx300s/arm_controller/joint_trajectory",
                                 self.trajectories.append, 50)
        node.create_subscription(PointStamped, "/pusher/state", lambda m: self.tips.append(
            np.array([m.point.x, m.point.y, m.point.z])), 50)


def test_the_real_rig_graph_calibrates_estimates_and_drives_the_arm(
        ros_context, tmp_path, rig_folders, shipped_models, shipped_dynamics):
    context, domain_id = ros_context
    root, cameras, truth = rig_folders
    node = rclpy.create_node("real_rig_test", context=context)
    seen = Recorder(node)
    calibrate = node.create_client(Calibrate, "/osf/calibrate")
    action = ActionClient(node, PushToGoal, "/osf/push_to_goal")
    env = {"ROS_DOMAIN_ID": str(domain_id)}
    with NodeProcess(python_script(FAKE_CONTROLLER), domain_id):
        launcher = Launcher(graph(tmp_path, root, shipped_models, shipped_dynamics[1]),
                            tmp_path / "logs", env=env).start()
        try:
            answer = call_service(node, calibrate, Calibrate.Request(
                image_folder=str(root / "board")), 240, attempt=240)
            assert answer.success, answer.message
            spin_until(node, lambda: watch(launcher) or bool(seen.scenes), 240,
                       "the first scene from the folders")
            first = conv.scene_to_arrays(seen.scenes[0])
            # The driver moves the arm from its sleep pose to the ready position on launch.
            spin_until(node, lambda: watch(launcher) or (seen.tips and np.linalg.norm(
                seen.tips[-1] - [*READY_XY, 0.005]) < 0.005), 60, "the arm at the ready position")
            # As its operator would: a driver that halted on a late joint state while the
            # graph started (two cores busy with COLMAP and the first search) is resumed.
            ready_arm(node, lambda s: spin_for(node, s), 60.0,
                      SingleThreadedExecutor(context=context))
            ready = seen.tips[-1].copy()
            goal = conv.SceneArrays(first.names, first.poses.copy(), first.bbox_min,
                                    first.bbox_max, np.ones(len(first.names)))
            goal.poses[:, 0] += 0.03
            trajectories = len(seen.trajectories)
            handle = send_goal(node, action, PushToGoal.Goal(goal=conv.arrays_to_scene(goal),
                                                             max_steps=50))
            assert handle.accepted
            spin_until(node, lambda: watch(launcher) or (
                len(seen.trajectories) > trajectories + 5
                and np.linalg.norm(seen.tips[-1][:2] - ready[:2]) > 0.01), 120,
                "joint trajectories that move the tip")
            handle.cancel_goal_async()
        finally:
            codes = launcher.stop()
            node.destroy_node()
    assert all(code in (0, -2) for code in codes.values()), codes
    # The calibration: every camera within a centimetre and a degree of where it was.
    calibration = {}
    for cam in load_calibration(tmp_path / "rig.yaml"):
        est, true = np.asarray(cam.table_from_camera), cameras[cam.name]
        turn = Rotation.from_quat(est[3:]).inv() * Rotation.from_quat(true[3:])
        calibration[cam.name] = (np.linalg.norm(est[:3] - true[:3]),
                                 np.degrees(turn.magnitude()))
    errors = np.linalg.norm(first.poses[:, :3] - truth[:, :3], axis=1)
    print("camera errors (m, deg):", calibration, "object errors (m):", errors,
          "trajectories:", len(seen.trajectories), "tip moved (m):",
          np.linalg.norm(seen.tips[-1][:2] - ready[:2]))
    assert all(m < 0.01 and deg < 1.0 for m, deg in calibration.values()), calibration
    # The estimate: every object named right and within 2 cm (from background masks without
    # names, through the calibration just made).
    assert first.names == NAMES
    assert errors.max() < 0.02, errors
    # The arm: commands within the driver's limit became trajectories of its six joints.
    speeds = [np.hypot(c.twist.linear.x, c.twist.linear.y) for c in seen.commands]
    assert speeds and max(speeds) <= 0.45 + 1e-9 and max(speeds) > 0.0
    assert all(len(t.joint_names) == 6 and t.points for t in seen.trajectories)


def camera_errors(cams, truth) -> dict[str, tuple[float, float]]:
    """Per camera: (position error m, rotation error deg) against the true poses."""
    out = {}
    for cam in cams:
        est, true = np.asarray(cam.table_from_camera), truth[cam.name]
        turn = Rotation.from_quat(est[3:]).inv() * Rotation.from_quat(true[3:])
        out[cam.name] = (float(np.linalg.norm(est[:3] - true[:3])),
                         float(np.degrees(turn.magnitude())))
    return out


def test_the_calibrator_calibrates_on_start_from_the_board_pictures(ros_context, tmp_path,
                                                                     rig_folders):
    """``calibrate_on_start``, as sim_real_rig.yaml runs it: the calibrator calibrates by
    itself once the folder's pictures are newer than its output file, writes the file and
    publishes /osf/calibration latched, so a node that subscribes later still gets it. Judged
    against the poses the pictures were taken from: within 5 mm and 0.5 degrees, the
    acceptance of the real rig's rehearsal."""
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile

    from osf_interfaces.msg import CameraCalibration

    context, domain_id = ros_context
    root, cameras, _ = rig_folders
    output = tmp_path / "rig.yaml"
    calibrator = [executable("osf_perception", "calibrator"), "--ros-args",
                  "-p", "calibrate_on_start:=true", "-p", f"image_folder:={root / 'board'}",
                  "-p", f"output_file:={output}",
                  "-p", f"intrinsics_file:={REPO / 'calib' / 'sim_default.yaml'}"]
    node = rclpy.create_node("calibrate_on_start_test", context=context)
    got = []
    latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    try:
        with NodeProcess(calibrator, domain_id):
            spin_until(node, lambda: output.exists(), 240.0, "the calibration file")
            node.create_subscription(CameraCalibration, "/osf/calibration", got.append,
                                     latched)   # subscribed after it was published
            spin_until(node, lambda: bool(got), 30.0, "the latched calibration")
    finally:
        node.destroy_node()
    published = camera_errors([conv.calibrated_camera_to_arrays(c) for c in got[-1].cameras],
                              cameras)
    written = camera_errors(load_calibration(output), cameras)
    print("camera errors (m, deg):", published)
    assert set(published) == {c.name for c in RIG} and published == written
    assert all(m < 0.005 and deg < 0.5 for m, deg in published.values()), published
