"""The ViperX 300 with its pusher in PyBullet, built from the same kinematic numbers as the driver.

Simple link shapes (capsules along the links), no meshes: enough to push objects and to
check the driver's kinematics against an independent forward model (PyBullet's own). The joints
are position-controlled motors with PyBullet's joint limits set; ``arm_in_loop.SimulatedArm`` adds a
joint_trajectory_controller in front of them and runs the whole arm in simulated time, so the
driver can be exercised in the loop without ROS or hardware.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from osf_viperx.vx300s import (
    BASE_HEIGHT,
    BODY_RADII,
    HOME,
    JOINT_POINTS,
    LOWER,
    SCREW_AXES,
    SLEEP_POSE,
    UPPER,
    PusherTool,
)

LINK_MASS = 0.6         # kg per moving link
MOTOR_FORCE = 200.0     # N m; strong enough that pushing objects barely deflects the arm
POSITION_GAIN = 0.6
VELOCITY_GAIN = 1.0
PUSHER_LINK = 6         # link index of the pusher
TIP_LINK = 7            # link index of the pusher tip frame


def _segment_shape(client, start, end, radius, rgba):
    """Collision and visual capsules from ``start`` to ``end`` in a link's frame."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    d = end - start
    length = float(np.linalg.norm(d))
    align, _ = Rotation.align_vectors([d / length], [[0.0, 0.0, 1.0]])
    frame = {"collisionFramePosition": ((start + end) / 2).tolist(),
             "collisionFrameOrientation": align.as_quat().tolist()}
    col = pb.createCollisionShape(pb.GEOM_CAPSULE, radius=radius, height=length,
                                  physicsClientId=client, **frame)
    vis = pb.createVisualShape(pb.GEOM_CAPSULE, radius=radius, length=length, rgbaColor=rgba,
                               visualFramePosition=frame["collisionFramePosition"],
                               visualFrameOrientation=frame["collisionFrameOrientation"],
                               physicsClientId=client)
    return col, vis


class SimArm:
    """A vx300s multibody mounted at ``table_from_base`` (4x4) in a PyBullet client."""

    def __init__(self, client: int, table_from_base: np.ndarray, tool: PusherTool | None = None,
                 q0=SLEEP_POSE):
        self.client = client
        self.tool = tool or PusherTool()
        T = np.asarray(table_from_base, dtype=float)
        grey, dark = [0.2, 0.2, 0.22, 1.0], [0.1, 0.1, 0.1, 1.0]
        c = client
        points = JOINT_POINTS
        # Each link's frame sits on its joint's axis at zero, aligned with the base frame, so
        # PyBullet's forward kinematics is the product of exponentials of the same screws.
        ends = [points[1] - points[0], points[2] - points[1], points[3] - points[2],
                points[4] - points[3], points[5] - points[4], HOME[:3, 3] - points[5]]
        shapes = [_segment_shape(c, [0, 0, 0], e, BODY_RADII[i + 1], grey)
                  for i, e in enumerate(ends)]
        offset = np.asarray(self.tool.offset, dtype=float)
        shapes.append(_segment_shape(c, [0, 0, 0], offset, self.tool.radius, dark))
        shapes.append((-1, -1))
        parents = np.vstack([np.zeros(3), points])
        positions = [points[i] - parents[i] for i in range(6)]
        positions += [HOME[:3, 3] - points[5], offset]
        base = {"radius": BODY_RADII[0], "physicsClientId": c}
        base_col = pb.createCollisionShape(pb.GEOM_CYLINDER, height=BASE_HEIGHT,
                                           collisionFramePosition=[0, 0, BASE_HEIGHT / 2],
                                           **base)
        base_vis = pb.createVisualShape(pb.GEOM_CYLINDER, length=BASE_HEIGHT,
                                        visualFramePosition=[0, 0, BASE_HEIGHT / 2],
                                        rgbaColor=grey, **base)
        n = len(shapes)
        self.body = pb.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=base_col, baseVisualShapeIndex=base_vis,
            basePosition=T[:3, 3].tolist(),
            baseOrientation=Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
            linkMasses=[LINK_MASS] * 6 + [0.2, 0.01],
            linkCollisionShapeIndices=[s[0] for s in shapes],
            linkVisualShapeIndices=[s[1] for s in shapes],
            linkPositions=[p.tolist() for p in positions],
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=list(range(n)),
            linkJointTypes=[pb.JOINT_REVOLUTE] * 6 + [pb.JOINT_FIXED] * 2,
            linkJointAxis=[s[:3].tolist() for s in SCREW_AXES] + [[0, 0, 1]] * 2,
            physicsClientId=c)
        for j in range(6):
            pb.changeDynamics(self.body, j, jointLowerLimit=float(LOWER[j]),
                              jointUpperLimit=float(UPPER[j]), linearDamping=0.0,
                              angularDamping=0.0, physicsClientId=c)
        self.reset(q0)

    def reset(self, q) -> None:
        q = np.asarray(q, dtype=float).reshape(6)
        for j in range(6):
            pb.resetJointState(self.body, j, float(q[j]), 0.0, physicsClientId=self.client)
        self.drive(q, np.zeros(6))

    def drive(self, q, qd) -> None:
        """Motor targets: positions and feed-forward velocities."""
        pb.setJointMotorControlArray(
            self.body, list(range(6)), pb.POSITION_CONTROL,
            targetPositions=np.asarray(q, dtype=float).tolist(),
            targetVelocities=np.asarray(qd, dtype=float).tolist(), forces=[MOTOR_FORCE] * 6,
            positionGains=[POSITION_GAIN] * 6, velocityGains=[VELOCITY_GAIN] * 6,
            physicsClientId=self.client)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        states = pb.getJointStates(self.body, list(range(6)), physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def tip(self) -> np.ndarray:
        """The pusher tip in the world (table) frame, from PyBullet's own kinematics."""
        state = pb.getLinkState(self.body, TIP_LINK, computeForwardKinematics=1,
                                physicsClientId=self.client)
        return np.array(state[4])

    def ignore_collisions_with(self, body: int) -> None:
        """The arm stands on the table: its links never collide with the table top."""
        for link in range(-1, TIP_LINK + 1):
            pb.setCollisionFilterPair(self.body, body, link, -1, 0, physicsClientId=self.client)
