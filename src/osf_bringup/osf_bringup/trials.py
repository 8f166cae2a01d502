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
