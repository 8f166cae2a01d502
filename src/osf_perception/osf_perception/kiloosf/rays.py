"""Camera rays, ray-box intersection and the first occupied voxel along a ray.

Cameras are OpenCV pinholes (pixel centres at integer coordinates) with table-from-camera poses;
rays are unit-length in the table frame and moved into each object's frame by its pose.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from osf_perception.kiloosf.scene import scene_models


def pose_rt(pose) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotation (…, 3, 3) and translation (…, 3) of [x, y, z, qx, qy, qz, qw] poses (…, 7)."""
    pose = np.asarray(pose, dtype=np.float64)
    flat = pose.reshape(-1, 7)
    rot = Rotation.from_quat(flat[:, 3:]).as_matrix().reshape(*pose.shape[:-1], 3, 3)
    return (torch.as_tensor(rot, dtype=torch.float32),
            torch.as_tensor(pose[..., :3], dtype=torch.float32))


def camera_rays(k: np.ndarray, table_from_camera, width: int, height: int,
                stride: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """Origins and unit directions (H*W, 3) in the table frame, row-major pixel order."""
    rot, trans = pose_rt(table_from_camera)
    v, u = torch.meshgrid(torch.arange(0, height, stride, dtype=torch.float32),
                          torch.arange(0, width, stride, dtype=torch.float32), indexing="ij")
    k = torch.as_tensor(k, dtype=torch.float32)
    d_cam = torch.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1],
                         torch.ones_like(u)], -1).reshape(-1, 3)
    d = d_cam @ rot.T
    d = d / d.norm(dim=-1, keepdim=True)
    return trans.expand_as(d).clone(), d


def ray_box(origins: torch.Tensor, dirs: torch.Tensor, lo: torch.Tensor,
            hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Slab test: (t_near, t_far, hit) of rays against the box [lo, hi]; t_near >= 0."""
    inv = 1.0 / torch.where(dirs.abs() < 1e-12, torch.full_like(dirs, 1e-12), dirs)
    t0, t1 = (lo - origins) * inv, (hi - origins) * inv
    t_near = torch.minimum(t0, t1).amax(-1).clamp(min=0.0)
    t_far = torch.maximum(t0, t1).amin(-1)
    return t_near, t_far, t_far > t_near


def _march(lookup, obj, origins, dirs, t_start, t_end, step, chunk=4096):
    """First sample (every ``step`` (R,) from t_start) that ``lookup`` (a scene's stacked
    occupancy) finds occupied in the grid of each ray's object ``obj``; inf if none before
    t_end."""
    out = torch.full((origins.shape[0],), float("inf"))
    if origins.shape[0] == 0:
        return out
    n_steps = int(torch.ceil(((t_end - t_start) / step).max()).clamp(min=1))
    ts = torch.arange(n_steps, dtype=torch.float32) + 0.5
    for start in range(0, origins.shape[0], chunk):
        sl = slice(start, start + chunk)
        t = t_start[sl, None] + ts * step[sl, None]                    # (R, S)
        hit = lookup.along(origins[sl], dirs[sl], t, obj[sl]) & (t < t_end[sl, None])
        first = torch.argmax(hit.to(torch.uint8), dim=-1)
        t_first = t.gather(1, first[:, None])[:, 0]
        out[sl] = torch.where(hit.any(-1), t_first, torch.full_like(t_first, float("inf")))
    return out


def first_hit(models, origins: torch.Tensor, dirs: torch.Tensor,
              obj: torch.Tensor | None = None) -> torch.Tensor:
    """Distance to the first occupied voxel along object-frame rays; inf where there is none.
    ``models``: one KiloOSF (every ray in its frame), or a scene's ``SceneModels`` with each
    ray's object ``obj`` (R,).

    Coarse to fine: march the cell grid (occupied cells grown by one) a cell per step, then the
    voxel grid at half a voxel per step from a cell before the coarse hit. The answer is within
    half a voxel of where the ray enters the occupied region. A ray crosses at least a cell of
    the grown cells before it reaches an occupied one (or enters the box within a cell of it),
    so a step of a cell cannot miss them (half a cell, before, took twice the coarse samples);
    and every fine sample lies on one grid of half voxels from the box's entry, so the answer
    is the one a fine march over the whole ray would give (up to the rounding of a sample's
    distance).
    """
    if obj is None:
        models, obj = scene_models([models]), torch.zeros(origins.shape[0], dtype=torch.long)
    out = torch.full((origins.shape[0],), float("inf"))
    t_near, t_far, hit = ray_box(origins, dirs, models.grid_min.index_select(0, obj),
                                 models.grid_max.index_select(0, obj))
    idx = torch.nonzero(hit).squeeze(1)
    if idx.numel() == 0:
        return out
    o, d, ob = origins.index_select(0, idx), dirs.index_select(0, idx), obj.index_select(0, idx)
    t0, t1 = t_near.index_select(0, idx), t_far.index_select(0, idx)
    cell, voxel = models.cell_size.index_select(0, ob), models.voxel_size.index_select(0, ob)
    t_c = _march(models.coarse, ob, o, d, t0, t1, cell)
    found = torch.nonzero(torch.isfinite(t_c)).squeeze(1)
    t1_found, cell, half = t1.index_select(0, found), cell.index_select(0, found), \
        voxel.index_select(0, found) / 2
    o, d, ob = o.index_select(0, found), d.index_select(0, found), ob.index_select(0, found)
    start = torch.maximum(t_c.index_select(0, found) - cell, t0.index_select(0, found))
    window = torch.minimum(start + 4 * cell, t1_found)
    t_f = _march(models.fine, ob, o, d, start, window, half)
    rest = torch.nonzero(~torch.isfinite(t_f) & (window < t1_found)).squeeze(1)
    if rest.numel():  # grazing rays that pass the first occupied cells: march on to the end
        t_f[rest] = _march(models.fine, ob[rest], o[rest], d[rest], window[rest],
                           t1_found[rest], half[rest])
    out[idx[found]] = t_f
    return out
