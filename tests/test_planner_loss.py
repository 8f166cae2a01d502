"""The planner lost mid-episode on the real rig's timing: the pusher stops within the world's
command timeout, judged on the simulator's pusher state. The graph is the shipped ground-truth
graph run continuously, through the graph runner."""

import os
import signal
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.action import ActionClient

from osf_bringup.graph import GraphFile
from osf_bringup.launcher import Launcher
from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.srv import ResetEpisode

from ros_harness import REPO, call_service, send_goal, spin_until

COMMAND_TIMEOUT = 0.5     # the bridge's, s


def test_the_pusher_stops_when_the_planner_dies(ros_context, tmp_path, shipped_dynamics):
    context, domain_id = ros_context
    node = rclpy.create_node("planner_loss_test", context=context)
    # (the world's stamp, position): judged on the world's clock, so a pause in delivery (a
    # SIGKILLed DDS participant can hold up the others' shared-memory transport for a while on
    # a loaded machine) cannot empty the window the test looks at
    track: list[tuple[float, np.ndarray]] = []
    node.create_subscription(PointStamped, "/pusher/state", lambda m: track.append(
        (conv.time_to_seconds(m.header.stamp), np.array([m.point.x, m.point.y]))), 100)
    reset = node.create_client(ResetEpisode, "/sim/reset_episode")
    action = ActionClient(node, PushToGoal, "/osf/push_to_goal")
    graph = GraphFile.load(REPO / "src/osf_bringup/graphs/sim_ground_truth.yaml", {
        "bridge": {"mode": "continuous", "publish_rate": 20.0, "settle_steps": 240,
                   "command_timeout": COMMAND_TIMEOUT},
        "planner": {"model_path": str(shipped_dynamics[1]),
                    "timing": "continuous", "samples": 100, "horizon": 10}})
    launcher = Launcher(graph, tmp_path / "logs", env={"ROS_DOMAIN_ID": str(domain_id)}).start()
    try:
        spin_until(node, lambda: reset.service_is_ready() and action.server_is_ready(), 120,
                   "the bridge and the planner")
        start = conv.scene_to_arrays(call_service(node, reset, ResetEpisode.Request(seed=5),
                                                  60, attempt=15).scene)
        goal = conv.SceneArrays(start.names, start.poses.copy(), start.bbox_min,
                                start.bbox_max, np.ones(3))
        goal.poses[:, 0] += 0.1
        assert send_goal(node, action, PushToGoal.Goal(goal=conv.arrays_to_scene(goal),
                                                       max_steps=500)).accepted

        def moved_since(t0):
            after = [p for t, p in track if t >= t0]
            return len(after) > 1 and np.linalg.norm(after[-1] - after[0]) > 0.01

        t0 = time.time()
        spin_until(node, lambda: moved_since(t0), 60, "the pusher moving")
        os.kill(launcher.pid("planner"), signal.SIGKILL)
        killed = time.time()

        def still():
            return [p for t, p in track if t > killed + COMMAND_TIMEOUT + 0.5]
        spin_until(node, lambda: len(still()) >= 10, 30, "ten states after the timeout")
        assert np.linalg.norm(np.ptp(np.stack(still()), axis=0)) < 1e-3
    finally:
        node.destroy_node()
        launcher.stop()
