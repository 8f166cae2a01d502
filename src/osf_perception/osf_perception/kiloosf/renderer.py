"""Compositional volume rendering of several KiloOSF objects under one light.

For every ray and every object: move the ray into the object's frame, intersect the object's
box, find the first occupied voxel, and take a few samples in a short window around it (the only
place the object's density lives along that ray). All samples of all objects are then merged by
depth and alpha-composited, a ray's weights ending once its transmittance is under 0.01; only
samples whose weight can show get colour. Optional shadow rays toward the light darken points that
another object hides from it (each object's own shadowing is part of its scattering function).

Batched: ``render_views`` renders B candidate scenes x V cameras in one call, as the pose and
light optimisers need.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch

from osf_interfaces.arrays import CameraArrays
from osf_perception.kiloosf.model import KiloOSF
from osf_perception.kiloosf.rays import camera_rays, first_hit, pose_rt, ray_box
from osf_perception.kiloosf.scene import SceneModels, scene_models


@dataclass(frozen=True)
class RenderLight:
    """A directional light toward ``direction`` (table frame), or a point light at ``position``
    (a spotlight when aimed at ``look_at``: cosine falloff off its axis); ``intensity`` scales
    the scattered light (1 = as in training)."""

    direction: tuple[float, float, float] = (0.3, -0.4, 0.85)
    position: tuple[float, float, float] | None = None
    look_at: tuple[float, float, float] | None = None
    intensity: float = 1.0


@dataclass(frozen=True)
class RenderSettings:
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    termination: float = 0.01       # early ray termination at this transmittance
    colour_threshold: float = 1e-4  # samples weighing less (within their object) get no colour
    shadows: bool = False
    shadow_factor: float = 0.55     # colour kept in another object's shadow
    chunk: int = 32768              # rays rendered together
    max_rays_per_pass: int = 1_000_000  # camera rays set up at once (scenes x views x pixels)


@dataclass
class RenderResult:
    rgb: torch.Tensor     # (..., H, W, 3) in [0, 1]
    alpha: torch.Tensor   # (..., H, W) accumulated opacity
    labels: torch.Tensor  # (..., H, W) uint8: k = models[k - 1], 0 = background
    depth: torch.Tensor   # (..., H, W) expected distance along the ray, metres; inf if none


def composite_weights(t: torch.Tensor, alpha: torch.Tensor, owner: torch.Tensor, objects: int,
                      termination: float):
    """What compositing samples (R, S) front to back needs of them but their colours: the depth
    order (R, S), each sample's weight in that order, accumulated alpha (R,), per-object weight
    (R, objects) and depth (R,)."""
    order = torch.argsort(t, dim=1)
    t, alpha = t.gather(1, order), alpha.gather(1, order)
    owner = owner.gather(1, order)
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[:, :1]), 1 - alpha[:, :-1]], 1), 1)
    weight = alpha * trans * (trans >= termination)
    acc = weight.sum(1)
    finite_t = torch.where(torch.isfinite(t), t, torch.zeros_like(t))
    depth = torch.where(acc > 1e-6, (weight * finite_t).sum(1) / acc.clamp(min=1e-6),
                        torch.full_like(acc, float("inf")))
    per_object = torch.zeros(t.shape[0], objects, dtype=weight.dtype).scatter_add_(
        1, owner.clamp(min=0), weight * (owner >= 0))
    return order, weight, acc, per_object, depth


def blend(rgb: torch.Tensor, order: torch.Tensor, weight: torch.Tensor, acc: torch.Tensor,
          background: torch.Tensor) -> torch.Tensor:
    """(R, 3) the samples' colours (R, S, 3) composited with ``composite_weights``' weights."""
    rgb = rgb.gather(1, order[..., None].expand_as(rgb))
    return (weight[..., None] * rgb).sum(1) + (1 - acc)[:, None] * background


def composite(t: torch.Tensor, alpha: torch.Tensor, rgb: torch.Tensor, owner: torch.Tensor,
              objects: int, background: torch.Tensor, termination: float):
    """Merge samples (R, S) by depth and composite front to back.

    Returns rgb (R, 3), accumulated alpha (R,), per-object weight (R, objects), depth (R,).
    """
    order, weight, acc, per_object, depth = composite_weights(t, alpha, owner, objects,
                                                              termination)
    return blend(rgb, order, weight, acc, background), acc, per_object, depth


def _pose_of(rot: torch.Tensor, trans: torch.Tensor, scene: torch.Tensor, objects: list[int]):
    """Rotations (len(objects) * R, 3, 3) and translations (len(objects) * R, 3) of ``objects``
    in each ray's scene ``scene`` (R,), object after object, from (B, N, 3, 3) and (B, N, 3)."""
    return (rot[:, objects].index_select(0, scene).transpose(0, 1).reshape(-1, 3, 3),
            trans[:, objects].index_select(0, scene).transpose(0, 1).reshape(-1, 3))


def _to_object(vectors: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
    """R^T v for per-ray rotations (R, 3, 3) and vectors (R, 3)."""
    return torch.einsum("rij,ri->rj", rot, vectors)


@dataclass
class _Samples:
    """What shading needs of the traced samples. A pair is a ray and an object its box
    meets (P pairs, in object order); only samples whose compositing weight can show get colour
    (M of them, in the same order)."""
    pair_rot: torch.Tensor     # (P, 3, 3) the object's rotation in the ray's scene
    pair_ray: torch.Tensor     # (P,) the ray, where it enters the object (for shadows) and
    pair_t_hit: torch.Tensor   # its object-frame view direction (P, 3)
    pair_view: torch.Tensor
    pair: torch.Tensor         # (M,) each visible sample's pair, its distance along the ray
    t: torch.Tensor
    slot: torch.Tensor         # (M,) its flat index into the rays' (R * N * K) samples
    feature: torch.Tensor      # (M, F) its feature and owning network (in the scene's stack)
    owner_net: torch.Tensor
    pair_bounds: list[int]     # object i's pairs are [pair_bounds[i], pair_bounds[i + 1])


@dataclass
class RayTrace:
    """The light-independent part of rendering rays: where they meet the objects, the samples'
    density, features and compositing weights. ``shade`` adds a light; a light search at fixed
    poses traces once and shades every candidate light (about a third of a render each)."""
    models: list
    stack: SceneModels
    rot: torch.Tensor          # (B, N, 3, 3), (B, N, 3) the scenes' object poses
    trans: torch.Tensor
    origins: torch.Tensor      # (R, 3) table-frame rays and their scenes (R,)
    dirs: torch.Tensor
    scene: torch.Tensor
    samples: _Samples
    order: torch.Tensor        # composite_weights' outputs over all samples (R, N * K)
    weight: torch.Tensor
    acc: torch.Tensor
    labels: torch.Tensor       # (R,) uint8
    depth: torch.Tensor
    settings: RenderSettings

    def shade(self, light: RenderLight) -> torch.Tensor:
        """(R, 3) the rays' colours under ``light``."""
        s, smp = self.settings, self.samples
        gain = torch.full((smp.pair.numel(),), float(light.intensity))
        if light.position is None:
            light_dir = torch.tensor(light.direction, dtype=torch.float32)
            # The same along a ray: encoded once per pair with its view direction.
            l_pair = _to_object((light_dir / light_dir.norm()).expand(smp.pair_rot.shape[0], 3),
                                smp.pair_rot)
        else:
            ray = smp.pair_ray.index_select(0, smp.pair)
            world = self.origins.index_select(0, ray) + self.dirs.index_select(0, ray) \
                * smp.t[:, None]
            to_light = torch.tensor(light.position, dtype=torch.float32) - world
            to_light = to_light / to_light.norm(dim=-1, keepdim=True)
            l_obj = _to_object(to_light, smp.pair_rot.index_select(0, smp.pair))
            if light.look_at is not None:
                axis = torch.tensor(light.look_at, dtype=torch.float32) - torch.tensor(
                    light.position, dtype=torch.float32)
                axis = axis / axis.norm().clamp(min=1e-9)
                gain = gain * (-(to_light @ axis)).clamp(min=0.0)
        encode = self.models[0].encode_directions     # the scene's models share it
        if light.position is None:
            directions = encode(smp.pair_view, l_pair).index_select(0, smp.pair)
        else:
            directions = encode(smp.pair_view.index_select(0, smp.pair), l_obj)
        rgb = self.stack.scattering_encoded(smp.feature, smp.owner_net, directions)
        rgb = (rgb * gain[:, None]).clamp(0, 1)
        n_models = len(self.models)
        if s.shadows and n_models > 1:
            lit = torch.ones(smp.pair_rot.shape[0])
            for i in range(n_models):
                pa, pb = smp.pair_bounds[i:i + 2]
                ray = smp.pair_ray[pa:pb]
                hit = self.origins.index_select(0, ray) + self.dirs.index_select(0, ray) \
                    * smp.pair_t_hit[pa:pb, None]
                lit[pa:pb] = _shadow(self.stack, i, self.rot, self.trans,
                                    self.scene.index_select(0, ray), hit, light, s)
            rgb = rgb * lit.index_select(0, smp.pair)[:, None]
        colours = torch.zeros(self.weight.numel(), 3)
        colours[smp.slot] = rgb
        bg = torch.tensor(s.background, dtype=torch.float32)
        return blend(colours.reshape(*self.weight.shape, 3), self.order, self.weight, self.acc,
                     bg)


def trace_rays(models: list[KiloOSF], poses, origins: torch.Tensor, dirs: torch.Tensor,
               scene: torch.Tensor, settings: RenderSettings | None = None) -> RayTrace:
    """Table-frame rays of scenes ``scene`` (R,) whose object poses are ``poses`` (B, N, 7),
    traced up to their light (``RayTrace.shade``).

    Every object's samples on every ray go through the scene's networks at once; those behind
    a nearer opaque object get no weight in compositing (early termination). A call per object
    and depth rank cost more: each call costs ~0.5 ms beyond its samples, and the farther ranks
    are few."""
    settings = settings or RenderSettings()
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, len(models), 7)
    rot, trans = pose_rt(poses)                                   # (B, N, 3, 3), (B, N, 3)
    n_rays, n_obj = origins.shape[0], len(models)
    counts = {model.config.samples for model in models}
    if len(counts) > 1:
        raise ValueError(f"the models of one scene must take as many samples a ray; these take "
                         f"{sorted(counts)} ({', '.join(m.name for m in models)})")
    k = counts.pop()
    stack = scene_models(models)
    # Every (ray, object) pair, object after object, in the object's frame.
    obj = torch.arange(n_obj).repeat_interleave(n_rays)
    r_all, tr_all = _pose_of(rot, trans, scene, list(range(n_obj)))            # (N * R, ...)
    o_all = _to_object(origins.repeat(n_obj, 1) - tr_all, r_all)
    d_all = _to_object(dirs.repeat(n_obj, 1), r_all)
    t_hit = first_hit(stack, o_all, d_all, obj)
    sel = torch.nonzero(torch.isfinite(t_hit)).squeeze(1)                       # the pairs
    pair_object, pair_ray = sel // n_rays, sel % n_rays
    pair_counts = torch.bincount(pair_object, minlength=n_obj)
    d_sel, t_sel = d_all.index_select(0, sel), t_hit.index_select(0, sel)
    t = torch.cat([m.sample_distances(t_m) for m, t_m in                         # (P, K)
                   zip(models, torch.split(t_sel, pair_counts.tolist()), strict=True)])
    pts = o_all.index_select(0, sel)[:, None] + d_sel[:, None] * t[..., None]
    density, feature, owner_net = stack.geometry(pts, pair_object)
    step = torch.tensor([m.sample_step for m in models]).index_select(0, pair_object)
    alpha = 1 - torch.exp(-density.reshape(-1, k) * step[:, None])               # (P, K)
    # Each sample's place among its ray's N * K: the object's K columns.
    slot = (((pair_ray * n_obj + pair_object) * k)[:, None] + torch.arange(k)).reshape(-1)
    t_all = torch.full((n_rays * n_obj * k,), float("inf")).index_put_((slot,), t.reshape(-1))
    a_all = torch.zeros(n_rays * n_obj * k).index_put_((slot,), alpha.reshape(-1))
    owner = torch.arange(n_obj).repeat_interleave(k).expand(n_rays, -1)
    order, weight, acc, per_object, depth = composite_weights(
        t_all.reshape(n_rays, -1), a_all.reshape(n_rays, -1), owner, n_obj,
        settings.termination)
    # Colour only the samples whose weight can show.
    placed = torch.zeros_like(weight).scatter_(1, order, weight).reshape(-1)
    visible = torch.nonzero(placed.index_select(0, slot) > settings.colour_threshold).squeeze(1)
    samples = _Samples(r_all.index_select(0, sel), pair_ray, t_sel, -d_sel, visible // k,
                       t.reshape(-1).index_select(0, visible), slot.index_select(0, visible),
                       feature.index_select(0, visible), owner_net.index_select(0, visible),
                       [0, *torch.cumsum(pair_counts, 0).tolist()])
    labels = torch.where(acc > 0.5, per_object.argmax(1) + 1, torch.zeros_like(acc).long())
    return RayTrace(list(models), stack, rot, trans, origins, dirs, scene, samples, order,
                    weight, acc, labels.to(torch.uint8), depth, settings)


def render_rays(models: list[KiloOSF], poses, origins: torch.Tensor, dirs: torch.Tensor,
                scene: torch.Tensor, light: RenderLight, settings: RenderSettings | None = None):
    """Render table-frame rays of scenes ``scene`` (R,) whose object poses are ``poses`` (B, N, 7).

    Returns rgb (R, 3), alpha (R,), labels (R,) uint8 and depth (R,).
    """
    trace = trace_rays(models, poses, origins, dirs, scene, settings)
    return trace.shade(light), trace.acc, trace.labels, trace.depth


def _shadow(stack: SceneModels, i, rot, trans, scene, points, light, settings) -> torch.Tensor:
    """Per point of object ``i``: 1, or shadow_factor where another object blocks the way to
    the light (one march for all the others)."""
    if light.position is None:
        to_light = torch.tensor(light.direction, dtype=torch.float32).expand_as(points)
        reach = torch.full((points.shape[0],), float("inf"))
    else:
        to_light = torch.tensor(light.position, dtype=torch.float32) - points
        reach = to_light.norm(dim=-1)
    to_light = to_light / to_light.norm(dim=-1, keepdim=True)
    others = [j for j in range(len(stack.models)) if j != i]
    r, tr = _pose_of(rot, trans, scene, others)
    n = points.shape[0]
    t = first_hit(stack, _to_object(points.repeat(len(others), 1) - tr, r),
                  _to_object(to_light.repeat(len(others), 1), r),
                  torch.tensor(others).repeat_interleave(n))
    blocked = (t.reshape(len(others), n) < reach).any(0)
    return torch.where(blocked, torch.full_like(reach, settings.shadow_factor),
                       torch.ones_like(reach))


def _scenes(models, poses, cameras: list[CameraArrays]) -> tuple[np.ndarray, tuple, bool]:
    """The poses as (B, N, 7) scenes, the result's (B, V, H, W), and whether one scene (N, 7)
    was asked for."""
    single = np.asarray(poses).ndim == 2
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, len(models), 7)
    sizes = {(c.intrinsics.width, c.intrinsics.height) for c in cameras}
    if len(sizes) != 1:
        raise ValueError(f"render_views needs cameras of one image size, got {sorted(sizes)}")
    (w, h) = sizes.pop()
    return poses, (poses.shape[0], len(cameras), h, w), single


def _box_rectangles(models: list[KiloOSF], rot: torch.Tensor, trans: torch.Tensor,
                    cameras: list[CameraArrays]) -> torch.Tensor:
    """(B, V, N, 4) pixel bounds [u_min, u_max, v_min, v_max] of each object's box in each
    camera, a pixel of margin all round; the whole plane where a corner is not in front of the
    camera. A pixel whose ray meets a box lies in the box's projection, inside these bounds."""
    unit = torch.tensor([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=torch.float32)
    lo = torch.stack([m.grid_min for m in models])                         # (N, 3)
    hi = torch.stack([m.grid_max for m in models])
    corners = lo[:, None] + unit * (hi - lo)[:, None]                      # (N, 8, 3)
    table = torch.einsum("bnij,nkj->bnki", rot, corners) + trans[:, :, None]  # (B, N, 8, 3)
    out = []
    for cam in cameras:
        r_cam, t_cam = pose_rt(cam.table_from_camera)
        k = torch.as_tensor(cam.intrinsics.k, dtype=torch.float32)
        c = (table - t_cam) @ r_cam                                         # camera frame
        z = c[..., 2].clamp(min=1e-6)
        u = k[0, 0] * c[..., 0] / z + k[0, 2]
        v = k[1, 1] * c[..., 1] / z + k[1, 2]
        rect = torch.stack([u.amin(-1) - 1, u.amax(-1) + 1, v.amin(-1) - 1, v.amax(-1) + 1], -1)
        behind = (c[..., 2] <= 1e-6).any(-1)
        whole = torch.tensor([-float("inf"), float("inf"), -float("inf"), float("inf")])
        out.append(torch.where(behind[..., None], whole, rect))
    return torch.stack(out, 1)


def _pixel_rays(cam: CameraArrays, width: int, height: int):
    """``camera_rays`` of a camera, kept for its next render (a camera rarely moves)."""
    k = np.asarray(cam.intrinsics.k, dtype=np.float64)
    pose = np.asarray(cam.table_from_camera, dtype=np.float64)
    return _cached_rays(k.tobytes(), pose.tobytes(), width, height)


@functools.lru_cache(maxsize=16)
def _cached_rays(k: bytes, pose: bytes, width: int, height: int):
    return camera_rays(np.frombuffer(k).reshape(3, 3).copy(), np.frombuffer(pose).copy(), width,
                       height)


def _traced_chunks(models: list[KiloOSF], poses: np.ndarray, cameras: list[CameraArrays],
                   shape: tuple, settings: RenderSettings):
    """Per chunk of the camera rays that meet some object's box: their flat indices into
    ``shape`` (B, V, H, W) flattened and their RayTrace, chunk after chunk (a chunk's samples
    are let go once used)."""
    b, v, h, w = shape
    rays = [_pixel_rays(c, w, h) for c in cameras]
    origins = torch.stack([r[0] for r in rays]).reshape(-1, 3)            # (V * HW, 3)
    dirs = torch.stack([r[1] for r in rays]).reshape(-1, 3)
    rot, trans = pose_rt(poses)
    rects = _box_rectangles(models, rot, trans, cameras)                    # (B, V, N, 4)
    us, vs = torch.arange(w, dtype=torch.float32), torch.arange(h, dtype=torch.float32)
    per_pass = max(1, settings.max_rays_per_pass // (v * h * w))
    for b0 in range(0, b, per_pass):
        rect = rects[b0:b0 + per_pass, ..., None]                           # (S, V, N, 4, 1)
        # Only pixels inside some box's bounds can meet it; of those, the rays that do.
        inside = (((us >= rect[..., 0, :]) & (us <= rect[..., 1, :]))[..., None, :]
                  & ((vs >= rect[..., 2, :]) & (vs <= rect[..., 3, :]))[..., :, None])
        near = torch.nonzero(inside.any(2).reshape(-1)).squeeze(1)          # into (S, V, H, W)
        pixel = near % (v * h * w)
        o, d = origins.index_select(0, pixel), dirs.index_select(0, pixel)
        scene = near // (v * h * w) + b0
        meets = torch.zeros(o.shape[0], dtype=torch.bool)
        for i, model in enumerate(models):
            r, tr = _pose_of(rot, trans, scene, [i])
            _, _, hit = ray_box(_to_object(o - tr, r), _to_object(d, r), model.grid_min,
                                model.grid_max)
            meets |= hit
        idx = torch.nonzero(meets).squeeze(1)
        for start in range(0, idx.numel(), settings.chunk):
            sel = idx[start:start + settings.chunk]
            yield near.index_select(0, sel) + b0 * v * h * w, trace_rays(
                models, poses, o.index_select(0, sel), d.index_select(0, sel),
                scene.index_select(0, sel), settings)


def _assembled(shaded, shape: tuple, single: bool, settings: RenderSettings) -> RenderResult:
    """The result images from (flat indices, trace, colours) of every chunk."""
    count = int(np.prod(shape))
    rgb = torch.tensor(settings.background, dtype=torch.float32).expand(count, 3).clone()
    alpha = torch.zeros(count)
    labels = torch.zeros(count, dtype=torch.uint8)
    depth = torch.full((count,), float("inf"))
    for idx, trace, colour in shaded:
        rgb[idx], alpha[idx], labels[idx], depth[idx] = colour, trace.acc, trace.labels, \
            trace.depth
    out = RenderResult(rgb.reshape(*shape, 3), alpha.reshape(shape), labels.reshape(shape),
                       depth.reshape(shape))
    if single:
        out = RenderResult(out.rgb[0], out.alpha[0], out.labels[0], out.depth[0])
    return out


@dataclass
class ViewTrace:
    """``render_views`` short of the light, kept whole: ``shade`` renders it under a light at
    about a third of a render's cost (the light search's candidates at fixed poses)."""
    chunks: list
    shape: tuple
    single: bool
    settings: RenderSettings

    @torch.no_grad()
    def shade(self, light: RenderLight) -> RenderResult:
        return _assembled(((idx, t, t.shade(light)) for idx, t in self.chunks), self.shape,
                          self.single, self.settings)


@torch.no_grad()
def trace_views(models: list[KiloOSF], poses, cameras: list[CameraArrays],
                settings: RenderSettings | None = None) -> ViewTrace:
    """``render_views`` up to the light, for several lights at the same poses."""
    settings = settings or RenderSettings()
    poses, shape, single = _scenes(models, poses, cameras)
    return ViewTrace(list(_traced_chunks(models, poses, cameras, shape, settings)), shape, single,
                     settings)


@torch.no_grad()
def render_views(models: list[KiloOSF], poses, cameras: list[CameraArrays],
                 light: RenderLight | None = None,
                 settings: RenderSettings | None = None) -> RenderResult:
    """Render B scenes (poses (B, N, 7), or (N, 7) for one) through every camera.

    Result arrays have shape (B, V, H, W, ...), or (V, H, W, ...) for a single scene. All cameras
    must share one image size.
    """
    settings = settings or RenderSettings()
    light = light or RenderLight()
    poses, shape, single = _scenes(models, poses, cameras)
    chunks = _traced_chunks(models, poses, cameras, shape, settings)
    return _assembled(((idx, t, t.shade(light)) for idx, t in chunks), shape, single, settings)
