"""viperx_driver, run as its installed executable against a fake arm_controller (the simulated
vx300s behind joint_trajectory_controller semantics), driven over ROS."""

import math
import re
import time

import numpy as np
import pytest
import rclpy
import yaml
from geometry_msgs.msg import PointStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from osf_interfaces import conversions as conv
from osf_perception.ingest import ROBOT_LABEL
from osf_viperx.vx300s import JOINT_NAMES, SLEEP_POSE

from ros_harness import REPO, NodeProcess, call_service, executable, python_script, spin_until

READY = np.array([0.0, 0.15, 0.005])
FAKE_CONTROLLER = REPO / "tests" / "fake_arm_controller.py"


class Arm:
    """Records /pusher/state (stamped when the arm measured it) and the fake arm's joint states;
    publishes commands."""

    def __init__(self, node):
        self.node = node
        self.states: list[tuple[float, np.ndarray]] = []
        self.joints = None
        node.create_subscription(PointStamped, "/pusher/state", self._on_state, 50)
        node.create_subscription(JointState, "/vx300s/joint_states", self._on_joints, 10)
        self.cmd = node.create_publisher(TwistStamped, "/pusher/cmd_vel", 10)
        self.bad_joints = node.create_publisher(JointState, "/vx300s/joint_states", 10)

    def _on_state(self, msg):
        self.states.append((conv.time_to_seconds(msg.header.stamp),
                            np.array([msg.point.x, msg.point.y, msg.point.z])))

    def _on_joints(self, msg):
        if list(msg.name) == list(JOINT_NAMES) and len(msg.position) == 6:
            self.joints = np.array(msg.position)

    def tip(self):
        return self.states[-1][1] if self.states else np.full(3, np.nan)

    def wait_ready(self, timeout=40.0):
        spin_until(self.node, lambda: np.linalg.norm(self.tip() - READY) < 0.002, timeout,
                   "the ready pose")
        # The driver's state reaching us says nothing of our commands reaching it: a command
        # sent before discovery matched our publisher to its subscription was lost (the
        # simulated arm's test under the whole suite's load, its one push never arriving).
        spin_until(self.node, lambda: self.cmd.get_subscription_count() > 0, timeout,
                   "the driver subscribed to our commands")
        self.spin_for(0.3)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        spin_until(self.node, lambda: time.monotonic() >= end, seconds + 5, "time to pass")

    def push(self, vx, vy, frame="table", wz=0.0, stamped=True):
        msg = TwistStamped()
        msg.header.frame_id = frame
        if stamped:   # as the planner sends them: the driver counts a lifetime from the stamp
            msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = vx, vy, wz
        self.cmd.publish(msg)


@pytest.fixture
def arm_rig(ros_context, request):
    """(Arm, driver process, node) with the fake controller and the driver running."""
    context, domain_id = ros_context
    node = rclpy.create_node("driver_test", context=context)
    params = getattr(request, "param", [])
    driver = [executable("osf_viperx", "viperx_driver"), "--ros-args",
              *[a for p in params for a in ("-p", p)]]
    with NodeProcess(python_script(FAKE_CONTROLLER), domain_id), \
            NodeProcess(driver, domain_id) as proc:
        try:
            arm = Arm(node)
            arm.wait_ready()
            yield arm, proc, node
        finally:
            node.destroy_node()


def distance_to_line(points, origin, direction):
    d = direction / np.linalg.norm(direction)
    r = points[:, :2] - origin[:2]
    return np.abs(r[:, 0] * d[1] - r[:, 1] * d[0])


@pytest.mark.parametrize("arm_rig", [["mode:=continuous", "command_timeout:=0.2"]],
                         indirect=True)
def test_streamed_velocity_follows_the_line_stops_when_stale_and_parks(arm_rig):
    arm, proc, _ = arm_rig
    start = arm.tip().copy()
    v = np.array([0.1, -0.15])
    first = len(arm.states)
    first_command = time.time()   # the clock the arm stamps its states with
    for _ in range(20):  # 20 Hz for 1 s, then silence
        arm.push(*v)
        last_command = time.time()
        arm.spin_for(0.05)
    arm.spin_for(1.0)
    stamps = np.array([t for t, _ in arm.states[first:]])
    tips = np.array([p for _, p in arm.states[first:]])
    assert distance_to_line(tips, start, v).max() < 0.005
    assert np.abs(tips[:, 2] - READY[2]).max() < 0.005
    # On a loaded machine the 20 commands take longer than 1 s to send: the travel is judged
    # on how long they were streamed (0.36 m seen for a 1 s bound of 0.25), with the bounds
    # the fixed second had (0.9 of it, 0.4 s more).
    streamed = last_command + 0.05 - first_command
    travelled = (tips[-1, :2] - start[:2]) @ v / np.linalg.norm(v)
    assert 0.9 * streamed < travelled / np.linalg.norm(v) < streamed + 0.4, (travelled, streamed)
    steps = np.linalg.norm(np.diff(tips, axis=0), axis=1)
    last_motion = stamps[1:][steps > 1e-4].max()
    # The watchdog (0.2 s from each command's stamp) stopped the arm: without it the arm would
    # move on for the whole second. Judged on the arm's own stamps, which /pusher/state carries:
    # receipt times carry each process's queueing (0.96 s seen under the whole suite's load
    # when the driver counted a lifetime from reading a command); the bound is on the
    # behaviour, not the speed (benchmarks/driver.py times it).
    assert last_motion - last_command < 0.6
    # Stopping the node parks the arm in the sleep pose, slowly, and the node exits when the
    # move should be done: within the move's logged duration (at most 6.5 s, checked in
    # test_pusher_driver.py) plus its shut-down, on a loaded machine too (the wait is on the
    # clock; a second SIGINT or a kill would end it sooner, never a clean stop).
    asked = time.monotonic()
    assert proc.stop(timeout=30) == 0
    took = time.monotonic() - asked
    moves = re.findall(r"moving to the sleep pose \((\d+\.\d) s\)", proc.output())
    assert len(moves) == 1, moves
    assert took < float(moves[0]) + 3.0, f"stopping took {took:.1f} s"
    spin_until(arm.node, lambda: arm.joints is not None and np.abs(
        arm.joints - SLEEP_POSE).max() < 0.02, 15, "the sleep pose")


def test_bad_input_is_refused_the_node_lives_and_stop_latches(arm_rig):
    arm, proc, node = arm_rig
    start = arm.tip().copy()
    arm.push(math.nan, 0.0)
    arm.push(0.0, math.inf)
    arm.push(0.6, 0.0)              # over the 0.5 m/s limit
    arm.push(0.1, 0.0, frame="map")  # not the table frame
    arm.push(0.1, 0.0, wz=math.nan)
    arm.bad_joints.publish(JointState(name=list(JOINT_NAMES), position=[0.0] * 5))
    arm.bad_joints.publish(JointState(name=list(JOINT_NAMES), position=[math.nan] * 6))
    arm.bad_joints.publish(JointState(name=["waist"], position=[0.0]))
    arm.spin_for(0.6)
    np.testing.assert_allclose(arm.tip(), start, atol=5e-4)  # nothing was executed
    assert proc.proc.poll() is None

    arm.push(0.1, 0.0)  # one action
    arm.spin_for(0.5)
    np.testing.assert_allclose(arm.tip()[:2] - start[:2], [0.1 * 50 / 240, 0.0], atol=0.003)

    for _ in range(6):  # toward -y past the workspace edge at -0.2: clipped there
        before = arm.tip()[1]
        arm.push(0.0, -0.4)
        # each action (8.3 cm) done before the next is sent, on a loaded machine too
        spin_until(node, lambda b=before: arm.tip()[1] < max(b - 0.075, -0.198), 10,
                   "an action toward -y")
        arm.spin_for(0.05)
    arm.spin_for(0.2)
    ys = np.array([p[1] for _, p in arm.states])
    assert ys.min() > -0.201 and arm.tip()[1] == pytest.approx(-0.2, abs=0.002)

    stop = node.create_client(Trigger, "/viperx_driver/stop")
    resume = node.create_client(Trigger, "/viperx_driver/resume")
    assert call_service(node, stop, Trigger.Request()).success
    held = arm.tip().copy()
    arm.push(0.1, 0.0)
    arm.spin_for(0.5)
    np.testing.assert_allclose(arm.tip(), held, atol=5e-4)  # refused while stopped
    assert call_service(node, resume, Trigger.Request()).success
    arm.push(0.1, 0.0)
    arm.spin_for(0.5)
    assert arm.tip()[0] - held[0] == pytest.approx(0.1 * 50 / 240, abs=0.003)
    assert proc.proc.poll() is None


def test_yaml_parameters_reach_the_node_and_a_missing_mount_file_stops_it(ros_context,
                                                                         tmp_path):
    _, domain_id = ros_context
    shipped = REPO / "src" / "osf_viperx" / "config" / "viperx_driver.yaml"
    doc = yaml.safe_load(shipped.read_text())
    doc["/viperx_driver"]["ros__parameters"]["mount_file"] = "/nonexistent/mount.yaml"
    custom = tmp_path / "driver.yaml"
    custom.write_text(yaml.safe_dump(doc))
    command = [executable("osf_viperx", "viperx_driver"), "--ros-args", "--params-file",
               str(custom)]
    with NodeProcess(command, domain_id) as proc:
        proc.proc.wait(30)
        assert proc.proc.returncode == 2
        assert "/nonexistent/mount.yaml does not exist" in proc.output()


def test_the_bridge_runs_the_simulated_arm_for_the_driver(ros_context):
    """pybullet_bridge with pusher:=vx300s plays the robot; the driver pushes with it, and the
    ground truth's pusher is the arm's tip. The driver's /pusher/body is the arm where its
    joints are, and camera_ingest's background masks, which keep it out, hold no blob of the
    arm: at most the one object in each view, and the arm labelled robot."""
    from visualization_msgs.msg import MarkerArray

    from osf_interfaces import conversions as conv
    from osf_interfaces.msg import Observation, SceneState
    from osf_viperx.vx300s import PusherKinematics, load_mount

    context, domain_id = ros_context
    node = rclpy.create_node("bridge_arm_test", context=context)
    bridge = [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
              "-p", "pusher:=vx300s", "-p", "mode:=continuous", "-p", "render_width:=160",
              "-p", "render_height:=120", "-p", "settle_steps:=60", "-p", "control_rate:=100.0",
              "-p", "publish_rate:=2.0", "-p", "objects:=['007_tuna_fish_can']"]
    driver = [executable("osf_viperx", "viperx_driver"), "--ros-args",
              "-p", "sleep_on_shutdown:=false"]
    ingest = [executable("osf_perception", "camera_ingest"), "--ros-args",
              "-p", f"calibration_file:={REPO / 'calib' / 'sim_default.yaml'}",
              "-p", "mask_source:=background"]
    truth, bodies, observations = [], [], []
    node.create_subscription(SceneState, "/sim/ground_truth", truth.append, 10)
    node.create_subscription(MarkerArray, "/pusher/body", bodies.append, 10)
    node.create_subscription(Observation, "/osf/observation", observations.append, 10)
    kinematics = PusherKinematics(load_mount(REPO / "calib" / "vx300s_mount.yaml"))
    try:
        with NodeProcess(bridge, domain_id) as bridge_proc, NodeProcess(driver, domain_id), \
                NodeProcess(ingest, domain_id) as ingest_proc:
            arm = Arm(node)
            arm.wait_ready(timeout=60)
            start = arm.tip().copy()
            arm.push(0.12, 0.0)
            arm.spin_for(0.6)
            np.testing.assert_allclose(arm.tip()[:2] - start[:2], [0.12 * 50 / 240, 0.0],
                                       atol=0.004)
            count, seen = len(truth), len(observations)
            spin_until(node, lambda: len(truth) > count + 2 and len(observations) > seen + 1,
                       10, "ground truth and observations")
            np.testing.assert_allclose(conv.scene_to_arrays(truth[-1]).pusher_position,
                                       arm.tip(), atol=0.003)
            segments, radii = conv.markers_to_capsules(bodies[-1])
            expected = kinematics.body(arm.joints)
            np.testing.assert_allclose(segments, expected[0], atol=0.002)
            np.testing.assert_allclose(radii, expected[1])
            views = [conv.view_to_arrays(v) for v in observations[-1].views]
            # The arm is no blob of its own: kept out of the blobs, it is labelled robot.
            blobs = [[name for name in v.labels if name != ROBOT_LABEL] for v in views]
            assert all(len(b) <= 1 for b in blobs), [v.labels for v in views]
            assert any(ROBOT_LABEL in v.labels for v in views), [v.labels for v in views]
            assert bridge_proc.proc.poll() is None and ingest_proc.proc.poll() is None
    finally:
        node.destroy_node()


def test_an_operator_waits_for_the_arm_to_end_its_start_up(ros_context):
    """``operator.ready_arm``, which push_demo and closed_loop.py call before they reset the
    world: it returns only once the driver's start-up move has put the pusher at the ready
    pose (a reset before then placed objects in the path of the arm's links)."""
    from osf_bringup.nodes.operator import ready_arm

    context, domain_id = ros_context
    node = rclpy.create_node("operator_test", context=context)
    driver = [executable("osf_viperx", "viperx_driver")]
    try:
        with NodeProcess(python_script(FAKE_CONTROLLER), domain_id), \
                NodeProcess(driver, domain_id):
            arm, executor = Arm(node), SingleThreadedExecutor(context=context)
            ready_arm(node, arm.spin_for, 120.0, executor)
            arm.spin_for(0.2)
            assert np.linalg.norm(arm.tip() - READY) < 0.002, arm.tip()
            ready_arm(node, arm.spin_for, 5.0, executor)   # a ready arm answers at once
    finally:
        node.destroy_node()
