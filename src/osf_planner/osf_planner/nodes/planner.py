"""planner: /osf/scene and /osf/goal in, /pusher/cmd_vel out, one command per action.

An episode starts from the push-to-goal action (feedback every step, result with the final
errors, cancellable) or from a scene on /osf/goal. In closed-loop mode every new scene (a new
step or stamp) is replanned from by MPPI over the PropNet dynamics; in open-loop mode (the
paper's real-robot mode) the whole sequence is planned once from the first scene and then
played, one action per new scene. A scene older than scene_timeout stops the pusher (a zero
command) until a fresh one arrives; a command is never NaN and never over max_speed.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from geometry_msgs.msg import TwistStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

from osf_common.cache import default_cache_dir
from osf_common.nodes.parameters import declare_settings
from osf_common.nodes.runner import run_node
from osf_common.task import EPISODE_ACTIONS
from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.msg import SceneState
from osf_planner.mppi import MPPIConfig, samples_for
from osf_planner.propnet.model import DynamicsFileError, PropNetDynamics, model_path
from osf_planner.propnet.rotations import rotation_between
from osf_planner.push_planner import CostConfig, PlanningError, PushPlanner, position_errors

MODES = ("closed_loop", "open_loop")


@dataclass(frozen=True)
class PlannerSettings:
    preset: str = "full"
    model_path: str = ""            # empty: the cache's dynamics/propnet.<preset>.pt
    mode: str = "closed_loop"
    samples: int = 0                # 0: the appendix's count for the goal's number of objects
    open_loop_iterations: int = 10
    seed: int = 0
    scene_timeout: float = 1.0
    max_speed: float = 0.45
    episode_actions: int = EPISODE_ACTIONS
    position_tolerance: float = 0.0

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")


PARAMETERS = {
    "preset": "which trained dynamics to load: quick or full",
    "model_path": "dynamics model file; empty = the cache's dynamics/propnet.<preset>.pt",
    "mode": "closed_loop: replan after every action; open_loop: plan once, then play the "
            "sequence",
    "samples": "MPPI samples; 0 = 800 for 3 objects, else 400",
    "open_loop_iterations": "open loop: MPPI iterations on the first scene",
    "seed": "MPPI seed",
    "scene_timeout": "seconds without a fresh scene before the pusher is stopped",
    "max_speed": "never command a faster pusher, m/s",
    "episode_actions": "actions per episode when the goal comes on /osf/goal or max_steps is 0",
    "position_tolerance": "stop early when the mean position error is below, m; 0 = never",
}
MPPI_PARAMETERS = {
    "horizon": "MPPI horizon, actions",
    "gamma": "MPPI temperature on normalised costs",
    "noise_variance": "sampling noise variance per action dimension, (m/s)^2",
    "beta": "noise correlation between consecutive steps",
    "action_limit": "velocity bound per axis, m/s",
    "cost_scale": "gamma's costs are divided by median - min (median) or max - min (range) "
                  "over the samples",
    "iterations": "closed loop: MPPI updates per replan",
}
COST_PARAMETERS = {
    "final_weight": "weight of the horizon's end",
    "orientation_weight": "cost in metres per radian of orientation error",
    "approach_weight": "cost in metres per metre from the pusher to the spot behind the object "
                       "farthest from its goal",
}


@dataclass
class PushEpisode:
    """One push-to-goal run: its goal, its budget, and how far it has got."""

    goal: conv.SceneArrays
    max_steps: int
    tolerance: float
    steps: int = 0
    done: threading.Event = field(default_factory=threading.Event)
    message: str = ""
    success: bool = False
    plan: np.ndarray | None = None        # open loop: the whole sequence
    last_scene_key: tuple | None = None
    errors: np.ndarray | None = None


class Planner(Node):
    def __init__(self):
        super().__init__("planner")
        self._group = ReentrantCallbackGroup()
        self._read_parameters()
        self.dynamics = PropNetDynamics.load(self.model_path)
        self.scene: conv.SceneArrays | None = None
        self.scene_time = -math.inf
        self.scene_key = None
        self.episode: PushEpisode | None = None
        self._lock = threading.RLock()
        self._stopped_for_staleness = False
        self._last_stop = -math.inf
        self.cmd_pub = self.create_publisher(TwistStamped, "/pusher/cmd_vel", 10)
        self.create_subscription(SceneState, "/osf/scene", self._on_scene, 10,
                                 callback_group=self._group)
        self.create_subscription(SceneState, "/osf/goal", self._on_goal_topic, 10,
                                 callback_group=self._group)
        self.create_timer(0.1, self._watchdog, callback_group=self._group)
        self._server = ActionServer(self, PushToGoal, "/osf/push_to_goal", self._execute,
                                    goal_callback=lambda _: GoalResponse.ACCEPT,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT,
                                    callback_group=self._group)
        self.get_logger().info(f"{self.mode} planner with {self.model_path}: horizon "
                               f"{self.mppi.horizon}, samples "
                               f"{'auto' if self.mppi_samples_auto else self.mppi.samples}")

    def _read_parameters(self) -> None:
        s = self.settings = declare_settings(self, PlannerSettings(), PARAMETERS)
        self.model_path = (Path(s.model_path) if s.model_path
                           else model_path(default_cache_dir(), s.preset))
        self.mode, self.seed = s.mode, s.seed
        self.scene_timeout, self.max_speed = s.scene_timeout, s.max_speed
        self.episode_actions = s.episode_actions
        self.open_loop_iterations = s.open_loop_iterations
        self.mppi = declare_settings(self, replace(MPPIConfig(), samples=max(s.samples, 2)),
                                     MPPI_PARAMETERS)
        self.mppi_samples_auto = s.samples == 0
        self.cost = declare_settings(self, CostConfig(), COST_PARAMETERS)

    # --- commands --------------------------------------------------------------------------
    def _publish(self, v) -> None:
        v = np.asarray(v, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(v)):
            self.get_logger().error(f"refusing to command a NaN velocity {v.tolist()}: stop")
            v = np.zeros(2)
        speed = float(np.linalg.norm(v))
        if speed > self.max_speed:
            v = v * (self.max_speed / speed)
        self.cmd_pub.publish(conv.planar_velocity_to_twist(v, self.get_clock().now().to_msg()))

    def stop_pusher(self) -> None:
        self._publish(np.zeros(2))

    def on_shutdown(self) -> None:
        if self.context.ok():
            self.stop_pusher()

    # --- scenes ----------------------------------------------------------------------------
    def _on_scene(self, msg: SceneState) -> None:
        try:
            scene = conv.scene_to_arrays(msg)
        except conv.ConversionError as err:
            self.get_logger().error(f"ignoring scene: {err}", throttle_duration_sec=5.0)
            return
        with self._lock:
            self.scene, self.scene_time = scene, time.monotonic()
            self.scene_key = (msg.step, msg.header.stamp.sec, msg.header.stamp.nanosec)
            self._stopped_for_staleness = False
            self._advance()

    def _watchdog(self) -> None:
        """Stop the pusher on a stale scene. Never waits for the lock: while a scene is
        being planned on it is fresh, and a timer callback blocked here would hold one of
        the executor's threads every period until none is left, after which the executor
        spins on the ready timer and starves the planning of the GIL."""
        if not self._lock.acquire(blocking=False):
            return
        try:
            self._check_staleness()
        finally:
            self._lock.release()

    def _check_staleness(self) -> None:
        if self.episode is None or self.episode.done.is_set():
            return
        now = time.monotonic()
        if now - self.scene_time > self.scene_timeout:
            if not self._stopped_for_staleness:
                self.get_logger().warning(f"no fresh scene for {self.scene_timeout} s: "
                                          "stopping the pusher")
                self._stopped_for_staleness = True
            # Repeated while stale: a lock-step world answers each with a fresh scene,
            # and one stop may be lost while the topic is still being discovered.
            if now - self._last_stop >= self.scene_timeout:
                self._last_stop = now
                self.stop_pusher()

    def _matched(self, scene: conv.SceneArrays, goal: conv.SceneArrays):
        """The scene's rows in the goal's object order."""
        missing = [n for n in goal.names if n not in scene.names]
        if missing:
            raise PlanningError(f"the scene lacks the goal's objects {', '.join(missing)}")
        idx = [scene.names.index(n) for n in goal.names]
        return scene.poses[idx], scene.bbox_min[idx], scene.bbox_max[idx]

    def _advance(self) -> None:
        """One step of the episode on a fresh scene: finish, or plan and command."""
        ep = self.episode
        if ep is None or ep.done.is_set() or self.scene_key == ep.last_scene_key:
            return
        if time.monotonic() - self.scene_time > self.scene_timeout:
            return
        ep.last_scene_key = self.scene_key
        try:
            poses, lo, hi = self._matched(self.scene, ep.goal)
            ep.errors = position_errors(poses, ep.goal.poses)
            if ep.steps >= ep.max_steps or (ep.tolerance > 0 and ep.errors.mean()
                                            < ep.tolerance):
                self._finish(True, f"{ep.steps} actions, mean position error "
                                   f"{ep.errors.mean():.4f} m")
                return
            if self.mode == "open_loop":
                if ep.plan is None:
                    ep.plan = self._plan_open_loop(poses, lo, hi, ep)
                v = ep.plan[ep.steps]
            else:
                v = self.push_planner.act(poses, self.scene.pusher_position, lo, hi)
        except (PlanningError, FloatingPointError) as err:
            self.get_logger().error(f"planning failed: {err}; stopping the pusher")
            self._finish(False, str(err))
            return
        ep.steps += 1
        self._publish(v)

    def _plan_open_loop(self, poses, lo, hi, ep: PushEpisode) -> np.ndarray:
        planner = PushPlanner(self.dynamics, replace(self.push_planner.mppi.config,
                                                     horizon=ep.max_steps), self.cost,
                              self.seed)
        planner.set_goal(ep.goal.poses)
        return planner.plan_sequence(poses, self.scene.pusher_position, lo, hi,
                                     self.open_loop_iterations)

    # --- episodes --------------------------------------------------------------------------
    def start_episode(self, goal: conv.SceneArrays, max_steps: int,
                      tolerance: float) -> PushEpisode:
        with self._lock:
            if self.episode is not None and not self.episode.done.is_set():
                self._finish(False, "replaced by a new goal")
            config = self.mppi
            if self.mppi_samples_auto:
                config = replace(config, samples=samples_for(len(goal.names)))
            self.push_planner = PushPlanner(self.dynamics, config, self.cost, self.seed)
            self.push_planner.set_goal(goal.poses)
            self.episode = PushEpisode(goal, max_steps or self.episode_actions, tolerance)
            self.get_logger().info(f"pushing {', '.join(goal.names)} to the goal in at most "
                                   f"{self.episode.max_steps} actions")
            if time.monotonic() - self.scene_time > self.scene_timeout:
                self.stop_pusher()  # a lock-step world answers a command with a fresh scene
            else:
                self._advance()
            return self.episode

    def _finish(self, success: bool, message: str) -> None:
        ep = self.episode
        if ep is None or ep.done.is_set():
            return
        ep.success, ep.message = success, message
        ep.done.set()
        self.stop_pusher()
        self.get_logger().info(f"episode ended: {message}")

    def _on_goal_topic(self, msg: SceneState) -> None:
        try:
            goal = conv.scene_to_arrays(msg)
            self.start_episode(goal, self.episode_actions, self.settings.position_tolerance)
        except (conv.ConversionError, PlanningError) as err:
            self.get_logger().error(f"ignoring goal: {err}")

    def _execute(self, handle):
        try:
            goal = conv.scene_to_arrays(handle.request.goal)
            ep = self.start_episode(goal, int(handle.request.max_steps),
                                    float(handle.request.position_tolerance))
        except (conv.ConversionError, PlanningError) as err:
            handle.abort()
            return PushToGoal.Result(success=False, message=str(err))
        reported = -1
        while not ep.done.wait(0.05):
            if handle.is_cancel_requested:
                with self._lock:
                    self._finish(False, "cancelled")
                handle.canceled()
                return self._result(ep)
            if ep.steps != reported and ep.errors is not None:
                reported = ep.steps
                handle.publish_feedback(PushToGoal.Feedback(
                    step=ep.steps, mean_position_error=float(ep.errors.mean())))
        if ep.success:
            handle.succeed()
        else:
            handle.abort()
        return self._result(ep)

    def _result(self, ep: PushEpisode) -> PushToGoal.Result:
        result = PushToGoal.Result(success=ep.success, message=ep.message, steps=ep.steps,
                                   object_names=list(ep.goal.names))
        if self.scene is not None:
            try:
                poses, _, _ = self._matched(self.scene, ep.goal)
                result.final_position_errors = position_errors(poses, ep.goal.poses).tolist()
                rot = rotation_between(torch.as_tensor(poses[:, 3:]),
                                       torch.as_tensor(ep.goal.poses[:, 3:]))
                result.final_orientation_errors = torch.linalg.norm(rot, dim=-1).tolist()
            except PlanningError:
                pass
        return result


def main(args=None):
    run_node("planner", Planner, args, startup_errors=(DynamicsFileError, ValueError),
             executor=lambda: MultiThreadedExecutor(num_threads=4))


if __name__ == "__main__":
    main()
