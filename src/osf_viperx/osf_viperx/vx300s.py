"""ViperX 300 6DOF (Interbotix vx300s) kinematics, with a vertical cylindrical pusher as its tool.

Forward kinematics is the product of exponentials over Interbotix's space-frame screw axes and
home pose (``../shared/design.md``); the space frame is the robot's base frame. Pushing needs the
tip of the pusher at one height above the table with the pusher held vertical: three position
and two direction constraints on six joints, so one freedom is left (the spin about the
pusher's own axis). Inverse kinematics solves that with scipy's bounded least squares, joint
limits as bounds and a weak pull toward the seed, which picks the solution nearest the arm's
current posture and keeps consecutive solutions smooth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import pose_to_matrix
from osf_interfaces.calibration_file import CalibrationFileError, load_robot_mount

JOINT_NAMES = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")

# Space-frame screw axes, rows (w, v), and the home pose M of the end-effector frame
# (ee_gripper_link) at all joints zero; from Interbotix's vx300s description.
SCREW_AXES = np.array([
    [0, 0, 1, 0, 0, 0],
    [0, 1, 0, -0.12705, 0, 0],
    [0, 1, 0, -0.42705, 0, 0.05955],
    [1, 0, 0, 0, 0.42705, 0],
    [0, 1, 0, -0.42705, 0, 0.35955],
    [1, 0, 0, 0, 0.42705, 0],
], dtype=float)
HOME = np.eye(4)
HOME[:3, 3] = (0.536494, 0.0, 0.42705)

LOWER = np.radians([-180.0, -106.0, -101.0, -180.0, -107.0, -180.0])
UPPER = np.radians([180.0, 72.0, 92.0, 180.0, 128.0, 180.0])
MAX_JOINT_SPEED = np.pi  # rad/s, every joint
# Interbotix's sleep pose with the wrist raised (0.8 -> 0.0 rad): there the pusher lies level,
# 0.30 m above the table; in the gripper's own pose its tip would hang at the table.
SLEEP_POSE = np.array([0.0, -1.85, 1.55, 0.0, 0.0, 0.0])
# The joint points the screw axes pass through at zero (base frame), for building link shapes.
JOINT_POINTS = np.array([
    [0.0, 0.0, 0.079],  # the waist axis is vertical; its height only places the link shapes
    [0.0, 0.0, 0.12705],
    [0.05955, 0.0, 0.42705],
    [0.2, 0.0, 0.42705],  # forearm roll runs along x; placed mid-forearm
    [0.35955, 0.0, 0.42705],
    [0.45, 0.0, 0.42705],  # wrist rotate along x; placed between the wrist and the tool
])

# The arm's body as capsules: the base column, then one per link from its joint to the next
# joint (the last to the end-effector frame). The simulated arm is built of these shapes, and
# camera_ingest keeps them out of background masks (``PusherKinematics.body``).
BASE_HEIGHT = 0.07
BODY_RADII = np.array([0.05, 0.03, 0.03, 0.03, 0.03, 0.02, 0.02])

DOWN = np.array([0.0, 0.0, -1.0])


class IKError(ValueError):
    """A pusher target the arm cannot reach (or not within its joint limits)."""


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


_W = np.stack([_skew(w) for w in SCREW_AXES[:, :3]])   # (6, 3, 3)
_WW = _W @ _W


def screw_exps(q) -> np.ndarray:
    """(6, 4, 4): exp([S_i] q_i) for every joint, in one batched call (unit screws, |w| = 1)."""
    q = np.asarray(q, dtype=float)
    out = np.zeros((6, 4, 4))
    out[:, 3, 3] = 1.0
    out[:, :3, :3] = Rotation.from_rotvec(SCREW_AXES[:, :3] * q[:, None]).as_matrix()
    g = (np.eye(3) * q[:, None, None] + (1 - np.cos(q))[:, None, None] * _W
         + (q - np.sin(q))[:, None, None] * _WW)
    out[:, :3, 3] = np.einsum("kij,kj->ki", g, SCREW_AXES[:, 3:])
    return out


def forward_kinematics(q) -> np.ndarray:
    """base-from-end-effector 4x4 at joint positions ``q`` (6,)."""
    T = np.eye(4)
    for E in screw_exps(q):
        T = T @ E
    return T @ HOME


def body_segments(q) -> np.ndarray:
    """(7, 2, 3) base-frame end points of the body's capsules (``BODY_RADII``) at joint
    positions ``q``: each link moves with its own joint and those before it."""
    ends = np.vstack([JOINT_POINTS, HOME[:3, 3]])
    segments = [np.array([[0.0, 0.0, 0.0], [0.0, 0.0, BASE_HEIGHT]])]
    T = np.eye(4)
    for i, E in enumerate(screw_exps(q)):
        T = T @ E
        segments.append(ends[i:i + 2] @ T[:3, :3].T + T[:3, 3])
    return np.stack(segments)


def space_jacobian(q) -> tuple[np.ndarray, np.ndarray]:
    """(6, 6) space Jacobian (columns are joint twists (w, v) in the base frame) and the
    end-effector transform, computed together because IK needs both."""
    J = np.zeros((6, 6))
    T = np.eye(4)
    for i, E in enumerate(screw_exps(q)):
        if i == 0:
            J[:, 0] = SCREW_AXES[0]
        else:
            # Ad_T applied to (w, v): (R w, p x R w + R v).
            Rw = T[:3, :3] @ SCREW_AXES[i, :3]
            J[:3, i] = Rw
            J[3:, i] = _skew(T[:3, 3]) @ Rw + T[:3, :3] @ SCREW_AXES[i, 3:]
        T = T @ E
    return J, T @ HOME


def load_mount(path) -> np.ndarray:
    """The table-from-base 4x4 of a vx300s mount file (``calib/README.md``); a file for another
    robot is refused, since these kinematics are the vx300s's."""
    mount = load_robot_mount(path)
    if mount.robot_model != "vx300s":
        raise CalibrationFileError(f"{path} is for a {mount.robot_model!r}; these kinematics "
                                   "are the vx300s's only")
    return pose_to_matrix(mount.table_from_base)


def _tilt(axis: np.ndarray) -> float:
    """Angle between a table-frame unit axis and the table's down direction, radians."""
    return float(np.arccos(np.clip(axis @ DOWN, -1.0, 1.0)))


def within_limits(q, tolerance: float = 1e-9) -> bool:
    """Whether joint positions ``q`` (6,) or (K, 6) are finite and within the limits."""
    q = np.asarray(q, dtype=float)
    return bool(np.all(np.isfinite(q)) and np.all(q >= LOWER - tolerance)
                and np.all(q <= UPPER + tolerance))


@dataclass(frozen=True)
class PusherTool:
    """The pusher in place of the gripper: its tip ``offset`` in the end-effector frame and its
    ``axis`` there (unit), which points down the pusher toward the tip. 23 cm long: the wrist
    (a 2 cm capsule) then clears objects up to 0.21 m tall, the task's cracker box included;
    with 10 cm it pushed the tops of the mustard bottle and the sugar box (0.175 m), which the
    dynamics never saw, and toppled the box (test_pusher_driver.py, the arm's pushes of tall
    objects against the floating pusher)."""
    offset: tuple[float, float, float] = (0.23, 0.0, 0.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    radius: float = 0.01   # m, as the floating pusher's (the dynamics were trained with it)

    def __post_init__(self):
        a = np.asarray(self.axis, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or abs(np.linalg.norm(a) - 1) > 1e-6:
            raise ValueError(f"the pusher axis must be a unit 3-vector, got {self.axis}")
        if np.asarray(self.offset).shape != (3,) or not np.all(np.isfinite(self.offset)):
            raise ValueError(f"the pusher tip offset must be a finite 3-vector, got {self.offset}")


@dataclass
class PusherKinematics:
    """The arm mounted at ``table_from_base`` with a pusher: tip positions in the table frame."""
    table_from_base: np.ndarray = field(default_factory=lambda: np.eye(4))
    tool: PusherTool = field(default_factory=PusherTool)
    # IK keeps this far inside the joint limits, so a solution never rides a hard stop.
    limit_margin: float = 0.02
    tolerance: float = 2e-4          # m, tip position error an IK answer may have
    axis_tolerance: float = np.radians(0.5)
    axis_weight: float = 0.1         # m per unit of axis error: 1 degree weighs like 1.7 mm
    posture_weight: float = 1e-3     # m per rad of distance from the seed

    def __post_init__(self):
        T = np.asarray(self.table_from_base, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError("table_from_base must be a finite 4x4 transform")
        self.table_from_base = T
        self.base_from_table = np.linalg.inv(T)
        self._offset = np.asarray(self.tool.offset, dtype=float)
        self._axis = np.asarray(self.tool.axis, dtype=float)
        self.lower = LOWER + self.limit_margin
        self.upper = UPPER - self.limit_margin
        # In the base frame the pusher must point along the table's down direction.
        self._down = self.base_from_table[:3, :3] @ DOWN

    # --- forward ---------------------------------------------------------------------------
    def tip(self, q) -> np.ndarray:
        """Table-frame position of the pusher's tip."""
        T = self.table_from_base @ forward_kinematics(q)
        return T[:3, :3] @ self._offset + T[:3, 3]

    def tip_and_axis(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Table-frame tip position and the pusher's unit axis (toward the tip)."""
        T = self.table_from_base @ forward_kinematics(q)
        return T[:3, :3] @ self._offset + T[:3, 3], T[:3, :3] @ self._axis

    def body(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The arm's body at ``q`` as table-frame capsules, the pusher last (from the
        end-effector to the tip): end points (8, 2, 3) and radii (8,). The pusher is in it so
        that what hides the objects is kept out of masks whatever its length."""
        T = self.table_from_base
        links = body_segments(q) @ T[:3, :3].T + T[:3, 3]
        pusher = np.stack([links[-1, 1], self.tip(q)])
        return np.vstack([links, pusher[None]]), np.r_[BODY_RADII, self.tool.radius]

    def tilt(self, q) -> float:
        """Angle between the pusher and the table's vertical, radians."""
        return _tilt(self.tip_and_axis(q)[1])

    # --- inverse ---------------------------------------------------------------------------
    def _residual_and_jacobian(self, q, target_base, seed):
        J, T = space_jacobian(q)
        R, p = T[:3, :3], T[:3, 3]
        tip = R @ self._offset + p
        axis = R @ self._axis
        w, v = J[:3], J[3:]
        # A joint twist (w, v) moves a point x at v + w x x = v - [x] w, and turns a
        # direction a at w x a = -[a] w.
        d_tip = v - _skew(tip) @ w
        d_axis = -_skew(axis) @ w
        res = np.concatenate([tip - target_base, self.axis_weight * (axis - self._down),
                              self.posture_weight * (q - seed)])
        jac = np.vstack([d_tip, self.axis_weight * d_axis, self.posture_weight * np.eye(6)])
        return res, jac

    def solve(self, target, seed) -> np.ndarray:
        """Joint positions putting the tip at table-frame ``target`` (3,) with the pusher
        vertical, nearest ``seed``; IKError when no such posture is within the limits."""
        target = np.asarray(target, dtype=float).reshape(-1)
        seed = np.asarray(seed, dtype=float).reshape(-1)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise IKError(f"an IK target must be a finite (x, y, z), got {target.tolist()}")
        if seed.shape != (6,) or not np.all(np.isfinite(seed)):
            raise IKError(f"an IK seed must be 6 finite joint positions, got {seed.tolist()}")
        target_base = self.base_from_table[:3, :3] @ target + self.base_from_table[:3, 3]
        x0 = np.clip(seed, self.lower, self.upper)
        cache = {}

        def evaluate(q):
            key = q.tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = self._residual_and_jacobian(q, target_base, x0)
            return cache[key]

        answer = least_squares(lambda q: evaluate(q)[0], x0, jac=lambda q: evaluate(q)[1],
                               bounds=(self.lower, self.upper), method="trf", xtol=1e-12,
                               ftol=1e-12, gtol=1e-12, max_nfev=100)
        q = answer.x
        tip, axis = self.tip_and_axis(q)
        err = float(np.linalg.norm(tip - target))
        tilt = _tilt(axis)
        if err > self.tolerance or tilt > self.axis_tolerance:
            raise IKError(f"pusher target {np.round(target, 4).tolist()} is out of reach: the "
                          f"best posture within the joint limits is {err * 1000:.1f} mm off "
                          f"and tilted {np.degrees(tilt):.1f} deg")
        return q
