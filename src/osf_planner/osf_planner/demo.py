"""push_demo: one simulated closed-loop episode of the node graph, on ground-truth state.

Starts the pybullet bridge (lock-step) and the planner as separate processes, the bridge's
/sim/ground_truth remapped onto /osf/scene (perception joins with its own launch), resets the
episode to a seeded start scene, draws a settled goal scene independently from the same
distribution, sends the push-to-goal action (50 actions), prints the error at every step and
writes a top-view PNG: start, goal and final object positions and the pusher's path.
Uses the cached full dynamics, else the quick ones, training the quick preset when none exist.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np


def _dynamics(cache: Path) -> Path:
    from osf_planner.propnet.model import DynamicsFileError, PropNetDynamics
    from osf_planner.propnet.training import PRESETS, model_path, train_dynamics

    for preset in ("full", "quick"):
        try:
            PropNetDynamics.load(model_path(cache, preset))
            return model_path(cache, preset)
        except DynamicsFileError as err:
            if model_path(cache, preset).is_file():
                print(f"push_demo: {err}", flush=True)
    print("push_demo: no usable trained dynamics in the cache; training the quick preset "
          "(about 2 minutes)", flush=True)
    train_dynamics(PRESETS["quick"], cache)
    return model_path(cache, "quick")


def _goal(seed: int, names: list[str]) -> np.ndarray:
    """A settled goal arrangement drawn independently of the start."""
    from osf_sim_bridge.catalogue import object_spec
    from osf_sim_bridge.scenes import sample_scene
    from osf_sim_bridge.world import World

    with World() as world:
        layout = sample_scene(np.random.default_rng(seed + 10_000),
                              [object_spec(n) for n in names])
        world.reset(names, layout.poses)
        return world.object_poses()


def top_view(path: Path, names, start, goal, final, pusher, size: int = 600,
             extent: float = 0.3) -> None:
    """Top view of the table: goal (hollow), start (grey), final (filled), pusher path."""
    img = np.full((size, size, 3), 255, np.uint8)

    def px(xy):
        return (int(round((xy[0] + extent) / (2 * extent) * (size - 1))),
                int(round((extent - xy[1]) / (2 * extent) * (size - 1))))

    for k in range(-3, 4):
        c = k * 0.1
        cv2.line(img, px((c, -extent)), px((c, extent)), (235, 235, 235), 1)
        cv2.line(img, px((-extent, c)), px((extent, c)), (235, 235, 235), 1)
    colours = [(40, 40, 220), (40, 160, 40), (220, 120, 30), (160, 40, 160)]
    for i in range(1, len(pusher)):
        cv2.line(img, px(pusher[i - 1]), px(pusher[i]), (120, 120, 120), 1, cv2.LINE_AA)
    for k, name in enumerate(names):
        colour = colours[k % len(colours)]
        cv2.circle(img, px(start[k]), 6, (170, 170, 170), -1, cv2.LINE_AA)
        cv2.circle(img, px(goal[k]), 11, colour, 2, cv2.LINE_AA)
        cv2.circle(img, px(final[k]), 6, colour, -1, cv2.LINE_AA)
        cv2.line(img, px(start[k]), px(final[k]), (170, 170, 170), 1, cv2.LINE_AA)
        cv2.putText(img, name, (10, 20 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1,
                    cv2.LINE_AA)
    cv2.putText(img, "grey: start, ring: goal, dot: final, line: pusher", (10, size - 12),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (90, 90, 90), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def _executable(package: str, name: str) -> str:
    prefix = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    for root in prefix:
        candidate = Path(root) / "lib" / package / name
        if candidate.exists():
            return str(candidate)
    raise FileNotFoundError(f"{package}/{name} is not installed (source tools/env.sh)")


def run(args) -> int:
    import rclpy
    from action_msgs.msg import GoalStatus
    from geometry_msgs.msg import PointStamped
    from rclpy.action import ActionClient
    from rclpy.node import Node

    from osf_interfaces import conversions as conv
    from osf_interfaces.action import PushToGoal
    from osf_interfaces.msg import SceneState
    from osf_interfaces.srv import ResetEpisode
    from osf_planner.planner import position_errors
    from osf_sim_bridge.shards import default_cache_dir

    names = list(args.objects)
    model = _dynamics(default_cache_dir())
    goal_poses = _goal(args.seed, names)
    env = {**os.environ, "ROS_DOMAIN_ID": str(args.domain_id)}
    logs = Path(args.logs)
    logs.mkdir(parents=True, exist_ok=True)
    commands = {
        "bridge": [_executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
                   "-p", "render_width:=64", "-p", "render_height:=48",
                   "-p", f"objects:={names}", "-r", "/sim/ground_truth:=/osf/scene"],
        "planner": [_executable("osf_planner", "planner"), "--ros-args",
                    "-p", f"model_path:={model}", "-p", f"seed:={args.seed}"]}
    procs = []
    for name, command in commands.items():
        with open(logs / f"{name}.log", "w") as log:
            procs.append(subprocess.Popen(command, env=env, stdout=log,
                                          stderr=subprocess.STDOUT))
    print(f"push_demo: node logs in {logs}/")
    rclpy.init(domain_id=args.domain_id)
    node = Node("push_demo")
    try:
        pusher_path, scenes = [], []
        node.create_subscription(PointStamped, "/pusher/state",
                                 lambda m: pusher_path.append((m.point.x, m.point.y)), 100)
        node.create_subscription(SceneState, "/osf/scene", scenes.append, 10)
        reset = node.create_client(ResetEpisode, "/sim/reset_episode")
        action = ActionClient(node, PushToGoal, "/osf/push_to_goal")
        t_wait = time.monotonic()
        while not (reset.service_is_ready() and action.server_is_ready()):
            rclpy.spin_once(node, timeout_sec=0.1)
            if any(p.poll() is not None for p in procs) or time.monotonic() - t_wait > 60:
                raise RuntimeError(f"the bridge or the planner did not come up (see {logs}/)")
        future = reset.call_async(ResetEpisode.Request(seed=args.seed, object_names=names))
        rclpy.spin_until_future_complete(node, future, timeout_sec=60)
        start = conv.scene_to_arrays(future.result().scene)
        goal = conv.SceneArrays(names, goal_poses, start.bbox_min, start.bbox_max,
                                np.ones(len(names)))
        initial = position_errors(start.poses, goal_poses)
        print(f"push_demo: seed {args.seed}, initial mean error {initial.mean():.3f} m "
              f"({', '.join(f'{n} {e:.3f}' for n, e in zip(names, initial, strict=True))})")
        pusher_path.clear()
        pusher_path.append(tuple(start.pusher_position[:2]))

        def feedback(msg):
            print(f"  step {msg.feedback.step:2d}: mean position error "
                  f"{msg.feedback.mean_position_error:.3f} m", flush=True)

        t0 = time.monotonic()
        send = action.send_goal_async(PushToGoal.Goal(goal=conv.arrays_to_scene(goal),
                                                      max_steps=args.actions),
                                      feedback_callback=feedback)
        rclpy.spin_until_future_complete(node, send, timeout_sec=30)
        handle = send.result()
        deadline = time.monotonic() + args.timeout
        while handle.status not in (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED,
                                    GoalStatus.STATUS_CANCELED):
            rclpy.spin_once(node, timeout_sec=0.1)
            if any(p.poll() is not None for p in procs):
                raise RuntimeError(f"a node stopped during the episode (see {logs}/)")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the episode did not end within {args.timeout} s")
        # The result is a service reply, which DDS can drop while discovery settles: ask again.
        for _ in range(10):
            result_future = handle.get_result_async()
            rclpy.spin_until_future_complete(node, result_future, timeout_sec=3.0)
            if result_future.done():
                break
        else:
            raise RuntimeError("the planner never answered the result request")
        result = result_future.result().result
        final = np.asarray(result.final_position_errors)
        print(f"push_demo: {result.steps} actions in {time.monotonic() - t0:.0f} s; final mean "
              f"error {final.mean():.3f} m (initial {initial.mean():.3f} m): {result.message}")
        for _ in range(10):  # the scene after the planner's stop command
            rclpy.spin_once(node, timeout_sec=0.05)
        last = conv.scene_to_arrays(scenes[-1])
        final_xy = last.poses[[last.names.index(n) for n in names], :2]
        print("push_demo: final positions " + ", ".join(
            f"{n} ({x:.3f}, {y:.3f})" for n, (x, y) in zip(names, final_xy, strict=True)))
        top_view(Path(args.plot), names, start.poses[:, :2], goal_poses[:, :2], final_xy,
                 np.array(pusher_path))
        print(f"push_demo: top view written to {args.plot}")
        return 0 if result.success else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def main(argv=None) -> int:
    from osf_planner.task import EPISODE_ACTIONS, TASK_OBJECTS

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
