"""The scene as a graph: one node per object plus one for the pusher, edges between near nodes.

Node input (appendix section 4): the node's pose, the pusher's action, an is-pusher flag and the
node's bounding box (min and max, object frame); the orientation up to the box's half-turn
symmetry about its vertical (ours, ``box_orientation``). The pusher's node has the identity
orientation and the pusher cylinder's box. What the network sees of a node can leave out
everything that turns or moves with the whole scene (ours, ``node_inputs``: ``invariant``).
Edges join two nodes whose planar centre distance is below half the sum of their largest bbox
sides plus 0.03 m (our reading of "the largest axis of the axis-aligned bounding box of both
objects plus epsilon": two boxes closer than that may touch within one action). Everything is
batched over B scenes with a fixed node count.
"""

from __future__ import annotations

import math

import torch

from osf_planner.propnet.rotations import quat_conjugate, quat_multiply, to_heading, yaw_of

EDGE_MARGIN = 0.03            # appendix section 4: epsilon
NODE_FEATURES = 16            # position 3, quaternion 4, action 2, is-pusher 1, bbox 3 + 3
INVARIANT_INPUTS = 14         # height 1, tilt 4, action in the node's frame 2, is-pusher 1, bbox 6


def pusher_box(radius: float, height: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The pusher's box in its own frame, whose origin is the centre of its tip."""
    return (torch.tensor([-radius, -radius, 0.0]), torch.tensor([radius, radius, height]))


def canonical(quat: torch.Tensor) -> torch.Tensor:
    """q and -q are one rotation: keep w >= 0 so the network sees one of them."""
    return torch.where(quat[..., 3:4] < 0, -quat, quat)


LEVEL_WITHIN = math.radians(15)  # a box tilted less than this from face-down is taken as resting


def _yaw_only(quat: torch.Tensor, yaw: torch.Tensor | None = None) -> torch.Tensor:
    half = (yaw_of(quat) if yaw is None else yaw) / 2
    zero = torch.zeros_like(half)
    return torch.stack([zero, zero, torch.sin(half), torch.cos(half)], -1)


def box_orientation(quat: torch.Tensor, toward: torch.Tensor | None = None) -> torch.Tensor:
    """The orientation the network sees (ours). The network knows an object only by its box,
    and a box on a table rests on a face: an estimate tilted a few degrees from upright (or
    from upside down, the same box) is levelled to its heading, and of the two headings a half
    turn apart, which leave the box as it was, the one within [-pi/2, pi/2] is kept (given
    ``toward`` (..., 2), the planar offset from the box to the pusher: the one that has the
    pusher behind it, at x <= 0 in its frame). The estimator returns a can or a bottle either
    way round and some degrees off upright (their silhouettes match both ways); fed those raw
    quaternions, out of the distribution of the settled training scenes, quick dynamics pushed
    nothing at all (benchmarks/README)."""
    x, y = quat[..., 0], quat[..., 1]
    up = 1 - 2 * (x * x + y * y)                      # the box's own z axis, upward part
    flipped = quat_multiply(quat, torch.tensor([1.0, 0.0, 0.0, 0.0]).expand_as(quat))
    level = math.cos(LEVEL_WITHIN)
    quat = torch.where((up > level)[..., None], _yaw_only(quat),
                       torch.where((up < -level)[..., None], _yaw_only(flipped), quat))
    turned = quat_multiply(quat, torch.tensor([0.0, 0.0, 1.0, 0.0]).expand_as(quat))
    yaw = yaw_of(quat)
    if toward is None:
        turn = yaw.abs() > math.pi / 2
    else:
        turn = torch.cos(yaw) * toward[..., 0] + torch.sin(yaw) * toward[..., 1] > 0
    return canonical(torch.where(turn[..., None], turned, quat))


def node_features(poses: torch.Tensor, pusher: torch.Tensor, action: torch.Tensor,
                  bbox_min: torch.Tensor, bbox_max: torch.Tensor,
                  pusher_bbox: tuple[torch.Tensor, torch.Tensor],
                  facing_pusher: bool = False) -> torch.Tensor:
    """(B, N + 1, 16) features; objects first, the pusher last. ``facing_pusher``: of a box's
    two headings a half turn apart, the one with the pusher behind it (``box_orientation``'s
    ``toward``), a choice that turns with the scene as the heading within [-pi/2, pi/2] does
    not (what ``node_inputs(.., invariant)`` needs).

    poses (B, N, 7), pusher (B, 3) tip position, action (B, 2) velocity, bbox_* (B, N, 3)."""
    b, n = poses.shape[:2]
    identity = torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(b, 1, 4)
    toward = pusher[:, None, :2] - poses[..., :2] if facing_pusher else None
    pose = torch.cat([torch.cat([poses[..., :3], pusher[:, None]], 1),
                      torch.cat([box_orientation(poses[..., 3:], toward), identity], 1)], -1)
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


def headings(feats: torch.Tensor) -> torch.Tensor:
    """(B, M) the yaw of each node's frame: an object's heading (of ``box_orientation``), the
    pusher's that of its action (it has none of its own)."""
    action = feats[:, -1:, 7:9]
    return torch.cat([yaw_of(feats[:, :-1, 3:7]), torch.atan2(action[..., 1], action[..., 0])], 1)


def node_inputs(feats: torch.Tensor, invariant: bool, frame: torch.Tensor | None = None
                ) -> torch.Tensor:
    """What the node encoder sees of the features (B, M, 16): all of them, or (``invariant``,
    ours) only what stays the same when the whole scene is turned and moved on the table (B,
    M, 14): the height, the tilt left when the heading is taken out of the orientation, the
    action in the node's frame (``headings``), the flag and the box. Turned training scenes
    teach a network that only approximately; these inputs make it exact, and absolute
    positions, which turning does not vary in radius, are no longer seen. ``frame``: the
    ``headings``, where the caller has them already."""
    if not invariant:
        return feats
    frame = headings(feats) if frame is None else frame
    quat = feats[..., 3:7]
    # The pusher's orientation is the identity, its tilt too whatever its frame.
    yaw = torch.cat([frame[:, :-1], torch.zeros_like(frame[:, -1:])], 1)
    tilt = canonical(quat_multiply(quat_conjugate(_yaw_only(quat, yaw)), quat))
    action = to_heading(feats[..., 7:9], frame)
    return torch.cat([feats[..., 2:3], tilt, action, feats[..., 9:16]], -1)
