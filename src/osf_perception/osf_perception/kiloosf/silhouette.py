"""Per-object masks of many candidate scenes at once, by projecting occupancy.

The pose optimiser's inner loop compares masks only, so it needs no colour and no ray marching:
every object's occupied shell voxels are moved by the candidate pose, projected into every camera,
and z-buffered per pixel against the other objects' voxels. A voxel is splatted over the pixels
its projection covers (a radius of up to 2 pixels, from its own depth), so near objects come out
without holes and far ones are not dilated. One z-buffer serves all objects: each splat writes a
key of (quantised depth, object), and the per-pixel minimum is the nearest object. One call
handles B scenes x V cameras.
"""

from __future__ import annotations

import numpy as np
import torch

from osf_interfaces.arrays import CameraArrays
from osf_perception.kiloosf.model import KiloOSF
from osf_perception.kiloosf.rays import pose_rt


def _shell(model: KiloOSF) -> torch.Tensor:
    cached = getattr(model, "_shell_points", None)
    if cached is None or cached[0] is not model.dense_occupancy:
        cached = (model.dense_occupancy, model.surface_voxels())
        model._shell_points = cached
    return cached[1]


MAX_SPLAT = 2          # pixels; a radius past 2 costs more than it buys
DEPTH_STEP = 1e-5      # metres per z-buffer key step: ties below 10 um go to the lower object
MAX_DEPTH = 100.0      # metres; farther voxels share the last key (int32 keys: 4e7 x (N + 1))


@torch.no_grad()
def _splat_rings(zbuf: torch.Tensor, wide: list, w: int, h: int) -> None:
    """Write each wide voxel's key into the square rings of pixels around its own, out to its
    reach, keeping the nearest key per pixel."""
    flat_base, u, v, key, reach = (torch.cat(parts) for parts in zip(*wide, strict=True))
    for ring in range(1, MAX_SPLAT + 1):
        sel = reach >= ring
        flat_base, u, v, key, reach = flat_base[sel], u[sel], v[sel], key[sel], reach[sel]
        for du in range(-ring, ring + 1):
            for dv in range(-ring, ring + 1):
                if max(abs(du), abs(dv)) != ring:
                    continue
                ui, vi = u + du, v + dv
                ok = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
                zbuf.scatter_reduce_(0, (flat_base + vi * w + ui)[ok], key[ok], reduce="amin")


def render_silhouettes(models: list[KiloOSF], poses, cameras: list[CameraArrays],
                       chunk_scenes: int = 64) -> torch.Tensor:
    """Label images (B, V, H, W) uint8, k = models[k - 1], 0 = background, for poses (B, N, 7)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, len(models), 7)
    sizes = {(c.intrinsics.width, c.intrinsics.height) for c in cameras}
    if len(sizes) != 1:
        raise ValueError(f"render_silhouettes needs cameras of one image size, got {sizes}")
    (w, h), b_total, v_count = sizes.pop(), poses.shape[0], len(cameras)
    n = len(models)
    cam_rot, cam_trans = pose_rt(np.stack([c.table_from_camera for c in cameras]))  # (V,3,3)
    ks = torch.tensor(np.stack([c.intrinsics.k for c in cameras]), dtype=torch.float32)
    shells = [_shell(m) for m in models]
    out = torch.zeros(b_total, v_count, h * w, dtype=torch.uint8)
    empty = torch.iinfo(torch.int32).max
    for start in range(0, b_total, chunk_scenes):
        rot, trans = pose_rt(poses[start:start + chunk_scenes])       # (B, N, 3, 3)
        b = rot.shape[0]
        base = ((torch.arange(b)[:, None, None] * v_count
                 + torch.arange(v_count)[None, :, None]) * (h * w))
        zbuf = torch.full((b * v_count * h * w,), empty, dtype=torch.int32)
        wide = []  # (flat base, u, v, key, reach) of the voxels splatted past their pixel
        for i, (model, pts) in enumerate(zip(models, shells, strict=True)):
            world = torch.einsum("bij,pj->bpi", rot[:, i], pts) + trans[:, i, None]  # (B,P,3)
            cam = torch.einsum("vji,bvpj->bvpi", cam_rot,
                               world[:, None] - cam_trans[None, :, None])           # (B,V,P,3)
            z = cam[..., 2]
            zc = z.clamp(min=1e-3)
            fx, fy = ks[None, :, None, 0, 0], ks[None, :, None, 1, 1]
            u = torch.round(fx * cam[..., 0] / zc + ks[None, :, None, 0, 2]).long()
            v = torch.round(fy * cam[..., 1] / zc + ks[None, :, None, 1, 2]).long()
            key = (zc.clamp(max=MAX_DEPTH) / DEPTH_STEP).int() * (n + 1) + (i + 1)
            front = z > 1e-3
            ok = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            zbuf.scatter_reduce_(0, (base + v * w + u)[ok], key[ok], reduce="amin")
            # How many pixels each voxel spans where it is: its splat radius (mostly 0).
            reach = torch.ceil(fx * model.voxel_size / zc / 2 - 0.5).clamp(0, MAX_SPLAT)
            splat = front & (reach > 0) & (u >= -MAX_SPLAT) & (u < w + MAX_SPLAT) \
                & (v >= -MAX_SPLAT) & (v < h + MAX_SPLAT)
            if bool(splat.any()):
                wide.append((base.expand_as(u)[splat], u[splat], v[splat], key[splat],
                             reach[splat]))
        if wide:
            _splat_rings(zbuf, wide, w, h)
        labels = torch.where(zbuf == empty, 0, zbuf % (n + 1)).to(torch.uint8)
        out[start:start + b] = labels.reshape(b, v_count, h * w)
    return out.reshape(b_total, v_count, h, w)
