"""Per-object masks of many candidate scenes at once, by projecting occupancy.

The pose optimiser's inner loop compares masks only, so it needs no colour and no ray marching:
every object's occupied shell voxels are moved by the candidate pose, projected into every camera,
and z-buffered per pixel against the other objects' voxels. A voxel is splatted over the pixels
its projection covers (a radius of up to 2 pixels, from its own depth), so near objects come out
without holes and far ones are not dilated. One z-buffer serves all objects: each splat writes a
key of (quantised depth, object), the object in the key's low bits, and the per-pixel minimum is
the nearest object; an empty pixel's key has zero low bits, so masking them off gives every
label at once. One call handles B scenes x V cameras.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import CameraArrays, pose_to_matrix
from osf_perception.kiloosf.model import KiloOSF

# Shell voxels per cell edge. Finer occupancy (the full preset's 8) is merged to this: at the
# estimator's 128 px its voxels are under a pixel, and the shell of 6x the points took the
# searches' silhouettes 11x as long, with a worse mask IoU against the simulator (0.919 against
# 0.961 merged; benchmarks/README, twenty-third session).
SHELL_PER_CELL = 4


def _shell(model: KiloOSF) -> tuple[torch.Tensor, float]:
    """The model's shell voxel centres and their size, cached until its occupancy changes."""
    cached = getattr(model, "_shell_points", None)
    if cached is None or cached[0] is not model.dense_occupancy:
        cached = (model.dense_occupancy, model.surface_voxels(SHELL_PER_CELL))
        model._shell_points = cached
    return cached[1]


MAX_SPLAT = 2          # pixels; a radius past 2 costs more than it buys
DEPTH_STEP = 1e-5      # metres per z-buffer key step: ties below 10 um go to the lower object
MAX_DEPTH = 100.0      # metres; farther voxels share the last key (int32 keys: 4e7 x (N + 1))


@torch.no_grad()
def _splat_rings(zbuf: torch.Tensor, wide: list, w: int, h: int) -> None:
    """Write each wide voxel's key into the square rings of pixels around its own, out to its
    reach, keeping the nearest key per pixel. ``zbuf`` is flat, rows of h * w + 1 (the last
    entry of a row takes the writes that fall outside its image)."""
    row, u, v, key, reach = (torch.cat(parts) for parts in zip(*wide, strict=True))
    stride = h * w + 1
    for ring in range(1, MAX_SPLAT + 1):
        sel = reach >= ring
        row, u, v, key, reach = row[sel], u[sel], v[sel], key[sel], reach[sel]
        first = row * stride
        for du in range(-ring, ring + 1):
            for dv in range(-ring, ring + 1):
                if max(abs(du), abs(dv)) != ring:
                    continue
                ui, vi = u + du, v + dv
                ok = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
                zbuf.scatter_reduce_(0, first + torch.where(ok, vi * w + ui, h * w), key,
                                     reduce="amin")


def _projections(cameras: list[CameraArrays], poses: np.ndarray) -> torch.Tensor:
    """(B, N, V, 3, 4) pixel-from-object matrices K [R | t] of every object in every scene and
    camera: one product per point instead of object-to-table, table-to-camera and K."""
    cam_from_table = np.stack([np.linalg.inv(pose_to_matrix(c.table_from_camera))[:3]
                               for c in cameras])                                 # (V, 3, 4)
    pixel_from_table = np.stack([c.intrinsics.k for c in cameras]) @ cam_from_table
    flat = poses.reshape(-1, 7)
    table_from_object = np.zeros((len(flat), 4, 4))
    table_from_object[:, :3, :3] = Rotation.from_quat(flat[:, 3:]).as_matrix()
    table_from_object[:, :3, 3] = flat[:, :3]
    table_from_object[:, 3, 3] = 1.0
    out = pixel_from_table[None] @ table_from_object[:, None]                    # (BN, V, 3, 4)
    return torch.as_tensor(out.reshape(*poses.shape[:2], len(cameras), 3, 4),
                           dtype=torch.float32)


@torch.no_grad()
def render_silhouettes(models: list[KiloOSF], poses, cameras: list[CameraArrays],
                       chunk_scenes: int = 64) -> torch.Tensor:
    """Label images (B, V, H, W) uint8, k = models[k - 1], 0 = background, for poses (B, N, 7)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, len(models), 7)
    sizes = {(c.intrinsics.width, c.intrinsics.height) for c in cameras}
    if len(sizes) != 1:
        raise ValueError(f"render_silhouettes needs cameras of one image size, got {sizes}")
    (w, h), b_total, v_count = sizes.pop(), poses.shape[0], len(cameras)
    n = len(models)
    bits = max(1, n.bit_length())             # object labels 1..n in a key's low bits
    if (int(MAX_DEPTH / DEPTH_STEP) + 1) << bits >= torch.iinfo(torch.int32).max:
        raise ValueError(f"render_silhouettes packs depth and object in int32 keys: {n} "
                         "objects are too many")
    fx = torch.tensor([c.intrinsics.k[0, 0] for c in cameras], dtype=torch.float32)[:, None]
    shells = [_shell(m) for m in models]
    out = torch.zeros(b_total, v_count, h * w, dtype=torch.uint8)
    empty = (torch.iinfo(torch.int32).max >> bits) << bits   # behind everything, label 0
    for start in range(0, b_total, chunk_scenes):
        proj = _projections(cameras, poses[start:start + chunk_scenes])   # (B, N, V, 3, 4)
        b = proj.shape[0]
        rows = b * v_count
        # One row per (scene, camera); its last entry takes the points outside the image.
        zbuf = torch.full((rows, h * w + 1), empty, dtype=torch.int32)
        wide = []  # (row, u, v, key, reach) of the voxels splatted past their pixel
        for i, (pts, voxel) in enumerate(shells):
            m = proj[:, i].reshape(rows * 3, 4)
            uvz = torch.addmm(m[:, 3:], m[:, :3], pts.T).view(rows, 3, -1)      # (rows, 3, P)
            z = uvz[:, 2]
            zc = z.clamp(min=1e-3)
            inv = zc.reciprocal()
            u, v = torch.round(uvz[:, 0] * inv), torch.round(uvz[:, 1] * inv)
            key = ((zc.clamp(max=MAX_DEPTH) / DEPTH_STEP).int() << bits) | (i + 1)
            front = z > 1e-3
            ok = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            # Exact in float32 up to 2^24 pixels an image.
            pixel = torch.where(ok, v * w + u, h * w).long()
            zbuf.scatter_reduce_(1, pixel, key, reduce="amin")
            # A voxel nearer than fx * its size spans more than a pixel where it is: it is
            # splatted out to its reach (mostly none at the search's resolutions).
            span = fx.repeat(b, 1) * voxel
            near = front & (zc < span)
            if not bool(near.any()):
                continue
            splat = near & (u >= -MAX_SPLAT) & (u < w + MAX_SPLAT) \
                & (v >= -MAX_SPLAT) & (v < h + MAX_SPLAT)
            if bool(splat.any()):
                row = torch.arange(rows)[:, None].expand_as(u)[splat]
                reach = torch.ceil(span.expand_as(u)[splat] / zc[splat] / 2 - 0.5) \
                    .clamp(0, MAX_SPLAT)
                wide.append((row, u[splat].long(), v[splat].long(), key[splat], reach))
        if wide:
            _splat_rings(zbuf.view(-1), wide, w, h)
        labels = (zbuf[:, :h * w] & ((1 << bits) - 1)).to(torch.uint8)
        out[start:start + b] = labels.reshape(b, v_count, h * w)
    return out.reshape(b_total, v_count, h, w)
