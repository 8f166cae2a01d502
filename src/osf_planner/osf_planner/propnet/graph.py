"""The scene as a graph: one node per object plus one for the pusher, edges between near nodes.

Node input (appendix section 4): the node's pose, the pusher's action, an is-pusher flag and the
node's bounding box (min and max, object frame); the orientation up to the box's half-turn
symmetry about its vertical (ours, ``box_orientation``). The pusher's node has the identity
orientation and the pusher cylinder's box. Edges join two nodes whose planar centre distance is
below half the sum of their largest bbox sides plus 0.03 m (our reading of "the largest axis of
the axis-aligned bounding box of both objects plus epsilon": two boxes closer than that may
touch within one action). Everything is batched over B scenes with a fixed node count.
"""

from __future__ import annotations

import math

import torch

from osf_planner.propnet.rotations import quat_multiply, quat_rotate, to_heading, yaw_of

EDGE_MARGIN = 0.03            # appendix section 4: epsilon
NODE_FEATURES = 16            # position 3, quaternion 4, action 2, is-pusher 1, bbox 3 + 3
FOOTPRINT = 8                 # centre 2, heading axis 2, half sides 2, the action's shift 2


def pusher_box(radius: float, height: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The pusher's box in its own frame, whose origin is the centre of its tip."""
    return (torch.tensor([-radius, -radius, 0.0]), torch.tensor([radius, radius, height]))


def canonical(quat: torch.Tensor) -> torch.Tensor:
    """q and -q are one rotation: keep w >= 0 so the network sees one of them."""
    return torch.where(quat[..., 3:4] < 0, -quat, quat)


LEVEL_WITHIN = math.radians(15)  # a box tilted less than this from face-down is taken as resting


def _yaw_only(quat: torch.Tensor) -> torch.Tensor:
    half = yaw_of(quat) / 2
    zero = torch.zeros_like(half)
    return torch.stack([zero, zero, torch.sin(half), torch.cos(half)], -1)


def box_orientation(quat: torch.Tensor) -> torch.Tensor:
    """The orientation the network sees (ours). The network knows an object only by its box,
    and a box on a table rests on a face: an estimate tilted a few degrees from upright (or
    from upside down, the same box) is levelled to its heading, and of the two headings a half
    turn apart, which leave the box as it was, the one within [-pi/2, pi/2] is kept. The
    estimator returns a can or a bottle either way round and some degrees off upright (their
    silhouettes match both ways); fed those raw quaternions, out of the distribution of the
    settled training scenes, quick dynamics pushed nothing at all (benchmarks/README)."""
    x, y = quat[..., 0], quat[..., 1]
    up = 1 - 2 * (x * x + y * y)                      # the box's own z axis, upward part
    flipped = quat_multiply(quat, torch.tensor([1.0, 0.0, 0.0, 0.0]).expand_as(quat))
    level = math.cos(LEVEL_WITHIN)
    quat = torch.where((up > level)[..., None], _yaw_only(quat),
                       torch.where((up < -level)[..., None], _yaw_only(flipped), quat))
    turned = quat_multiply(quat, torch.tensor([0.0, 0.0, 1.0, 0.0]).expand_as(quat))
    return canonical(torch.where(yaw_of(quat).abs()[..., None] > math.pi / 2, turned, quat))


def node_features(poses: torch.Tensor, pusher: torch.Tensor, action: torch.Tensor,
                  bbox_min: torch.Tensor, bbox_max: torch.Tensor,
                  pusher_bbox: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """(B, N + 1, 16) features; objects first, the pusher last.

    poses (B, N, 7), pusher (B, 3) tip position, action (B, 2) velocity, bbox_* (B, N, 3)."""
    b, n = poses.shape[:2]
    identity = torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(b, 1, 4)
    pose = torch.cat([torch.cat([poses[..., :3], pusher[:, None]], 1),
                      torch.cat([box_orientation(poses[..., 3:]), identity], 1)], -1)
    act = action[:, None].expand(b, n + 1, 2)
    flag = torch.zeros(b, n + 1, 1)
    flag[:, n] = 1.0
    lo = torch.cat([bbox_min, pusher_bbox[0].expand(b, 1, 3)], 1)
    hi = torch.cat([bbox_max, pusher_bbox[1].expand(b, 1, 3)], 1)
    return torch.cat([pose, act, flag, lo, hi], -1)


def edges(features: torch.Tensor, margin: float = EDGE_MARGIN) -> torch.Tensor:
    """(B, M, M) bool adjacency, receiver i <- sender j, no self edges."""
    xy = features[..., :2]
    size = (features[..., 13:16] - features[..., 10:13]).amax(-1)          # largest bbox side
    dist = torch.linalg.norm(xy[:, :, None] - xy[:, None], dim=-1)
    reach = (size[:, :, None] + size[:, None]) / 2 + margin
    eye = torch.eye(features.shape[1], dtype=torch.bool)
    return (dist < reach) & ~eye


def footprints(poses: torch.Tensor, pusher: torch.Tensor, shift: torch.Tensor,
               bbox_min: torch.Tensor, bbox_max: torch.Tensor, heading: torch.Tensor,
               pusher_radius: float) -> torch.Tensor:
    """(B, N + 1, 8) each node's footprint: the smallest rectangle, aligned with the node's
    heading, that holds the shadow of its box (turned by its true orientation, so a box lying
    on its side or upside down casts its real outline), and how far the action moves it (the
    pusher's ``shift`` (B, 2); objects' 0). The network sees a body only through its box;
    where a push starts and stops touching is the rectangles' clearance, which is hard to
    learn from centres, headings and box sides alone and where the rollout error lies
    (benchmarks/README, nineteenth session).

    poses (B, N, 7) true poses, pusher (B, 3), bbox_* (B, N, 3), heading (B, N) the yaw the
    network sees (``box_orientation``'s)."""
    b, n = poses.shape[:2]
    pick = torch.tensor([[(k >> d) & 1 for d in range(3)] for k in range(8)], dtype=torch.bool)
    corners = torch.where(pick, bbox_max[:, :, None], bbox_min[:, :, None])      # (B, N, 8, 3)
    shadow = quat_rotate(poses[:, :, None, 3:].expand(b, n, 8, 4), corners)[..., :2]
    local = to_heading(shadow, heading[..., None])
    lo, hi = local.amin(2), local.amax(2)
    centre = poses[..., :2] + to_heading((lo + hi) / 2, -heading)
    axis = torch.stack([torch.cos(heading), torch.sin(heading)], -1)
    objects = torch.cat([centre, axis, (hi - lo) / 2, torch.zeros(b, n, 2)], -1)
    tool = torch.cat([pusher[:, :2], torch.tensor([1.0, 0.0]).expand(b, 2),
                      torch.full((b, 2), pusher_radius), shift], -1)
    return torch.cat([objects, tool[:, None]], 1)


def _extent(rect: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
    """(E, K) the half width of each rectangle (E, 8) along each of its K normals (E, K, 2)."""
    u = rect[:, None, 2:4]
    v = torch.stack([-u[..., 1], u[..., 0]], -1)
    return (rect[:, None, 4:5] * (normals * u).sum(-1, keepdim=True).abs()
            + rect[:, None, 5:6] * (normals * v).sum(-1, keepdim=True).abs())[..., 0]


def clearance(a: torch.Tensor, b: torch.Tensor, moved: bool = False) -> torch.Tensor:
    """(E,) the gap between footprints a and b (E, 8) along the axis that separates them best
    (the separating-axis test): > 0 apart by at least that much, < 0 overlapping that deep;
    ``moved``: after each has moved by its shift."""
    ua, ub = a[:, 2:4], b[:, 2:4]
    normals = torch.stack([ua, torch.stack([-ua[:, 1], ua[:, 0]], -1),
                           ub, torch.stack([-ub[:, 1], ub[:, 0]], -1)], 1)     # (E, 4, 2)
    apart = b[:, :2] - a[:, :2]
    if moved:
        apart = apart + b[:, 6:8] - a[:, 6:8]
    distance = (apart[:, None] * normals).sum(-1).abs()
    return (distance - _extent(a, normals) - _extent(b, normals)).amax(1)
