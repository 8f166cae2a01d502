"""The simulated table: PyBullet physics at 240 Hz, catalogue objects, a cylindrical pusher.

One action is a planar pusher velocity held for 50 physics steps (50/240 s, appendix section 8).
The pusher is a dynamic cylinder whose velocity is set every physics step to the command plus a
small correction toward the integrated commanded path, so it pushes like a rigid body yet tracks
its path within a millimetre. A world is deterministic: the same reset and the same actions give
the same states bit for bit (each reset rebuilds the simulation from nothing).

With an ``ArmMount`` the pusher is instead the simulated ViperX 300 (``sim_arm.py``), driven by
joint trajectories through a joint_trajectory_controller follower on the world's clock; pusher
velocities are then the driver's business and the world ignores them. The arm keeps its joints
across resets.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb

from osf_sim_bridge.camera import Light, Render, SimCamera
from osf_sim_bridge.catalogue import ObjectSpec, obj_vertex_bounds, object_spec
from osf_sim_bridge.sim_arm import SimArm
from osf_viperx.joint_trajectory import JointPath, TrajectoryFollower
from osf_viperx.vx300s import JOINT_NAMES, SLEEP_POSE, PusherTool


@dataclass(frozen=True)
class WorldConfig:
    time_step: float = 1.0 / 240.0      # appendix section 8: physics at 240 Hz
    action_steps: int = 50              # one action = 50/240 s (appendix section 8)
    settle_steps: int = 1000            # objects fall onto the table (appendix section 8)
    pusher_radius: float = 0.01         # metres
    pusher_height: float = 0.10
    pusher_clearance: float = 0.002     # gap between the pusher tip and the table, metres
    pusher_mass: float = 2.0            # kg; heavy enough that objects barely deflect it
    pusher_max_speed: float = 0.5       # m/s, commanded speeds above are scaled down to this
    pusher_correction: float = 0.3      # fraction of the path error removed each physics step
    workspace: tuple[float, float, float, float] = (-0.4, 0.4, -0.4, 0.4)  # pusher x/y bounds
    table_half_extents: tuple[float, float] = (0.6, 0.5)
    object_friction: float = 0.5
    table_friction: float = 0.5
    pusher_friction: float = 0.3

    def __post_init__(self):
        if self.time_step <= 0 or self.action_steps < 1 or self.settle_steps < 0:
            raise ValueError("time_step > 0, action_steps >= 1 and settle_steps >= 0 are needed")
        if self.pusher_max_speed <= 0:
            raise ValueError(f"pusher_max_speed must be positive, got {self.pusher_max_speed}")
        x0, x1, y0, y1 = self.workspace
        if not (x0 < x1 and y0 < y1):
            raise ValueError(
                f"workspace must be (x_min, x_max, y_min, y_max), got {self.workspace}")

    @property
    def action_duration(self) -> float:
        return self.action_steps * self.time_step


@dataclass(frozen=True)
class ArmMount:
    """The simulated vx300s as the pusher: where its base is, its tool, its first joints."""
    table_from_base: np.ndarray               # 4x4
    tool: PusherTool = PusherTool()
    initial: tuple[float, ...] = tuple(SLEEP_POSE)


@dataclass(frozen=True)
class Snapshot:
    """Where every body is at one instant: what a camera needs to show it
    (``camera_process``)."""

    poses: np.ndarray               # (N, 7) the objects, table frame
    pusher_pose: np.ndarray | None  # (7,) the floating pusher's body, if there is one
    arm_joints: np.ndarray | None   # (6,) the simulated arm's joints, if there is one


class World:
    """A PyBullet DIRECT client holding the table, the objects and the pusher."""

    def __init__(self, config: WorldConfig | None = None, ycb_root: str | None = None,
                 with_table: bool = True, arm: ArmMount | None = None):
        self.config = config or WorldConfig()
        self.ycb_root = ycb_root
        self.with_table = with_table
        self.client = pb.connect(pb.DIRECT)
        self.names: list[str] = []
        self.specs: list[ObjectSpec] = []
        self._bodies: list[int] = []
        self._pusher: int | None = None
        self._target = np.zeros(2)
        self._active_steps = 0  # physics steps since the reset's settling
        self._decals: list[tuple[Path, Path, np.ndarray]] = []
        self._files: tempfile.TemporaryDirectory | None = None
        self.time = 0.0  # simulated seconds of episodes since the world was made
        self.arm_mount = arm
        self.arm: SimArm | None = None
        self.arm_controller = None if arm is None else TrajectoryFollower(JOINT_NAMES,
                                                                          arm.initial)

    # --- lifetime --------------------------------------------------------------------------
    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None
        if self._files is not None:
            self._files.cleanup()
            self._files = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- building --------------------------------------------------------------------------
    def reset(self, names: list[str], poses: np.ndarray, pusher_xy=None,
              settle_steps: int | None = None) -> None:
        """Rebuild the world with ``names`` at table-from-object ``poses`` (N, 7), then settle."""
        poses = np.asarray(poses, dtype=float).reshape(len(names), 7)
        if len(set(names)) != len(names):
            raise ValueError(f"object names must be unique, got {names}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("object poses hold NaN or infinite values")
        cfg, c = self.config, self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=cfg.time_step, deterministicOverlappingPairs=1,
                                     physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        self._table = self._build_table() if self.with_table else None
        self.specs = [object_spec(n, self.ycb_root) for n in names]
        self.names = list(names)
        self._bodies = [self._build_object(s, p) for s, p in zip(self.specs, poses, strict=True)]
        self._pusher = None
        if self.arm_mount is not None:
            m = self.arm_mount
            self.arm = SimArm(c, m.table_from_base, m.tool, self.arm_controller.desired(
                self.time)[0])
            if self.with_table:
                self.arm.ignore_collisions_with(self._table)
        elif pusher_xy is not None:
            self._pusher = self._build_pusher(np.asarray(pusher_xy, dtype=float))
        for decal in self._decals:
            self._build_decal(*decal)
        started = self.time   # settling is before the episode: the arm's clock does not run
        for _ in range(cfg.settle_steps if settle_steps is None else settle_steps):
            self._physics_step(np.zeros(2))
        self.time = started
        self._active_steps = 0

    def _build_table(self) -> int:
        c, (hx, hy) = self.client, self.config.table_half_extents
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[hx, hy, 0.025], physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[hx, hy, 0.025],
                                   rgbaColor=[0.62, 0.6, 0.56, 1], physicsClientId=c)
        table = pb.createMultiBody(0, col, vis, basePosition=[0, 0, -0.025], physicsClientId=c)
        pb.changeDynamics(table, -1, lateralFriction=self.config.table_friction,
                          physicsClientId=c)
        return table

    def add_decal(self, image: np.ndarray, size: tuple[float, float],
                  table_from_decal: np.ndarray) -> None:
        """A flat printed rectangle, visual only and kept across resets: a marker board or a
        tablecloth for calibration scenes. The decal frame is the image's: x along its columns,
        y down its rows, origin at its top-left corner, ``size`` (width, height) metres; lying
        face up, that frame is turned half a turn about x from the table's."""
        image = np.asarray(image, dtype=np.uint8)
        if image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"a decal image must be (H, W, 3) RGB, got shape {image.shape}")
        if self._files is None:
            self._files = tempfile.TemporaryDirectory(prefix="osf-decals-")
        folder = Path(self._files.name)
        k = len(self._decals)
        texture, mesh = folder / f"decal_{k}.png", folder / f"decal_{k}.obj"
        cv2.imwrite(str(texture), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        w, h = size
        # Two faces (both windings), so the decal shows whichever side faces the camera.
        mesh.write_text(
            f"v 0 0 0\nv {w} 0 0\nv {w} {h} 0\nv 0 {h} 0\n"
            "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\nvn 0 0 -1\nvn 0 0 1\n"
            "f 1/1/1 3/3/1 2/2/1\nf 1/1/1 4/4/1 3/3/1\n"
            "f 1/1/2 2/2/2 3/3/2\nf 1/1/2 3/3/2 4/4/2\n")
        decal = (mesh, texture, np.asarray(table_from_decal, dtype=float).reshape(7))
        self._decals.append(decal)
        self._build_decal(*decal)

    def _build_decal(self, mesh: Path, texture: Path, pose: np.ndarray) -> int:
        c = self.client
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(mesh), physicsClientId=c)
        body = pb.createMultiBody(0, -1, vis, basePosition=list(pose[:3]),
                                  baseOrientation=list(pose[3:]), physicsClientId=c)
        tex = pb.loadTexture(str(texture), physicsClientId=c)
        pb.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1],
                             physicsClientId=c)
        return body

    def _build_object(self, spec: ObjectSpec, pose: np.ndarray) -> int:
        c = self.client
        if spec.mesh_file:
            # The object frame sits at the mesh's bounding-box centre, as for the proxies.
            lo, hi = obj_vertex_bounds(Path(spec.mesh_file))
            shift = (-(lo + hi) / 2).tolist()
            col = pb.createCollisionShape(pb.GEOM_MESH, fileName=spec.mesh_file,
                                          collisionFramePosition=shift, physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_MESH, fileName=spec.mesh_file,
                                       visualFramePosition=shift, physicsClientId=c)
        else:
            col_parts = [p for p in spec.parts if p.collision]
            col = pb.createCollisionShapeArray(**_shape_array(col_parts, "collision"),
                                               physicsClientId=c)
            vis = pb.createVisualShapeArray(**_shape_array(spec.parts, "visual"),
                                            physicsClientId=c)
        body = pb.createMultiBody(spec.mass, col, vis, basePosition=pose[:3].tolist(),
                                  baseOrientation=pose[3:].tolist(), physicsClientId=c)
        for i, part in enumerate(spec.parts):
            pb.changeVisualShape(body, -1, shapeIndex=i, rgbaColor=list(part.rgba),
                                 physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=self.config.object_friction,
                          restitution=0.0, physicsClientId=c)
        return body

    def _build_pusher(self, xy: np.ndarray) -> int:
        cfg, c = self.config, self.client
        r, h = cfg.pusher_radius, cfg.pusher_height
        col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=h, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=h,
                                   rgbaColor=[0.15, 0.15, 0.15, 1], physicsClientId=c)
        xy = self._clip_to_workspace(xy)
        body = pb.createMultiBody(cfg.pusher_mass, col, vis,
                                  basePosition=[xy[0], xy[1], cfg.pusher_clearance + h / 2],
                                  physicsClientId=c)
        # Rotation is not the pusher's business: a huge inertia keeps it upright under contact.
        pb.changeDynamics(body, -1, lateralFriction=cfg.pusher_friction,
                          localInertiaDiagonal=[1e4, 1e4, 1e4], linearDamping=0.0,
                          angularDamping=0.0, physicsClientId=c)
        if self.with_table:
            pb.setCollisionFilterPair(body, self._table, -1, -1, 0, physicsClientId=c)
        self._target = xy.copy()
        return body

    def place(self, poses: np.ndarray) -> None:
        """Put the objects at ``poses`` (N, 7) at once, without physics: for rendering
        hypotheses (an oracle renderer), not for simulating."""
        poses = np.asarray(poses, dtype=float).reshape(len(self._bodies), 7)
        if not np.all(np.isfinite(poses)):
            raise ValueError("object poses hold NaN or infinite values")
        for body, pose in zip(self._bodies, poses, strict=True):
            pb.resetBasePositionAndOrientation(body, pose[:3].tolist(), pose[3:].tolist(),
                                               physicsClientId=self.client)

    def snapshot(self) -> Snapshot:
        pusher = None
        if self._pusher is not None:
            pos, quat = pb.getBasePositionAndOrientation(self._pusher,
                                                         physicsClientId=self.client)
            pusher = np.r_[pos, quat]
        return Snapshot(self.object_poses(), pusher,
                        None if self.arm is None else self.arm.joint_state()[0])

    def show(self, snapshot: Snapshot) -> None:
        """Put every body where ``snapshot`` says, without physics: a mirror of another world
        for its cameras."""
        self.place(snapshot.poses)
        if snapshot.pusher_pose is not None and self._pusher is not None:
            p = snapshot.pusher_pose
            pb.resetBasePositionAndOrientation(self._pusher, p[:3].tolist(), p[3:].tolist(),
                                               physicsClientId=self.client)
        if snapshot.arm_joints is not None and self.arm is not None:
            self.arm.reset(snapshot.arm_joints)

    # --- stepping --------------------------------------------------------------------------
    def clamp_velocity(self, velocity) -> np.ndarray:
        """The velocity the pusher will really take: finite, planar, at most the speed limit."""
        v = np.asarray(velocity, dtype=float).reshape(-1)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"pusher velocity must be a finite (vx, vy), got {velocity!r}")
        speed = np.linalg.norm(v)
        limit = self.config.pusher_max_speed
        return v * (limit / speed) if speed > limit else v

    def step(self, velocity) -> np.ndarray:
        """Execute one action; returns the (clamped) velocity that was applied."""
        v = self.clamp_velocity(velocity)
        for _ in range(self.config.action_steps):
            self._physics_step(v)
        return v

    def physics_step(self, velocity) -> np.ndarray:
        """One physics step at ``velocity`` (continuous control); returns what was applied."""
        v = self.clamp_velocity(velocity)
        self._physics_step(v)
        return v

    def _clip_to_workspace(self, xy: np.ndarray) -> np.ndarray:
        x0, x1, y0, y1 = self.config.workspace
        return np.array([np.clip(xy[0], x0, x1), np.clip(xy[1], y0, y1)])

    def _physics_step(self, v: np.ndarray) -> None:
        cfg, c = self.config, self.client
        if self._pusher is not None:
            pos, _ = pb.getBasePositionAndOrientation(self._pusher, physicsClientId=c)
            z_goal = cfg.pusher_clearance + cfg.pusher_height / 2
            err = np.array([self._target[0] - pos[0], self._target[1] - pos[1], z_goal - pos[2]])
            # Feed the commanded motion forward (stopping at the workspace edge) and remove a
            # part of the error to the commanded path on top of it.
            target = self._clip_to_workspace(self._target + v * cfg.time_step)
            feed = (target - self._target) / cfg.time_step
            self._target = target
            vel = np.r_[feed, 0.0] + cfg.pusher_correction * err / cfg.time_step
            pb.resetBaseVelocity(self._pusher, vel.tolist(), [0, 0, 0], physicsClientId=c)
            pb.applyExternalForce(self._pusher, -1, [0, 0, 9.81 * cfg.pusher_mass], pos,
                                  pb.WORLD_FRAME, physicsClientId=c)
        if self.arm is not None:
            self.arm.drive(*self.arm_controller.desired(self.time))
        pb.stepSimulation(physicsClientId=c)
        self.time += cfg.time_step
        self._active_steps += 1

    # --- the arm ---------------------------------------------------------------------------
    def send_arm_trajectory(self, joint_names, times_from_start, positions,
                            started_ago: float | None = None) -> JointPath:
        """A joint trajectory as the arm's controller receives it now (replaces the last);
        ``started_ago``: how long before now its stamp was (None: a zero stamp, start now)."""
        if self.arm_controller is None:
            raise ValueError("this world has no arm")
        start = None if started_ago is None else self.time - started_ago
        return self.arm_controller.accept(joint_names, times_from_start, positions, self.time,
                                          start)

    def send_arm_path(self, path: JointPath, lead: float = 0.02) -> JointPath:
        """A driver's path, as its trajectory message would carry it."""
        return self.send_arm_trajectory(JOINT_NAMES, *path.points_after(self.time, lead))

    def arm_joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        if self.arm is None:
            raise ValueError("this world has no arm (or no reset yet)")
        return self.arm.joint_state()

    @property
    def steps(self) -> int:
        """Actions executed since the reset (in continuous control, whole action durations)."""
        return self._active_steps // self.config.action_steps

    # --- state -----------------------------------------------------------------------------
    def object_poses(self) -> np.ndarray:
        """(N, 7) table-from-object poses ``[x, y, z, qx, qy, qz, qw]``."""
        out = np.zeros((len(self._bodies), 7))
        for i, body in enumerate(self._bodies):
            pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
            out[i, :3], out[i, 3:] = pos, quat
        return out

    def pusher_position(self) -> np.ndarray:
        """Centre of the pusher's tip in the table frame (z = its height above the table)."""
        if self.arm is not None:
            return self.arm.tip()
        if self._pusher is None:
            return np.full(3, np.nan)
        pos, _ = pb.getBasePositionAndOrientation(self._pusher, physicsClientId=self.client)
        return np.array([pos[0], pos[1], pos[2] - self.config.pusher_height / 2])

    def object_aabbs(self) -> np.ndarray:
        """(N, 2, 3) PyBullet's world-frame AABBs of the objects' collision shapes."""
        return np.array([pb.getAABB(b, physicsClientId=self.client) for b in self._bodies])

    def bboxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) object-frame bounding boxes, min and max."""
        if not self.specs:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return (np.stack([s.bbox_min for s in self.specs]),
                np.stack([s.bbox_max for s in self.specs]))

    def render(self, camera: SimCamera, light: Light | None = None) -> Render:
        """RGB, labels (k = ``names[k - 1]``) and depth seen by ``camera``."""
        labels = {body: i + 1 for i, body in enumerate(self._bodies)}
        return camera.render(self.client, light or Light(), labels)


MAX_SHAPES = 16  # PyBullet silently drops the shapes of an array beyond this many


def _shape_array(parts, kind: str) -> dict:
    """Arguments of createCollisionShapeArray / createVisualShapeArray for ``parts``."""
    if len(parts) > MAX_SHAPES:
        raise ValueError(f"a body holds at most {MAX_SHAPES} {kind} shapes, got {len(parts)}")
    types = {"box": pb.GEOM_BOX, "cylinder": pb.GEOM_CYLINDER, "sphere": pb.GEOM_SPHERE}
    half, radii, lengths = [], [], []
    for p in parts:
        half.append(list(p.size) if p.kind == "box" else [0.0, 0.0, 0.0])
        radii.append(p.size[0] if p.kind != "box" else 0.0)
        lengths.append(p.size[1] if p.kind == "cylinder" else 0.0)
    return {"shapeTypes": [types[p.kind] for p in parts], "halfExtents": half, "radii": radii,
            "lengths": lengths,
            f"{kind}FramePositions": [list(p.position) for p in parts],
            f"{kind}FrameOrientations": [list(p.quaternion) for p in parts]}
