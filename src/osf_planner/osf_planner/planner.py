"""Pushing objects to a goal arrangement: the PropNet dynamics inside MPPI, without ROS.

The cost of a rolled-out sequence is the mean planar distance of the objects to their goal
positions, averaged over the horizon (so plans that get there sooner win) plus the same at the
horizon's end, and optionally the objects' rotation angle to their goal orientation, weighted.
"""

from __future__ import annotations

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


class PlanningError(RuntimeError):
    """A scene or goal the planner cannot use; the text says why."""


def goal_cost(poses: torch.Tensor, goal: torch.Tensor, config: CostConfig) -> torch.Tensor:
    """(S,) cost of rolled-out poses (S, H, N, 7) against goal poses (N, 7)."""
    dist = torch.linalg.norm(poses[..., :2] - goal[:, :2], dim=-1).mean(-1)       # (S, H)
    cost = dist.mean(-1) + config.final_weight * dist[:, -1]
    if config.orientation_weight > 0:
        angle = torch.linalg.norm(rotation_between(poses[..., 3:], goal[:, 3:].expand_as(
            poses[..., 3:])), dim=-1).mean(-1)
        cost = cost + config.orientation_weight * (angle.mean(-1) + config.final_weight
                                                   * angle[:, -1])
    return cost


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

    def set_goal(self, goal_poses) -> None:
        goal = np.asarray(goal_poses, dtype=np.float64)
        if goal.ndim != 2 or goal.shape[1] != 7 or len(goal) == 0:
            raise PlanningError(f"goal poses must have shape (N, 7), got {goal.shape}")
        self.goal = _checked("goal poses", goal, goal.shape)
        self.mppi.reset()

    @torch.no_grad()
    def act(self, poses, pusher, bbox_min, bbox_max) -> np.ndarray:
        """Replan from this scene and return the first action (vx, vy), m/s, within bounds."""
        if self.goal is None:
            raise PlanningError("no goal set")
        n = self.goal.shape[0]
        poses = _checked("object poses", poses, (n, 7))
        pusher = _checked("pusher position", pusher, (3,))
        lo, hi = _checked("bbox_min", bbox_min, (n, 3)), _checked("bbox_max", bbox_max, (n, 3))
        s = self.mppi.config.samples

        def rollout_cost(actions: torch.Tensor) -> torch.Tensor:
            predicted, _ = self.dynamics.rollout(poses.expand(s, n, 7), pusher.expand(s, 3),
                                                 actions, lo.expand(s, n, 3), hi.expand(s, n, 3))
            return goal_cost(predicted, self.goal, self.cost)

        self.plan = self.mppi.plan(rollout_cost)
        limit = self.mppi.config.action_limit
        action = self.plan[0].clamp(-limit, limit).numpy().astype(np.float64)
        self.mppi.shift()
        if not np.all(np.isfinite(action)):
            raise PlanningError("the plan holds NaN; not acting")
        return action
