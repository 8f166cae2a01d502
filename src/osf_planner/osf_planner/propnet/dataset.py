"""Push trajectories as training windows for the dynamics (appendix sections 4 and 8).

A window is 4 consecutive states and the 3 actions between them, for the 3-step rollout loss.
Trajectories are split into training and validation sets whole (by trajectory, seeded), so no
validation window shares a scene with training. The normalisation statistics come from the
training trajectories only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from osf_common.shards import read_dataset
from osf_planner.propnet.graph import node_features, node_inputs, pusher_box
from osf_planner.propnet.rotations import (
    heading_motion,
    quat_multiply,
    rotation_between,
    to_heading,
    yaw_of,
)


@dataclass
class Windows:
    poses: torch.Tensor      # (W, K + 1, N, 7) object poses
    pusher: torch.Tensor     # (W, K + 1, 3) pusher tip positions
    actions: torch.Tensor    # (W, K, 2) velocities
    bbox_min: torch.Tensor   # (W, N, 3)
    bbox_max: torch.Tensor

    def __len__(self) -> int:
        return self.poses.shape[0]

    def subset(self, index) -> Windows:
        return Windows(self.poses[index], self.pusher[index], self.actions[index],
                       self.bbox_min[index], self.bbox_max[index])

    def turned(self, angles: torch.Tensor) -> Windows:
        """Each window turned about the table's vertical axis by its angle (W,), rad: pushes on a
        flat table do the same whichever way the scene faces, so training sees every contact
        from many sides (ours; the appendix does not augment)."""
        a = angles.to(self.poses.dtype)
        turn = torch.stack([torch.zeros_like(a), torch.zeros_like(a), torch.sin(a / 2),
                            torch.cos(a / 2)], -1)
        poses = torch.cat([to_heading(self.poses[..., :2], -a[:, None, None]),
                           self.poses[..., 2:3],
                           quat_multiply(turn[:, None, None], self.poses[..., 3:])], -1)
        pusher = torch.cat([to_heading(self.pusher[..., :2], -a[:, None]), self.pusher[..., 2:]],
                           -1)
        return Windows(poses, pusher, to_heading(self.actions, -a[:, None]), self.bbox_min,
                       self.bbox_max)

    def grown(self, lower: torch.Tensor, upper: torch.Tensor) -> Windows:
        """Each box grown by ``lower`` below and ``upper`` above (W, N, 3), m: the estimator
        reads boxes from KiloOSF occupancy, 0.5-1.4 cm larger than the catalogue's, so the
        dynamics learn to take a box as an outline, not an exact size (ours)."""
        return Windows(self.poses, self.pusher, self.actions, self.bbox_min - lower,
                       self.bbox_max + upper)


@dataclass
class Trajectories:
    poses: np.ndarray        # (J, T + 1, N, 7)
    pusher: np.ndarray       # (J, T + 1, 3)
    actions: np.ndarray      # (J, T, 2)
    bbox_min: np.ndarray     # (J, N, 3)
    bbox_max: np.ndarray
    names: np.ndarray        # (J, N)

    def __len__(self) -> int:
        return self.poses.shape[0]

    def take(self, index) -> Trajectories:
        return Trajectories(self.poses[index], self.pusher[index], self.actions[index],
                            self.bbox_min[index], self.bbox_max[index], self.names[index])

    def windows(self, steps: int = 3) -> Windows:
        t_total = self.actions.shape[1]
        if t_total < steps:
            raise ValueError(f"trajectories of {t_total} actions are shorter than the "
                             f"{steps}-step rollout")
        starts = range(t_total - steps + 1)
        poses = np.concatenate([self.poses[:, t:t + steps + 1] for t in starts])
        pusher = np.concatenate([self.pusher[:, t:t + steps + 1] for t in starts])
        actions = np.concatenate([self.actions[:, t:t + steps] for t in starts])
        reps = len(starts)
        as_t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        return Windows(as_t(poses), as_t(pusher), as_t(actions),
                       as_t(np.concatenate([self.bbox_min] * reps)),
                       as_t(np.concatenate([self.bbox_max] * reps)))


def load_trajectories(folder: str | Path) -> Trajectories:
    """Every trajectory of a ``generate_push_data`` folder."""
    _, shards = read_dataset(Path(folder), "push_trajectories")
    cat = lambda key: np.concatenate([s[key] for s in shards])  # noqa: E731
    return Trajectories(cat("object_poses"), cat("pusher"), cat("actions"), cat("bbox_min"),
                        cat("bbox_max"), cat("object_names"))


def split(trajectories: Trajectories, validation: float, seed: int
          ) -> tuple[Trajectories, Trajectories]:
    """(training, validation) by whole trajectory."""
    n = len(trajectories)
    n_val = max(1, int(round(n * validation))) if n > 1 else 0
    order = np.random.default_rng(seed).permutation(n)
    return trajectories.take(np.sort(order[n_val:])), trajectories.take(np.sort(order[:n_val]))


def normalisation(train: Trajectories, pusher_radius: float, pusher_height: float,
                  invariant: bool = False):
    """(input_mean, input_std, motion_mean, motion_std) over every training state and action
    (the inputs as ``node_inputs(.., invariant)`` gives them); the motions in each object's
    heading frame, as the model predicts them."""
    poses = torch.as_tensor(train.poses[:, :-1], dtype=torch.float32)
    j, t, n, _ = poses.shape
    flat = poses.reshape(j * t, n, 7)
    feats = node_features(
        flat, torch.as_tensor(train.pusher[:, :-1], dtype=torch.float32).reshape(j * t, 3),
        torch.as_tensor(train.actions, dtype=torch.float32).reshape(j * t, 2),
        torch.as_tensor(train.bbox_min, dtype=torch.float32).repeat_interleave(t, 0),
        torch.as_tensor(train.bbox_max, dtype=torch.float32).repeat_interleave(t, 0),
        pusher_box(pusher_radius, pusher_height), invariant)
    after = torch.as_tensor(train.poses[:, 1:], dtype=torch.float32).reshape(j * t, n, 7)
    motion = heading_motion(torch.cat([after[..., :3] - flat[..., :3],
                                       rotation_between(after[..., 3:], flat[..., 3:])], -1),
                            yaw_of(feats[:, :-1, 3:7])).reshape(-1, 6)
    feats = node_inputs(feats, invariant)
    feats = feats.reshape(-1, feats.shape[-1])
    return feats.mean(0), feats.std(0), motion.mean(0), motion.std(0)
