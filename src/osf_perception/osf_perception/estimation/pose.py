"""Every object's 6-DoF pose by CMA-ES over KiloOSF renders (appendix sections 3.1 and 7).

Each object is 7 numbers, position in [-0.5, 0.5] x [-0.5, 0.5] x [0, 0.1] and an unnormalised
quaternion in [-0.3, 0.3]^4 (normalised before rendering); all objects are optimised jointly, as
in the paper, or (``per_object``) one object at a time with the others held: ours, for the
narrow refinement after the initial search, where a 7-D search needs far fewer renders to move
each object than a 7N-D one; or (``separable``, ours) one CMA-ES run per object, all at once:
each candidate scene moves every object to its own run's next sample, and each run is told
its own object's (1 - IoU) in it (``BY_OBJECT``), so N 7-D searches cost the renders of one
(an object's loss depends on the others' poses only where they hide it). The loop is cmaes'
ask/tell: ask a population, render it in one batched call, score, tell. Losses: ``iou``
(1 - mask IoU, summed over objects and views; silhouettes only), ``mse`` (appearance MSE of
full renders) or ``both``. The renderer is a parameter (a ``Scorer``): KiloOSF by default;
benchmarks plug in PyBullet rendering the true shapes as an oracle.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from cmaes import CMA

from osf_interfaces.arrays import CameraArrays
from osf_perception.ingest import resize_view
from osf_perception.kiloosf.renderer import (
    RenderLight,
    RenderResult,
    RenderSettings,
    render_views,
)
from osf_perception.kiloosf.silhouette import render_silhouettes

POSITION_BOUNDS = ((-0.5, 0.5), (-0.5, 0.5), (0.0, 0.1))   # appendix section 3.1
QUATERNION_BOUND = 0.3                                      # appendix section 3.1
LOSSES = ("iou", "mse", "both")
# Ours: an observed label for pixels the robot hides (the ingest's ROBOT_LABEL). They count for
# no object: the pusher pressed against an object cuts its masks, which nearly doubled its
# (1 - IoU) at its true pose (0.056 -> 0.104 over 24 simulated pushes, full models) and sent 7
# of the 24 over the bar at which tracking searches an object again.
UNSEEN = 255
# The loss a scorer returns per object, (P, N), for the separable search: each object's
# (1 - IoU) over all views (with its rest prior, when the search has one).
BY_OBJECT = "iou_by_object"


@dataclass(frozen=True)
class PoseSearch:
    """One CMA-ES run: the appendix's settings are the presets below."""

    sigma: float
    population: int
    iterations: int                 # 0: no search, the start as it is (then the yaw sweep)
    loss: str = "iou"
    image_size: int | None = None   # render the population at this longer side, px (None: as
                                    # observed); the observation is area-resized to match
    per_object: bool = False        # one CMA-ES run per object in turn, the others held
    separable: bool = False         # ours: one CMA-ES run per object, all in the same renders,
                                    # each told its own object's (1 - IoU); iou loss only
    yaw_sweep: int = 0              # after the search, try each object at this many yaws over
                                    # half a turn about its estimate; if one wins, search again
    rest_prior: float = 0.0         # ours: weight of each object's tilt off its nearest resting
                                    # pose beyond REST_TOLERANCE in the loss (``tilt_off_rest``);
                                    # 0 = free 6-DoF

    def __post_init__(self):
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if self.sigma <= 0 or self.population < 2 or self.iterations < 0:
            raise ValueError("sigma > 0, population >= 2 and iterations >= 0 are needed")
        if self.image_size is not None and self.image_size < 8:
            raise ValueError(f"image_size must be at least 8 px, got {self.image_size}")
        if self.yaw_sweep < 0 or self.yaw_sweep == 1:
            raise ValueError(f"yaw_sweep is 0 (off) or at least 2 yaws, got {self.yaw_sweep}")
        if not self.rest_prior >= 0:
            raise ValueError(f"rest_prior must be 0 (off) or more, got {self.rest_prior}")
        if self.separable and (self.per_object or self.loss != "iou"):
            raise ValueError("a separable search is one run per object at once, on the iou "
                             "loss: not with per_object or another loss")


# Appendix section 3.1 (masks in all frames / masks in the first frame only) and section 7.
INITIAL_MASKS = PoseSearch(sigma=0.2, population=500, iterations=10, loss="iou")
TRACKING_MASKS = PoseSearch(sigma=0.01, population=50, iterations=2, loss="iou")
INITIAL_FIRST_MASK = PoseSearch(sigma=0.2, population=1000, iterations=20, loss="iou")
# Ours: the appearance search renders its 500 candidates at 32 px (1/16 of the pixels of 128 px
# renders, ~15x faster; the MSE of area-filtered images still resolves millimetres).
TRACKING_APPEARANCE = PoseSearch(sigma=0.01, population=500, iterations=2, loss="mse",
                                 image_size=32)
REAL_FROM_PRIOR = PoseSearch(sigma=0.05, population=15, iterations=125, loss="iou")
# Ours, after the initial search: the 7N-D search at sigma 0.2 rarely improves on its start (the
# triangulated, yaw-swept mask centroids, ~1 cm off: a silhouette's centroid is not the
# object's centre); per object at sigma 0.01, 384 renders move each to its silhouette. A box
# seen edge-on can settle 10-30 degrees off in yaw, where a narrow search cannot leave: a sweep
# of 24 yaws per object about the estimate, and the search once more from the winners.
REFINE_MASKS = PoseSearch(sigma=0.01, population=16, iterations=8, loss="iou", per_object=True,
                          yaw_sweep=24)
# Ours, the default initial stage: the triangulated, yaw-swept start with no joint search. In
# the estimation benchmark the appendix's 500 x 10 (INITIAL_MASKS, 26.6 s of a 28.8 s
# estimate) returned that start unchanged (``appendix_search_only.objects_moved_from_start``
# in benchmarks/results/estimation.json); REFINE_MASKS after it does the work, in ~2 s.
INITIAL_START = replace(INITIAL_MASKS, iterations=0)
# Ours: the objects rest on the table. Free in 6-DoF, tracking's narrow searches let an object's
# tilt random-walk where its silhouettes barely change with it (the potted meat can, tilted over
# 10 degrees in half of the closed loop's estimates, never in truth); the planner's dynamics then
# sees a tipped box. Tilts up to REST_TOLERANCE cost nothing (a model's imperfect shape can fit
# its masks best a few degrees off, and the planner levels such boxes); beyond it, weighted 3,
# 20 degrees must buy 0.14 of IoU, 30 degrees 0.36. Tracking only (with its searches again of
# strays): in the first estimate's refinement the prior cost 0.06 +- 0.03 cm (estimation
# benchmark, paired over 20 scenes), and one estimate has no time to random-walk.
REST_PRIOR = 3.0
REST_TOLERANCE = math.radians(10)
# Ours, also: tracking's 50 x 2 as one search per object (``separable``) in the same renders. The
# joint 21-D search kept an object at its start whenever no candidate bettered all three at
# once: replayed on the closed loop's pushes (3 episodes, 150 observations, full models), 66
# observations left an object off its masks for the ~1 s narrow search, against 43 separable,
# and the error was 0.41 cm against 0.30.
TRACKING_ON_TABLE = replace(TRACKING_MASKS, rest_prior=REST_PRIOR, separable=True)


@dataclass
class ObservedViews:
    """What the optimiser compares renders with, one entry per camera (same image size)."""

    cameras: list[CameraArrays]
    rgb: np.ndarray | None          # (V, H, W, 3) uint8, or None for masks only
    labels: np.ndarray | None       # (V, H, W) uint8: k = the k-th object of the estimate,
                                    # UNSEEN = hidden by the robot
    light: RenderLight = field(default_factory=RenderLight)
    background: np.ndarray | None = None  # (V, H, W, 3) uint8 empty-table captures: renders
                                          # are composited over them and compared everywhere

    def resized(self, longer_side: int) -> ObservedViews:
        """The same observation at another resolution, intrinsics scaled to match."""
        h, w = (self.rgb if self.rgb is not None else self.labels).shape[1:3]
        scale = longer_side / max(w, h)
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        if size == (w, h):
            return self
        rgb, labels, background, cams = [], [], [], []
        blank = np.zeros((h, w, 3), np.uint8)
        for i, cam in enumerate(self.cameras):
            image = self.rgb[i] if self.rgb is not None else blank
            mask = self.labels[i] if self.labels is not None else None
            small, small_mask, intr = resize_view(image, mask, cam.intrinsics, *size)
            rgb.append(small)
            labels.append(small_mask)
            if self.background is not None:
                background.append(resize_view(self.background[i], None, cam.intrinsics,
                                              *size)[0])
            cams.append(CameraArrays(cam.name, intr, cam.table_from_camera))
        return replace(self, cameras=cams,
                       rgb=np.stack(rgb) if self.rgb is not None else None,
                       labels=np.stack(labels) if self.labels is not None else None,
                       background=np.stack(background) if background else None)


@dataclass
class PoseEstimate:
    poses: np.ndarray       # (N, 7) table-from-object, unit quaternions
    loss: float
    seconds: float
    renders: int            # candidate scenes rendered
    history: list[float]    # best loss per iteration


def params_to_poses(x: np.ndarray, n: int) -> np.ndarray:
    """(P, 7N) CMA-ES parameters -> (P, N, 7) poses with unit quaternions."""
    p = np.asarray(x, dtype=np.float64).reshape(-1, n, 7).copy()
    q = p[..., 3:]
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    p[..., 3:] = np.where(norm > 1e-9, q / np.maximum(norm, 1e-9), [0.0, 0.0, 0.0, 1.0])
    return p


def poses_to_params(poses: np.ndarray, models) -> np.ndarray:
    """(N, 7) poses -> a 7N parameter vector inside the bounds (quaternion scaled to fit)."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 7).copy()
    p[:, 3:] *= 0.999 * QUATERNION_BOUND / np.abs(p[:, 3:]).max(axis=1, keepdims=True)
    lo, hi = bounds(models).T
    return np.clip(p.reshape(-1), lo, hi)


def bounds(models) -> np.ndarray:
    """Per-parameter (low, high). Our object frames sit at the bbox centre, not at the bottom as
    YCB's do, so the appendix's z range [0, 0.1] bounds the object's underside: the centre's
    range is raised by each object's half height. The occupancy's underside is never seen by
    the training views and comes out too low by up to a few centimetres, so the range reaches
    5 cm further down."""
    out = []
    for model in models:
        lift = -float(model.bbox[0][2])
        (x0, x1), (y0, y1), (z0, z1) = POSITION_BOUNDS
        out += [(x0, x1), (y0, y1), (max(0.0, z0 + lift - 0.05), z1 + lift)]
        out += [(-QUATERNION_BOUND, QUATERNION_BOUND)] * 4
    return np.array(out, dtype=np.float64)


# A renderer for the search: loss of each candidate scene (P, N, 7) against an observation.
Scorer = Callable[[np.ndarray, "ObservedViews", str], np.ndarray]


def tilt_off_rest(poses: np.ndarray, tolerance: float = 0.0) -> np.ndarray:
    """(P, N) by how much each object's tilt from its nearest face-down pose exceeds
    ``tolerance`` (radians), as cos(tolerance) - cos(tilt), for poses (P, N, 7): 0 for a box
    resting on any of its faces, at any yaw (the tilt's cosine is the largest upward part of
    its three axes)."""
    from scipy.spatial.transform import Rotation

    poses = np.asarray(poses, dtype=np.float64)
    axes = Rotation.from_quat(poses[..., 3:].reshape(-1, 4)).as_matrix()
    up = np.abs(axes[:, 2, :]).max(-1).reshape(poses.shape[:-1])
    return np.maximum(0.0, math.cos(tolerance) - up)


def _resting(scorer: Scorer, weight: float) -> Scorer:
    """``scorer`` with each candidate's tilts off rest beyond REST_TOLERANCE added, times
    ``weight`` in units of the IoU loss (for the mse loss, at the rate ``both`` weighs it)."""
    if not weight:
        return scorer

    def rested(poses, obs, loss):
        scale = weight / MSE_WEIGHT_IN_BOTH if loss == "mse" else weight
        tilt = tilt_off_rest(poses, REST_TOLERANCE)
        return scorer(poses, obs, loss) + scale * (tilt if loss == BY_OBJECT else tilt.sum(-1))
    return rested


def iou_loss(pred: torch.Tensor, observed: torch.Tensor, n: int) -> torch.Tensor:
    """Sum over objects of (1 - IoU) over all views together; pred (P, V, H, W), observed
    (V, H, W)."""
    return object_iou_losses(pred, observed, n).sum(1)


def object_iou_losses(pred: torch.Tensor, observed: torch.Tensor, n: int) -> torch.Tensor:
    """(P, N) per object (1 - IoU) over all views together. One histogram of (candidate,
    rendered label, observed label) over every pixel gives each candidate's intersections and
    areas at once; a render's pixels where the observation is UNSEEN count in neither."""
    p_count, m = pred.shape[0], n + 1
    seen = observed.flatten().to(torch.int32)
    seen = seen.masked_fill(seen == UNSEEN, m)     # its own column, left out of the areas
    code = pred.flatten(1).to(torch.int32) * (m + 1) + seen[None]
    code += torch.arange(p_count, dtype=torch.int32)[:, None] * (m * (m + 1))
    counts = torch.bincount(code.flatten(), minlength=p_count * m * (m + 1)).reshape(
        p_count, m, m + 1)
    k = torch.arange(1, m)
    inter = counts[:, k, k].float()
    union = counts[:, k, :m].sum(-1).float() + counts[:, :, k].sum(1).float() - inter
    return (1 - inter / union.clamp(min=1)).where(union > 0, torch.zeros_like(union))


def image_error(rgb: torch.Tensor, labels: torch.Tensor, obs: ObservedViews) -> torch.Tensor:
    """Appearance MSE per candidate of renders rgb (P, V, H, W, 3) in [0, 1] with their labels.

    With an empty-table background the renders are whole images and every pixel counts; without
    one (the table is not modelled) the pixels that the observation or the render call object.
    Pixels the robot hides (UNSEEN) count in neither."""
    target = torch.as_tensor(obs.rgb, dtype=torch.float32) / 255.0
    err = ((rgb - target[None]) ** 2).mean(-1)
    counted = None
    if obs.background is None:
        region = torch.as_tensor(obs.labels > 0) if obs.labels is not None else \
            torch.ones(target.shape[:3], dtype=torch.bool)
        counted = region[None] | (labels > 0)
    if obs.labels is not None and (obs.labels == UNSEEN).any():
        seen = torch.as_tensor(obs.labels != UNSEEN)[None]
        counted = seen if counted is None else counted & seen
    if counted is None:
        return err.flatten(1).mean(1)
    return (err * counted).flatten(1).sum(1) / counted.flatten(1).sum(1).clamp(min=1)


def appearance_loss(models, poses, obs: ObservedViews, settings: RenderSettings) -> torch.Tensor:
    """Appearance MSE per candidate of KiloOSF renders (over the background when there is one)."""
    return render_error(render_views(models, poses, obs.cameras, obs.light, settings), obs,
                        settings)


def render_error(out: RenderResult, obs: ObservedViews, settings: RenderSettings
                 ) -> torch.Tensor:
    """Appearance MSE per candidate of renders ``out`` (B, V, ...) made with ``settings``."""
    rgb = out.rgb
    if obs.background is not None:
        bg = torch.as_tensor(obs.background, dtype=torch.float32) / 255.0
        rgb = rgb + (1 - out.alpha)[..., None] * (bg - torch.tensor(settings.background))
    return image_error(rgb, out.labels, obs)


def combine_losses(loss: str, iou: Callable[[], torch.Tensor],
                   mse: Callable[[], torch.Tensor]) -> np.ndarray:
    """The search's loss per candidate from its parts, each computed only if ``loss`` needs it:
    any renderer scores the same way."""
    total = iou() if loss in ("iou", "both") else 0.0
    if loss in ("mse", "both"):
        total = total + mse() * (MSE_WEIGHT_IN_BOTH if loss == "both" else 1.0)
    return total.numpy().astype(np.float64)


def score(models, poses: np.ndarray, obs: ObservedViews, loss: str,
          settings: RenderSettings | None = None) -> np.ndarray:
    """Loss of each candidate scene (P, N, 7) against ``obs``, rendered by the KiloOSF models;
    (P, N) per object for ``BY_OBJECT``."""
    if loss == BY_OBJECT:
        return object_losses(models, poses, obs)

    def iou():
        if obs.labels is None:
            raise ValueError("the iou loss needs observed masks")
        return iou_loss(render_silhouettes(models, poses, obs.cameras),
                        torch.as_tensor(obs.labels), len(models))

    def mse():
        if obs.rgb is None:
            raise ValueError("the mse loss needs observed images")
        return appearance_loss(models, poses, obs, settings or RenderSettings())

    return combine_losses(loss, iou, mse)


def object_losses(models, poses: np.ndarray, obs: ObservedViews) -> np.ndarray:
    """(P, N) each object's (1 - IoU) in candidate scenes (P, N, 7): which object of an
    estimate no longer matches its masks."""
    if obs.labels is None:
        raise ValueError("per-object losses need observed masks")
    pred = render_silhouettes(models, np.asarray(poses).reshape(-1, len(models), 7), obs.cameras)
    return object_iou_losses(pred, torch.as_tensor(obs.labels), len(models)).numpy() \
        .astype(np.float64)


MSE_WEIGHT_IN_BOTH = 10.0  # an MSE of 0.01 weighs as much as 0.1 of IoU


def kiloosf_scorer(models, settings: RenderSettings | None = None) -> Scorer:
    return lambda poses, obs, loss: score(models, poses, obs, loss, settings)


def triangulate_masks(obs: ObservedViews, n: int, models=None,
                      scorer: Scorer | None = None) -> np.ndarray:
    """(N, 7) upright poses at the points nearest to every view's ray through each object's mask
    centroid: where the initial search starts (the appendix leaves its mean open). Objects seen
    in fewer than two views start at the table's centre. With ``models`` (anything with a
    ``bbox``), positions are clipped to the bounds and each yaw swept by ``scorer``."""
    from osf_interfaces.arrays import pose_to_matrix

    poses = np.tile([0.0, 0.0, 0.05, 0.0, 0.0, 0.0, 1.0], (n, 1))
    if obs.labels is None:
        return poses
    for k in range(n):
        a, b = np.zeros((3, 3)), np.zeros(3)
        views = 0
        for cam, labels in zip(obs.cameras, obs.labels, strict=True):
            v, u = np.nonzero(labels == k + 1)
            if len(u) < 5:
                continue
            t = pose_to_matrix(cam.table_from_camera)
            kk = cam.intrinsics.k
            d = t[:3, :3] @ np.array([(u.mean() - kk[0, 2]) / kk[0, 0],
                                      (v.mean() - kk[1, 2]) / kk[1, 1], 1.0])
            d /= np.linalg.norm(d)
            proj = np.eye(3) - np.outer(d, d)
            a += proj
            b += proj @ t[:3, 3]
            views += 1
        if views >= 2:
            poses[k, :3] = np.linalg.solve(a, b)
    if models is not None:
        lo, hi = bounds(models).reshape(n, 7, 2)[:, :3].transpose(2, 0, 1)
        poses[:, :3] = np.clip(poses[:, :3], lo, hi)
        poses = _sweep_yaw(scorer or kiloosf_scorer(models), poses, obs)
    return poses


def _sweep_yaw(scorer: Scorer, poses: np.ndarray, obs: ObservedViews, steps: int = 12,
               about_estimate: bool = False, objects=None) -> np.ndarray:
    """Per object in turn, the best of ``steps`` yaws by mask IoU over half a turn (a
    silhouette cannot tell a box from itself turned by 180 degrees): upright at yaws from 0,
    or turns of the estimate about the table's vertical from -90 degrees (0 among them)."""
    from scipy.spatial.transform import Rotation

    poses = poses.copy()
    first = -(steps // 2) if about_estimate else 0
    turns = Rotation.from_euler("z", ((np.arange(steps) + first) * np.pi / steps)[:, None])
    for k in range(len(poses)) if objects is None else objects:
        trials = np.repeat(poses[None], steps, axis=0)
        start = Rotation.from_quat(poses[k, 3:]) if about_estimate else Rotation.identity()
        trials[:, k, 3:] = (turns * start).as_quat()
        losses = scorer(trials, obs, "iou")
        if about_estimate and losses[steps // 2] <= losses.min():
            continue  # the estimate itself is (one of) the best: keep it exactly
        poses = trials[int(np.argmin(losses))]
    return poses


def estimate_poses(models, obs: ObservedViews, search: PoseSearch, initial: np.ndarray | None,
                   seed: int = 0, settings: RenderSettings | None = None,
                   scorer: Scorer | None = None, objects=None,
                   sigma_scale: np.ndarray | None = None) -> PoseEstimate:
    """Run CMA-ES from ``initial`` (N, 7), or, when None, from upright poses at the triangulated
    mask centroids (the table's centre without masks). ``scorer`` renders and scores candidates
    (default: the KiloOSF ``models``; ``models`` then only need a ``bbox`` for the bounds).
    ``objects``: the indices of the objects searched, the others held (None: all).
    ``sigma_scale`` (N,): each object's step size as a multiple of the search's (a separable
    search only: one run per object)."""
    n = len(models)
    scale = _sigma_scales(sigma_scale, search, n)
    t0 = time.perf_counter()
    scorer = _resting(scorer or kiloosf_scorer(models, settings), search.rest_prior)
    if search.image_size is not None:
        obs = obs.resized(search.image_size)
    box = bounds(models)
    if initial is None:
        initial = triangulate_masks(obs, n, models, scorer)
    x = poses_to_params(initial, models)
    # The start itself competes: the estimate is never worse than where the search began.
    best_loss = float(scorer(params_to_poses(x[None], n), obs, search.loss)[0])
    history, renders = [], 1
    moved = list(range(n)) if objects is None else sorted(set(int(k) for k in objects))
    params = [np.arange(7 * k, 7 * k + 7) for k in moved]
    blocks = params if search.per_object else [np.concatenate(params)]

    def search_blocks(x, best_loss, first_seed):
        nonlocal renders
        if search.separable and search.iterations:
            x, best_loss, r = _search_separable(scorer, obs, search, x, params, box,
                                                first_seed, history, scale[moved])
            renders += r
            return x, best_loss
        for b, block in enumerate(blocks if search.iterations else []):
            x, best_loss, r = _search_block(scorer, obs, search, x, best_loss, block,
                                            box[block], first_seed + b, history)
            renders += r
        return x, best_loss

    x, best_loss = search_blocks(x, best_loss, seed)
    if search.yaw_sweep and obs.labels is not None:
        poses = params_to_poses(x[None], n)[0]
        swept = _sweep_yaw(scorer, poses, obs, search.yaw_sweep, about_estimate=True,
                           objects=moved)
        renders += len(moved) * search.yaw_sweep
        if not np.array_equal(swept, poses):
            x = poses_to_params(swept, models)
            best_loss = float(scorer(params_to_poses(x[None], n), obs, search.loss)[0])
            renders += 1
            x, best_loss = search_blocks(x, best_loss, seed + len(blocks))
    return PoseEstimate(params_to_poses(x[None], n)[0], best_loss,
                        time.perf_counter() - t0, renders, history)


def _sigma_scales(sigma_scale, search: PoseSearch, n: int) -> np.ndarray:
    if sigma_scale is None:
        return np.ones(n)
    scale = np.asarray(sigma_scale, dtype=np.float64)
    if not search.separable:
        raise ValueError("per-object step sizes need a separable search (one run per object)")
    if scale.shape != (n,) or not np.all(np.isfinite(scale) & (scale > 0)):
        raise ValueError(f"sigma_scale needs {n} positive finite factors, got {scale}")
    return scale


def _search_block(scorer: Scorer, obs: ObservedViews, search: PoseSearch, x: np.ndarray,
                  best_loss: float, block: np.ndarray, box: np.ndarray, seed: int,
                  history: list[float]) -> tuple[np.ndarray, float, int]:
    """CMA-ES over ``x[block]`` with the rest of ``x`` held; the best full vector and loss."""
    n = len(x) // 7
    opt = CMA(mean=x[block].copy(), sigma=search.sigma, bounds=box, seed=seed,
              population_size=search.population)
    renders = 0

    def candidates(parts: np.ndarray) -> np.ndarray:
        full = np.repeat(x[None], len(parts), axis=0)
        full[:, block] = parts
        return full

    for _ in range(search.iterations):
        xs = candidates(np.stack([opt.ask() for _ in range(opt.population_size)]))
        losses = scorer(params_to_poses(xs, n), obs, search.loss)
        renders += len(xs)
        opt.tell(list(zip(xs[:, block], losses, strict=True)))
        i = int(np.argmin(losses))
        if losses[i] < best_loss or not np.isfinite(best_loss):
            x, best_loss = xs[i].copy(), float(losses[i])
        history.append(best_loss)
    # CMA-ES's mean often beats every sample it drew (it averages the good ones).
    mean = candidates(opt.mean[None])
    mean_loss = float(scorer(params_to_poses(mean, n), obs, search.loss)[0])
    if mean_loss < best_loss or not np.isfinite(best_loss):
        x, best_loss = mean[0], mean_loss
    return x, best_loss, renders + 1


def _search_separable(scorer: Scorer, obs: ObservedViews, search: PoseSearch, x: np.ndarray,
                      blocks: list[np.ndarray], box: np.ndarray, seed: int,
                      history: list[float], sigma_scale: np.ndarray
                      ) -> tuple[np.ndarray, float, int]:
    """One CMA-ES run per object's ``blocks`` of ``x`` (step size ``search.sigma`` times its
    ``sigma_scale``), all drawn into the same candidate scenes, each told its object's loss
    there; the best full vector and its loss. Each
    object keeps its best sample, or its run's mean, or its start, whichever scored lowest;
    the scene they make is scored once more, and an object worse there than at its start
    (another's new pose hides it) goes back to its start."""
    n = len(x) // 7
    objects = [int(block[0]) // 7 for block in blocks]

    def losses_of(xs: np.ndarray) -> np.ndarray:
        return np.asarray(scorer(params_to_poses(xs, n), obs, BY_OBJECT), dtype=np.float64)

    start_loss = losses_of(x[None])[0]
    best, best_loss = x.copy(), start_loss[objects].copy()
    runs = [CMA(mean=x[block].copy(), sigma=search.sigma * float(sigma_scale[k]),
                bounds=box[block], seed=seed + k, population_size=search.population)
            for k, block in enumerate(blocks)]
    xs = np.repeat(x[None], search.population, axis=0)
    for _ in range(search.iterations):
        for run, block in zip(runs, blocks, strict=True):
            xs[:, block] = np.stack([run.ask() for _ in range(search.population)])
        losses = losses_of(xs)[:, objects]
        for k, (run, block) in enumerate(zip(runs, blocks, strict=True)):
            run.tell(list(zip(xs[:, block], losses[:, k], strict=True)))
            i = int(np.argmin(losses[:, k]))
            if losses[i, k] < best_loss[k]:
                best[block], best_loss[k] = xs[i, block], losses[i, k]
        history.append(float(best_loss.sum()))
    # CMA-ES's mean often beats every sample it drew (it averages the good ones).
    mean = x.copy()
    for run, block in zip(runs, blocks, strict=True):
        mean[block] = run.mean
    won = losses_of(mean[None])[0, objects] < best_loss
    for block in np.array(blocks)[won]:
        best[block] = mean[block]
    joined, renders = _joined(losses_of, best, x, start_loss, blocks, objects)
    return best, float(joined.sum()), 2 + search.iterations * search.population + renders


def _joined(losses_of, best: np.ndarray, start: np.ndarray, start_loss: np.ndarray,
            blocks: list[np.ndarray], objects: list[int]) -> tuple[np.ndarray, int]:
    """The per-object losses of the scene the separate runs' winners make together (``best``,
    changed in place): an object worse there than at its start goes back to it. With the
    renders that took."""
    joined = losses_of(best[None])[0]
    back = [k for k, obj in enumerate(objects) if joined[obj] > start_loss[obj]]
    for k in back:
        best[blocks[k]] = start[blocks[k]]
    if not back:
        return joined, 1
    return losses_of(best[None])[0], 2


def refine_estimate(first: PoseEstimate, models, obs: ObservedViews, search: PoseSearch,
                    seed: int = 0, settings: RenderSettings | None = None,
                    scorer: Scorer | None = None, objects=None) -> PoseEstimate:
    """A second search from ``first``'s poses (of ``objects`` only, when given), reported as
    one estimate (time, renders and history of both stages)."""
    second = estimate_poses(models, obs, search, first.poses, seed, settings, scorer, objects)
    return PoseEstimate(second.poses, second.loss, first.seconds + second.seconds,
                        first.renders + second.renders, first.history + second.history)
