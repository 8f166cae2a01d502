"""Pushing objects to a goal arrangement: the PropNet dynamics inside MPPI, without ROS.

The cost of a rolled-out sequence is the mean planar distance of the objects to their goal
positions, averaged over the horizon (so plans that get there sooner win) plus the same at the
horizon's end, and optionally the objects' rotation angle to their goal orientation, weighted.
An approach term (ours) adds how near the pusher has come, so far, to the spot behind the object
farthest from its goal, on the side away from the goal, averaged over the horizon: from a pusher
that starts far off, almost no sampled plan touches an object within the horizon, every plan
then costs the same and MPPI's weighted mean goes nowhere. Nearest so far, not the distance at
each step: the spot lies a gap behind the object's widest half, so a pusher pushing from
contact is nearer the object than the spot, and a term on the distance itself taxed every push
it had led to (plans hovered at the spot; a 4 cm push of the nearest object in 8 actions, 400
samples x 15, 10 seeds x 2 planner seeds on ground truth, kept 0.52 of its error, 0.26 now).

Looking ahead (ours): after an action is chosen, the dynamics predict the scene it leads to, and
``look_ahead`` makes the next replan's first MPPI update from that prediction while the world
executes the action and perception estimates the result; the replan itself then makes only the
updates left, from the scene it is given. The updates are the same in number and kind; the
first starts from the model's guess of the state instead of its estimate, and the time from a
scene to its command shrinks by one update. Those left may draw fewer samples
(``scene_samples``): they correct a plan the look-ahead has already improved, and the time an
update takes is about proportional to its samples. A scene that comes while the look-ahead runs
cuts it short (``MPPI.plan``'s ``stop``): its update is made from the sequences rolled out so
far, and the scene's update rolls out those it left, where they are more than its own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from osf_planner.mppi import MPPI, MPPIConfig
from osf_planner.propnet.model import PropNetDynamics
from osf_planner.propnet.rotations import rotation_between


@dataclass(frozen=True)
class CostConfig:
    final_weight: float = 1.0         # weight of the horizon's end beside the horizon's mean
    orientation_weight: float = 0.0   # metres of cost per radian of rotation error
    approach_weight: float = 0.3      # metres of cost per metre between the push spot and the
                                      # pusher's nearest approach to it so far
    approach_gap: float = 0.01        # the push spot's clearance behind the object, metres


@dataclass(frozen=True)
class PushTarget:
    """Which object the approach term steers to, and from where to push it."""

    index: int
    direction: torch.Tensor   # (2,) unit, toward the object's goal
    offset: float             # from the object's centre back to the push spot, metres


class PlanningError(RuntimeError):
    """A scene or goal the planner cannot use; the text says why."""


def goal_cost(poses: torch.Tensor, goal: torch.Tensor, config: CostConfig,
              pusher: torch.Tensor | None = None, target: PushTarget | None = None
              ) -> torch.Tensor:
    """(S,) cost of rolled-out poses (S, H, N, 7) against goal poses (N, 7), with the pusher's
    path (S, H, 3) for the approach term."""
    dist = torch.linalg.norm(poses[..., :2] - goal[:, :2], dim=-1).mean(-1)       # (S, H)
    cost = dist.mean(-1) + config.final_weight * dist[:, -1]
    if config.orientation_weight > 0:
        angle = torch.linalg.norm(rotation_between(poses[..., 3:], goal[:, 3:].expand_as(
            poses[..., 3:])), dim=-1).mean(-1)
        cost = cost + config.orientation_weight * (angle.mean(-1) + config.final_weight
                                                   * angle[:, -1])
    if pusher is not None and target is not None and config.approach_weight > 0:
        spot = poses[..., target.index, :2] - target.direction * target.offset   # (S, H, 2)
        gap = torch.linalg.norm(pusher[..., :2] - spot, dim=-1)
        cost = cost + config.approach_weight * gap.cummin(-1).values.mean(-1)
    return cost


def push_target(poses: torch.Tensor, goal: torch.Tensor, bbox_min: torch.Tensor,
                bbox_max: torch.Tensor, pusher_radius: float, gap: float) -> PushTarget:
    """The object farthest from its goal, pushed from its far side."""
    delta = goal[:, :2] - poses[:, :2]
    k = int(torch.argmax(torch.linalg.norm(delta, dim=-1)))
    direction = delta[k] / torch.linalg.norm(delta[k]).clamp(min=1e-9)
    half = float((bbox_max[k, :2] - bbox_min[k, :2]).max()) / 2
    return PushTarget(k, direction, half + pusher_radius + gap)


def position_errors(poses: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Per object, the planar distance to its goal position (metres)."""
    return np.linalg.norm(np.asarray(poses)[:, :2] - np.asarray(goal)[:, :2], axis=1)


def _checked(name: str, array, shape) -> torch.Tensor:
    a = np.asarray(array, dtype=np.float64)
    if a.shape != shape:
        raise PlanningError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise PlanningError(f"{name}: NaN or infinite values")
    return torch.as_tensor(a, dtype=torch.float32)


class PushPlanner:
    def __init__(self, dynamics: PropNetDynamics, mppi: MPPIConfig | None = None,
                 cost: CostConfig | None = None, seed: int = 0):
        self.dynamics = dynamics.eval()
        self.mppi = MPPI(mppi, seed)
        self.cost = cost or CostConfig()
        self.goal: torch.Tensor | None = None
        self.plan: torch.Tensor | None = None
        self._last: tuple | None = None   # the last scene acted on, and its action
        self._looked_ahead = 0            # updates made since, from the predicted scene
        self.ahead_samples = 0            # sequences the last look-ahead rolled out

    def set_goal(self, goal_poses) -> None:
        goal = np.asarray(goal_poses, dtype=np.float64)
        if goal.ndim != 2 or goal.shape[1] != 7 or len(goal) == 0:
            raise PlanningError(f"goal poses must have shape (N, 7), got {goal.shape}")
        self.goal = _checked("goal poses", goal, goal.shape)
        self.mppi.reset()
        self._last, self._looked_ahead = None, 0

    @torch.no_grad()
    def improve(self, poses, pusher, bbox_min, bbox_max, samples: int | None = None,
                stop: Callable[[], bool] | None = None) -> torch.Tensor:
        """One MPPI update of the whole plan from this scene (``samples`` sequences, default
        the config's; with ``stop``, only those rolled out before it turned true), nothing
        executed; the plan."""
        if self.goal is None:
            raise PlanningError("no goal set")
        n = self.goal.shape[0]
        poses = _checked("object poses", poses, (n, 7))
        pusher = _checked("pusher position", pusher, (3,))
        lo, hi = _checked("bbox_min", bbox_min, (n, 3)), _checked("bbox_max", bbox_max, (n, 3))
        s = samples or self.mppi.config.samples

        target = push_target(poses, self.goal, lo, hi, self.dynamics.config.pusher_radius,
                             self.cost.approach_gap)

        def rollout_cost(actions: torch.Tensor) -> torch.Tensor:
            b = actions.shape[0]
            predicted, path = self.dynamics.rollout(poses.expand(b, n, 7), pusher.expand(b, 3),
                                                    actions, lo.expand(b, n, 3),
                                                    hi.expand(b, n, 3))
            return goal_cost(predicted, self.goal, self.cost, path, target)

        self.plan = self.mppi.plan(rollout_cost, s, stop)
        return self.plan

    def act(self, poses, pusher, bbox_min, bbox_max) -> np.ndarray:
        """Replan from this scene (``iterations`` MPPI updates, less those ``look_ahead``
        made, then with ``scene_samples`` samples, or the samples the last look-ahead did not
        roll out where those are more) and return the first action
        (vx, vy), m/s, within bounds; the rest of the plan warm-starts the next call."""
        c = self.mppi.config
        samples = c.samples
        if self._looked_ahead and c.scene_samples:
            # A look-ahead its scene cut short leaves the samples it did not roll out to this.
            samples = max(min(c.scene_samples, c.samples), c.samples - self.ahead_samples)
        for _ in range(max(1, c.iterations - self._looked_ahead)):
            plan = self.improve(poses, pusher, bbox_min, bbox_max, samples)
        action = plan[0].clamp(-c.action_limit, c.action_limit).numpy().astype(np.float64)
        self.mppi.shift()
        if not np.all(np.isfinite(action)):
            raise PlanningError("the plan holds NaN; not acting")
        self._last, self._looked_ahead = (poses, pusher, bbox_min, bbox_max, action), 0
        return action

    @property
    def looked_ahead(self) -> int:
        """The next replan's updates made so far, from the predicted scene."""
        return self._looked_ahead

    def look_ahead(self, stop: Callable[[], bool] | None = None) -> bool:
        """One of the next replan's updates, from the scene the dynamics predict the last
        action leads to; False when there is none left to make (no action yet, or all but
        the one the next scene must get are made). ``stop``: true once the scene has come;
        the update is then made from the sequences rolled out so far (``ahead_chunk`` at a
        time), so the scene does not wait for the rest."""
        if self._last is None or self._looked_ahead >= self.mppi.config.iterations - 1:
            return False
        self.improve(*self._predict(*self._last), stop=stop)
        self._looked_ahead += 1
        self.ahead_samples = len(self.mppi.last_costs)
        return True

    @torch.no_grad()
    def _predict(self, poses, pusher, bbox_min, bbox_max, actions) -> tuple:
        """The scene after ``actions`` ((2,) or (M, 2)) by the dynamics; made here, not in
        ``act``, so a replan that nobody looks ahead from pays nothing for it."""
        poses, pusher = torch.as_tensor(poses).float()[None], torch.as_tensor(pusher).float()[None]
        lo, hi = torch.as_tensor(bbox_min).float()[None], torch.as_tensor(bbox_max).float()[None]
        for action in torch.as_tensor(np.asarray(actions)).float().reshape(-1, 2):
            poses, pusher = self.dynamics.step(poses, pusher, action[None], lo, hi)
        return poses[0].double().numpy(), pusher[0].double().numpy(), bbox_min, bbox_max

    def plan_after(self, poses, pusher, bbox_min, bbox_max, prior, shift: int) -> np.ndarray:
        """Continuous timing: the plan (horizon, 2), within bounds, from the scene the
        dynamics predict after ``prior`` (the actions the world runs before the plan starts),
        warm-started from the last plan rolled on by ``shift`` actions."""
        prior = np.asarray(prior, dtype=np.float64).reshape(-1, 2)
        _checked("prior actions", prior, prior.shape)
        if len(prior):
            poses, pusher, bbox_min, bbox_max = self._predict(poses, pusher, bbox_min,
                                                              bbox_max, prior)
        for _ in range(min(shift, self.mppi.config.horizon)):
            self.mppi.shift()
        return self.plan_sequence(poses, pusher, bbox_min, bbox_max, self.mppi.config.iterations)

    def plan_sequence(self, poses, pusher, bbox_min, bbox_max, iterations: int) -> np.ndarray:
        """The whole plan (horizon, 2) from one scene (the open-loop mode's, or continuous
        timing's): ``iterations`` MPPI updates, clipped to the bounds."""
        if iterations < 1:
            raise ValueError(f"open-loop planning needs at least 1 iteration, got {iterations}")
        for _ in range(iterations):
            plan = self.improve(poses, pusher, bbox_min, bbox_max)
        limit = self.mppi.config.action_limit
        plan = plan.clamp(-limit, limit).numpy().astype(np.float64)
        if not np.all(np.isfinite(plan)):
            raise PlanningError("the plan holds NaN; not acting")
        return plan
