"""The planner node over ROS, as its installed executable, with the shipped dynamics."""

import re
import time

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PointStamped, TwistStamped
from rcl_interfaces.msg import Log
from rclpy.action import ActionClient

from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.msg import SceneState
from osf_interfaces.srv import ResetEpisode

from ros_harness import (
    NodeProcess,
    action_result,
    call_service,
    executable,
    send_goal,
    spin_until,
)


@pytest.fixture
def planner_command(shipped_dynamics):
    _, path = shipped_dynamics
    return [executable("osf_planner", "planner"), "--ros-args",
            "-p", f"model_path:={path}",
            "-p", "samples:=64", "-p", "horizon:=8", "-p", "scene_samples:=16"]


class Commands:
    def __init__(self, node):
        self.received = []
        node.create_subscription(TwistStamped, "/pusher/cmd_vel",
                                 lambda m: self.received.append((time.monotonic(), m)), 50)

    def velocities(self):
        return np.array([[m.twist.linear.x, m.twist.linear.y] for _, m in self.received])


def wait_future(node, future, timeout, what):
    spin_until(node, future.done, timeout, what)
    return future.result()


def test_push_to_goal_round_trip_with_the_bridge(ros_context, planner_command):
    context, domain_id = ros_context
    node = rclpy.create_node("planner_test", context=context)
    bridge = [executable("osf_sim_bridge", "pybullet_bridge"), "--ros-args",
              "-p", "render_width:=64", "-p", "render_height:=48", "-p", "settle_steps:=240",
              "-r", "/sim/ground_truth:=/osf/scene"]
    commands = Commands(node)
    truth = []
    node.create_subscription(SceneState, "/osf/scene", truth.append, 10)
    reset = node.create_client(ResetEpisode, "/sim/reset_episode")
    client = ActionClient(node, PushToGoal, "/osf/push_to_goal")
    with NodeProcess(bridge, domain_id) as b, NodeProcess(planner_command, domain_id) as p:
        try:
            spin_until(node, lambda: reset.service_is_ready() and client.server_is_ready(),
                       60.0, "the bridge's reset service and the planner's action")
            start = conv.scene_to_arrays(call_service(node, reset,
                                                      ResetEpisode.Request(seed=3)).scene)
            goal = conv.SceneArrays(start.names, start.poses.copy(), start.bbox_min,
                                    start.bbox_max, np.ones(3))
            goal.poses[0, 0] += 0.05
            feedback = []
            handle = send_goal(node, client,
                               PushToGoal.Goal(goal=conv.arrays_to_scene(goal), max_steps=4),
                               feedback_callback=lambda m: feedback.append(m.feedback))
            assert handle.accepted
            answer = action_result(node, handle, 90)
            assert answer.status == GoalStatus.STATUS_SUCCEEDED, answer.result.message
            result = answer.result
            assert result.success and result.steps == 4
            assert list(result.object_names) == start.names
            assert len(result.final_position_errors) == 3
            assert abs(result.final_position_errors[1]) < 0.05  # objects are where they were
            assert feedback and all(f.mean_position_error > 0 for f in feedback)
            # Lock-step: the world moved exactly the four planned actions, each a push, and
            # no stop followed (it would have been a fifth action).
            spin_until(node, lambda: len(truth) and truth[-1].step >= start.step + 4, 10,
                       "the world's state after the fourth action")
            commands_then = len(commands.received)
            quiet = time.monotonic() + 2.0
            spin_until(node, lambda: time.monotonic() > quiet, 5, "two quiet seconds")
            v = commands.velocities()
            assert len(commands.received) == commands_then == 4
            assert np.all(np.isfinite(v)) and np.all(np.linalg.norm(v, axis=1) <= 0.45 + 1e-9)
            assert np.all(np.linalg.norm(v, axis=1) > 0)
            assert truth[-1].step == start.step + 4
            # Each command was followed by one of the next replan's two MPPI updates, made
            # from the predicted scene, so the later scenes waited for the other one only,
            # with scene_samples (16 of the 64 samples).
            planned = re.findall(r"action (\d) planned in [\d.]+ s \((\d) of 2 updates looked "
                                 r"ahead(?: on (\d+) samples)?; (\d+) samples from the scene\)",
                                 p.so_far())
            assert planned == [("1", "0", "", "64"), ("2", "1", "64", "16"),
                               ("3", "1", "64", "16"), ("4", "1", "64", "16")], planned

            # Cancelling stops the pusher at once.
            handle = send_goal(node, client,
                               PushToGoal.Goal(goal=conv.arrays_to_scene(goal), max_steps=200))
            spin_until(node, lambda: len(commands.received) >= 8, 30, "pushing")
            wait_future(node, handle.cancel_goal_async(), 30, "the cancel")
            answer = action_result(node, handle, 30)
            assert answer.status == GoalStatus.STATUS_CANCELED
            spin_until(node, lambda: np.all(commands.velocities()[-1] == 0), 10, "a stop")
            assert b.proc.poll() is None and p.proc.poll() is None
        except Exception:
            p.stop()
            print("planner log:\n" + p.output())
            raise
        finally:
            node.destroy_node()


def test_a_stale_scene_stops_the_pusher_and_bad_goals_are_refused(ros_context,
                                                                   planner_command):
    context, domain_id = ros_context
    node = rclpy.create_node("stale_test", context=context)
    commands = Commands(node)
    scene_pub = node.create_publisher(SceneState, "/osf/scene", 10)
    goal_pub = node.create_publisher(SceneState, "/osf/goal", 10)
    box = ("003_cracker_box", np.array([[0.0, 0.0, 0.105, 0, 0, 0, 1.0]]))
    scene = conv.SceneArrays([box[0]], box[1], np.array([[-0.08, -0.03, -0.105]]),
                             np.array([[0.08, 0.03, 0.105]]), np.ones(1),
                             np.array([-0.15, 0.0, 0.002]), 0)
    pusher_pub = node.create_publisher(PointStamped, "/pusher/state", 10)
    logs = []
    node.create_subscription(Log, "/rosout", lambda m: logs.append(m.msg)
                             if m.name == "planner" else None, 50)

    def publish_scene():
        stamp = node.get_clock().now().to_msg()
        pusher_pub.publish(conv.array_to_pusher_state(scene.pusher_position, stamp))
        scene_pub.publish(conv.arrays_to_scene(scene, stamp))

    command = planner_command + ["-p", "scene_timeout:=0.5", "-p", "timing:=continuous"]
    with NodeProcess(command, domain_id) as p:
        try:
            spin_until(node, lambda: goal_pub.get_subscription_count() > 0
                       and scene_pub.get_subscription_count() > 0
                       and pusher_pub.get_subscription_count() > 0, 60.0, "the planner")
            bad = conv.SceneArrays(["024_bowl"], box[1], scene.bbox_min, scene.bbox_max,
                                   np.ones(1))
            # The bad goal meets a scene (sent until the planner says it refused the goal),
            # then the good one comes: ordered by what the planner logs, not by sleeps.
            goal_pub.publish(conv.arrays_to_scene(bad))     # not in the scene: refused
            last = [0.0]

            def refused():
                if time.monotonic() - last[0] > 0.1:
                    last[0] = time.monotonic()
                    publish_scene()
                return any("lacks the goal's objects 024_bowl" in m for m in logs)
            spin_until(node, refused, 30, "the planner's refusal of the bad goal")
            goal = conv.SceneArrays([box[0]], box[1] + [0.06, 0, 0, 0, 0, 0, 0],
                                    scene.bbox_min, scene.bbox_max, np.ones(1))
            publish_scene()
            scene_sent = time.monotonic()
            goal_pub.publish(conv.arrays_to_scene(goal))
            # (The refused goal, and a goal that comes before its scene, send stop commands.)
            def pushes():
                return [t for t, m in commands.received if m.twist.linear.x != 0
                        or m.twist.linear.y != 0]
            spin_until(node, lambda: pushes(), 30, "a push command")
            # No scene follows: within the timeout the pusher is told to stop.
            spin_until(node, lambda: commands.received[-1][0] > pushes()[-1]
                       and np.all(commands.velocities()[-1] == 0), 5, "a stop command")
            # ... not before the scene is scene_timeout old (planning time does not count).
            assert commands.received[-1][0] - scene_sent >= 0.45
            v = commands.velocities()
            assert np.all(np.isfinite(v)) and np.all(np.linalg.norm(v, axis=1) <= 0.45 + 1e-9)
            assert p.proc.poll() is None
        finally:
            node.destroy_node()
        p.stop()
        log = p.output()
    assert "lacks the goal's objects 024_bowl" in log and "no fresh scene" in log, log
