"""The graph's data as plain numpy: poses, intrinsics, views, cameras, scenes.

Library code (renderers, estimators, planners, the simulator) works on these and never on a
message; ``osf_interfaces.conversions`` turns messages into them and back. Conventions: a pose is
``[x, y, z, qx, qy, qz, qw]`` (metres, scipy's scalar-last quaternion). Non-unit quaternions are
normalised (the pose optimiser proposes unnormalised ones by design); zero, NaN or infinite ones
are refused, as are NaN or infinite positions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

TABLE_FRAME = "table"


class ConversionError(ValueError):
    """A message or array that cannot be converted; the text says which field and why."""



def checked_pose(values, what: str) -> np.ndarray:
    """A finite ``[x, y, z, qx, qy, qz, qw]`` with its quaternion normalised, or an error."""
    pose = np.asarray(values, dtype=np.float64)
    if pose.shape != (7,):
        raise ConversionError(f"{what} must be [x, y, z, qx, qy, qz, qw], got shape {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ConversionError(f"{what} holds NaN or infinite values: {pose.tolist()}")
    if np.linalg.norm(pose[3:]) < 1e-9:
        raise ConversionError(f"{what} has a zero quaternion")
    out = pose.copy()
    out[3:] = Rotation.from_quat(pose[3:]).as_quat()
    return out


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform of a ``[x, y, z, qx, qy, qz, qw]`` pose."""
    pose = checked_pose(pose, "pose")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(pose[3:]).as_matrix()
    out[:3, 3] = pose[:3]
    return out


def matrix_to_pose(matrix: np.ndarray) -> np.ndarray:
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
        raise ConversionError(f"transform must be a finite 4x4 matrix, got shape {matrix.shape}")
    return np.concatenate([matrix[:3, 3], Rotation.from_matrix(matrix[:3, :3]).as_quat()])



@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics at a given image size; ``k`` in pixels, ``d`` plumb_bob."""

    width: int
    height: int
    k: np.ndarray
    d: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self):
        k = np.asarray(self.k, dtype=np.float64)
        if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise ConversionError(f"intrinsics K must be a finite 3x3 with fx, fy > 0, got {k}")
        if self.width <= 0 or self.height <= 0:
            raise ConversionError(f"image size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "k", k)
        object.__setattr__(self, "d", np.asarray(self.d, dtype=np.float64).reshape(-1))


def scale_intrinsics(intr: Intrinsics, width: int, height: int) -> Intrinsics:
    """The same camera at another resolution (OpenCV pixel centres on integers)."""
    sx, sy = width / intr.width, height / intr.height
    k = intr.k.copy()
    k[0, 0] *= sx
    k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
    k[1, 1] *= sy
    k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
    return Intrinsics(width, height, k, intr.d)


@dataclass
class ViewArrays:
    """One camera's view as arrays; ``mask`` is None when the view carries no segmentation."""

    camera_name: str
    rgb: np.ndarray
    mask: np.ndarray | None
    labels: list[str]
    intrinsics: Intrinsics
    table_from_camera: np.ndarray  # [x, y, z, qx, qy, qz, qw]


@dataclass
class CameraArrays:
    """One calibrated camera; ``reprojection_error_px`` is negative when unknown."""

    name: str
    intrinsics: Intrinsics
    table_from_camera: np.ndarray
    reprojection_error_px: float = -1.0


@dataclass
class SceneArrays:
    """A scene as arrays, one row per object in ``names`` order."""

    names: list[str]
    poses: np.ndarray        # (N, 7) table-from-object [x, y, z, qx, qy, qz, qw]
    bbox_min: np.ndarray     # (N, 3) object frame, metres
    bbox_max: np.ndarray     # (N, 3) object frame, metres
    confidence: np.ndarray   # (N,) in [0, 1]
    pusher_position: np.ndarray = field(default_factory=lambda: np.zeros(3))  # table frame, m
    step: int = 0

    def __post_init__(self):
        n = len(self.names)
        if len(set(self.names)) != n:
            raise ConversionError(f"object names must be unique, got {self.names}")
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(n, 7)
        self.bbox_min = np.asarray(self.bbox_min, dtype=np.float64).reshape(n, 3)
        self.bbox_max = np.asarray(self.bbox_max, dtype=np.float64).reshape(n, 3)
        self.confidence = np.asarray(self.confidence, dtype=np.float64).reshape(n)
        self.pusher_position = np.asarray(self.pusher_position, dtype=np.float64).reshape(3)
        if n:
            self.poses = np.stack([checked_pose(p, f"pose of {name!r}")
                                   for name, p in zip(self.names, self.poses, strict=True)])
        for what in ("bbox_min", "bbox_max", "confidence", "pusher_position"):
            if not np.all(np.isfinite(getattr(self, what))):
                raise ConversionError(f"scene {what} holds NaN or infinite values")
        bad = np.nonzero(np.any(self.bbox_min > self.bbox_max, axis=1))[0]
        if bad.size:
            raise ConversionError(f"bbox_min exceeds bbox_max for {self.names[bad[0]]!r}")
        if np.any((self.confidence < 0) | (self.confidence > 1)):
            raise ConversionError(f"confidence must lie in [0, 1], got {self.confidence}")


@dataclass
class LightArrays:
    """A light estimate: position and look-at point in the table frame (for the simulated
    model, ``position`` is the direction toward the light), intensity gain, fit loss."""

    position: np.ndarray     # (3,)
    look_at: np.ndarray      # (3,)
    intensity: float = 1.0
    loss: float = 0.0

    def __post_init__(self):
        self.position = np.asarray(self.position, dtype=np.float64).reshape(3)
        self.look_at = np.asarray(self.look_at, dtype=np.float64).reshape(3)
        self.intensity, self.loss = float(self.intensity), float(self.loss)
        values = [*self.position, *self.look_at, self.intensity, self.loss]
        if not np.all(np.isfinite(values)):
            raise ConversionError(f"light estimate holds NaN or infinite values: {values}")
