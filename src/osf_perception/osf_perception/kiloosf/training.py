"""Fitting a KiloOSF to simulated views of one object, fast on a CPU.

Instead of KiloNeRF's teacher -> occupancy -> distillation route, this uses what the simulator
gives for free (appendix section 2's views come with depth and masks):

1. **Occupancy by carving.** A voxel is free if some view sees past it (it projects outside the
   mask, or in front of the observed depth). What survives is the object, about one voxel thick
   too big at worst; its bounds are the model's bounding box.
2. **Training rays.** Only rays that meet occupied voxels carry any density, and along each only a
   window of a few voxels around the first occupied one does: the samples the renderer will take.
3. **Fitting** the tiny MLPs directly (no teacher), by volume rendering those windows:
   photometric MSE + accumulated-alpha vs mask + expected depth vs the depth map.

Presets: ``quick`` (a few minutes, tests and the demo) and ``full`` (the quality target).
Checkpoints make a run resumable; the result is a versioned model file with a held-out report.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from osf_common.atomic import atomic_write
from osf_interfaces.arrays import CameraArrays, Intrinsics
from osf_perception.kiloosf.model import KiloOSF, KiloOSFConfig, ModelFileError, model_path
from osf_perception.kiloosf.rays import first_hit, pose_rt
from osf_perception.kiloosf.renderer import (
    RenderLight,
    RenderSettings,
    composite,
    render_views,
)

IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class TrainPreset:
    name: str
    views: int                 # training views generated (appendix: 1000)
    view_size: int             # their resolution (appendix: 256)
    iterations: int
    batch_rays: int
    rays_per_view: int         # object rays drawn per view (plus a band around the silhouette)
    # Extra object rays per view from the band just inside the silhouette, where most of the
    # held-out error lies (0: every object pixel equally likely, the recipe before).
    edge_rays_per_view: int = 0
    learning_rate: float = 5e-3
    final_learning_rate: float = 5e-4
    heldout_views: int = 16
    heldout_size: int = 128    # estimation resolution (appendix section 3)
    mask_weight: float = 0.5
    depth_weight: float = 0.01
    checkpoint_every: int = 500
    model: KiloOSFConfig = KiloOSFConfig()


PRESETS = {
    "quick": TrainPreset("quick", views=600, view_size=128, iterations=800, batch_rays=2048,
                         rays_per_view=1500, heldout_views=8),
    # full: occupancy voxels of half the quick preset's edge (8 a cell), the sample window as
    # long in metres (2 + 8 of them): +2.7 dB on the bottle's held-out views, +2.0 dB on its
    # object pixels (benchmarks/README, twenty-third session).
    "full": TrainPreset("full", views=1000, view_size=256, iterations=3000, batch_rays=4096,
                        rays_per_view=3000, edge_rays_per_view=1000,
                        model=KiloOSFConfig(occupancy_per_cell=8, window_before=2.0,
                                            window_after=8.0)),
}


@dataclass
class Views:
    """A view dataset in memory (see osf_sim_bridge.datagen for the fields)."""

    rgb: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    k: np.ndarray
    poses: np.ndarray   # object_from_camera (V, 7)
    light: np.ndarray   # (V, 3)
    bbox_min: np.ndarray
    bbox_max: np.ndarray
    background: np.ndarray  # (3,) in [0, 1]


def load_views(folder: Path) -> Views:
    from osf_common.shards import read_dataset

    manifest, shards = read_dataset(folder, "object_views")
    cat = {k: np.concatenate([s[k] for s in shards]) for k in shards[0]}
    bg_pixels = cat["rgb"][cat["mask"] == 0]
    background = (np.median(bg_pixels, axis=0) / 255.0 if len(bg_pixels)
                  else np.ones(3))
    s = manifest["settings"]
    return Views(cat["rgb"], cat["mask"], cat["depth"], cat["intrinsics"],
                 cat["object_from_camera"], cat["light_direction"], np.asarray(s["bbox_min"]),
                 np.asarray(s["bbox_max"]), background)


def grid_bounds(bbox_min, bbox_max, config: KiloOSFConfig) -> tuple[np.ndarray, np.ndarray]:
    """The model's box: the generator's rough box grown by 10% and two voxels all round, so the
    carved object never touches the grid's edge (the model reads its own bbox off occupancy)."""
    lo, hi = np.asarray(bbox_min, float), np.asarray(bbox_max, float)
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * 1.1
    voxel = 2 * half.max() / (config.occupancy_longest_axis - 4)
    half = half + 2 * voxel
    cell = 2 * half.max() / config.cells_longest_axis
    dims = np.ceil(2 * half / cell - 1e-6)
    return centre - dims * cell / 2, centre + dims * cell / 2


@torch.no_grad()
def carve_occupancy(views: Views, grid_min, grid_max, config: KiloOSFConfig) -> torch.Tensor:
    """Voxels no view sees past: outside a (dilated) mask, or in front of the observed depth."""
    grid_min, grid_max = np.asarray(grid_min), np.asarray(grid_max)
    cell = (grid_max - grid_min).max() / config.cells_longest_axis
    voxel = cell / config.occupancy_per_cell
    dims = np.round((grid_max - grid_min) / voxel).astype(int)
    axes = [grid_min[i] + (np.arange(dims[i]) + 0.5) * voxel for i in range(3)]
    centres = torch.as_tensor(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3),
                              dtype=torch.float32)
    free = torch.zeros(centres.shape[0], dtype=torch.bool)
    rot, trans = pose_rt(views.poses)
    h, w = views.mask.shape[1:]
    reach = 0.87 * voxel  # a voxel's half diagonal
    for v in range(len(views.poses)):
        cam = (centres - trans[v]) @ rot[v]
        z = cam[:, 2]
        k = views.k[v]
        u = torch.round(k[0, 0] * cam[:, 0] / z + k[0, 2]).long()
        vv = torch.round(k[1, 1] * cam[:, 1] / z + k[1, 2]).long()
        seen = (z > 1e-3) & (u >= 0) & (u < w) & (vv >= 0) & (vv < h)
        radius = int(math.ceil(k[0, 0] * reach / max(float(z[seen].min()), 1e-3))) if \
            seen.any() else 1
        kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
        mask = torch.as_tensor(cv2.dilate(views.mask[v], kernel) > 0)
        depth = views.depth[v].astype(np.float32).copy()
        depth[views.mask[v] == 0] = np.inf
        near = torch.as_tensor(cv2.erode(depth, kernel))
        ui, vi = u.clamp(0, w - 1), vv.clamp(0, h - 1)
        outside = ~mask[vi, ui]
        in_front = z < near[vi, ui] - reach
        free |= seen & (outside | in_front)
    return (~free).reshape(*dims)


def _view_rays(views: Views, v: int, pixels: np.ndarray):
    """Object-frame origins, directions, depth-along-ray of pixels (P, 2) of view v."""
    rot, trans = pose_rt(views.poses[v])
    k = views.k[v]
    u, vv = pixels[:, 0].astype(np.float32), pixels[:, 1].astype(np.float32)
    d_cam = torch.as_tensor(np.stack([(u - k[0, 2]) / k[0, 0], (vv - k[1, 2]) / k[1, 1],
                                      np.ones_like(u)], -1), dtype=torch.float32)
    norm = d_cam.norm(dim=-1)
    d = (d_cam @ rot.T) / norm[:, None]
    z = torch.as_tensor(views.depth[v][pixels[:, 1], pixels[:, 0]], dtype=torch.float32)
    return trans.expand_as(d), d, z * norm  # depth along the unit ray


BAND = np.ones((7, 7), np.uint8)  # the silhouette's bands are 3 pixels wide


def silhouette_bands(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bands (H, W) bool just inside and just outside a mask's silhouette."""
    inside = mask > 0
    return inside & ~(cv2.erode(mask, BAND) > 0), (cv2.dilate(mask, BAND) > 0) & ~inside


def _draw(rng: np.random.Generator, where: np.ndarray, count: int) -> np.ndarray:
    """Up to ``count`` distinct pixels (u, v) of a bool image, drawn uniformly."""
    px = np.argwhere(where)[:, ::-1]
    return px[rng.choice(len(px), min(count, len(px)), replace=False)]


@torch.no_grad()
def training_rays(model: KiloOSF, views: Views, rays_per_view: int, seed: int,
                  progress: bool = True, edge_rays_per_view: int = 0) -> dict:
    """Rays of every view that meet the occupancy: object pixels, a band around them and, with
    ``edge_rays_per_view``, more from the band just inside the silhouette."""
    rng = np.random.default_rng(seed)
    out = {k: [] for k in ("o", "d", "t_hit", "t_depth", "rgb", "mask", "light")}
    for v in tqdm(range(len(views.poses)), desc="training rays", unit="view", leave=False,
                  disable=not progress):
        mask = views.mask[v]
        edge, ring = silhouette_bands(mask)
        # The same draws as before the edge band when it is off: object pixels, then the ring.
        pixels = [_draw(rng, mask > 0, rays_per_view), _draw(rng, ring, rays_per_view // 3)]
        if edge_rays_per_view:
            pixels.append(_draw(rng, edge, edge_rays_per_view))
        pixels = np.concatenate(pixels)
        if len(pixels) == 0:
            continue
        o, d, t_depth = _view_rays(views, v, pixels)
        t_hit = first_hit(model, o, d)
        keep = torch.isfinite(t_hit)
        m = torch.as_tensor(mask[pixels[:, 1], pixels[:, 0]] > 0)
        out["o"].append(o[keep])
        out["d"].append(d[keep])
        out["t_hit"].append(t_hit[keep])
        out["t_depth"].append(torch.where(m, t_depth, torch.zeros_like(t_depth))[keep])
        out["rgb"].append(torch.as_tensor(views.rgb[v][pixels[:, 1], pixels[:, 0]] / 255.0,
                                          dtype=torch.float32)[keep])
        out["mask"].append(m[keep].float())
        out["light"].append(torch.as_tensor(views.light[v], dtype=torch.float32).expand(
            int(keep.sum()), 3))
    return {k: torch.cat(v) for k, v in out.items()}


def _window_render(model: KiloOSF, rays: dict, idx: torch.Tensor, background: torch.Tensor):
    t = model.sample_distances(rays["t_hit"][idx])
    o, d = rays["o"][idx], rays["d"][idx]
    pts = o[:, None] + d[:, None] * t[..., None]
    view = (-d)[:, None].expand_as(pts)
    light = rays["light"][idx][:, None].expand_as(pts)
    density, rgb = model(pts.reshape(-1, 3), view.reshape(-1, 3), light.reshape(-1, 3))
    k = t.shape[1]
    alpha = 1 - torch.exp(-density.reshape(-1, k) * model.sample_step)
    owner = torch.zeros_like(t, dtype=torch.long)
    return composite(t, alpha, rgb.reshape(-1, k, 3), owner, 1, background, 0.0)


def _learning_rate(preset: TrainPreset, it: int) -> float:
    frac = it / max(preset.iterations - 1, 1)
    return preset.learning_rate * (preset.final_learning_rate / preset.learning_rate) ** frac


def fit(model: KiloOSF, rays: dict, preset: TrainPreset, background: np.ndarray,
        checkpoint: Path | None = None, seed: int = 0, progress: bool = True) -> dict:
    """Optimise the tiny MLPs; resumes from ``checkpoint`` when it holds this run's state."""
    bg = torch.tensor(background, dtype=torch.float32)
    optimiser = torch.optim.Adam(model.parameters(), lr=preset.learning_rate)
    start, history = 0, []
    # A checkpoint resumes the same run; asking for more iterations extends it.
    key = {"preset": {k: v for k, v in dataclasses.asdict(preset).items() if k != "iterations"},
           "seed": seed, "name": model.name, "encoding": "sines, then cosines"}
    if checkpoint is not None and checkpoint.is_file():
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)
        if state.get("key") == key and torch.equal(state["occupancy"], model.occupancy):
            model.load_state_dict(state["model"])
            optimiser.load_state_dict(state["optimiser"])
            start, history = int(state["iteration"]), list(state["history"])
    n = rays["o"].shape[0]
    bar = tqdm(total=preset.iterations, initial=start, desc=f"fit {model.name}", unit="it",
               disable=not progress)
    model.train()
    for it in range(start, preset.iterations):
        for group in optimiser.param_groups:
            group["lr"] = _learning_rate(preset, it)
        gen = torch.Generator().manual_seed(seed * 1_000_003 + it)
        idx = torch.randint(0, n, (preset.batch_rays,), generator=gen)
        rgb, acc, _, depth = _window_render(model, rays, idx, bg)
        m = rays["mask"][idx]
        loss_rgb = ((rgb - rays["rgb"][idx]) ** 2).mean()
        loss_mask = ((acc - m) ** 2).mean()
        depth_err = torch.where(m > 0, depth - rays["t_depth"][idx], torch.zeros_like(depth))
        depth_err = torch.nan_to_num(depth_err, nan=0.0, posinf=0.0, neginf=0.0)
        loss_depth = (depth_err / model.voxel_size).pow(2).mean()
        loss = loss_rgb + preset.mask_weight * loss_mask + preset.depth_weight * loss_depth
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        if it % 50 == 0 or it == preset.iterations - 1:
            history.append([it, float(loss_rgb.detach())])
            bar.set_postfix(psnr=f"{-10 * math.log10(max(history[-1][1], 1e-10)):.1f}")
        bar.update(1)
        if checkpoint is not None and ((it + 1) % preset.checkpoint_every == 0
                                       or it + 1 == preset.iterations):
            _save_checkpoint(checkpoint, key, model, optimiser, it + 1, history)
    bar.close()
    model.eval()
    return {"history": history}


def _save_checkpoint(path: Path, key, model, optimiser, iteration, history) -> None:
    atomic_write(path, lambda f: torch.save({
        "key": key, "occupancy": model.occupancy, "model": model.state_dict(),
        "optimiser": optimiser.state_dict(), "iteration": iteration, "history": history}, f))


@torch.no_grad()
def heldout_psnr(model: KiloOSF, views: Views, size: int | None = None) -> dict:
    """PSNR of full renders against held-out views (the object alone, its background kept).

    Returns the mean over views of the full-image PSNR and of the PSNR over object pixels only.
    """
    settings = RenderSettings(background=tuple(views.background))
    full, obj = [], []
    for v in range(len(views.poses)):
        h, w = views.mask.shape[1:]
        cam = CameraArrays("heldout", Intrinsics(w, h, views.k[v]), views.poses[v])
        out = render_views([model], IDENTITY[None], [cam], RenderLight(
            direction=tuple(views.light[v])), settings)
        pred = out.rgb[0].numpy()
        gt = views.rgb[v] / 255.0
        full.append(_psnr(pred, gt))
        m = views.mask[v] > 0
        obj.append(_psnr(pred[m], gt[m]) if m.any() else float("nan"))
    return {"psnr_db": float(np.mean(full)), "psnr_object_pixels_db": float(np.nanmean(obj)),
            "views": len(views.poses)}


def _psnr(pred: np.ndarray, gt: np.ndarray) -> float:
    mse = float(np.mean((pred - gt) ** 2))
    return 10 * math.log10(1.0 / max(mse, 1e-12))


def train_object(name: str, preset: TrainPreset, cache: Path, seed: int = 0,
                 progress: bool = True, ycb_root: str | None = None) -> tuple[KiloOSF, dict]:
    """Generate views if needed, carve, fit, evaluate, save. Returns the model and report."""
    from osf_sim_bridge.datagen import ViewDataConfig, generate_object_views

    t0 = time.perf_counter()
    train_dir = cache / "views" / f"{name}_{preset.views}x{preset.view_size}px_seed{seed}"
    held_dir = cache / "views" / (f"{name}_{preset.heldout_views}x{preset.heldout_size}px"
                                  f"_heldout_seed{seed + 1000}")
    generate_object_views(train_dir, ViewDataConfig(name, preset.views, preset.view_size,
                                                    preset.view_size, seed=seed,
                                                    ycb_root=ycb_root), progress=progress)
    generate_object_views(held_dir, ViewDataConfig(name, preset.heldout_views,
                                                   preset.heldout_size, preset.heldout_size,
                                                   seed=seed + 1000, ycb_root=ycb_root),
                          progress=progress)
    t_data = time.perf_counter()
    views = load_views(train_dir)
    grid_min, grid_max = grid_bounds(views.bbox_min, views.bbox_max, preset.model)
    occupancy = carve_occupancy(views, grid_min, grid_max, preset.model)
    torch.manual_seed(seed)
    model = KiloOSF(name, grid_min, grid_max, occupancy, preset.model)
    rays = training_rays(model, views, preset.rays_per_view, seed, progress,
                         preset.edge_rays_per_view)
    t_rays = time.perf_counter()
    out_dir = cache / "kiloosf"
    fit_info = fit(model, rays, preset, views.background,
                   out_dir / f"{name}.{preset.name}.checkpoint.pt", seed, progress)
    model.refine_by_density()
    t_fit = time.perf_counter()
    report = heldout_psnr(model, load_views(held_dir))
    lo, hi = model.bbox
    report.update({
        "object": name, "preset": preset.name, "seed": seed,
        "networks": model.networks, "training_rays": int(rays["o"].shape[0]),
        "bbox_min": lo.tolist(), "bbox_max": hi.tolist(),
        "seconds_data": t_data - t0, "seconds_carve_and_rays": t_rays - t_data,
        "seconds_fit": t_fit - t_rays, "seconds_total": time.perf_counter() - t0,
        "model_mb": model.size_bytes() / 2**20, "history": fit_info["history"]})
    model.save(model_path(cache, name, preset.name), report)
    return model, report


def main(argv=None) -> int:
    from osf_common.cache import default_cache_dir
    from osf_common.shards import DatasetError

    p = argparse.ArgumentParser(description="Train the KiloOSF of a catalogue object from "
                                "simulated views (generated if missing); resumable.")
    p.add_argument("--object", required=True, nargs="+", help="catalogue name(s)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="quick")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache", type=Path, default=None, help="default: $OSF_PUSH_CACHE or "
                   "~/.cache/osf-push")
    p.add_argument("--ycb-root")
    args = p.parse_args(argv)
    cache = args.cache or default_cache_dir()
    for name in args.object:
        try:
            _, report = train_object(name, PRESETS[args.preset], cache, args.seed,
                                     ycb_root=args.ycb_root)
        except (KeyError, ValueError, DatasetError, ModelFileError) as err:
            print(f"train_kiloosf: {err}", file=sys.stderr)
            return 2
        print(f"{name}: held-out PSNR {report['psnr_db']:.2f} dB (object pixels "
              f"{report['psnr_object_pixels_db']:.2f} dB), {report['seconds_total'] / 60:.1f} min, "
              f"{report['model_mb']:.1f} MB -> {model_path(cache, name, args.preset)}")
    return 0
