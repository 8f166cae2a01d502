"""pybullet_bridge node, run as its installed executable, driven over ROS."""

import math

import numpy as np
import pytest
import rclpy
import yaml
from geometry_msgs.msg import Point, PointStamped, TwistStamped
from sensor_msgs.msg import CameraInfo, Image

from osf_interfaces import conversions as conv
from osf_interfaces.msg import MaskLabels, SceneState
from osf_interfaces.srv import ResetEpisode

from ros_harness import REPO, NodeProcess, call_service, executable, spin_until

CAMERAS = ("cam0", "cam1", "cam2")


class Listener:
    """Keeps the latest message of every bridge topic."""

    def __init__(self, node):
        self.node, self.latest, self.count = node, {}, {}
        topics = {"/sim/ground_truth": SceneState, "/pusher/state": PointStamped}
        for cam in CAMERAS:
            topics.update({f"/cameras/{cam}/image_raw": Image, f"/cameras/{cam}/mask": Image,
                           f"/cameras/{cam}/camera_info": CameraInfo,
                           f"/cameras/{cam}/mask_labels": MaskLabels})
        for topic, msg_type in topics.items():
            node.create_subscription(msg_type, topic, self._keep(topic), 10)
        self.topics = list(topics)
        self.cmd = node.create_publisher(TwistStamped, "/pusher/cmd_vel", 10)
        self.reset_client = node.create_client(ResetEpisode, "/sim/reset_episode")

    def _keep(self, topic):
        def callback(msg):
            self.latest[topic] = msg
            self.count[topic] = self.count.get(topic, 0) + 1
        return callback

    def truth_step(self):
        msg = self.latest.get("/sim/ground_truth")
        return None if msg is None else msg.step

    def wait_step(self, step, timeout=30.0):
        spin_until(self.node, lambda: self.truth_step() == step and all(
            t in self.latest and self._stamp(t) == self._stamp("/sim/ground_truth")
            for t in self.topics), timeout, f"every topic at step {step}")

    def _stamp(self, topic):
        stamp = self.latest[topic].header.stamp
        return stamp.sec, stamp.nanosec

    def reset(self, seed, names, timeout=30.0):
        return call_service(self.node, self.reset_client,
                            ResetEpisode.Request(seed=seed, object_names=names), timeout)

    def push(self, vx, vy, wz=0.0):
        msg = TwistStamped()
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = vx, vy, wz
        self.cmd.publish(msg)


@pytest.fixture
def bridge(ros_context):
    context, domain_id = ros_context
    node = rclpy.create_node("bridge_test", context=context)
    command = [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
               "-p", "render_width:=96", "-p", "render_height:=72", "-p", "settle_steps:=240",
               "-p", "max_speed:=0.4"]
    with NodeProcess(command, domain_id) as proc:
        try:
            yield Listener(node), proc
        finally:
            node.destroy_node()


def test_reset_command_and_observe_round_trip(bridge):
    listener, proc = bridge
    names = ["004_sugar_box", "024_bowl"]
    answer = listener.reset(11, names)
    assert answer.success, answer.message
    scene = conv.scene_to_arrays(answer.scene)
    assert scene.names == names and scene.step == 0
    np.testing.assert_allclose(scene.bbox_max - scene.bbox_min, [[0.038, 0.089, 0.175],
                                                                 [0.159, 0.159, 0.053]])
    again = conv.scene_to_arrays(listener.reset(11, names).scene)
    np.testing.assert_array_equal(again.poses, scene.poses)  # same seed, same scene

    listener.wait_step(0)
    start = np.array([listener.latest["/pusher/state"].point.x,
                      listener.latest["/pusher/state"].point.y])
    listener.push(0.1, -0.05)
    listener.wait_step(1)
    for cam in CAMERAS:
        rgb = conv.image_to_numpy(listener.latest[f"/cameras/{cam}/image_raw"], "rgb8")
        labels = list(listener.latest[f"/cameras/{cam}/mask_labels"].labels)
        mask = conv.mask_to_numpy(listener.latest[f"/cameras/{cam}/mask"], labels)
        info = conv.camera_info_to_intrinsics(listener.latest[f"/cameras/{cam}/camera_info"])
        assert rgb.shape == (72, 96, 3) and mask.shape == (72, 96)
        assert (info.width, info.height) == (96, 72) and labels == names
        assert set(np.unique(mask)) <= {0, 1, 2} and (mask > 0).any()
    end = np.array([listener.latest["/pusher/state"].point.x,
                    listener.latest["/pusher/state"].point.y])
    np.testing.assert_allclose(end - start, np.array([0.1, -0.05]) * 50 / 240, atol=0.002)
    assert proc.proc.poll() is None


def test_reset_to_a_given_arrangement(bridge):
    listener, proc = bridge
    names = ["003_cracker_box", "010_potted_meat_can"]
    sampled = conv.scene_to_arrays(listener.reset(5, names).scene)   # settled poses
    wanted = sampled.poses.copy()
    wanted[:, 0] += [0.05, -0.04]                                   # moved, still upright
    request = ResetEpisode.Request(seed=0, object_names=names,
                                   object_poses=[conv.array_to_pose(p) for p in wanted],
                                   pusher_position=Point(x=0.25, y=-0.25))
    answer = call_service(listener.node, listener.reset_client, request)
    assert answer.success, answer.message
    placed = conv.scene_to_arrays(answer.scene)
    np.testing.assert_allclose(placed.poses[:, :3], wanted[:, :3], atol=0.003)
    np.testing.assert_allclose(placed.pusher_position[:2], [0.25, -0.25], atol=1e-6)
    request.object_poses = request.object_poses[:1]                 # one pose for two names
    bad = call_service(listener.node, listener.reset_client, request)
    assert not bad.success and "one finite pose per object (2)" in bad.message
    assert proc.proc.poll() is None


def test_bad_commands_are_refused_or_clamped_and_the_node_lives(bridge):
    listener, proc = bridge
    assert listener.reset(3, ["003_cracker_box"]).success
    listener.wait_step(0)
    listener.push(math.nan, 0.1)       # refused: no step
    listener.push(0.1, math.inf)       # refused: no step
    listener.push(0.0, 0.0, wz=math.nan)
    start = np.array([listener.latest["/pusher/state"].point.x,
                      listener.latest["/pusher/state"].point.y])
    listener.push(3.0, 4.0)            # clamped to max_speed 0.4 along (0.6, 0.8)
    listener.wait_step(1)
    end = np.array([listener.latest["/pusher/state"].point.x,
                    listener.latest["/pusher/state"].point.y])
    np.testing.assert_allclose(end - start, np.array([0.24, 0.32]) * 50 / 240, atol=0.002)
    bad = listener.reset(4, ["999_nothing"])
    assert not bad.success and "999_nothing" in bad.message
    listener.push(0.0, 0.1)  # still serving after all of that
    listener.wait_step(2)
    assert proc.proc.poll() is None


def test_missing_calibration_file_stops_with_a_reason(ros_context):
    _, domain_id = ros_context
    command = [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
               "-p", "cameras_file:=/nonexistent/rig.yaml"]
    with NodeProcess(command, domain_id) as proc:
        proc.proc.wait(30)
        assert proc.proc.returncode == 2
        assert "/nonexistent/rig.yaml does not exist" in proc.output()


def test_continuous_mode_stops_the_pusher_when_commands_go_stale(ros_context):
    context, domain_id = ros_context
    node = rclpy.create_node("continuous_test", context=context)
    command = [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
               "-p", "mode:=continuous", "-p", "command_timeout:=0.3", "-p", "publish_rate:=20.0",
               "-p", "render_width:=32", "-p", "render_height:=24", "-p", "settle_steps:=10",
               "-p", "objects:=['073g_lego_duplo']"]
    try:
        with NodeProcess(command, domain_id) as proc:
            listener = Listener(node)
            spin_until(node, lambda: "/pusher/state" in listener.latest, 30, "the pusher state")

            def pusher():
                p = listener.latest["/pusher/state"].point
                return np.array([p.x, p.y])

            start = pusher()
            listener.push(0.2, 0.0)  # one command, then silence
            spin_until(node, lambda: np.linalg.norm(pusher() - start) > 0.01, 10, "motion")
            count = listener.count["/pusher/state"]
            spin_until(node, lambda: listener.count["/pusher/state"] > count + 15, 10, "states")
            stopped = pusher()
            count = listener.count["/pusher/state"]
            spin_until(node, lambda: listener.count["/pusher/state"] > count + 5, 10, "states")
            # Moved for about the timeout (0.3 s at 0.2 m/s = 6 cm), then stayed put.
            assert 0.01 < stopped[0] - start[0] < 0.2 * 0.3 + 0.03
            np.testing.assert_allclose(pusher(), stopped, atol=1e-4)
            assert proc.proc.poll() is None
    finally:
        node.destroy_node()


def test_webcam_frames_come_late_by_the_latency_and_some_are_lost(ros_context):
    """A continuous bridge's webcams: each frame keeps its exposure's stamp and is published
    its latency later; a share of them never comes."""
    context, domain_id = ros_context
    node = rclpy.create_node("webcam_test", context=context)
    command = [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
               "-p", "mode:=continuous", "-p", "publish_rate:=10.0",
               "-p", "render_width:=32", "-p", "render_height:=24", "-p", "settle_steps:=10",
               "-p", "objects:=['073g_lego_duplo']", "-p", "webcam_latency:=0.3",
               "-p", "webcam_drop_rate:=0.3", "-p", "webcam_noise_std:=3.0"]
    lateness, truths = [], []
    node.create_subscription(SceneState, "/sim/ground_truth", lambda m: truths.append(m), 10)
    node.create_subscription(Image, "/cameras/cam0/image_raw", lambda m: lateness.append(
        conv.time_to_seconds(node.get_clock().now().to_msg()) - conv.time_to_seconds(
            m.header.stamp)), 10)
    try:
        with NodeProcess(command, domain_id) as proc:
            spin_until(node, lambda: len(lateness) >= 40, 60, "40 frames of cam0")
            assert min(lateness) >= 0.3, min(lateness)   # never earlier than the latency
            share = len(lateness) / len(truths)
            assert 0.45 < share < 0.9, (len(lateness), len(truths))
            assert proc.proc.poll() is None
    finally:
        node.destroy_node()


def test_parameters_load_from_yaml(ros_context, tmp_path):
    """The shipped YAML is valid, and a YAML file's values reach the node."""
    context, domain_id = ros_context
    shipped = REPO / "src" / "osf_sim_bridge" / "config" / "pybullet_bridge.yaml"
    params = yaml.safe_load(shipped.read_text())["/pybullet_bridge"]["ros__parameters"]
    params.update(objects=["036_wood_block", "007_tuna_fish_can"], render_width=32,
                  render_height=24, settle_steps=10)
    custom = tmp_path / "bridge.yaml"
    custom.write_text(yaml.safe_dump({"/pybullet_bridge": {"ros__parameters": params}}))
    node = rclpy.create_node("yaml_test", context=context)
    command = [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
               "--params-file", str(custom)]
    try:
        with NodeProcess(command, domain_id):
            answer = Listener(node).reset(1, [])  # empty names: the configured objects
            assert answer.success
            assert [o.name for o in answer.scene.objects] == ["036_wood_block",
                                                              "007_tuna_fish_can"]
    finally:
        node.destroy_node()
