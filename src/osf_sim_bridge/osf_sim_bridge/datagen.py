"""Training data from the simulator: push trajectories (dynamics) and object views (KiloOSF).

Both follow the appendix exactly where it speaks and write resumable shard folders
(``osf_common.shards``). Shard and item seeds derive from the run's seed and the item's index,
so any shard can be remade alone and comes out bit for bit the same.

Push trajectories (kind ``push_trajectories``), per shard of K trajectories of T actions over N
objects:
    object_names  (K, N) str     catalogue names
    bbox_min/max  (K, N, 3)      object-frame bounding boxes, metres
    object_poses  (K, T+1, N, 7) table-from-object [x, y, z, qx, qy, qz, qw] before each action
                                 and after the last
    pusher        (K, T+1, 3)    pusher tip position, table frame, metres
    actions       (K, T, 2)      pusher velocity applied for one action (50/240 s), m/s
    seeds         (K,)           the seed of each trajectory

Object views (kind ``object_views``), per shard of K views of one object at H x W:
    rgb                (K, H, W, 3) uint8
    mask               (K, H, W) uint8, 1 where the object is
    depth              (K, H, W) float32, metres along the optical axis, 0 on background
    intrinsics         (K, 3, 3) OpenCV K, pixels
    object_from_camera (K, 7) optical-frame pose in the object frame [x, y, z, qx, qy, qz, qw]
    light_direction    (K, 3) unit vector from the object toward the light
The object sits at the identity pose, alone (no table), so object and world frames coincide;
bbox_min/max and dimensions are in the manifest.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from osf_common.cache import default_cache_dir
from osf_common.shards import (
    DatasetError,
    open_dataset,
    shard_is_complete,
    shard_path,
    write_shard,
)
from osf_interfaces.arrays import Intrinsics
from osf_sim_bridge.camera import Light, SimCamera, look_at_pose
from osf_sim_bridge.catalogue import OBJECT_NAMES, object_spec
from osf_sim_bridge.scenes import (
    PushRecipe,
    SceneConfig,
    aimed_push,
    random_pushes,
    sample_scene,
)
from osf_sim_bridge.world import World, WorldConfig

# Bumped whenever the same settings would render different pixels, so stale shards are refused.
RENDER_VERSION = 2


def _settings(config) -> dict:
    settings = {**dataclasses.asdict(config), "render_version": RENDER_VERSION}
    # Datasets made before push recipes existed were the appendix's: they stay valid.
    if settings.get("pushes") == dataclasses.asdict(PushRecipe()):
        del settings["pushes"]
    return settings


# --- push trajectories -------------------------------------------------------------------------


@dataclass(frozen=True)
class PushDataConfig:
    trajectories: int = 1000
    steps: int = 50                   # appendix section 8: 50 random velocities per trajectory
    objects_per_scene: int = 3        # appendix section 8
    velocity_limit: float = 0.3       # appendix section 8: velocities in [-0.3, 0.3]^2
    object_names: tuple[str, ...] = OBJECT_NAMES
    seed: int = 0
    shard_size: int = 20
    world: WorldConfig = field(default_factory=WorldConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    pushes: PushRecipe = field(default_factory=PushRecipe)   # the appendix's by default
    ycb_root: str | None = None

    def __post_init__(self):
        if self.trajectories < 1 or self.steps < 1 or self.shard_size < 1:
            raise ValueError("trajectories, steps and shard_size must be at least 1")
        if not 1 <= self.objects_per_scene <= len(self.object_names):
            raise ValueError(f"objects_per_scene must lie in [1, {len(self.object_names)}]")
        for name in self.object_names:
            object_spec(name)  # unknown names fail here, before any work


def push_trajectory(world: World, config: PushDataConfig, seed: int) -> dict[str, np.ndarray]:
    """One random scene and push sequence, recorded per the appendix."""
    rng = np.random.default_rng(seed)
    # Some draws (a plate, a pitcher and a cracker box) cannot lie apart in the appendix's
    # 30 x 30 cm region: those objects are drawn again, from the same generator.
    for _ in range(50):
        names = list(rng.choice(config.object_names, size=config.objects_per_scene,
                                replace=False))
        specs = [object_spec(n, config.ycb_root) for n in names]
        try:
            layout = sample_scene(rng, specs, config.scene, config.world.pusher_radius)
            break
        except RuntimeError:
            continue
    else:
        raise RuntimeError(f"no {config.objects_per_scene} of {list(config.object_names)} "
                           f"could be placed apart in 50 draws")
    world.reset(names, layout.poses, layout.pusher_xy)
    lo, hi = world.bboxes()
    # The appendix's draws all at once (as datasets made before recipes were drawn).
    actions = random_pushes(rng, config.steps, config.velocity_limit) \
        if config.pushes.kind == "random" else None
    poses, pusher, applied = [world.object_poses()], [world.pusher_position()], []
    for k in range(config.steps):
        a = actions[k] if actions is not None else \
            _recipe_push(rng, config, pusher[-1], poses[-1], lo, hi)
        applied.append(world.step(a))
        poses.append(world.object_poses())
        pusher.append(world.pusher_position())
    return {"object_names": np.array(names), "bbox_min": lo, "bbox_max": hi,
            "object_poses": np.stack(poses), "pusher": np.stack(pusher),
            "actions": np.stack(applied), "seeds": np.array(seed)}


def _recipe_push(rng, config: PushDataConfig, pusher_xy, poses, lo, hi) -> np.ndarray:
    """One action of an aimed recipe, drawn from the state it starts in."""
    if rng.random() < config.pushes.aimed_share:
        return aimed_push(rng, pusher_xy, poses, lo, hi, config.pushes, config.velocity_limit)
    return random_pushes(rng, 1, config.velocity_limit)[0]


def generate_push_data(out: Path, config: PushDataConfig, overwrite: bool = False,
                       progress: bool = True) -> int:
    """Make every missing shard of the dataset in ``out``; returns how many were made."""
    open_dataset(out, "push_trajectories", _settings(config), overwrite)
    n_shards = math.ceil(config.trajectories / config.shard_size)
    todo = [i for i in range(n_shards) if not shard_is_complete(shard_path(out, i))]
    done = (n_shards - len(todo)) * config.shard_size
    bar = tqdm(total=config.trajectories, initial=min(done, config.trajectories),
               unit="traj", desc="push trajectories", disable=not progress)
    with World(config.world, config.ycb_root) as world:
        for i in todo:
            first = i * config.shard_size
            items = []
            for j in range(first, min(first + config.shard_size, config.trajectories)):
                items.append(push_trajectory(world, config, _item_seed(config.seed, j)))
                bar.update(1)
            write_shard(shard_path(out, i), {k: np.stack([it[k] for it in items])
                                             for k in items[0]})
    bar.close()
    return len(todo)


def _item_seed(seed: int, index: int) -> int:
    """A seed for item ``index`` of a run, independent of every other item."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


# --- object views ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ViewDataConfig:
    object_name: str
    views: int = 1000                                  # appendix section 2
    width: int = 256                                   # appendix section 2: 256 x 256
    height: int = 256
    yaw_range: tuple[float, float] = (0.0, 2 * math.pi)     # appendix section 2
    pitch_range: tuple[float, float] = (-math.pi / 2, 0.0)  # appendix section 2
    distance_range: tuple[float, float] = (0.25, 0.4)       # metres to the bbox centre
    light_box: tuple[tuple[float, float], ...] = ((-20.0, 20.0), (-20.0, 20.0), (5.0, 10.0))
    fov_margin: float = 1.15           # the bounding sphere fills 1/margin of the nearest view
    shadow: bool = True
    seed: int = 0
    shard_size: int = 50
    ycb_root: str | None = None

    def __post_init__(self):
        object_spec(self.object_name)
        if self.views < 1 or self.width < 8 or self.height < 8 or self.shard_size < 1:
            raise ValueError("views >= 1, width and height >= 8 and shard_size >= 1 are needed")


def view_intrinsics(config: ViewDataConfig) -> Intrinsics:
    """One K per object: its bounding sphere fits the nearest view with a margin.

    The appendix gives no field of view; a fixed one per object keeps the object as large as
    possible in every view without ever leaving the frame.
    """
    spec = object_spec(config.object_name, config.ycb_root)
    radius = float(np.linalg.norm(spec.dimensions)) / 2
    half_fov = math.asin(min(0.99, radius * config.fov_margin / config.distance_range[0]))
    f = min(config.width, config.height) / 2 / math.tan(half_fov)
    k = np.array([[f, 0, (config.width - 1) / 2], [0, f, (config.height - 1) / 2], [0, 0, 1]])
    return Intrinsics(config.width, config.height, k)


def sample_view(rng: np.random.Generator, config: ViewDataConfig) -> tuple[np.ndarray, np.ndarray]:
    """(object_from_camera pose (7,), light direction (3,)) for one view, per the appendix."""
    yaw = rng.uniform(*config.yaw_range)
    pitch = rng.uniform(*config.pitch_range)
    dist = rng.uniform(*config.distance_range)
    # The camera looks along (cos p cos y, cos p sin y, sin p) at the bbox centre (the origin);
    # pitch <= 0 puts it on the upper hemisphere; roll 0 keeps the image's up toward +z.
    look = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw),
                     math.sin(pitch)])
    pose = look_at_pose(-dist * look, np.zeros(3))
    light = np.array([rng.uniform(lo, hi) for lo, hi in config.light_box])
    return pose, light / np.linalg.norm(light)


def generate_object_views(out: Path, config: ViewDataConfig, overwrite: bool = False,
                          progress: bool = True) -> int:
    """Make every missing shard of the view dataset in ``out``; returns how many were made."""
    spec = object_spec(config.object_name, config.ycb_root)
    settings = {**_settings(config), "bbox_min": spec.bbox_min.tolist(),
                "bbox_max": spec.bbox_max.tolist(), "dimensions": list(spec.dimensions)}
    open_dataset(out, "object_views", settings, overwrite)
    intr = view_intrinsics(config)
    n_shards = math.ceil(config.views / config.shard_size)
    todo = [i for i in range(n_shards) if not shard_is_complete(shard_path(out, i))]
    bar = tqdm(total=config.views, initial=min((n_shards - len(todo)) * config.shard_size,
                                               config.views),
               unit="view", desc=f"views of {config.object_name}", disable=not progress)
    with World(WorldConfig(settle_steps=0), config.ycb_root, with_table=False) as world:
        world.reset([config.object_name], [[0, 0, 0, 0, 0, 0, 1]])
        for i in todo:
            rows = []
            first = i * config.shard_size
            for j in range(first, min(first + config.shard_size, config.views)):
                pose, light = sample_view(np.random.default_rng(_item_seed(config.seed, j)),
                                          config)
                render = world.render(SimCamera("view", intr, pose),
                                      Light(direction=tuple(light), shadow=config.shadow))
                rows.append({"rgb": render.rgb, "mask": (render.labels == 1).astype(np.uint8),
                             "depth": render.depth, "intrinsics": intr.k,
                             "object_from_camera": pose, "light_direction": light})
                bar.update(1)
            write_shard(shard_path(out, i), {k: np.stack([r[k] for r in rows]) for k in rows[0]})
    bar.close()
    return len(todo)


# --- console scripts ---------------------------------------------------------------------------


def push_data_main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Random push trajectories for dynamics training "
                                "(appendix section 8), as resumable shards.")
    p.add_argument("--out", type=Path, help="dataset folder (default: cache/push_data/seed<S>)")
    p.add_argument("--trajectories", type=int, default=PushDataConfig.trajectories)
    p.add_argument("--steps", type=int, default=PushDataConfig.steps)
    p.add_argument("--objects-per-scene", type=int, default=PushDataConfig.objects_per_scene)
    p.add_argument("--objects", nargs="+", default=list(OBJECT_NAMES),
                   help="catalogue names to draw scenes from (default: all 18)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shard-size", type=int, default=PushDataConfig.shard_size)
    p.add_argument("--ycb-root", help="folder of YCB meshes (<root>/<name>/google_16k/...)")
    p.add_argument("--overwrite", action="store_true", help="discard an existing dataset")
    args = p.parse_args(argv)
    try:
        config = PushDataConfig(args.trajectories, args.steps, args.objects_per_scene,
                                object_names=tuple(args.objects), seed=args.seed,
                                shard_size=args.shard_size, ycb_root=args.ycb_root)
        out = args.out or default_cache_dir() / "push_data" / f"seed{args.seed}"
        made = generate_push_data(out, config, args.overwrite)
    except (ValueError, KeyError, DatasetError, RuntimeError) as err:
        print(f"generate_push_data: {err}", file=sys.stderr)
        return 2
    print(f"{out}: {made} shard(s) made, dataset complete")
    return 0


def object_views_main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Rendered views of one object for KiloOSF training "
                                "(appendix section 2), as resumable shards.")
    p.add_argument("--object", required=True, help="catalogue name, e.g. 003_cracker_box")
    p.add_argument("--out", type=Path, help="dataset folder (default: cache/views/<object>)")
    p.add_argument("--views", type=int, default=ViewDataConfig.views)
    p.add_argument("--size", type=int, default=ViewDataConfig.width, help="square image size")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shard-size", type=int, default=ViewDataConfig.shard_size)
    p.add_argument("--no-shadow", action="store_true")
    p.add_argument("--ycb-root")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    try:
        config = ViewDataConfig(args.object, args.views, args.size, args.size, seed=args.seed,
                                shard_size=args.shard_size, shadow=not args.no_shadow,
                                ycb_root=args.ycb_root)
        out = args.out or default_cache_dir() / "views" / f"{args.object}_seed{args.seed}"
        made = generate_object_views(out, config, args.overwrite)
    except (ValueError, KeyError, DatasetError) as err:
        print(f"generate_object_views: {err}", file=sys.stderr)
        return 2
    print(f"{out}: {made} shard(s) made, dataset complete")
    return 0
