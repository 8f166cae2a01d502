"""Trials of the pushing task in the simulator: closed loop on ground truth, no ROS.

Start and goal scenes are drawn independently from the appendix's scene distribution (objects
at x, y in [-0.15, 0.15], yaw U[0, 2pi]) and settled; an episode is 50 actions; its error is the
mean over objects of the planar distance between final and goal positions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from osf_common.task import EPISODE_ACTIONS, TASK_OBJECTS
from osf_planner.push_planner import PushPlanner, position_errors
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.rig import draw_scene
from osf_sim_bridge.scenes import sample_scene
from osf_sim_bridge.world import World

SHORT_PUSH = 0.04          # metres: how far a short push moves the object nearest the pusher
SHORT_PUSH_ACTIONS = 8     # actions for one: the pusher covers 0.06 m an action at the limit


def nudged_goal(poses: np.ndarray, pusher: np.ndarray, distance: float = SHORT_PUSH
                ) -> np.ndarray:
    """Goal poses (N, 7): the object nearest the pusher ``distance`` further along the line
    from the pusher through it, the others where they are. The last stretch of every task,
    where the pusher starts near and must push just so far."""
    goal = np.array(poses, dtype=np.float64)
    away = goal[:, :2] - np.asarray(pusher, dtype=np.float64)[None, :2]
    k = int(np.argmin(np.linalg.norm(away, axis=1)))
    goal[k, :2] += distance * away[k] / np.linalg.norm(away[k])
    return goal


def short_push_task(world: World, seed: int, names=TASK_OBJECTS) -> np.ndarray:
    """Goal poses (N, 7) of a short push; leaves ``world`` reset to the scene the simulated
    rig draws for ``seed`` (the bridge's reset with that seed)."""
    draw_scene(world, seed, list(names))
    return nudged_goal(world.object_poses(), world.pusher_position())


def sample_task(world: World, seed: int, names=TASK_OBJECTS) -> np.ndarray:
    """Settled goal poses (N, 7); leaves ``world`` reset to an independent settled start."""
    rng = np.random.default_rng(seed)
    specs = [object_spec(n, world.ycb_root) for n in names]
    goal = sample_scene(rng, specs, pusher_radius=world.config.pusher_radius)
    world.reset(list(names), goal.poses)
    goal_poses = world.object_poses()
    start = sample_scene(rng, specs, pusher_radius=world.config.pusher_radius)
    world.reset(list(names), start.poses, start.pusher_xy)
    return goal_poses


@dataclass
class TrialResult:
    errors: np.ndarray       # (T + 1, N) planar distance to goal per object, before each action
    actions: np.ndarray      # (T, 2) executed velocities
    pusher: np.ndarray       # (T + 1, 3)
    poses: np.ndarray        # (T + 1, N, 7)
    goal: np.ndarray         # (N, 7)
    plan_seconds: np.ndarray  # (T,)

    @property
    def initial_error(self) -> float:
        return float(self.errors[0].mean())

    @property
    def final_error(self) -> float:
        return float(self.errors[-1].mean())


def run_trial(world: World, planner: PushPlanner, goal: np.ndarray,
                actions: int = EPISODE_ACTIONS,
                on_step: Callable[[int, float], None] | None = None,
                look_ahead: bool = False) -> TrialResult:
    """Closed loop on ground-truth state: replan from the world's state before every action.
    ``look_ahead``: as the planner node does by default, the planner looks ahead while the world
    executes (``PushPlanner.look_ahead``, not counted in ``plan_seconds``)."""
    import time

    planner.set_goal(goal)
    lo, hi = world.bboxes()
    poses, pusher, executed, secs = [world.object_poses()], [world.pusher_position()], [], []
    for t in range(actions):
        t0 = time.perf_counter()
        v = planner.act(poses[-1], pusher[-1], lo, hi)
        secs.append(time.perf_counter() - t0)
        if look_ahead:
            planner.look_ahead()
        executed.append(world.step(v))
        poses.append(world.object_poses())
        pusher.append(world.pusher_position())
        if on_step is not None:
            on_step(t + 1, float(position_errors(poses[-1], goal).mean()))
    errors = np.stack([position_errors(p, goal) for p in poses])
    return TrialResult(errors, np.stack(executed), np.stack(pusher), np.stack(poses), goal,
                         np.array(secs))


@dataclass
class ContinuousResult:
    initial_error: float
    final_error: float
    actions: int              # planned actions the pusher was sent
    world_seconds: float      # simulated time the episode took
    plan_seconds: np.ndarray  # (P,) each plan's real planning time


def run_continuous_trial(world: World, planner: PushPlanner, goal: np.ndarray,
                         actions: int = EPISODE_ACTIONS, plan_actions: int = 2,
                         latency: float = 0.4, scene_rate: float = 10.0,
                         time_limit: float | None = None) -> ContinuousResult:
    """Closed loop on ground-truth state in continuous timing, as the planner node streams it:
    the world runs on in simulated time while each plan is made (for as long as the planning
    really takes), scenes come ``scene_rate`` times a second and ``latency`` s old, and each plan
    is sent one action per action duration (``PushEpisode``'s stream), at most ``plan_actions``
    of it. Without ROS, so the timing is the planner's own, free of the graph's load."""
    import time

    from osf_interfaces.arrays import SceneArrays
    from osf_planner.episode import EpisodeSettings, PushEpisode, PusherTrack

    planner.set_goal(goal)
    names, (lo, hi) = list(world.names), world.bboxes()
    plan_seconds: list[float] = []

    def policy(poses, pusher, lo_, hi_, step, lead=None):
        t0 = time.perf_counter()
        plan = planner.plan_after(poses, pusher, lo_, hi_, lead.prior, lead.shift)
        plan_seconds.append(time.perf_counter() - t0)
        return plan

    track = PusherTrack()
    settings = EpisodeSettings(timing="continuous", scene_timeout=1e3, pusher_timeout=1e3,
                               action_period=world.config.action_duration,
                               plan_actions=plan_actions)
    episode = PushEpisode(SceneArrays(names, goal, lo, hi, np.ones(len(names))), actions, 0.0,
                          policy, track, settings)
    dt, every = world.config.time_step, max(1, round(1.0 / (scene_rate * world.config.time_step)))
    limit = 12.0 * actions if time_limit is None else time_limit
    clock, tick, velocity = 0.0, 0, np.zeros(2)
    scenes = [(0.0, world.object_poses(), world.pusher_position())]
    track.add(scenes[0][2], 0.0, 0.0)
    initial = float(position_errors(world.object_poses(), goal).mean())

    def run_until(end: float) -> None:
        nonlocal clock, tick, velocity
        while clock < end - 1e-9:
            due = episode.stream.due(clock)
            velocity = velocity if due is None else due
            world.physics_step(velocity)
            clock, tick = clock + dt, tick + 1
            if tick % every == 0:
                scenes.append((clock, world.object_poses(), world.pusher_position()))
                track.add(scenes[-1][2], clock, clock)

    while not episode.done and clock < limit:
        stamp, poses, pusher = next(s for s in reversed(scenes) if s[0] <= clock - latency
                                    or s is scenes[0])
        t0 = time.perf_counter()
        sent = episode.on_scene(SceneArrays(names, poses, lo, hi, np.ones(len(names))), stamp,
                                clock)
        run_until(clock + max(time.perf_counter() - t0, dt))
        velocity = velocity if sent is None else sent
        stop = episode.on_tick(clock)
        velocity = velocity if stop is None else stop
    run_until(clock + settings.action_period)   # the last action sent plays out
    episode.stream.stop()
    velocity = np.zeros(2)
    run_until(clock + 0.5)                      # and the objects come to rest
    return ContinuousResult(initial, float(position_errors(world.object_poses(), goal).mean()),
                            episode.steps, clock, np.array(plan_seconds))
