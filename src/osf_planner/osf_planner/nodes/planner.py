"""planner: /osf/scene, /pusher/state and /osf/goal in, /pusher/cmd_vel out.

An episode starts from the push-to-goal action (feedback every step, result with the final
errors, cancellable) or from a scene on /osf/goal; ``osf_planner.episode.PushEpisode`` decides
what to command, and this node only feeds it messages. In closed-loop mode every new scene is
replanned from by MPPI over the PropNet dynamics; in open-loop mode (the paper's real-robot
mode) the whole sequence is planned once from the first scene and then played, one action per
new scene. The pusher's position is the world's (/pusher/state), paired with each scene by
stamp. ``timing: lockstep`` (the simulator) sends only planned commands; ``continuous`` (the
real rig) streams each plan one action per the dynamics' action duration from a thread of its
own, planned from the state the world will be in when the plan starts, and stops the pusher
when the scene or the pusher state goes stale. The episode's times are this node's clock, the
one the world stamps its scenes with. A command is never NaN and never over max_speed.
"""

from __future__ import annotations

import math
import queue
import threading
import time
import traceback
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from geometry_msgs.msg import Point, PointStamped, TwistStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile

from osf_common.cache import default_cache_dir
from osf_common.nodes.parameters import declare_settings
from osf_common.nodes.runner import run_node
from osf_common.task import EPISODE_ACTIONS
from osf_interfaces import conversions as conv
from osf_interfaces.action import PushToGoal
from osf_interfaces.msg import PusherStatus, SceneState
from osf_planner.episode import EpisodeSettings, PushEpisode, PusherTrack, WorldStatus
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
    max_speed: float = 0.45
    episode_actions: int = EPISODE_ACTIONS
    position_tolerance: float = 0.0
    torch_threads: int = 1          # see PARAMETERS
    look_ahead: bool = True         # see PARAMETERS (ours; false: every update after the scene)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.torch_threads < 1:
            raise ValueError(f"torch_threads must be at least 1, got {self.torch_threads}")



PARAMETERS = {
    "preset": "which trained dynamics to load: quick or full",
    "model_path": "dynamics model file; empty = the cache's dynamics/propnet.<preset>.pt",
    "mode": "closed_loop: replan after every action; open_loop: plan once, then play the "
            "sequence",
    "samples": "MPPI samples; 0 = 800 for 3 objects, else 400",
    "open_loop_iterations": "open loop: MPPI iterations on the first scene",
    "seed": "MPPI seed",
    "max_speed": "never command a faster pusher, m/s",
    "episode_actions": "actions per episode when the goal comes on /osf/goal or max_steps is 0",
    "position_tolerance": "stop early when the mean position error is below, m; 0 = never",
    "torch_threads": "torch threads for planning. The executor runs planning on whichever of "
                     "its threads is free, and each such thread brought its own spinning "
                     "OpenMP team: with 2 threads a replan took 2.3 s against 0.8 s with 1",
    "look_ahead": "closed loop: while waiting for the next scene, make the first of its MPPI "
                  "updates from the dynamics' prediction of the scene the last action leads "
                  "to, so the scene itself waits only for the last update (false: all "
                  "iterations after the scene, as the appendix)",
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
    "scene_samples": "closed loop, looking ahead: at most this many samples in the updates a "
                     "replan makes from its scene once one was made from the prediction "
                     "(ours); 0 = samples",
    "ahead_chunk": "closed loop, looking ahead: sequences rolled out between looks for the "
                   "scene; one that comes cuts the look-ahead short, its update made from those "
                   "rolled out (ours)",
}
EPISODE_PARAMETERS = {
    "timing": "lockstep: the world moves one action per command (the simulator); continuous: "
              "it runs on (the real rig), and stale input stops the pusher",
    "scene_timeout": "continuous: seconds without a fresh scene before the pusher is stopped",
    "pusher_timeout": "continuous: a /pusher/state older than this (s) is not planned from",
    "stamp_tolerance": "a pusher state within this many seconds of a scene's stamp is its",
    "resend_after": "lockstep: the world still showing the planned-from state this long (s) "
                    "after a command means it was lost: send it again",
    "wait_warning": "lockstep: seconds without a scene of a newer state before the wait is "
                    "reported",
    "plan_actions": "continuous: actions of each plan sent (one per the dynamics' action "
                    "duration) before the pusher waits for the next plan; 0 = the whole plan, "
                    "until the next replaces it",
}
COST_PARAMETERS = {
    "final_weight": "weight of the horizon's end",
    "orientation_weight": "cost in metres per radian of orientation error",
    "approach_weight": "cost in metres per metre from the pusher to the spot behind the object "
                       "farthest from its goal",
}


class _Reply:
    """An answer handed from the planning thread to a waiting callback."""

    def __init__(self):
        self._event = threading.Event()
        self._value = (None, None)

    def give(self, value, error) -> None:
        self._value = (value, error)
        self._event.set()

    def wait(self, timeout: float = 60.0):
        if not self._event.wait(timeout):
            return None, TimeoutError("the planning thread did not take the goal")
        return self._value


class Planner(Node):
    def __init__(self):
        super().__init__("planner")
        self._group = ReentrantCallbackGroup()
        self._read_parameters()
        self.dynamics = PropNetDynamics.load(self.model_path)
        # Continuous timing streams plans at the pace the model predicts them.
        self.timing = replace(self.timing, action_period=self.dynamics.config.action_duration)
        self.scene: conv.SceneArrays | None = None
        self.scene_stamp = -math.inf
        self.scene_time = -math.inf
        self.pusher = PusherTrack()
        self.world = WorldStatus()
        self.episode: PushEpisode | None = None
        self.episode_done = threading.Event()
        self._stale_said = False
        self._wait_said = False
        self._inbox: queue.Queue = queue.Queue()
        self._closing = threading.Event()
        self._scene_came = threading.Event()   # a scene is queued: a look-ahead stops short
        self._look_ahead = None   # the running closed-loop planner's look_ahead, if enabled
        self._publish_lock = threading.RLock()   # a streamed action never follows its stop
        self.cmd_pub = self.create_publisher(TwistStamped, "/pusher/cmd_vel", 10)
        self.create_subscription(SceneState, "/osf/scene", self._on_scene, 10,
                                 callback_group=self._group)
        self.create_subscription(PointStamped, "/pusher/state", self._on_pusher, 50,
                                 callback_group=self._group)
        self.create_subscription(SceneState, "/osf/goal", self._on_goal_topic, 10,
                                 callback_group=self._group)
        self.create_subscription(PusherStatus, "/pusher/status", self._on_status, QoSProfile(
            depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL), callback_group=self._group)
        self.create_timer(0.1, self._watchdog, callback_group=self._group)
        self._server = ActionServer(self, PushToGoal, "/osf/push_to_goal", self._execute,
                                    goal_callback=lambda _: GoalResponse.ACCEPT,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT,
                                    callback_group=self._group)
        self._planning = threading.Thread(target=self._plan_loop, name="planning", daemon=True)
        self._planning.start()
        self._streaming = threading.Thread(target=self._stream_loop, name="streaming",
                                           daemon=True)
        self._streaming.start()
        self.get_logger().info(f"{self.settings.mode} planner ({self.timing.timing}) with "
                               f"{self.model_path}: horizon {self.mppi.horizon}, samples "
                               f"{'auto' if self.settings.samples == 0 else self.mppi.samples}")

    def _read_parameters(self) -> None:
        s = self.settings = declare_settings(self, PlannerSettings(), PARAMETERS)
        torch.set_num_threads(s.torch_threads)
        self.model_path = (Path(s.model_path) if s.model_path
                           else model_path(default_cache_dir(), s.preset))
        self.mppi = declare_settings(self, replace(MPPIConfig(), samples=max(s.samples, 2)),
                                     MPPI_PARAMETERS)
        self.cost = declare_settings(self, CostConfig(), COST_PARAMETERS)
        self.timing = declare_settings(self, EpisodeSettings(), EPISODE_PARAMETERS)

    def on_shutdown(self) -> None:
        self._closing.set()
        self._planning.join(timeout=5.0)
        self._streaming.join(timeout=1.0)
        if self.context.ok() and self.timing.timing == "continuous":
            self.stop_pusher()

    # --- commands --------------------------------------------------------------------------
    def _publish(self, v) -> None:
        v = np.asarray(v, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(v)):
            self.get_logger().error(f"refusing to command a NaN velocity {v.tolist()}: stop")
            v = np.zeros(2)
        speed = float(np.linalg.norm(v))
        if speed > self.settings.max_speed:
            v = v * (self.settings.max_speed / speed)
        with self._publish_lock:
            self.cmd_pub.publish(conv.planar_velocity_to_twist(v, self.get_clock().now().to_msg()))

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _stream_loop(self) -> None:
        """Continuous timing: send each streamed action at its boundary (the planning thread
        is busy planning the next)."""
        while not self._closing.is_set():
            ep = self.episode
            stream = None if ep is None or ep.done else ep.stream
            if stream is None:
                self._closing.wait(0.02)
                continue
            with self._publish_lock:   # due and its publishing as one, against a stop
                v = stream.due(self._now())
                if v is not None:
                    self._publish(v)
            due = stream.next_due()
            self._closing.wait(0.02 if due is None else min(0.02, max(0.0, due - self._now())))

    def stop_pusher(self) -> None:
        self._publish(np.zeros(2))

    def _command(self, v) -> None:
        """Publish what the episode answered, and note its end."""
        ep = self.episode
        if v is not None:
            self._publish(v)
            if ep is not None:
                ep.sent(self._now())   # after the planning the command waited for
        if ep is not None and ep.done and not self.episode_done.is_set():
            self.episode_done.set()
            self.get_logger().info(f"episode ended: {ep.message}")
        elif v is not None and self._look_ahead is not None and ep is not None and not ep.done:
            # While the world executes it and perception estimates the result: the next scene
            # then waits only for the update left; one that comes sooner cuts it short.
            self._look_ahead(self._scene_came.is_set)

    # --- inputs: callbacks only convert and queue; the planning thread does the rest --------
    def _on_scene(self, msg: SceneState) -> None:
        try:
            scene = conv.scene_to_arrays(msg)
        except conv.ConversionError as err:
            self.get_logger().error(f"ignoring scene: {err}", throttle_duration_sec=5.0)
            return
        stamp = conv.time_to_seconds(msg.header.stamp)
        self._scene_came.set()
        self._inbox.put(("scene", (scene, stamp), self._now()))

    def _on_pusher(self, msg: PointStamped) -> None:
        try:
            position = conv.pusher_state_to_array(msg)
        except conv.ConversionError as err:
            self.get_logger().error(f"ignoring pusher state: {err}", throttle_duration_sec=5.0)
            return
        stamp = conv.time_to_seconds(msg.header.stamp)
        self._inbox.put(("pusher", (position, stamp), self._now()))

    def _on_status(self, msg: PusherStatus) -> None:
        self._inbox.put(("status", (msg.state, msg.reason, msg.refused), self._now()))

    def _watchdog(self) -> None:
        self._inbox.put(("tick", None, self._now()))

    def _on_goal_topic(self, msg: SceneState) -> None:
        try:
            goal = conv.scene_to_arrays(msg)
        except conv.ConversionError as err:
            self.get_logger().error(f"ignoring goal: {err}")
            return
        self._inbox.put(("start", (goal, self.settings.episode_actions,
                                   self.settings.position_tolerance, None), self._now()))

    # --- the planning thread -----------------------------------------------------------------
    def _plan_loop(self) -> None:
        """All planning happens here, one event batch at a time, so executor callbacks only
        convert and queue and never wait on planning (blocked ones used to hold the executor's
        threads), and torch is called from one thread only (calls from several threads, each
        with its own OpenMP team, made replans about 3x slower). A backlog is coalesced:
        every pusher state is kept, only the newest scene is planned from."""
        while not self._closing.is_set():
            try:
                events = [self._inbox.get(timeout=0.2)]
            except queue.Empty:
                continue
            self._scene_came.clear()   # the scenes queued so far are taken now
            while True:
                try:
                    events.append(self._inbox.get_nowait())
                except queue.Empty:
                    break
            try:
                self._handle(events)
            except Exception:  # noqa: BLE001 (log it and keep planning; stop in continuous)
                self.get_logger().error("planning step failed:\n" + traceback.format_exc())
                if self.timing.timing == "continuous":
                    self.stop_pusher()

    def _handle(self, events) -> None:
        latest = self._take(events)
        ep = self.episode
        if ep is None or ep.done:
            return
        now = self._now()
        if latest is not None:
            (scene, stamp), when = latest
            self._command(ep.on_scene(scene, stamp, now, when))
        if any(kind == "status" for kind, _, _ in events):
            self._command(ep.on_world(now))
        if any(kind == "pusher" for kind, _, _ in events):
            self._command(ep.on_pusher(now))
        self._command(ep.on_tick(now))
        self._say_staleness(ep)

    def _take(self, events):
        """Pusher states, goals and cancels in order; the newest scene, returned. Only the
        planning thread touches the episode and the track, so nothing here needs a lock."""
        latest = None
        for kind, data, when in events:
            if kind == "pusher":
                self.pusher.add(*data, when)
            elif kind == "status":
                self._world_said(*data)
            elif kind == "start":
                self._start(*data)
            elif kind == "cancel" and data is self.episode:
                self._command(data.finish(False, "cancelled"))
            elif kind == "scene":
                latest = (data, when)
        if latest is not None:
            (self.scene, self.scene_stamp), self.scene_time = latest
        return latest

    def _world_said(self, state: str, reason: str, refused: int) -> None:
        if (state, reason) != (self.world.state, self.world.reason):
            self.get_logger().info(f"the pusher is {state}" + (f": {reason}" if reason else ""))
        self.world.update(state, reason, refused)

    def _say_staleness(self, ep: PushEpisode) -> None:
        waiting = ep.waiting(self._now())
        if waiting and not self._wait_said:
            self.get_logger().warning(f"no scene of a newer state for "
                                      f"{self.timing.wait_warning} s after action {ep.steps}: "
                                      "waiting (lock-step; is the estimator running?)")
        elif not waiting and self._wait_said:
            self.get_logger().info("a scene again: going on")
        self._wait_said = waiting
        if ep.stale and not self._stale_said:
            self._stale_said = True
            self.get_logger().warning(f"no fresh scene or pusher state for "
                                      f"{self.timing.scene_timeout} s: stopping the pusher")
        elif not ep.stale and self._stale_said:
            self._stale_said = False
            self.get_logger().info("fresh input again")

    # --- episodes --------------------------------------------------------------------------
    def _policy(self, goal: conv.SceneArrays, max_steps: int):
        config = self.mppi
        if self.settings.samples == 0:
            config = replace(config, samples=samples_for(len(goal.names)))
        if self.settings.mode == "closed_loop":
            planner = PushPlanner(self.dynamics, config, self.cost, self.settings.seed)
            planner.set_goal(goal.poses)
            self._look_ahead = planner.look_ahead if self.settings.look_ahead and \
                self.timing.timing == "lockstep" else None

            def act(poses, pusher, lo, hi, step, lead=None):
                if lead is not None:   # continuous timing: the whole plan, from its start
                    t0 = time.perf_counter()
                    plan = planner.plan_after(poses, pusher, lo, hi, lead.prior, lead.shift)
                    self.get_logger().info(
                        f"planned from action {step + 1} in {time.perf_counter() - t0:.2f} s, "
                        f"from the state {len(lead.prior)} actions after the scene")
                    return plan
                t0, ahead = time.perf_counter(), planner.looked_ahead
                v = planner.act(poses, pusher, lo, hi)
                on = f" on {planner.ahead_samples} samples" if ahead else ""
                self.get_logger().info(f"action {step + 1} planned in "
                                       f"{time.perf_counter() - t0:.2f} s ({ahead} of "
                                       f"{config.iterations} updates looked ahead{on}; "
                                       f"{len(planner.mppi.last_costs)} samples from the "
                                       f"scene)")
                return v
            return act
        planner = PushPlanner(self.dynamics, replace(config, horizon=max_steps), self.cost,
                              self.settings.seed)
        planner.set_goal(goal.poses)
        self._look_ahead = None
        plan: list[np.ndarray] = []
        played = [0]   # continuous: actions of the sequence whose time has passed

        def play(poses, pusher, lo, hi, step, lead=None):
            if not plan:
                plan.extend(planner.plan_sequence(poses, pusher, lo, hi,
                                                  self.settings.open_loop_iterations))
            if lead is None:
                return plan[step]
            played[0] += lead.shift   # the sequence goes on where its time has come to
            return np.array(plan[played[0]:]).reshape(-1, 2)
        return play

    def _start(self, goal: conv.SceneArrays, max_steps: int, tolerance: float,
               reply: _Reply | None) -> None:
        """On the planning thread: end a running episode, begin the new one from the newest
        scene (in lock-step the world has not moved since; in continuous timing only while it
        is fresh)."""
        try:
            if self.episode is not None and not self.episode.done:
                self._command(self.episode.finish(False, "replaced by a new goal"))
            max_steps = max_steps or self.settings.episode_actions
            episode = PushEpisode(goal, max_steps, tolerance, self._policy(goal, max_steps),
                                  self.pusher, self.timing, self.world)
        except (PlanningError, ValueError) as err:
            self.get_logger().error(f"ignoring goal: {err}")
            if reply is not None:
                reply.give(None, err)
            return
        self.episode, self.episode_done = episode, threading.Event()
        if reply is not None:
            reply.give((episode, self.episode_done), None)
        self.get_logger().info(f"pushing {', '.join(goal.names)} to the goal in at most "
                               f"{max_steps} actions")
        now = self._now()
        self._command(episode.on_world(now))   # a pusher halted already ends it here
        if episode.done:
            return
        if self.scene is not None and (self.timing.timing == "lockstep" or
                                       now - self.scene_time <= self.timing.scene_timeout):
            self._command(episode.on_scene(self.scene, self.scene_stamp, self.scene_time))

    def _execute(self, handle):
        try:
            goal = conv.scene_to_arrays(handle.request.goal)
        except conv.ConversionError as err:
            handle.abort()
            return PushToGoal.Result(success=False, message=str(err))
        reply = _Reply()
        self._inbox.put(("start", (goal, int(handle.request.max_steps),
                                   float(handle.request.position_tolerance), reply),
                         self._now()))
        started, err = reply.wait()
        if started is None:
            handle.abort()
            return PushToGoal.Result(success=False, message=str(err))
        ep, done = started
        reported = -1
        while not done.wait(0.05):
            if self._closing.is_set() or not self.context.ok():
                # Shutting down: end here, or the executor's worker thread loops on and the
                # process outlives its SIGINT (Python joins those threads at exit).
                self._inbox.put(("cancel", ep, self._now()))
                return self._result(ep)
            if handle.is_cancel_requested:
                self._cancel(ep)
                handle.canceled()
                return self._result(ep)
            if ep.steps != reported and ep.steps > 0:     # after each planned action
                reported = ep.steps
                handle.publish_feedback(_feedback(ep))
        if ep.success:
            handle.succeed()
        else:
            handle.abort()
        return self._result(ep)

    def _cancel(self, ep: PushEpisode) -> None:
        """A cancel stops the pusher at once, whatever the timing."""
        self._inbox.put(("cancel", ep, self._now()))
        if ep.stream is not None:
            ep.stream.stop()   # before the stop below: nothing streamed after it
        self.stop_pusher()

    def _result(self, ep: PushEpisode) -> PushToGoal.Result:
        result = PushToGoal.Result(success=ep.success, message=ep.message, steps=ep.steps,
                                   object_names=list(ep.goal.names))
        scene = self.scene
        if scene is not None and all(n in scene.names for n in ep.goal.names):
            idx = [scene.names.index(n) for n in ep.goal.names]
            poses = scene.poses[idx]
            result.final_position_errors = position_errors(poses, ep.goal.poses).tolist()
            rot = rotation_between(torch.as_tensor(poses[:, 3:]),
                                   torch.as_tensor(ep.goal.poses[:, 3:]))
            result.final_orientation_errors = torch.linalg.norm(rot, dim=-1).tolist()
        return result


def _feedback(ep: PushEpisode) -> PushToGoal.Feedback:
    msg = PushToGoal.Feedback(step=ep.steps, mean_position_error=float(ep.errors.mean()))
    if ep.planned_from is not None:
        stamp, pusher = ep.planned_from
        msg.state_stamp = conv.seconds_to_time(stamp)
        msg.pusher_position = Point(x=float(pusher[0]), y=float(pusher[1]), z=float(pusher[2]))
    return msg


def main(args=None):
    run_node("planner", Planner, args, startup_errors=(DynamicsFileError, ValueError),
             executor=lambda: MultiThreadedExecutor(num_threads=4))


if __name__ == "__main__":
    main()
