"""A camera's intrinsics from a series of calibration-board views (OpenCV ``calibrateCamera``),
with the reprojection RMS that says how well they fit."""

from __future__ import annotations

import cv2
import numpy as np

from osf_interfaces.arrays import Intrinsics
from osf_perception.calibration.board import CharucoTarget, TargetError


class IntrinsicsError(RuntimeError):
    """Too few usable views; the text says how many."""


def calibrate_intrinsics(images: list[np.ndarray], target: CharucoTarget,
                         min_views: int = 4, distortion: bool = True
                         ) -> tuple[Intrinsics, float]:
    """(intrinsics, RMS px) from RGB views of the board at several poses; views where the board
    is not seen well are skipped. ``distortion``: fit plumb_bob k1, k2, p1, p2 (k3 held at 0),
    else none."""
    object_points, image_points, skipped = [], [], []
    sizes = {im.shape[:2] for im in images}
    if len(sizes) > 1:
        raise IntrinsicsError(f"the views differ in size: {sorted(sizes)}")
    for i, image in enumerate(images):
        try:
            det = target.detect(image, f"view {i}")
        except TargetError as err:
            skipped.append(str(err))
            continue
        object_points.append(det.board_points.astype(np.float32))
        image_points.append(det.image_points.astype(np.float32))
    if len(object_points) < min_views:
        raise IntrinsicsError(f"{len(object_points)} of {len(images)} views show the board; at "
                              f"least {min_views} are needed ({'; '.join(skipped[:3])})")
    h, w = images[0].shape[:2]
    flags = cv2.CALIB_FIX_K3 if distortion else (
        cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3)
    rms, k, d, _, _ = cv2.calibrateCamera(object_points, image_points, (w, h), None, None,
                                          flags=flags)
    return Intrinsics(w, h, k, d.reshape(-1)[:5]), float(rms)
