"""The whole perception graph as a user runs it: ``graphs/sim_perception.yaml`` through the graph
runner (bridge in lock-step with its cameras at 640x480 -> camera_ingest -> estimator ->
planner), on the shipped models (the same bits on every machine), judged on the simulator's
ground truth.

The test sits between the ingest and the estimator and drops one observation on purpose: the
episode must not stall on it. In the second episode it kills the estimator: the planner waits
(lock-step) and says so, the runner restarts the estimator, which warm-starts from its last
estimate, and the episode goes on to its end; the third runs on the restarted estimator."""

import os
import signal

import numpy as np
import rclpy
import yaml
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PointStamped, TwistStamped
from rclpy.action import ActionClient
from sensor_msgs.msg import CameraInfo

from osf_bringup.graph import GraphFile
from osf_bringup.launcher import Launcher
from osf_bringup.trials import nudged_goal
from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.msg import Observation, SceneState
from osf_interfaces.srv import ResetEpisode

from ros_harness import REPO, action_result, call_service, send_goal, spin_until

NAMES = ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]
SEEDS = (0, 1, 2)
ACTIONS = 8
DROP = 3          # the relay drops the 3rd observation of the first episode
ENDED = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED, GoalStatus.STATUS_CANCELED)


def stamp_of(msg) -> float:
    return conv.time_to_seconds(msg.header.stamp)


def graph_file(tmp_path, models, dynamics_path):
    """The shipped graph with the ingest's observations routed through the test, on the
    shipped models (quick KiloOSF, full dynamics)."""
    doc = yaml.safe_load((REPO / "src/osf_bringup/graphs/sim_perception.yaml").read_text())
    doc["nodes"]["camera_ingest"]["remaps"] = {"/osf/observation": "/test/ingested"}
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump(doc))
    overrides = {
        "estimator": {"model_dir": str(models.cache / "kiloosf"), "preset": models.preset,
                      "light.population": 12, "light.iterations": 2,
                      "state_file": str(tmp_path / "last_scene.json")},
        # MPPI cut to what an 8-action push needs (the appendix's 800 x 30 plans 4x longer)
        "planner": {"model_path": str(dynamics_path),
                    "samples": 400, "horizon": 15, "wait_warning": 2.0},
    }
    return GraphFile.load(path, overrides)


class Watcher:
    """The user's side: relays observations (dropping one), records what the world did."""

    def __init__(self, node):
        self.node = node
        self.relayed, self.dropped = 0, 0
        self.pusher: dict[float, np.ndarray] = {}
        self.truth: list[SceneState] = []
        self.scenes: list[SceneState] = []
        self.commands = 0
        self.camera_info: CameraInfo | None = None
        self.drop_next = False
        self.out = node.create_publisher(Observation, "/osf/observation", 5)
        node.create_subscription(Observation, "/test/ingested", self._relay, 5)
        node.create_subscription(PointStamped, "/pusher/state", lambda m: self.pusher.__setitem__(
            stamp_of(m), np.array([m.point.x, m.point.y, m.point.z])), 50)
        node.create_subscription(SceneState, "/sim/ground_truth", self.truth.append, 50)
        node.create_subscription(SceneState, "/osf/scene", self.scenes.append, 50)
        node.create_subscription(TwistStamped, "/pusher/cmd_vel", self._command, 50)
        node.create_subscription(CameraInfo, "/cameras/cam0/camera_info",
                                 lambda m: setattr(self, "camera_info", m), 5)

    def _relay(self, msg):
        self.relayed += 1
        if self.drop_next and self.relayed >= DROP:
            self.drop_next, self.dropped = False, self.dropped + 1
            return
        self.out.publish(msg)

    def _command(self, msg):
        self.commands += 1

    def truth_at(self, stamp):
        return next(s for s in reversed(self.truth) if abs(stamp_of(s) - stamp) < 1e-6)


def goal_near_the_pusher(start: conv.SceneArrays) -> conv.SceneArrays:
    """A short push (``nudged_goal``): a few actions' work."""
    return conv.SceneArrays(start.names, nudged_goal(start.poses, start.pusher_position),
                            start.bbox_min, start.bbox_max, np.ones(len(start.names)))


def running(launcher) -> bool:
    """False, after letting the runner restart what died (and raise if a required node did)."""
    launcher.poll()
    return False


def run_episode(node, watcher, launcher, reset, action, seed, drop=False, kill_after=None,
                first=False):
    """One episode of ACTIONS actions from seed's start scene; (error before, after) on the
    simulator's ground truth. Checks the lock-step and pusher-position promises on the way.
    ``kill_after``: kill the estimator once the planner reports this many actions; not
    ``first``: the reset moves every object from where the last episode left it."""
    before = conv.scene_to_arrays(watcher.truth[-1]) if watcher.truth else None
    answer = call_service(node, reset, ResetEpisode.Request(seed=seed), 60, attempt=15)
    assert answer.success, answer.message
    start, start_stamp = conv.scene_to_arrays(answer.scene), stamp_of(answer.scene)
    # The estimator's scene of the reset state: every object 17-32 cm from where it was, and
    # the estimate there all the same (tracking from the masks' moved centres, the narrow
    # search or the initial one), judged on the simulator.
    spin_until(node, lambda: any(abs(stamp_of(s) - start_stamp) < 1e-6
                                 for s in watcher.scenes) or launcher.poll(),
               150, f"seed {seed}: the estimate of the start scene")
    first = conv.scene_to_arrays(next(s for s in watcher.scenes
                                      if abs(stamp_of(s) - start_stamp) < 1e-6))
    order = [first.names.index(n) for n in start.names]
    off = np.linalg.norm(first.poses[order, :2] - start.poses[:, :2], axis=1)
    assert off.max() < 0.02, (seed, off)
    if not first:
        moved = np.linalg.norm(start.poses[:, :2] - before.poses[:, :2], axis=1)
        assert moved.min() > 0.1, (seed, moved)
    goal = goal_near_the_pusher(start)
    watcher.drop_next, watcher.relayed = drop, 0
    commands, feedback = watcher.commands, []
    handle = send_goal(node, action, PushToGoal.Goal(goal=conv.arrays_to_scene(goal),
                                                     max_steps=ACTIONS),
                       feedback_callback=lambda m: feedback.append(m.feedback))
    assert handle.accepted
    if kill_after is not None:
        spin_until(node, lambda: running(launcher) or any(f.step >= kill_after
                                                          for f in feedback),
                   120, f"action {kill_after}")
        os.kill(launcher.pid("estimator"), signal.SIGKILL)
    spin_until(node, lambda: running(launcher) or handle.status in ENDED, 300,
               f"seed {seed}: the end of the episode")
    result = action_result(node, handle, 30).result
    assert result.steps == ACTIONS, result.message
    spin_until(node, lambda: watcher.truth[-1].step >= start.step + ACTIONS, 20,
               "the world's last state")
    end = conv.scene_to_arrays(watcher.truth[-1])
    # Lock-step: the world executed exactly the planned actions, no stops or extras.
    assert end.step == start.step + ACTIONS
    assert watcher.commands - commands == ACTIONS
    # Every action was planned from the pusher where the world had it in that state.
    assert len({f.step for f in feedback}) >= ACTIONS - 1
    for f in feedback:
        stamp = conv.time_to_seconds(f.state_stamp)
        used = np.array([f.pusher_position.x, f.pusher_position.y, f.pusher_position.z])
        world = next(p for s, p in watcher.pusher.items() if abs(s - stamp) < 1e-6)
        np.testing.assert_allclose(used, world, atol=1e-9)
        np.testing.assert_allclose(used, conv.scene_to_arrays(
            watcher.truth_at(stamp)).pusher_position, atol=1e-9)
    if kill_after is not None:    # the restarted estimator went on from its kept estimate
        _, restart, after = launcher.log_path("estimator").read_text().partition(
            "--- restart 1 ---")
        assert restart, "the estimator was not restarted"
        assert "warm start from" in after and "the track was lost" not in after, after[-3000:]
    return (np.linalg.norm(start.poses[:, :2] - goal.poses[:, :2], axis=1).mean(),
            np.linalg.norm(end.poses[:, :2] - goal.poses[:, :2], axis=1).mean())


def test_the_perception_graph_pushes_objects_towards_their_goal(ros_context, tmp_path,
                                                                 shipped_models,
                                                                 shipped_dynamics):
    context, domain_id = ros_context
    node = rclpy.create_node("graph_test", context=context)
    watcher = Watcher(node)
    reset = node.create_client(ResetEpisode, "/sim/reset_episode")
    action = ActionClient(node, PushToGoal, "/osf/push_to_goal")
    graph = graph_file(tmp_path, shipped_models, shipped_dynamics[1])
    launcher = Launcher(graph, tmp_path / "logs",
                        env={"ROS_DOMAIN_ID": str(domain_id)}).start()
    report = {}
    try:
        spin_until(node, lambda: reset.service_is_ready() and action.server_is_ready()
                   and not launcher.poll(), 120, "the bridge and the planner")
        for i, seed in enumerate(SEEDS):
            report[seed] = run_episode(node, watcher, launcher, reset, action, seed,
                                       drop=i == 0, kill_after=3 if i == 1 else None,
                                       first=i == 0)
        # a short push: the planner before its approach term was mended kept 0.9-1.0 in seed 2
        assert all(after < 0.75 * before for before, after in report.values()), report
        assert watcher.dropped == 1
        assert watcher.camera_info is not None
        assert (watcher.camera_info.width, watcher.camera_info.height) == (640, 480)
        assert not launcher.poll()
    finally:
        node.destroy_node()
        codes = launcher.stop()
        print("episodes, seed: (mean error before, after):", report)
    assert all(c == 0 for c in codes.values()), codes
    planner = (tmp_path / "logs" / "planner.log").read_text()
    assert "waiting (lock-step; is the estimator running?)" in planner, planner[-3000:]
