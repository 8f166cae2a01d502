"""Quaternion algebra in torch, [x, y, z, w] like scipy's ``Rotation``.

The dynamics are trained through 3-step rollouts and MPPI rolls out 800 scenes at once, so
rotations must be batched torch and differentiable; scipy's Rotation is the reference these
are tested against."""

from __future__ import annotations

import torch


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The rotation a * b (b first, then a)."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack([aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw,
                        aw * bw - ax * bx - ay * by - az * bz], -1)


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([-q[..., :3], q[..., 3:]], -1)


def rotvec_to_quat(v: torch.Tensor) -> torch.Tensor:
    angle = torch.linalg.norm(v, dim=-1, keepdim=True)
    half = angle / 2
    # sin(x/2)/x, with its limit 1/2 - x^2/48 near zero
    scale = torch.where(angle > 1e-6, torch.sin(half) / angle.clamp(min=1e-6),
                        0.5 - angle ** 2 / 48)
    return torch.cat([v * scale, torch.cos(half)], -1)


def quat_to_rotvec(q: torch.Tensor) -> torch.Tensor:
    q = torch.where(q[..., 3:4] < 0, -q, q)
    s = torch.linalg.norm(q[..., :3], dim=-1, keepdim=True)
    angle = 2 * torch.atan2(s, q[..., 3:4])
    scale = torch.where(s > 1e-6, angle / s.clamp(min=1e-6), 2.0 + s ** 2 / 3)
    return q[..., :3] * scale


def rotation_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The rotation vector taking orientation b to orientation a (table frame): a * b^-1."""
    return quat_to_rotvec(quat_multiply(a, quat_conjugate(b)))


def yaw_of(q: torch.Tensor) -> torch.Tensor:
    """The heading (rad) of the rotation's x axis projected on the table plane."""
    x, y, z, w = q.unbind(-1)
    return torch.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


def to_heading(xy: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """Planar vectors (..., 2) in the table frame -> in the frame turned by ``heading``."""
    c, s = torch.cos(heading), torch.sin(heading)
    return torch.stack([c * xy[..., 0] + s * xy[..., 1], -s * xy[..., 0] + c * xy[..., 1]], -1)


def heading_motion(motion: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """(..., 6) table-frame motion [dp, rotation vector] -> in the heading frame (the planar
    parts of both turned, the vertical ones kept)."""
    return torch.cat([to_heading(motion[..., 0:2], heading), motion[..., 2:3],
                      to_heading(motion[..., 3:5], heading), motion[..., 5:6]], -1)


def from_heading_motion(motion: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    return heading_motion(motion, -heading)
