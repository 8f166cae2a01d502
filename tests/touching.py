"""A scene with two objects touching, for the tests of masks without names."""

import numpy as np
from scipy.spatial.transform import Rotation


def mustard_against_the_cracker_box(poses: np.ndarray, bbox_min: np.ndarray,
                                    bbox_max: np.ndarray) -> np.ndarray:
    """``poses`` (N, 7) of the cracker box (0), the mustard bottle (1) and a third object (2)
    with the bottle stood against the box's broad side, turned as the box is, on the side away
    from the third object (1 mm apart before settling): in every camera the two are one blob."""
    out = np.array(poses, dtype=float)
    box = Rotation.from_quat(out[0, 3:])
    normal = box.apply([1.0, 0.0, 0.0])[:2]
    side = 1.0 if np.dot(out[2, :2] - out[0, :2], normal) < 0 else -1.0
    apart = ((bbox_max[0, 0] - bbox_min[0, 0]) + (bbox_max[1, 0] - bbox_min[1, 0])) / 2 + 0.001
    out[1, :2] = out[0, :2] + side * apart * normal
    out[1, 3:] = out[0, 3:]
    return out
