"""Which blob is which object, for masks without names (background subtraction, a class-agnostic
segmenter): blobs per camera, no identity, no correspondence between cameras, and objects that
touch or hide each other merged into one blob.

Ours, using what the models know:
1. **Footprint**: the table points (a 4 mm grid, 1 cm above the table) that every camera which
   sees them sees as foreground: a slice of the visual hull through every object's base.
2. **Places**: the centroids of the footprint's connected parts and the k-means centres
   (K = N and N + 1) of its cells, so touching objects (one part) still get a place each.
3. **Each object alone** at each place, upright at 12 yaws over half a turn: the yaw whose
   silhouette best matches the blobs it touches (IoU over all views), and that cost.
4. **Assignments** of the objects to distinct places, scored jointly by (1 - IoU) of the
   rendered scene's union against the foreground; the best four are each settled, by CMA-ES
   over every object's (x, y, yaw) on that union loss (24 x 12, sigma 2 cm: a place is a
   footprint cell, not the object's centre; with two objects touching the places nearest the
   cracker box were 2.6 and 4 cm off it, and the mustard bottle went 7.6 cm wrong without
   this), then ranked again with the appearance MSE (the objects' colours), which tells apart
   objects of like silhouette.
5. **Labels**: every observed blob goes to the object whose render covers most of it; a blob
   several objects cover (touching, occluding) is split by the rendered label map, and its
   pixels none covers go to the nearest of those objects. With these labels the named-mask
   searches run unchanged; the tracker relabels every later observation at its last poses.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import cv2
import numpy as np
import torch
from cmaes import CMA
from scipy import ndimage
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import pose_to_matrix
from osf_perception.estimation.pose import (
    MSE_WEIGHT_IN_BOTH,
    POSITION_BOUNDS,
    UNSEEN,
    ObservedViews,
    appearance_loss,
    iou_loss,
)
from osf_perception.kiloosf.renderer import RenderSettings
from osf_perception.kiloosf.silhouette import render_silhouettes


@dataclass(frozen=True)
class IdentifySettings:
    cell: float = 0.004             # footprint grid, m
    height: float = 0.01            # footprint slice above the table, m
    yaws: int = 12                  # per object and place, over half a turn
    min_cells: int = 4              # smaller footprint parts are noise
    merge_distance: float = 0.015   # places closer than this are one, m
    max_assignments: int = 2000     # scored jointly by silhouettes (else the best places only)
    appearance_top: int = 6         # of those, ranked again by appearance
    settle_top: int = 4             # of those, each moved onto the foreground first
    settle_population: int = 24     # CMA-ES over (x, y, yaw) of every object, union IoU
    settle_iterations: int = 12
    settle_sigma: float = 0.02      # m (yaw: YAW_SCALE rad per unit)
    appearance_size: int = 48       # px, longer side of the appearance renders


@dataclass
class Identification:
    poses: np.ndarray       # (N, 7) upright at the chosen places and yaws
    labels: np.ndarray      # (V, H, W) uint8 object labels (k + 1) of the observed blobs
    places: np.ndarray      # (C, 2) the candidate places
    assignment: tuple       # the place index of each object
    loss: float             # union (1 - IoU) of the chosen scene
    renders: int


def footprint(obs: ObservedViews, foreground: np.ndarray, cell: float, height: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) table xy of the grid points every camera that sees them sees as foreground (and
    at least two do), and the (ny, nx) occupancy grid with its (x0, y0) origin."""
    (x0, x1), (y0, y1), _ = POSITION_BOUNDS
    xs, ys = np.arange(x0, x1 + 1e-9, cell), np.arange(y0, y1 + 1e-9, cell)
    gx, gy = np.meshgrid(xs, ys)
    points = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, height)], axis=1)
    inside = np.ones(len(points), bool)
    seen = np.zeros(len(points), int)
    for cam, fg in zip(obs.cameras, foreground, strict=True):
        camera_from_table = np.linalg.inv(pose_to_matrix(cam.table_from_camera))
        p = points @ camera_from_table[:3, :3].T + camera_from_table[:3, 3]
        front = p[:, 2] > 1e-3
        k = cam.intrinsics.k
        z = np.where(front, p[:, 2], 1.0)
        u = np.round(k[0, 0] * p[:, 0] / z + k[0, 2]).astype(int)
        v = np.round(k[1, 1] * p[:, 1] / z + k[1, 2]).astype(int)
        h, w = fg.shape
        valid = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        hit = np.zeros(len(points), bool)
        hit[valid] = fg[v[valid], u[valid]]
        inside &= hit | ~valid
        seen += valid
    occupied = (inside & (seen >= 2)).reshape(gx.shape)
    return points[occupied.ravel(), :2], occupied


def candidate_places(obs: ObservedViews, foreground: np.ndarray, n: int,
                     settings: IdentifySettings, seed: int = 0) -> np.ndarray:
    """(C, 2) table xy where an object may stand (see the module's docstring, step 2)."""
    cells, grid = footprint(obs, foreground, settings.cell, settings.height)
    if len(cells) < settings.min_cells:
        raise ValueError("no object in view of two cameras: the masks' footprint on the "
                         "table is empty")
    count, parts = cv2.connectedComponents(grid.astype(np.uint8), connectivity=8)
    flat = parts.ravel()[grid.ravel()]
    places = [cells[flat == i].mean(axis=0) for i in range(1, count)
              if (flat == i).sum() >= settings.min_cells]
    cv2.setRNGSeed(seed)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-5)
    for k in (n, n + 1):
        if len(cells) >= k:
            _, _, centres = cv2.kmeans(cells.astype(np.float32), k, None, criteria, 5,
                                       cv2.KMEANS_PP_CENTERS)
            places += list(centres.astype(np.float64))
    kept: list[np.ndarray] = []
    for p in places:
        if all(np.linalg.norm(p - q) >= settings.merge_distance for q in kept):
            kept.append(p)
    return np.array(kept)


def _upright(models, places: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """(C, Y, N, 7) each object upright (resting on the table) at each place and yaw."""
    n = len(models)
    quats = Rotation.from_euler("z", yaws[:, None]).as_quat()
    out = np.zeros((len(places), len(yaws), n, 7))
    for k, model in enumerate(models):
        out[:, :, k, :2] = places[:, None]
        out[:, :, k, 2] = -float(model.bbox[0][2])
        out[:, :, k, 3:] = quats[None]
    return out


def _alone_costs(models, obs: ObservedViews, blobs: np.ndarray, places: np.ndarray,
                 settings: IdentifySettings) -> tuple[np.ndarray, np.ndarray]:
    """(N, C) per object and place the best cost of step 3 and (N, C) its yaw."""
    yaws = np.arange(settings.yaws) * np.pi / settings.yaws
    poses = _upright(models, places, yaws)
    n, c, y = len(models), len(places), len(yaws)
    blob_t = torch.as_tensor(blobs.astype(np.int64))
    costs, best = np.zeros((n, c)), np.zeros((n, c))
    for k, model in enumerate(models):
        sil = render_silhouettes([model], poses[:, :, k:k + 1].reshape(-1, 1, 7),
                                 obs.cameras) > 0                    # (C*Y, V, H, W)
        cost = np.zeros(len(sil))
        for i, s in enumerate(sil):
            touched = torch.zeros_like(s)
            for v in range(s.shape[0]):
                ids = torch.unique(blob_t[v][s[v]])
                ids = ids[ids > 0]
                if len(ids):
                    touched[v] = torch.isin(blob_t[v], ids)
            inter = (s & touched).sum().item()
            union = (s | touched).sum().item()
            cost[i] = 1.0 - inter / max(union, 1)
        cost = cost.reshape(c, y)
        costs[k], best[k] = cost.min(axis=1), yaws[cost.argmin(axis=1)]
    return costs, best


def identify(models, obs: ObservedViews, blobs: np.ndarray,
             settings: IdentifySettings | None = None, seed: int = 0) -> Identification:
    """Poses and blob labels of ``models`` from masks without names: ``blobs`` (V, H, W) holds
    each view's blobs (any positive value, unrelated between views)."""
    s = settings or IdentifySettings()
    n = len(models)
    foreground = blobs > 0
    places = candidate_places(obs, foreground, n, s, seed)
    if len(places) < n:  # fewer places than objects: stack the rest at the best ones
        places = np.concatenate([places, np.repeat(places[:1], n - len(places), axis=0)])
    costs, yaws = _alone_costs(models, obs, blobs, places, s)
    renders = n * len(places) * s.yaws
    options = [range(len(places))] * n
    if _count_assignments(len(places), n) > s.max_assignments:
        keep = max(n, 3)
        options = [np.argsort(costs[k])[:keep] for k in range(n)]
    assignments = [a for a in itertools.product(*options) if len(set(a)) == n]
    scenes = np.zeros((len(assignments), n, 7))
    for i, a in enumerate(assignments):
        for k, place in enumerate(a):
            scenes[i, k, :2] = places[place]
            scenes[i, k, 2] = -float(models[k].bbox[0][2])
            scenes[i, k, 3:] = Rotation.from_euler("z", yaws[k, place]).as_quat()
    losses = union_losses(models, scenes, obs, foreground)
    renders += len(scenes)
    top = np.argsort(losses)[:s.settle_top]
    for i in top:
        scenes[i], losses[i], r = _settle(models, scenes[i], obs, foreground, s,
                                          seed + int(i))
        renders += r
    top = top[np.argsort(losses[top])][:s.appearance_top]
    if obs.rgb is not None and len(top) > 1:
        small = replace(obs, labels=_observed(obs, foreground)).resized(s.appearance_size)
        with torch.no_grad():
            mse = appearance_loss(models, scenes[top], small, RenderSettings()).numpy()
        renders += len(top)
        best = int(top[np.argmin(losses[top] + MSE_WEIGHT_IN_BOTH * mse)])
    else:
        best = int(top[0])
    labels = label_blobs(models, scenes[best], obs, blobs)
    return Identification(scenes[best], labels, places, assignments[best],
                          float(losses[best]), renders)


YAW_SCALE = 0.05   # parameter units per rad: the sigma 0.02 turns by about 0.4 rad


def union_losses(models, scenes: np.ndarray, obs: ObservedViews, foreground: np.ndarray
                 ) -> np.ndarray:
    """(P,) 1 - IoU of each scene's rendered union (P, N, 7) against the foreground."""
    union = render_silhouettes(models, scenes, obs.cameras) > 0
    return iou_loss(union.to(torch.uint8), torch.as_tensor(_observed(obs, foreground)),
                    1).numpy().astype(np.float64)


def _observed(obs: ObservedViews, foreground: np.ndarray) -> np.ndarray:
    """(V, H, W) uint8: 1 on the foreground, UNSEEN where the observation has the robot."""
    out = foreground.astype(np.uint8)
    if obs.labels is not None:
        out[obs.labels == UNSEEN] = UNSEEN
    return out


def _settle(models, scene: np.ndarray, obs: ObservedViews, foreground: np.ndarray,
            s: IdentifySettings, seed: int) -> tuple[np.ndarray, float, int]:
    """The scene's objects moved (x, y, yaw; upright) to match the foreground together: a
    place is a footprint cell, not the object's centre, and objects in one blob share it."""
    n = len(models)
    yaw0 = Rotation.from_quat(scene[:, 3:]).as_euler("zyx")[:, 0]
    x0 = np.concatenate([scene[:, :2], (yaw0 * YAW_SCALE)[:, None]], axis=1).ravel()
    (bx0, bx1), (by0, by1), _ = POSITION_BOUNDS
    box = np.tile([[bx0, bx1], [by0, by1], [-np.pi * YAW_SCALE, 2 * np.pi * YAW_SCALE]],
                  (n, 1))
    opt = CMA(mean=np.clip(x0, box[:, 0], box[:, 1]), sigma=s.settle_sigma, bounds=box,
              seed=seed, population_size=s.settle_population)

    def scenes_of(xs: np.ndarray) -> np.ndarray:
        p = np.repeat(scene[None], len(xs), axis=0)
        xs = xs.reshape(len(xs), n, 3)
        p[:, :, :2] = xs[:, :, :2]
        p[:, :, 3:] = Rotation.from_euler("z", xs[:, :, 2].reshape(-1, 1) / YAW_SCALE).as_quat() \
            .reshape(len(xs), n, 4)
        return p

    best_x, best = x0, float(union_losses(models, scene[None], obs, foreground)[0])
    for _ in range(s.settle_iterations):
        xs = np.stack([opt.ask() for _ in range(opt.population_size)])
        losses = union_losses(models, scenes_of(xs), obs, foreground)
        opt.tell(list(zip(xs, losses, strict=True)))
        if losses.min() < best:
            best_x, best = xs[int(np.argmin(losses))], float(losses.min())
    renders = 1 + s.settle_iterations * s.settle_population
    return scenes_of(best_x[None])[0], best, renders


def _count_assignments(places: int, n: int) -> int:
    return int(np.prod(np.arange(places - n + 1, places + 1))) if places >= n else 0


def label_blobs(models, poses: np.ndarray, obs: ObservedViews, blobs: np.ndarray) -> np.ndarray:
    """(V, H, W) uint8 object labels (k + 1) of the observed blobs at the scene ``poses``
    (N, 7); see the module's docstring, step 5."""
    pred = render_silhouettes(models, np.asarray(poses)[None], obs.cameras)[0].numpy()
    out = np.zeros(blobs.shape, np.uint8)
    for v in range(len(blobs)):
        rendered = pred[v]
        if not rendered.any():
            continue
        for blob in np.unique(blobs[v]):
            if blob == 0:
                continue
            pixels = blobs[v] == blob
            owners, counts = np.unique(rendered[pixels], return_counts=True)
            covered = owners > 0
            owners, counts = owners[covered], counts[covered]
            if len(owners) == 0:
                owners = np.unique(rendered[rendered > 0])  # nearest of any object
            elif counts.max() >= 0.9 * counts.sum():
                out[v][pixels] = owners[np.argmax(counts)]
                continue
            among = np.where(np.isin(rendered, owners), rendered, 0)
            _, (iy, ix) = ndimage.distance_transform_edt(among == 0, return_indices=True)
            out[v][pixels] = among[iy, ix][pixels]
    return out
