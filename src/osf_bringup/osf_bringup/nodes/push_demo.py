"""push_demo: one simulated closed-loop episode of the node graph, on ground-truth state.

Starts the pybullet bridge (lock-step) and the planner as separate processes, the bridge's
/sim/ground_truth remapped onto /osf/scene (perception joins with its own launch), resets the
episode to a seeded start scene, draws a settled goal scene independently from the same
distribution, sends the push-to-goal action (50 actions), prints the error at every step and
writes a top-view PNG: start, goal and final object positions and the pusher's path.
Uses the cached full dynamics, else the quick ones, training the quick preset when none exist.
The steps: start the graph, wait for it, run the episode, report.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rclpy
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PointStamped
from rclpy.action import ActionClient
from rclpy.node import Node

from osf_bringup.demo import choose_dynamics, goal_arrangement, top_view
from osf_bringup.processes import NodeProcesses, executable
from osf_common.cache import default_cache_dir
from osf_common.task import EPISODE_ACTIONS, TASK_OBJECTS
from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.msg import SceneState
from osf_interfaces.srv import ResetEpisode
from osf_planner.push_planner import position_errors

ENDED = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED, GoalStatus.STATUS_CANCELED)


@dataclass
class EpisodeRecord:
    """What the demo saw of one episode, for its report."""

    start: conv.SceneArrays
    goal_poses: np.ndarray
    result: PushToGoal.Result
    seconds: float
    last_scene: conv.SceneArrays
    pusher_path: np.ndarray


def start_graph(args, names: list[str], model: Path) -> NodeProcesses:
    """The bridge (lock-step, ground truth as the scene) and the planner, as processes."""
    commands = {
        "bridge": [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
                   "-p", "render_width:=64", "-p", "render_height:=48",
                   "-p", f"objects:={names}", "-r", "/sim/ground_truth:=/osf/scene"],
        "planner": [executable("osf_planner", "planner"), "--ros-args",
                    "-p", f"model_path:={model}", "-p", f"seed:={args.seed}"]}
    env = {**os.environ, "ROS_DOMAIN_ID": str(args.domain_id)}
    graph = NodeProcesses(commands, Path(args.logs), env)
    print(f"push_demo: node logs in {graph.logs}/")
    return graph


class DemoClient(Node):
    """The user's side of the graph: reset the world, send the goal, watch the episode."""

    def __init__(self, graph: NodeProcesses):
        super().__init__("push_demo")
        self.graph = graph
        self.pusher_path: list[tuple[float, float]] = []
        self.scenes: list[SceneState] = []
        self.create_subscription(PointStamped, "/pusher/state",
                                 lambda m: self.pusher_path.append((m.point.x, m.point.y)), 100)
        self.create_subscription(SceneState, "/osf/scene", self.scenes.append, 10)
        self.reset_client = self.create_client(ResetEpisode, "/sim/reset_episode")
        self.action = ActionClient(self, PushToGoal, "/osf/push_to_goal")

    def _check_graph(self, when: str) -> None:
        dead = self.graph.dead()
        if dead:
            raise RuntimeError(f"{', '.join(dead)} stopped {when} (see {self.graph.logs}/)")

    def wait_for_graph(self, timeout: float = 60.0) -> None:
        t_wait = time.monotonic()
        while not (self.reset_client.service_is_ready() and self.action.server_is_ready()):
            rclpy.spin_once(self, timeout_sec=0.1)
            self._check_graph("while starting")
            if time.monotonic() - t_wait > timeout:
                raise RuntimeError(f"the bridge or the planner did not come up "
                                   f"(see {self.graph.logs}/)")

    def reset(self, seed: int, names: list[str]) -> conv.SceneArrays:
        future = self.reset_client.call_async(ResetEpisode.Request(seed=seed, object_names=names))
        rclpy.spin_until_future_complete(self, future, timeout_sec=60)
        if not future.done():
            raise RuntimeError("the bridge did not answer the reset")
        start = conv.scene_to_arrays(future.result().scene)
        self.pusher_path[:] = [tuple(start.pusher_position[:2])]
        return start

    def push_to_goal(self, goal: conv.SceneArrays, actions: int,
                     timeout: float) -> PushToGoal.Result:
        def feedback(msg):
            print(f"  step {msg.feedback.step:2d}: mean position error "
                  f"{msg.feedback.mean_position_error:.3f} m", flush=True)

        send = self.action.send_goal_async(PushToGoal.Goal(goal=conv.arrays_to_scene(goal),
                                                           max_steps=actions),
                                           feedback_callback=feedback)
        rclpy.spin_until_future_complete(self, send, timeout_sec=30)
        if not send.done():
            raise RuntimeError("the planner did not accept the goal")
        handle = send.result()
        deadline = time.monotonic() + timeout
        while handle.status not in ENDED:
            rclpy.spin_once(self, timeout_sec=0.1)
            self._check_graph("during the episode")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the episode did not end within {timeout} s")
        # The result is a service reply, which DDS can drop while discovery settles: ask again.
        for _ in range(10):
            result_future = handle.get_result_async()
            rclpy.spin_until_future_complete(self, result_future, timeout_sec=3.0)
            if result_future.done():
                return result_future.result().result
        raise RuntimeError("the planner never answered the result request")

    def last_scene(self) -> conv.SceneArrays:
        for _ in range(10):  # the scene after the planner's stop command
            rclpy.spin_once(self, timeout_sec=0.05)
        return conv.scene_to_arrays(self.scenes[-1])


def run_episode(client: DemoClient, args, names: list[str],
                goal_poses: np.ndarray) -> EpisodeRecord:
    start = client.reset(args.seed, names)
    goal = conv.SceneArrays(names, goal_poses, start.bbox_min, start.bbox_max,
                            np.ones(len(names)))
    initial = position_errors(start.poses, goal_poses)
    print(f"push_demo: seed {args.seed}, initial mean error {initial.mean():.3f} m "
          f"({', '.join(f'{n} {e:.3f}' for n, e in zip(names, initial, strict=True))})")
    t0 = time.monotonic()
    result = client.push_to_goal(goal, args.actions, args.timeout)
    seconds = time.monotonic() - t0
    return EpisodeRecord(start, goal_poses, result, seconds, client.last_scene(),
                         np.array(client.pusher_path))


def report(record: EpisodeRecord, names: list[str], plot: Path) -> None:
    initial = position_errors(record.start.poses, record.goal_poses)
    final = np.asarray(record.result.final_position_errors)
    print(f"push_demo: {record.result.steps} actions in {record.seconds:.0f} s; final mean "
          f"error {final.mean():.3f} m (initial {initial.mean():.3f} m): "
          f"{record.result.message}")
    last = record.last_scene
    final_xy = last.poses[[last.names.index(n) for n in names], :2]
    print("push_demo: final positions " + ", ".join(
        f"{n} ({x:.3f}, {y:.3f})" for n, (x, y) in zip(names, final_xy, strict=True)))
    top_view(plot, names, record.start.poses[:, :2], record.goal_poses[:, :2], final_xy,
             record.pusher_path)
    print(f"push_demo: top view written to {plot}")


def run(args) -> int:
    names = list(args.objects)
    model = choose_dynamics(default_cache_dir())
    goal_poses = goal_arrangement(args.seed, names)
    with start_graph(args, names, model) as graph:
        rclpy.init(domain_id=args.domain_id)
        client = DemoClient(graph)
        try:
            client.wait_for_graph()
            record = run_episode(client, args, names, goal_poses)
        finally:
            client.destroy_node()
            rclpy.try_shutdown()
    report(record, names, Path(args.plot))
    return 0 if record.result.success else 1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objects", nargs="+", default=list(TASK_OBJECTS))
    p.add_argument("--actions", type=int, default=EPISODE_ACTIONS)
    p.add_argument("--plot", default="demo_top_view.png")
    p.add_argument("--domain-id", type=int, default=42)
    p.add_argument("--timeout", type=float, default=600.0)
    p.add_argument("--logs", default="push_demo_logs", help="folder for the nodes' logs")
    args = p.parse_args(argv)
    try:
        return run(args)
    except (RuntimeError, FileNotFoundError, OSError) as err:
        print(f"push_demo: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
