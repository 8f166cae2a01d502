"""Random scenes exactly per the appendix (section 8), and random pushes.

Objects stand upright at x, y uniform in [-0.15, 0.15] with yaw uniform in [0, 2 pi]; they are
released just above the table and settle for 1000 physics steps in the world. Two things the
appendix leaves open are chosen here: placements whose footprints would overlap are redrawn
(interpenetrating bodies explode on release), and the pusher starts at a random free spot within
``pusher_range`` of the centre, clear of every object.

Pushes follow a ``PushRecipe``: the appendix's uniform random velocities, or (ours) a share of
them aimed at a point on or just beside an object's footprint, since the appendix's random walk
reaches an object in a few percent of its actions and the dynamics model's error lies at contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from osf_sim_bridge.catalogue import ObjectSpec


@dataclass(frozen=True)
class SceneConfig:
    xy_range: float = 0.15           # appendix section 8: x, y in [-0.15, 0.15]
    drop_height: float = 0.003       # gap between an object's lowest point and the table
    min_gap: float = 0.005           # least footprint clearance between objects, metres
    pusher_range: float = 0.25       # the pusher starts in [-r, r]^2
    pusher_clearance: float = 0.01   # least gap between the pusher and any object footprint
    max_tries: int = 2000


@dataclass
class SceneLayout:
    poses: np.ndarray       # (N, 7) table-from-object, released above the table
    pusher_xy: np.ndarray   # (2,)


def _corners(centre, half, yaw) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    return local @ np.array([[c, s], [-s, c]]) + centre


def footprints_overlap(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Separating-axis test of two convex polygons (4, 2), grown by ``gap``."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.stack([-edges[:, 1], edges[:, 0]], axis=1):
            n = np.array([nx, ny]) / np.hypot(nx, ny)
            pa, pb = a @ n, b @ n
            if pa.max() + gap < pb.min() or pb.max() + gap < pa.min():
                return False
    return True


def _point_in_grown_rect(point, centre, half, yaw, grow) -> bool:
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(point) - centre
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    return bool(np.all(np.abs(local) <= half + grow))


def sample_scene(rng: np.random.Generator, specs: list[ObjectSpec],
                 config: SceneConfig | None = None, pusher_radius: float = 0.01,
                 keep_clear=None) -> SceneLayout:
    """Place ``specs`` at random per the appendix; raises when they cannot be placed apart.
    ``keep_clear`` (K, 2): points no object may cover, for a pusher that is already there (an
    arm's); the first is then the layout's pusher position. Without it the draws are the
    appendix's, unchanged."""
    cfg = config or SceneConfig()
    clear = [] if keep_clear is None else np.asarray(keep_clear, dtype=float).reshape(-1, 2)
    grow = pusher_radius + cfg.pusher_clearance
    placed: list[tuple[np.ndarray, np.ndarray, float]] = []
    poses = np.zeros((len(specs), 7))
    for i, spec in enumerate(specs):
        half = np.asarray(spec.dimensions[:2]) / 2
        for _ in range(cfg.max_tries):
            centre = rng.uniform(-cfg.xy_range, cfg.xy_range, size=2)
            yaw = rng.uniform(0.0, 2 * np.pi)
            poly = _corners(centre, half, yaw)
            if not any(footprints_overlap(poly, _corners(*p), cfg.min_gap) for p in placed) \
                    and not any(_point_in_grown_rect(x, centre, half, yaw, grow) for x in clear):
                break
        else:
            raise RuntimeError(f"could not place {spec.name} clear of the other objects in "
                               f"{cfg.max_tries} tries; use fewer or smaller objects")
        placed.append((centre, half, yaw))
        z = spec.dimensions[2] / 2 + cfg.drop_height
        poses[i] = [*centre, z, *Rotation.from_euler("z", yaw).as_quat()]
    if len(clear):
        return SceneLayout(poses, clear[0].copy())
    for _ in range(cfg.max_tries):
        pusher = rng.uniform(-cfg.pusher_range, cfg.pusher_range, size=2)
        if not any(_point_in_grown_rect(pusher, c, h, y, grow) for c, h, y in placed):
            return SceneLayout(poses, pusher)
    raise RuntimeError("could not find a free start for the pusher")


PUSH_KINDS = ("random", "aimed")


@dataclass(frozen=True)
class PushRecipe:
    kind: str = "random"        # "random": the appendix's; "aimed": ours, a share aimed
    aimed_share: float = 0.5    # of the actions, aimed at an object
    margin: float = 0.02        # aim points lie up to this far beside the object's box, metres
    reach: float = 0.3          # objects farther out than this (|x| or |y|) are not aimed at

    def __post_init__(self):
        if self.kind not in PUSH_KINDS:
            raise ValueError(f"push recipe kind must be one of {PUSH_KINDS}, not {self.kind!r}")
        if not 0.0 <= self.aimed_share <= 1.0:
            raise ValueError(f"aimed_share must lie in [0, 1], got {self.aimed_share}")

    @property
    def tag(self) -> str:
        """What a dataset folder's name carries of the recipe: nothing for the appendix's, so
        folders made before recipes existed keep their names."""
        return "" if self.kind == "random" else f"_{self.kind}"


def aimed_push(rng: np.random.Generator, pusher_xy: np.ndarray, poses: np.ndarray,
               bbox_min: np.ndarray, bbox_max: np.ndarray, recipe: PushRecipe,
               limit: float = 0.3) -> np.ndarray:
    """(2,) a velocity toward a random point of a random object's box, grown by the recipe's
    margin: centre pushes, off-centre pushes and grazes alike. Speeds uniform in [0.1, 1] of
    ``limit``; a uniform random push when no object lies within reach."""
    near = np.flatnonzero(np.all(np.abs(poses[:, :2]) < recipe.reach, axis=1))
    if not len(near):
        return random_pushes(rng, 1, limit)[0]
    i = rng.choice(near)
    half, centre = (bbox_max[i] - bbox_min[i]) / 2, (bbox_max[i] + bbox_min[i]) / 2
    local = centre + rng.uniform(-1.0, 1.0, 3) * (half + recipe.margin)
    target = poses[i, :3] + Rotation.from_quat(poses[i, 3:]).apply(local)
    offset = target[:2] - pusher_xy[:2]
    distance = np.hypot(*offset)
    if distance < 1e-6:
        angle = rng.uniform(0.0, 2 * np.pi)
        offset, distance = np.array([np.cos(angle), np.sin(angle)]), 1.0
    return offset / distance * rng.uniform(0.1, 1.0) * limit


def random_pushes(rng: np.random.Generator, count: int, limit: float = 0.3) -> np.ndarray:
    """(count, 2) pusher velocities uniform in [-limit, limit]^2 (appendix section 8)."""
    return rng.uniform(-limit, limit, size=(count, 2))
