"""A camera's metric table-from-camera pose from known table points by PnP (appendix section 6).

RANSAC (OpenCV ``solvePnPRansac``) finds the pose and its inliers; Levenberg-Marquardt on the
inliers refines it. The pose is refused when too few points agree or they agree badly, so a
misdetected board never becomes a calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import Intrinsics


class PnPError(RuntimeError):
    """No trustworthy pose; the text says why."""


@dataclass
class PnPResult:
    table_from_camera: np.ndarray   # [x, y, z, qx, qy, qz, qw], OpenCV optical frame
    inliers: int
    points: int
    rms_px: float                   # reprojection RMS over the inliers


def camera_pose_from_extrinsics(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """OpenCV's camera-from-table (rvec, tvec) -> table-from-camera [x, y, z, qx, qy, qz, qw]."""
    r = Rotation.from_rotvec(np.asarray(rvec, dtype=float).reshape(3))
    position = -(r.inv().apply(np.asarray(tvec, dtype=float).reshape(3)))
    return np.concatenate([position, r.inv().as_quat()])


def extrinsics_from_camera_pose(table_from_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """table-from-camera [x, y, z, qx, qy, qz, qw] -> OpenCV's camera-from-table (rvec, tvec)."""
    pose = np.asarray(table_from_camera, dtype=float)
    r = Rotation.from_quat(pose[3:]).inv()
    return r.as_rotvec(), -r.apply(pose[:3])


def reprojection_rms_px(table_points: np.ndarray, image_points: np.ndarray,
                        intrinsics: Intrinsics, rvec: np.ndarray, tvec: np.ndarray) -> float:
    projected, _ = cv2.projectPoints(table_points, rvec, tvec, intrinsics.k, intrinsics.d)
    return float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - image_points) ** 2,
                                        axis=1))))


def solve_pnp(table_points: np.ndarray, image_points: np.ndarray, intrinsics: Intrinsics,
              min_inliers: int = 6, max_rms_px: float = 2.0, ransac_px: float = 3.0,
              where: str = "camera") -> PnPResult:
    obj = np.asarray(table_points, dtype=np.float64).reshape(-1, 3)
    img = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    if len(obj) != len(img):
        raise PnPError(f"{where}: {len(obj)} table points but {len(img)} image points")
    if len(obj) < max(4, min_inliers):
        raise PnPError(f"{where}: {len(obj)} points, at least {max(4, min_inliers)} needed")
    k, d = intrinsics.k, intrinsics.d
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(obj, img, k, d, reprojectionError=ransac_px,
                                                 iterationsCount=200, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_SQPNP)
    if not ok or inliers is None or len(inliers) < min_inliers:
        n = 0 if inliers is None else len(inliers)
        raise PnPError(f"{where}: PnP found no pose that {min_inliers} of the {len(obj)} "
                       f"points agree on ({n} did)")
    idx = inliers.reshape(-1)
    rvec, tvec = cv2.solvePnPRefineLM(obj[idx], img[idx], k, d, rvec, tvec)
    rms = reprojection_rms_px(obj[idx], img[idx], intrinsics, rvec, tvec)
    if not np.isfinite(rms) or rms > max_rms_px:
        raise PnPError(f"{where}: the PnP pose reprojects with {rms:.2f} px RMS, over the "
                       f"{max_rms_px} px allowed")
    return PnPResult(camera_pose_from_extrinsics(rvec, tvec), len(idx), len(obj), rms)
