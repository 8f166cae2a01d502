"""The SfM reconstruction made metric in the table frame: the similarity (scale, rotation,
translation) that best carries the SfM poses of the cameras PnP solved onto their PnP poses.

The rotation is the chordal mean of the per-camera rotation offsets, the scale and translation
the least-squares fit of the camera centres given it. Two cameras fix all seven numbers; every
further one averages the noise down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


class AlignmentError(RuntimeError):
    """Too few or degenerate correspondences; the text says which."""


@dataclass
class Similarity:
    scale: float
    rotation: Rotation
    translation: np.ndarray

    def apply_pose(self, pose: np.ndarray) -> np.ndarray:
        """A world-from-camera pose [x, y, z, qx, qy, qz, qw] -> table-from-camera."""
        pose = np.asarray(pose, dtype=float)
        position = self.scale * self.rotation.apply(pose[:3]) + self.translation
        return np.concatenate([position, (self.rotation * Rotation.from_quat(pose[3:])).as_quat()])


def fit_similarity(sfm_poses: list[np.ndarray], table_poses: list[np.ndarray]) -> Similarity:
    if len(sfm_poses) != len(table_poses):
        raise ValueError("every SfM pose needs its table pose")
    if len(sfm_poses) < 2:
        raise AlignmentError(f"the board was solved in {len(sfm_poses)} registered camera(s); "
                             "at least 2 are needed to fix the reconstruction's scale")
    sfm = np.asarray(sfm_poses, dtype=float)
    table = np.asarray(table_poses, dtype=float)
    offsets = Rotation.from_quat(table[:, 3:]) * Rotation.from_quat(sfm[:, 3:]).inv()
    rotation = offsets.mean()
    a = rotation.apply(sfm[:, :3])
    a_mean, b_mean = a.mean(0), table[:, :3].mean(0)
    spread = float(np.sum((a - a_mean) ** 2))
    if spread < 1e-12:
        raise AlignmentError("the cameras the board was solved in share one position in the "
                             "reconstruction; their scale cannot be fixed")
    scale = float(np.sum((a - a_mean) * (table[:, :3] - b_mean)) / spread)
    if scale <= 0:
        raise AlignmentError("the reconstruction and the board disagree (negative scale)")
    return Similarity(scale, rotation, b_mean - scale * a_mean)
