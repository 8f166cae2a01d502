"""Pinhole cameras and the light, rendered by PyBullet's TinyRenderer.

Cameras are described as everywhere else in the project: OpenCV intrinsics ``K`` and the
table-from-camera pose of the optical frame (z forward, x right, y down). This module turns them
into the OpenGL view and projection matrices PyBullet wants, and the depth buffer back into metric
depth along the optical axis, so a rendered pixel and ``K`` agree to the pixel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import CameraArrays, Intrinsics, pose_to_matrix, scale_intrinsics

# OpenCV optical frame -> OpenGL camera frame (x right, y up, looking down -z).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Light:
    """TinyRenderer's light: a directional source toward ``direction`` from the origin.

    ``direction`` is where the light sits as seen from the table's origin (it need not be unit
    length; PyBullet normalises it). Coefficients are TinyRenderer's shading terms.
    """

    direction: tuple[float, float, float] = (0.3, -0.4, 0.85)
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    distance: float = 2.0
    ambient: float = 0.45
    diffuse: float = 0.55
    specular: float = 0.05
    shadow: bool = True

    def __post_init__(self):
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-9:
            raise ValueError(f"light direction must be a finite non-zero 3-vector, got {d}")
        c = np.asarray(self.colour, dtype=float)
        if c.shape != (3,) or not np.all((c >= 0) & (c <= 1)):
            raise ValueError(f"light colour must be RGB in [0, 1], got {c}")


@dataclass
class Render:
    """One camera's image: RGB, object labels (0 = background), depth along the optical axis."""

    rgb: np.ndarray    # (H, W, 3) uint8
    labels: np.ndarray  # (H, W) uint8, k = the k-th object of the scene, 0 = none
    depth: np.ndarray | None  # (H, W) float32 metres, 0 where nothing was hit; None: not sent


@dataclass(frozen=True)
class SimCamera:
    """A camera of the rig; near/far bound what the depth buffer can see (metres)."""

    name: str
    intrinsics: Intrinsics
    table_from_camera: np.ndarray  # [x, y, z, qx, qy, qz, qw]
    near: float = 0.02
    far: float = 3.0
    _matrices: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_calibration(cls, cam: CameraArrays) -> SimCamera:
        return cls(cam.name, cam.intrinsics, np.asarray(cam.table_from_camera, dtype=float))

    def scaled(self, width: int, height: int) -> SimCamera:
        """The same camera rendering at another resolution (intrinsics scaled to match)."""
        return SimCamera(self.name, scale_intrinsics(self.intrinsics, width, height),
                         self.table_from_camera, self.near, self.far)

    def view_matrix(self) -> list[float]:
        if "view" not in self._matrices:
            table_from_gl = pose_to_matrix(self.table_from_camera) @ _CV_TO_GL
            self._matrices["view"] = np.linalg.inv(table_from_gl).T.reshape(-1).tolist()
        return self._matrices["view"]

    def projection_matrix(self) -> list[float]:
        """OpenGL projection reproducing ``K`` (OpenCV puts pixel centres on integers).

        TinyRenderer rasterises so that with ``cx`` as is and ``cy + 1`` an OpenCV projection
        lands on the right pixel (measured: a symmetric body's mask centroid falls on (cx, cy)
        to a tenth of a pixel at any image size; tests/test_sim_world.py pins it).
        """
        if "proj" not in self._matrices:
            k, w, h = self.intrinsics.k, self.intrinsics.width, self.intrinsics.height
            n, f = self.near, self.far
            cx, cy = k[0, 2], k[1, 2] + 1.0
            proj = np.array([
                [2 * k[0, 0] / w, 0.0, 1 - 2 * cx / w, 0.0],
                [0.0, 2 * k[1, 1] / h, 2 * cy / h - 1, 0.0],
                [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0.0, 0.0, -1.0, 0.0]])
            self._matrices["proj"] = proj.T.reshape(-1).tolist()
        return self._matrices["proj"]

    def render(self, client: int, light: Light, body_labels: dict[int, int]) -> Render:
        """Render what ``client`` holds; ``body_labels`` maps body ids to mask values."""
        w, h = self.intrinsics.width, self.intrinsics.height
        _, _, rgba, zbuf, seg = pb.getCameraImage(
            w, h, self.view_matrix(), self.projection_matrix(),
            lightDirection=list(light.direction), lightColor=list(light.colour),
            lightDistance=light.distance, shadow=int(light.shadow),
            lightAmbientCoeff=light.ambient, lightDiffuseCoeff=light.diffuse,
            lightSpecularCoeff=light.specular, renderer=pb.ER_TINY_RENDERER,
            physicsClientId=client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        seg = np.asarray(seg, dtype=np.int64).reshape(h, w)
        # Label lookup indexed by body id + 1 (background is -1); unlabelled bodies map to 0.
        lut = np.zeros(max(max(body_labels, default=0), int(seg.max())) + 2, dtype=np.uint8)
        for body, value in body_labels.items():
            lut[body + 1] = value
        labels = lut[seg + 1]
        n, f = self.near, self.far  # float64: the buffer's far end cancels badly in float32
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(h, w)
        depth = (f * n / (f - (f - n) * zbuf)).astype(np.float32)
        depth[seg < 0] = 0.0
        return Render(rgb, labels, depth)


def look_at_pose(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Table-from-camera pose of an optical frame at ``eye`` looking at ``target``."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along ``up``: any x in the plane will do
        x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.concatenate([eye, Rotation.from_matrix(np.stack([x, y, z], axis=1)).as_quat()])
