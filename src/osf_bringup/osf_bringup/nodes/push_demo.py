"""push_demo: one simulated pushing episode of the whole node graph, judged on ground truth.

By default it runs the perception graph (``graphs/sim_perception.yaml``): the pybullet bridge
in lock-step with its cameras at their native 640x480, camera_ingest, the estimator (KiloOSF
models) and the planner; ``--ground-truth`` runs the planner on the simulator's state instead
(``graphs/sim_ground_truth.yaml``). It resets a seeded start scene, draws a settled goal scene
independently from the same distribution, sends the push-to-goal action, and prints after every
action the true mean position error (from /sim/ground_truth) and how far the estimate is from
the truth. It writes a top view (outlines of start, goal, end and the estimate's end, and the
pusher's path) and, with perception, the estimate drawn over one camera at the start and the
end. Models: the cached full ones, else the quick ones, trained when missing.
The steps: start the graph, wait for it, run the episode, report.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rclpy
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PointStamped
from rclpy.action import ActionClient
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from osf_bringup.demo import (
    choose_dynamics,
    choose_kiloosf,
    goal_arrangement,
    top_view,
    write_png,
)
from osf_bringup.graph import GraphFile
from osf_bringup.launcher import GraphStopped, Launcher
from osf_bringup.nodes.operator import ready_arm
from osf_common.cache import default_cache_dir
from osf_common.nodes import replies
from osf_common.share import installed_file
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
    truth: conv.SceneArrays
    estimate: conv.SceneArrays | None
    pusher_path: np.ndarray


def start_graph(args, names: list[str], model: Path, kiloosf: str | None) -> Launcher:
    """The rig's graph file with this episode's objects, models and seed (started by
    ``with``)."""
    overrides = {"bridge": {"objects": names},
                 "planner": {"model_path": str(model), "seed": args.seed}}
    if kiloosf is not None:
        overrides["estimator"] = {"objects": names, "preset": kiloosf}
    graph_file = args.graph or installed_file(
        "osf_bringup", "graphs/" + ("sim_ground_truth.yaml" if args.ground_truth
                                    else "sim_perception.yaml"))
    graph = GraphFile.load(graph_file, overrides)
    launcher = Launcher(graph, args.logs, env={"ROS_DOMAIN_ID": str(args.domain_id)})
    print(f"push_demo: {Path(graph_file).name}: {', '.join(n.name for n in graph.nodes)}; "
          f"node logs in {launcher.logs}/")
    return launcher


class DemoClient(Node):
    """The user's side of the graph: reset the world, send the goal, watch the episode."""

    def __init__(self, graph: Launcher, ground_truth: bool):
        super().__init__("push_demo")
        self.graph = graph
        self.pusher_path: list[tuple[float, float]] = []
        self.scenes: list[SceneState] = []      # what the planner sees
        self.truth: list[SceneState] = []       # the simulator's state
        self.overlays: list[Image] = []
        self.create_subscription(PointStamped, "/pusher/state",
                                 lambda m: self.pusher_path.append((m.point.x, m.point.y)), 100)
        self.create_subscription(SceneState, "/osf/scene", self.scenes.append, 10)
        truth_topic = "/osf/scene" if ground_truth else "/sim/ground_truth"
        self.create_subscription(SceneState, truth_topic, self.truth.append, 10)
        if not ground_truth:
            self.create_subscription(Image, "/osf/debug/overlay", self.overlays.append, 2)
        self.reset_client = self.create_client(ResetEpisode, "/sim/reset_episode")
        self.action = ActionClient(self, PushToGoal, "/osf/push_to_goal")

    def _check_graph(self) -> None:
        for event in self.graph.poll():      # restarts respawned nodes; raises if one is lost
            print(f"push_demo: {event}", flush=True)

    def wait_for_graph(self, timeout: float = 120.0) -> None:
        t_wait = time.monotonic()
        while not (self.reset_client.service_is_ready() and self.action.server_is_ready()):
            rclpy.spin_once(self, timeout_sec=0.1)
            self._check_graph()
            if time.monotonic() - t_wait > timeout:
                raise RuntimeError(f"the bridge or the planner did not come up "
                                   f"(see {self.graph.logs}/)")

    def reset(self, seed: int, names: list[str]):
        """The start scene, and the stamp the world published it with."""
        try:   # a reset to a seed may run twice: asking again is safe
            answer = replies.call_service(self, self.reset_client,
                                          ResetEpisode.Request(seed=seed, object_names=names),
                                          timeout=60, attempt=15)
        except replies.NoReply as err:
            raise RuntimeError(f"the bridge did not reset the episode: {err}") from None
        if not answer.success:
            raise RuntimeError(f"the bridge did not reset the episode: {answer.message}")
        scene = answer.scene
        start = conv.scene_to_arrays(scene)
        self.pusher_path[:] = [tuple(start.pusher_position[:2])]
        return start, scene.header.stamp

    def ready_arm(self, timeout: float = 20.0) -> None:
        """Where an arm driver runs (``viperx_driver``), resume it as its operator would and
        wait until it is ready (``operator.ready_arm``)."""
        if any(n.name == "viperx_driver" for n in self.graph.graph.nodes):
            ready_arm(self, self.settle, timeout)

    def estimate_picture(self, timeout: float) -> np.ndarray | None:
        """The estimator's latest estimate drawn over its first camera (BGR), asked for: it
        is not streamed, since a render after every scene cost more than the tracking. None
        (and a line saying why) where the estimator cannot give one."""
        client = self.create_client(Trigger, "/osf/debug/render_overlay")
        before = len(self.overlays)
        try:
            answer = replies.call_service(self, client, Trigger.Request(), timeout=timeout,
                                          attempt=timeout)
        except replies.NoReply as err:
            print(f"push_demo: no picture of the estimate: {err}", flush=True)
            return None
        finally:
            self.destroy_client(client)
        if not answer.success:
            print(f"push_demo: no picture of the estimate: {answer.message}", flush=True)
            return None
        deadline = time.monotonic() + 10.0
        while len(self.overlays) == before and time.monotonic() < deadline:
            rclpy.spin_once(self, timeout_sec=0.05)
        if len(self.overlays) == before:
            print("push_demo: the estimator drew the estimate, but the picture did not arrive",
                  flush=True)
            return None
        return conv.image_to_numpy(self.overlays[-1], "rgb8")[..., ::-1]

    def wait_for_scene(self, stamp, timeout: float) -> None:
        """Until the planner's scene of the world's state ``stamp`` (lock-step) or of a later
        one (a continuous world runs on and stamps every frame anew) has arrived."""
        deadline = time.monotonic() + timeout
        since = conv.time_to_seconds(stamp) - 1e-6
        while not any(conv.time_to_seconds(s.header.stamp) >= since for s in self.scenes):
            rclpy.spin_once(self, timeout_sec=0.1)
            self._check_graph()
            if time.monotonic() > deadline:
                raise RuntimeError(f"no scene of the start state within {timeout:.0f} s "
                                   f"(see {self.graph.logs}/)")

    def push_to_goal(self, goal: conv.SceneArrays, actions: int,
                     timeout: float) -> PushToGoal.Result:
        def feedback(msg):
            line = (f"  step {msg.feedback.step:2d}: planner's error "
                    f"{msg.feedback.mean_position_error:.3f} m")
            if self.truth:
                true = conv.scene_to_arrays(self.truth[-1])
                idx = [true.names.index(n) for n in goal.names]
                line += (f", true error "
                         f"{position_errors(true.poses[idx], goal.poses).mean():.3f} m")
            print(line, flush=True)

        try:
            handle = replies.send_goal(self, self.action,
                                       PushToGoal.Goal(goal=conv.arrays_to_scene(goal),
                                                       max_steps=actions),
                                       feedback_callback=feedback, timeout=30)
        except replies.NoReply as err:
            raise RuntimeError(f"the planner did not answer the goal: {err}") from None
        if not handle.accepted:
            raise RuntimeError("the planner rejected the goal")
        deadline = time.monotonic() + timeout
        while handle.status not in ENDED:
            rclpy.spin_once(self, timeout_sec=0.1)
            self._check_graph()
            if time.monotonic() > deadline:
                raise RuntimeError(f"the episode did not end within {timeout} s")
        try:
            return replies.action_result(self, handle, timeout=30, attempt=3).result
        except replies.NoReply as err:
            raise RuntimeError(f"the planner never gave the result: {err}") from None

    def settle(self, seconds: float = 0.5) -> None:
        """Take in what is still on its way (the last scene, overlay, pusher state)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self, timeout_sec=0.05)


def run_episode(client: DemoClient, args, names: list[str],
                goal_poses: np.ndarray) -> EpisodeRecord:
    client.ready_arm(timeout=120.0)   # before the reset: see operator.ready_arm
    start, start_stamp = client.reset(args.seed, names)
    goal = conv.SceneArrays(names, goal_poses, start.bbox_min, start.bbox_max,
                            np.ones(len(names)))
    initial = position_errors(start.poses, goal_poses)
    print(f"push_demo: seed {args.seed}, initial mean error {initial.mean():.3f} m "
          f"({', '.join(f'{n} {e:.3f}' for n, e in zip(names, initial, strict=True))})")
    if not args.ground_truth:
        t0 = time.monotonic()
        client.wait_for_scene(start_stamp, args.timeout)
        print(f"push_demo: first estimate in {time.monotonic() - t0:.0f} s", flush=True)
        # Answered once the estimator's light search (right after the first scene) is done.
        picture = client.estimate_picture(args.timeout)
        if picture is not None:
            write_png(Path(args.estimate_plot.replace("{when}", "start")), picture)
    client.ready_arm()
    t0 = time.monotonic()
    result = client.push_to_goal(goal, args.actions, args.timeout)
    seconds = time.monotonic() - t0
    client.settle()
    truth = conv.scene_to_arrays(client.truth[-1])
    estimate = None if args.ground_truth else conv.scene_to_arrays(client.scenes[-1])
    if not args.ground_truth:
        picture = client.estimate_picture(60.0)
        if picture is not None:
            write_png(Path(args.estimate_plot.replace("{when}", "end")), picture)
    return EpisodeRecord(start, goal_poses, result, seconds, truth, estimate,
                         np.array(client.pusher_path))


FALLEN_DEG = 30.0


def tilt_degrees(start: np.ndarray, final: np.ndarray) -> np.ndarray:
    """Per object, how far its up axis turned from the start ((N, 7) poses, degrees)."""
    up0 = Rotation.from_quat(start[:, 3:]).apply([0.0, 0.0, 1.0])
    up1 = Rotation.from_quat(final[:, 3:]).apply([0.0, 0.0, 1.0])
    return np.degrees(np.arccos(np.clip(np.sum(up0 * up1, axis=1), -1.0, 1.0)))


def report(record: EpisodeRecord, names: list[str], plot: Path) -> None:
    initial = position_errors(record.start.poses, record.goal_poses)
    truth = record.truth
    final = truth.poses[[truth.names.index(n) for n in names]]
    true_final = position_errors(final, record.goal_poses)
    print(f"push_demo: {record.result.steps} actions in {record.seconds:.0f} s; final mean "
          f"error {true_final.mean():.3f} m on the simulator's ground truth (initial "
          f"{initial.mean():.3f} m): {record.result.message}")
    estimate = None
    if record.estimate is not None:
        est = record.estimate
        estimate = est.poses[[est.names.index(n) for n in names]]
        print(f"push_demo: the final estimate is {position_errors(estimate, final).mean():.3f}"
              f" m from the truth")
    tilts = tilt_degrees(record.start.poses[[record.start.names.index(n) for n in names]],
                         final)
    fallen = [f"{n} ({t:.0f} deg)" for n, t in zip(names, tilts, strict=True) if t > FALLEN_DEG]
    if fallen:   # the dynamics never saw an object on its side: no plan pushes it back
        print("push_demo: fell over or tipped: " + ", ".join(fallen))
    print("push_demo: final positions " + ", ".join(
        f"{n} ({x:.3f}, {y:.3f})" for n, (x, y) in zip(names, final[:, :2], strict=True)))
    top_view(plot, names, record.start.poses, record.goal_poses, final, record.pusher_path,
             record.start.bbox_min, record.start.bbox_max, estimate)
    print(f"push_demo: top view written to {plot}")


def run(args) -> int:
    names = list(args.objects)
    cache = default_cache_dir()
    model = choose_dynamics(cache)
    kiloosf = None if args.ground_truth else choose_kiloosf(cache, names)
    goal_poses = goal_arrangement(args.seed, names)
    with start_graph(args, names, model, kiloosf) as graph:
        rclpy.init(domain_id=args.domain_id)
        client = DemoClient(graph, args.ground_truth)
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
    p.add_argument("--ground-truth", action="store_true",
                   help="plan on the simulator's state, without perception")
    p.add_argument("--graph", help="another graph file of the simulated rig")
    p.add_argument("--plot", default="demo_top_view.png")
    p.add_argument("--estimate-plot", default="demo_estimate_{when}.png",
                   help="the estimate over one camera; {when} is start or end")
    p.add_argument("--domain-id", type=int, default=42)
    p.add_argument("--timeout", type=float, default=600.0)
    p.add_argument("--logs", default="push_demo_logs", help="folder for the nodes' logs")
    args = p.parse_args(argv)
    try:
        return run(args)
    except (RuntimeError, FileNotFoundError, OSError, GraphStopped, ValueError) as err:
        print(f"push_demo: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        print("push_demo: stopped by Ctrl-C or a signal; the graph was shut down",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
