"""The simulated rig as the bridge node runs it: reset an episode by seed, act, look through
the cameras.

This is everything the pybullet_bridge node does apart from speaking ROS, so it is tested
without ROS: an episode's initial scene comes from the appendix's scene sampler seeded by the
reset's seed, actions go to the world, and observations are renders of every rig camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from osf_sim_bridge.camera import Light, Render, SimCamera
from osf_sim_bridge.camera_process import CameraProcess
from osf_sim_bridge.catalogue import object_spec
from osf_sim_bridge.scenes import SceneConfig, sample_scene
from osf_sim_bridge.world import ArmMount, Snapshot, World, WorldConfig
from osf_viperx.vx300s import PusherKinematics


@dataclass
class RigState:
    step: int
    names: list[str]
    poses: np.ndarray       # (N, 7)
    bbox_min: np.ndarray    # (N, 3)
    bbox_max: np.ndarray    # (N, 3)
    pusher: np.ndarray      # (3,)


def draw_scene(world: World, seed: int, names: list[str], scene_config: SceneConfig | None = None,
               keep_clear=None) -> None:
    """Reset ``world`` to the scene of ``names`` drawn with ``seed`` and settle it: the draw of
    ``SimRig.reset``, for trials that start where the simulated rig's episode of a seed does."""
    specs = [object_spec(n, world.ycb_root) for n in names]
    layout = sample_scene(np.random.default_rng(seed), specs, scene_config or SceneConfig(),
                          world.config.pusher_radius, keep_clear=keep_clear)
    world.reset(list(names), layout.poses, layout.pusher_xy)


class SimRig:
    """With an ``arm``, objects are placed clear of the arm's pusher tip and of ``keep_clear``
    (the driver's ready spot, where the pusher comes down)."""

    def __init__(self, cameras: list[SimCamera], world_config: WorldConfig | None = None,
                 scene_config: SceneConfig | None = None, light: Light | None = None,
                 ycb_root: str | None = None, arm: ArmMount | None = None, keep_clear=()):
        if not cameras:
            raise ValueError("the simulated rig needs at least one camera")
        self.cameras = cameras
        self.light = light or Light()
        self.scene_config = scene_config or SceneConfig()
        self.ycb_root = ycb_root
        self.world = World(world_config, ycb_root, arm=arm)
        self.keep_clear = [np.asarray(p, dtype=float).reshape(2) for p in keep_clear]
        self._arm_kinematics = None if arm is None else PusherKinematics(arm.table_from_base,
                                                                         arm.tool)
        self.apart: CameraProcess | None = None

    def close(self) -> None:
        if self.apart is not None:
            self.apart.close()
        self.world.close()

    def cameras_apart(self) -> CameraProcess:
        """The rig's cameras rendering in a process of their own (a world in real time must
        not wait for them), kept showing each reset's scene from here on."""
        if self.apart is None:
            self.apart = CameraProcess(self.cameras, self.world.config, self.light,
                                       self.ycb_root, self.world.arm_mount)
            self._load_apart()
        return self.apart

    def _load_apart(self) -> None:
        if self.apart is not None:
            pusher = self.world.pusher_position()[:2]
            self.apart.load(self.world.names, self.world.object_poses(),
                            None if not np.all(np.isfinite(pusher)) else pusher)

    def snapshot(self) -> tuple[RigState, Snapshot]:
        """The state and where every body is, at one instant."""
        return self.state(), self.world.snapshot()

    def reset(self, seed: int, names: list[str], poses=None, pusher_xy=None) -> RigState:
        """A fresh scene of ``names`` drawn with ``seed`` (the same seed gives the same scene),
        or placed at ``poses`` (N, 7) with the pusher at ``pusher_xy``, then settled."""
        if not names:
            raise ValueError("an episode needs at least one object")
        for name in names:                      # unknown names fail here, the world untouched
            object_spec(name, self.ycb_root)
        if poses is not None:
            poses = np.asarray(poses, dtype=np.float64)
            pusher_xy = np.asarray(pusher_xy, dtype=np.float64).reshape(-1)[:2]
            if poses.shape != (len(names), 7) or not np.all(np.isfinite(poses)):
                raise ValueError(f"a given arrangement needs one finite pose per object "
                                 f"({len(names)}), got shape {poses.shape}")
            if pusher_xy.shape != (2,) or not np.all(np.isfinite(pusher_xy)):
                raise ValueError("a given arrangement needs a finite pusher position")
            self.world.reset(list(names), poses, pusher_xy)
        else:
            clear = None
            if self._arm_kinematics is not None:
                q = self.world.arm_controller.desired(self.world.time)[0]
                clear = [self._arm_kinematics.tip(q)[:2], *self.keep_clear]
            draw_scene(self.world, seed, names, self.scene_config, clear)
        self._load_apart()
        return self.state()

    def act(self, velocity) -> np.ndarray:
        """One action (50/240 s at ``velocity``, clamped to the limit); the applied velocity."""
        return self.world.step(velocity)

    def state(self) -> RigState:
        lo, hi = self.world.bboxes()
        return RigState(self.world.steps, list(self.world.names), self.world.object_poses(),
                            lo, hi, self.world.pusher_position())

    def observe(self) -> list[tuple[SimCamera, Render]]:
        return [(cam, self.world.render(cam, self.light)) for cam in self.cameras]

    def empty_table(self) -> list[tuple[SimCamera, np.ndarray]]:
        """Each camera's RGB view of the table alone, in the rig's light: the empty-table
        capture background masks subtract, as a real rig takes before objects are placed.
        Rendered in a world of its own, so the episode's simulation is left untouched."""
        with World(self.world.config, self.ycb_root) as empty:
            empty.reset([], np.zeros((0, 7)), settle_steps=0)
            return [(cam, empty.render(cam, self.light).rgb) for cam in self.cameras]
