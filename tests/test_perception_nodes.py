"""The perception chain over ROS: pybullet_bridge -> camera_ingest -> estimator, as installed
executables, with the shipped quick KiloOSF models."""

from dataclasses import replace

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import TwistStamped
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from osf_interfaces import conversions as conv
from osf_interfaces.msg import LightEstimate, Observation, SceneState
from osf_interfaces.srv import ResetEpisode, SetGoalFromImage
from osf_perception.estimation.pose import triangulate_masks
from osf_perception.estimation.tracker import observation_from_views
from osf_perception.ingest import ROBOT_LABEL
from osf_perception.kiloosf.renderer import RenderLight

from ros_harness import REPO, NodeProcess, call_service, executable, spin_until
from touching import mustard_against_the_cracker_box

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


def node_command(package: str, name: str, *params: str) -> list:
    """The installed executable with ``params`` (``name:=value``) as ROS parameters."""
    return [executable(package, name), "--ros-args", *[a for p in params for a in ("-p", p)]]


def ingest_command(*params: str) -> list:
    """camera_ingest on the simulated rig's calibration file."""
    return node_command("osf_perception", "camera_ingest",
                        f"calibration_file:={REPO / 'calib' / 'sim_default.yaml'}", *params)


@pytest.fixture
def estimator_command(shipped_models):
    return [executable("osf_perception", "estimator"), "--ros-args",
            "-p", f"model_dir:={shipped_models.cache / 'kiloosf'}",
            "-p", f"preset:={shipped_models.preset}",
            "-p", "light.population:=12", "-p", "light.iterations:=2",
            # A continuous bridge renders beside it, as in sim_arm_perception.yaml: with two
            # torch threads and a busy job beside the test, the light search (24 renders)
            # took over 30 s after the scene and the test failed.
            "-p", "torch_threads:=1"]


def test_bridge_through_ingest_to_estimator_publishes_the_scene(ros_context, shipped_models,
                                                                estimator_command):
    context, domain_id = ros_context
    node = rclpy.create_node("chain_test", context=context)
    bridge = node_command("osf_sim_bridge", "pybullet_bridge", "mode:=continuous",
                          "publish_rate:=1.0", "settle_steps:=240", "render_width:=320",
                          "render_height:=240")
    ingest = ingest_command()
    latest = Latest(node, {"/osf/scene": SceneState, "/osf/light": LightEstimate,
                           "/osf/debug/overlay": Image, "/osf/observation": Observation,
                           "/osf/goal": SceneState, "/sim/ground_truth": SceneState})
    bad = node.create_publisher(Observation, "/osf/observation", 5)
    prior_pub = node.create_publisher(SceneState, "/osf/prior", 5)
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
                                      len(NAMES), [shipped_models(n) for n in NAMES])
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

            # An observation from the ingest is 3 views at 128x128 with the bridge's masks,
            # the pusher (where /pusher/state puts it) labelled robot where no object shows.
            observation = latest.msgs["/osf/observation"]
            assert [v.camera_name for v in observation.views] == ["cam0", "cam1", "cam2"]
            view = conv.view_to_arrays(observation.views[0])
            assert view.rgb.shape == (128, 128, 3) and view.labels[:3] == NAMES
            for v in map(conv.view_to_arrays, observation.views):
                assert v.labels in (NAMES, [*NAMES, ROBOT_LABEL]), v.labels
            robot = [v for v in map(conv.view_to_arrays, observation.views)
                     if ROBOT_LABEL in v.labels]
            assert robot and all((v.mask == len(NAMES) + 1).sum() >= 5 for v in robot)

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
            # push ours out of the node's queue (depth 2) while it estimates. A new capture
            # has a new stamp: under its old one it could be the state last estimated.
            i.stop()
            bad.publish(Observation())
            observation.step = 1000
            observation.header.stamp = node.get_clock().now().to_msg()
            bad.publish(observation)
            spin_until(node, lambda: getattr(latest.msgs.get("/osf/scene"), "step", 0) == 1000,
                       60.0, "the scene of observation 1000")
            # The world sending that state again (lock-step's recovery of a lost message)
            # gets its scene again, not a second estimate.
            stamp = conv.time_to_seconds(observation.header.stamp)
            observation.step = 999
            bad.publish(observation)
            spin_until(node, lambda: scene_stamps.count(stamp) == 2, 30.0, "the scene again")
            assert latest.msgs["/osf/scene"].step == 1000

            # A detector's poses, each object 3 cm and 20 degrees off, start the next
            # estimate (the appendix's 125 x 15); one without every object is refused.
            truth = conv.scene_to_arrays(latest.msgs["/sim/ground_truth"])
            prior = truth.poses.copy()
            for k, heading in enumerate((0.3, 2.4, 4.4)):
                prior[k, :2] += 0.03 * np.array([np.cos(heading), np.sin(heading)])
                prior[k, 3:] = (Rotation.from_euler("z", 20, degrees=True)
                                * Rotation.from_quat(prior[k, 3:])).as_quat()
            prior_pub.publish(conv.arrays_to_scene(replace(
                truth, names=NAMES[:2], poses=prior[:2], bbox_min=truth.bbox_min[:2],
                bbox_max=truth.bbox_max[:2], confidence=truth.confidence[:2])))
            prior_pub.publish(conv.arrays_to_scene(replace(truth, poses=prior)))
            # The executor takes one message per subscription a turn: an observation sent
            # now could be estimated before the good prior is read. Wait for the node's word.
            spin_until(node, lambda: "pose prior received" in e.so_far(), 30.0, "the prior")
            scenes = {}
            for step in (1001, 1002):
                observation.step = step
                observation.header.stamp = node.get_clock().now().to_msg()
                bad.publish(observation)
                spin_until(node, lambda s=step: getattr(latest.msgs.get("/osf/scene"), "step",
                                                        0) == s, 60.0, f"the scene of {step}")
                scenes[step] = latest.msgs["/osf/scene"]
            assert all(p.proc.poll() is None for p in (b, e))
        finally:
            node.destroy_node()
        e.stop()
        log = e.output()
    assert "observation 0: the observation holds no usable views" in log, log
    assert "observation 999: the state of the last estimate (same stamp), its scene sent " \
        "again" in log, log
    assert "ignoring the pose prior: it has no pose for 010_potted_meat_can" in log, log
    # The prior is taken by the first observation after it arrives, and only by that one.
    used = [step for step in scenes if f"observation {step}: estimated from the pose prior "
            "(125 x 15)" in log]
    assert used == [1001], log
    # Within a third of the prior's 3 cm (the acceptance's 1 cm), on the quick models at 128 px.
    errors = position_errors(scenes[used[0]], latest.msgs["/sim/ground_truth"])
    assert max(errors.values()) < 0.01, errors


def test_estimator_without_a_model_file_stops_with_a_reason(ros_context, tmp_path):
    _, domain_id = ros_context
    command = [executable("osf_perception", "estimator"), "--ros-args",
               "-p", f"model_dir:={tmp_path}", "-p", "objects:=['003_cracker_box']"]
    with NodeProcess(command, domain_id) as proc:
        proc.proc.wait(60)
        out = proc.output()
    assert proc.proc.returncode == 2
    assert f"{tmp_path}/003_cracker_box.quick.kiloosf.pt does not exist" in out


def test_estimator_light_model_sets_its_search_and_wrong_searches_are_refused(ros_context,
                                                                              tmp_path):
    """One parameter picks the appendix's real spotlight search (50 x 15, sigma 7.5), read
    before the models (the empty model folder then stops the node); a wrong light model, or
    tracking by appearance left separable (per-object losses need masks), stops it with the
    parameters named; so does a step for objects at rest outside (0, 1] of tracking's."""
    _, domain_id = ros_context
    base = [executable("osf_perception", "estimator"), "--ros-args",
            "-p", f"model_dir:={tmp_path}", "-p", "objects:=['003_cracker_box']"]
    with NodeProcess([*base, "-p", "light.model:=real"], domain_id) as proc:
        proc.proc.wait(60)
        out = proc.output()
    assert "light: the real model, 50 x 15 at sigma 7.5" in out, out
    with NodeProcess([*base, "-p", "light.model:=spot"], domain_id) as proc:
        proc.proc.wait(60)
        out = proc.output()
    assert proc.proc.returncode == 2
    assert "light.model must be one of ['real', 'sim'] or none, got 'spot'" in out, out
    with NodeProcess([*base, "-p", "tracking.loss:=mse"], domain_id) as proc:
        proc.proc.wait(60)
        out = proc.output()
    assert proc.proc.returncode == 2
    assert "tracking.*: a separable search is one run per object at once, on the iou loss" \
        in out, out
    with NodeProcess([*base, "-p", "still_sigma:=1.5"], domain_id) as proc:
        proc.proc.wait(60)
        out = proc.output()
    assert proc.proc.returncode == 2
    assert "still_sigma in (0, 1], got 0.002 and 1.5" in out, out


def test_background_masks_without_names_through_the_graph(ros_context, estimator_command):
    """Lock-step bridge at the cameras' native 640x480 (its empty-table captures latched),
    camera_ingest with background masks (blobs named object_k, the pusher left out), the
    estimator: every object found within 1.5 cm and named right in the scene of seed 3, then
    after a reset to seed 8 (the estimator labels the blobs at its last estimate, finds the
    track lost and matches them anew), then in seed 3's scene with the mustard bottle against
    the cracker box (one blob for the two in every camera)."""
    context, domain_id = ros_context
    node = rclpy.create_node("background_test", context=context)
    bridge = node_command("osf_sim_bridge", "pybullet_bridge", "seed:=3", "settle_steps:=240")
    ingest = ingest_command("mask_source:=background")
    latest = Latest(node, {"/osf/scene": SceneState, "/sim/ground_truth": SceneState,
                           "/osf/observation": Observation})
    reset = node.create_client(ResetEpisode, "/sim/reset_episode")
    with NodeProcess(bridge, domain_id) as b, NodeProcess(ingest, domain_id) as i, \
            NodeProcess(estimator_command, domain_id) as e:
        try:
            found = {}
            for scene in ("seed 3", "seed 8", "touching"):
                if scene == "seed 3":
                    truth = latest.wait("/sim/ground_truth", 60.0)
                    seed_3 = conv.scene_to_arrays(truth)
                else:  # the reset's answer holds the new state, with the stamp it goes out by
                    request = ResetEpisode.Request(seed=8, object_names=NAMES)
                    if scene == "touching":
                        request.object_poses = [conv.array_to_pose(p) for p in
                                                mustard_against_the_cracker_box(
                                                    seed_3.poses, seed_3.bbox_min,
                                                    seed_3.bbox_max)]
                        request.pusher_position.x, request.pusher_position.y = \
                            seed_3.pusher_position[:2]
                    answer = call(node, reset, request, 60.0)
                    assert answer.success, answer.message
                    truth = answer.scene
                spin_until(node, lambda t=truth: (s := latest.msgs.get("/osf/scene")) is not None
                           and s.header.stamp == t.header.stamp, 120.0, f"the scene of {scene}")
                found[scene] = position_errors(latest.msgs["/osf/scene"], truth)
            view = conv.view_to_arrays(latest.msgs["/osf/observation"].views[0])
            assert all(p.proc.poll() is None for p in (b, i, e))
        finally:
            node.destroy_node()
    assert view.labels[0] == "object_1" and not set(view.labels) & set(NAMES)
    assert all(max(errors.values()) < 0.015 for errors in found.values()), found


def _behind_in_x(scene: conv.SceneArrays, k: int, gap: float) -> np.ndarray:
    """Where a pusher of 1 cm radius stands ``gap`` behind object ``k`` in -x, level with it."""
    corners = np.array([[x, y, 0.0] for x in (scene.bbox_min[k, 0], scene.bbox_max[k, 0])
                        for y in (scene.bbox_min[k, 1], scene.bbox_max[k, 1])])
    reach = Rotation.from_quat(scene.poses[k, 3:]).apply(corners)[:, 0].min()
    return np.array([scene.poses[k, 0] + reach - 0.01 - gap, scene.poses[k, 1]])


def test_masks_in_the_first_frame_only_then_appearance_tracks_a_push(ros_context,
                                                                     estimator_command):
    """The first-mask graph mode: camera_ingest sends masks with the first observation of an
    episode only; the estimator estimates from them, then tracks by appearance alone over the
    bridge's latched empty-table captures, under the light it estimated (the appendix's 50 x
    3). A reset is a new episode: masks again and an estimate afresh; then one push moves the
    mustard bottle about 2 cm, which appearance follows to within 1.5 cm, a third of not
    moving at all, every object judged on the simulator."""
    context, domain_id = ros_context
    node = rclpy.create_node("first_mask_test", context=context)
    bridge = node_command("osf_sim_bridge", "pybullet_bridge", "seed:=3", "settle_steps:=240")
    ingest = ingest_command("mask_frames:=first")
    estimator = [*estimator_command, "-p", "light.population:=50", "-p", "light.iterations:=3",
                 "-p", "background_topic:=true", "-p", "tracking.loss:=mse",
                 "-p", "tracking.population:=500", "-p", "tracking.image_size:=32",
                 "-p", "tracking.separable:=false"]
    latest = Latest(node, {"/osf/scene": SceneState, "/sim/ground_truth": SceneState,
                           "/osf/light": LightEstimate})
    # Whether any observation of a state (by its stamp) carried masks: judged on the state a
    # scene was estimated from, since the bridge republishes a state (same stamp) and the
    # ingest sends those without masks.
    masked = {}

    def on_observation(m):
        stamp = conv.time_to_seconds(m.header.stamp)
        masked[stamp] = masked.get(stamp, False) or \
            conv.view_to_arrays(m.views[0]).mask is not None

    node.create_subscription(Observation, "/osf/observation", on_observation, 50)

    def had_masks(msg) -> bool:
        stamp = conv.time_to_seconds(msg.header.stamp)
        spin_until(node, lambda: stamp in masked, 10.0, "the observation of a scene")
        return masked[stamp]

    reset = node.create_client(ResetEpisode, "/sim/reset_episode")
    command = node.create_publisher(TwistStamped, "/pusher/cmd_vel", 10)
    with NodeProcess(bridge, domain_id) as b, NodeProcess(ingest, domain_id) as i, \
            NodeProcess(estimator, domain_id) as e:
        try:
            assert had_masks(latest.wait("/osf/scene", 150.0))
            truth = conv.scene_to_arrays(latest.msgs["/sim/ground_truth"])
            latest.wait("/osf/light", 60.0)   # tracking by appearance needs the light
            moved = truth.poses.copy()
            moved[1, :2] += (0.03, 0.0)        # a new episode, the bottle elsewhere
            request = ResetEpisode.Request(object_names=NAMES, object_poses=[
                conv.array_to_pose(p) for p in moved])
            request.pusher_position.x, request.pusher_position.y = _behind_in_x(
                replace(truth, poses=moved), 1, 0.0)
            answer = call(node, reset, request, 60.0)
            assert answer.success, answer.message
            spin_until(node, lambda: latest.msgs["/osf/scene"].header.stamp
                       == answer.scene.header.stamp, 120.0, "the new episode's scene")
            first = latest.msgs["/osf/scene"]
            again = had_masks(first)
            anew = position_errors(first, answer.scene)
            command.publish(conv.planar_velocity_to_twist(   # 3 cm from its box's corner
                np.array([0.03 * 240 / 50, 0.0]), node.get_clock().now().to_msg()))
            spin_until(node, lambda: conv.scene_to_arrays(
                latest.msgs["/sim/ground_truth"]).step == 1, 60.0, "the push")
            pushed = latest.msgs["/sim/ground_truth"]
            spin_until(node, lambda: latest.msgs["/osf/scene"].header.stamp
                       == pushed.header.stamp, 120.0, "the scene after the push")
            observation = had_masks(pushed)
            tracked = position_errors(latest.msgs["/osf/scene"], pushed)
            still = position_errors(first, pushed)
            assert all(p.proc.poll() is None for p in (b, i, e))
        finally:
            node.destroy_node()
        e.stop()
        log = e.output()
    assert again and not observation   # masks once an episode
    assert "a new episode: its scene is estimated afresh" in log, log
    assert max(anew.values()) < 0.01, anew
    assert "empty-table capture received" in log, log
    assert still[NAMES[1]] > 0.012, still        # the push moved the bottle
    assert max(tracked.values()) < 0.015, (tracked, still)
    assert tracked[NAMES[1]] < still[NAMES[1]] / 3, (tracked, still)


def test_an_object_hidden_from_every_camera_does_not_stop_the_scene(ros_context,
                                                                    estimator_command):
    """The test sits between the ingest and the estimator and blanks the can out of every
    view's mask, as an arm or another object hiding it from all three cameras would: the
    scenes keep coming, the can held where it was last seen at confidence 0; once it shows
    again it is found, judged on the simulator's truth."""
    context, domain_id = ros_context
    node = rclpy.create_node("hidden_test", context=context)
    bridge = node_command("osf_sim_bridge", "pybullet_bridge", "mode:=continuous",
                          "publish_rate:=2.0", "settle_steps:=240", "render_width:=320",
                          "render_height:=240")
    ingest = [*ingest_command(), "-r", "/osf/observation:=/test/ingested"]
    hidden, can = {"on": False, "relayed": 0}, NAMES[2]
    out = node.create_publisher(Observation, "/osf/observation", 5)

    def relay(msg):
        if hidden["on"]:
            for view in msg.views:
                labels = list(view.labels)
                mask = conv.mask_to_numpy(view.mask, labels).copy()
                mask[mask == labels.index(can) + 1] = 0
                view.mask = conv.numpy_to_mask(mask, labels, view.mask.header)
            hidden["relayed"] += 1
        out.publish(msg)

    node.create_subscription(Observation, "/test/ingested", relay, 5)
    scenes = []
    node.create_subscription(SceneState, "/osf/scene", scenes.append, 20)
    latest = Latest(node, {"/sim/ground_truth": SceneState})

    def confidence(scene) -> float:
        return next(o.confidence for o in scene.objects if o.name == can)

    with NodeProcess(bridge, domain_id) as b, NodeProcess(ingest, domain_id) as i, \
            NodeProcess(estimator_command, domain_id) as e:
        try:
            spin_until(node, lambda: bool(scenes), 150.0, "the first scene")
            seen = conv.scene_to_arrays(scenes[-1]).poses[NAMES.index(can)]
            hidden["on"], since = True, len(scenes)
            spin_until(node, lambda: sum(confidence(s) == 0.0 for s in scenes[since:]) >= 3,
                       120.0, "three scenes with the can hidden")
            held = [conv.scene_to_arrays(s).poses[NAMES.index(can)] for s in scenes[since:]
                    if confidence(s) == 0.0]
            hidden["on"], back = False, len(scenes)
            spin_until(node, lambda: any(confidence(s) > 0.0 for s in scenes[back:]), 120.0,
                       "a scene with the can found again")
            found = next(s for s in scenes[back:] if confidence(s) > 0.0)
            truth = latest.wait("/sim/ground_truth", 10.0)
            assert all(p.proc.poll() is None for p in (b, i, e))
        finally:
            node.destroy_node()
        e.stop()
        log = e.output()
    assert hidden["relayed"] >= 3
    assert f"no view shows {can}" in log, log
    assert max(np.linalg.norm(p[:3] - seen[:3]) for p in held) < 0.005, (held, seen)
    assert position_errors(found, truth)[can] < 0.015


def test_a_graph_started_right_after_another_episode_estimates_the_new_scene(
        ros_context, estimator_command, tmp_path):
    """The estimator keeps its estimate for a restart's warm start (``state_file``); a graph
    started seconds later on another scene must not take the kept poses for it: the warm start
    does not fit the new masks, so the scene is searched afresh, judged on the truth. As on a
    real rig, no world tells the estimator of a new episode (the bridge's /osf/episode is kept
    from it), so the fit is all that stands between it and the old poses."""
    context, domain_id = ros_context
    node = rclpy.create_node("after_another_test", context=context)
    state = tmp_path / "last_scene.json"
    estimator = [*estimator_command, "-p", f"state_file:={state}",
                 "-r", "/osf/episode:=/test/no_episode"]
    found, logs = {}, {}
    for seed in (3, 8):
        bridge = node_command("osf_sim_bridge", "pybullet_bridge", f"seed:={seed}",
                              "settle_steps:=240")
        latest = Latest(node, {"/osf/scene": SceneState, "/sim/ground_truth": SceneState})
        with NodeProcess(bridge, domain_id), NodeProcess(ingest_command(), domain_id), \
                NodeProcess(estimator, domain_id) as e:
            scene = latest.wait("/osf/scene", 150.0)
            truth = latest.wait("/sim/ground_truth", 10.0)
            found[seed] = (position_errors(scene, truth), conv.scene_to_arrays(truth))
            # Kept right after the scene is sent: a stop before then would leave nothing.
            spin_until(node, state.exists, 30.0, "the kept estimate")
            e.stop()
            logs[seed] = e.output()
    node.destroy_node()
    moved = np.linalg.norm(found[3][1].poses[:, :2] - found[8][1].poses[:, :2], axis=1)
    assert moved.min() > 0.05, moved               # the second scene is another one
    assert "warm start" in logs[8] and "does not fit" in logs[8], logs[8]
    assert max(found[8][0].values()) < 0.015, found[8][0]
