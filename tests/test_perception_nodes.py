"""The perception chain over ROS: pybullet_bridge -> camera_ingest -> estimator, as installed
executables, with quick KiloOSF models trained by this test session."""

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from osf_interfaces import conversions as conv
from osf_interfaces.msg import LightEstimate, Observation, SceneState
from osf_interfaces.srv import SetGoalFromImage
from osf_perception.estimation.pose import triangulate_masks
from osf_perception.estimation.tracker import observation_from_views
from osf_perception.kiloosf.renderer import RenderLight

from ros_harness import REPO, NodeProcess, call_service, executable, spin_until

NAMES = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]


class Latest:
    """Keeps the latest message of each topic it listens to."""

    def __init__(self, node, topics):
        self.node, self.msgs = node, {}
        for topic, msg_type in topics.items():
            node.create_subscription(msg_type, topic, self._keep(topic), 5)

    def _keep(self, topic):
        def callback(msg):
            self.msgs[topic] = msg
        return callback

    def wait(self, topic, timeout):
        spin_until(self.node, lambda: topic in self.msgs, timeout, f"a message on {topic}")
        return self.msgs[topic]


def call(node, client, request, timeout=180.0):
    # An answer takes one pose search (seconds), so a lost reply is asked again after 60 s.
    return call_service(node, client, request, timeout, attempt=60.0)


def position_errors(scene: SceneState, truth: SceneState) -> dict[str, float]:
    est, ref = conv.scene_to_arrays(scene), conv.scene_to_arrays(truth)
    assert est.names == ref.names == NAMES
    return dict(zip(NAMES, np.linalg.norm(est.poses[:, :3] - ref.poses[:, :3], axis=1),
                    strict=True))


@pytest.fixture
def estimator_command(quick_models):
    for name in NAMES:
        quick_models(name)
    return [executable("osf_perception", "estimator"), "--ros-args",
            "-p", f"model_dir:={quick_models.cache / 'kiloosf'}", "-p", "preset:=quick",
            "-p", "light.population:=12", "-p", "light.iterations:=2",
            # A continuous bridge renders beside it, as in sim_arm_perception.yaml: with two
            # torch threads and a busy job beside the test, the light search (24 renders)
            # took over 30 s after the scene and the test failed.
            "-p", "torch_threads:=1"]


def test_bridge_through_ingest_to_estimator_publishes_the_scene(ros_context, quick_models,
                                                                estimator_command):
    context, domain_id = ros_context
    node = rclpy.create_node("chain_test", context=context)
    bridge = [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
              "-p", "mode:=continuous", "-p", "publish_rate:=1.0", "-p", "settle_steps:=240",
              "-p", "render_width:=320", "-p", "render_height:=240"]
    ingest = [executable("osf_perception", "camera_ingest"), "--ros-args",
              "-p", f"calibration_file:={REPO / 'calib' / 'sim_default.yaml'}"]
    latest = Latest(node, {"/osf/scene": SceneState, "/osf/light": LightEstimate,
                           "/osf/debug/overlay": Image, "/osf/observation": Observation,
                           "/osf/goal": SceneState, "/sim/ground_truth": SceneState})
    bad = node.create_publisher(Observation, "/osf/observation", 5)
    goal_client = node.create_client(SetGoalFromImage, "/osf/set_goal_from_image")
    overlay_client = node.create_client(Trigger, "/osf/debug/render_overlay")
    scene_stamps = []
    node.create_subscription(SceneState, "/osf/scene", lambda m: scene_stamps.append(
        conv.time_to_seconds(m.header.stamp)), 10)
    with NodeProcess(bridge, domain_id) as b, NodeProcess(ingest, domain_id) as i, \
            NodeProcess(estimator_command, domain_id) as e:
        try:
            scene = latest.wait("/osf/scene", 150.0)
            truth = latest.msgs["/sim/ground_truth"]
            errors = position_errors(scene, truth)
            assert max(errors.values()) < 0.03, errors
            # What the search adds beyond its start, the masks' triangulated centroids
            # (which alone come within ~1.2 cm): on the simulator's truth, not its own loss.
            views = [conv.view_to_arrays(v) for v in latest.msgs["/osf/observation"].views]
            start = triangulate_masks(observation_from_views(views, NAMES, RenderLight(), True),
                                      len(NAMES), [quick_models(n)[0] for n in NAMES])
            before = np.linalg.norm(start[:, :3] - conv.scene_to_arrays(truth).poses[:, :3],
                                    axis=1)
            assert np.mean(list(errors.values())) <= 0.7 * before.mean(), (errors, before)
            assert all(0 < o.confidence <= 1 for o in scene.objects)
            light = latest.wait("/osf/light", 30.0)
            assert light.header.frame_id == "table" and np.isfinite(light.loss)
            # The overlay is not streamed (it cost more than the tracking) but drawn on
            # request, with the header of the observation whose estimate it shows.
            assert "/osf/debug/overlay" not in latest.msgs
            answer = call(node, overlay_client, Trigger.Request())
            assert answer.success, answer.message
            overlay = latest.wait("/osf/debug/overlay", 10.0)
            assert (overlay.width, overlay.height, overlay.encoding) == (128, 128, "rgb8")
            stamp = conv.time_to_seconds(overlay.header.stamp)
            spin_until(node, lambda: stamp in scene_stamps, 10.0, "the overlay's scene")

            # An observation from the ingest is 3 views at 128x128 with the bridge's masks.
            observation = latest.msgs["/osf/observation"]
            assert [v.camera_name for v in observation.views] == ["cam0", "cam1", "cam2"]
            view = conv.view_to_arrays(observation.views[0])
            assert view.rgb.shape == (128, 128, 3) and view.labels == NAMES

            # A goal from the observed images: the same inverse rendering, on /osf/goal too.
            answer = call(node, goal_client, SetGoalFromImage.Request(
                goal_observation=observation))
            assert answer.success, answer.message
            assert max(position_errors(answer.goal, latest.msgs["/sim/ground_truth"])
                       .values()) < 0.03
            latest.wait("/osf/goal", 10.0)

            # Bad input is refused with a reason, and the node keeps serving.
            empty = call(node, goal_client, SetGoalFromImage.Request())
            assert not empty.success and "no usable views" in empty.message
            unmasked = Observation(views=[conv.arrays_to_view(
                conv.ViewArrays(view.camera_name, view.rgb, None, [], view.intrinsics,
                                view.table_from_camera))])
            answer = call(node, goal_client, SetGoalFromImage.Request(
                goal_observation=unmasked))
            assert not answer.success and "no masks" in answer.message
            assert all(p.proc.poll() is None for p in (b, i, e))

            # An observation without views is logged and dropped, and a real one is still
            # tracked after it. The ingest is stopped first so that its observations cannot
            # push ours out of the node's queue (depth 2) while it estimates.
            i.stop()
            bad.publish(Observation())
            observation.step = 1000
            bad.publish(observation)
            spin_until(node, lambda: getattr(latest.msgs.get("/osf/scene"), "step", 0) == 1000,
                       60.0, "the scene of observation 1000")
            assert all(p.proc.poll() is None for p in (b, e))
        finally:
            node.destroy_node()
        e.stop()
        log = e.output()
    assert "observation 0: the observation holds no usable views" in log, log


def test_estimator_without_a_model_file_stops_with_a_reason(ros_context, tmp_path):
    _, domain_id = ros_context
    command = [executable("osf_perception", "estimator"), "--ros-args",
               "-p", f"model_dir:={tmp_path}", "-p", "objects:=['003_cracker_box']"]
    with NodeProcess(command, domain_id) as proc:
        proc.proc.wait(60)
        out = proc.output()
    assert proc.proc.returncode == 2
    assert f"{tmp_path}/003_cracker_box.quick.kiloosf.pt does not exist" in out
