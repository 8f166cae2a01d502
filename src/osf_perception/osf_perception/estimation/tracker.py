"""The estimator's loop without ROS: light once, poses on every observation, warm-started.

The first observation gets the initial search from the triangulated masks (IoU) and, ours, a
narrow per-object refinement (``refine``; None skips it), then the light is estimated at those
poses; every later observation is tracked from the last estimate.
An estimate that is not finite is refused and the last good one kept. The appendix's masks-in-
first-frame-only mode tracks with the appearance loss instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from osf_interfaces.arrays import CameraArrays, ViewArrays
from osf_perception.estimation.light import SIM_LIGHT, LightFit, LightSearch, estimate_light
from osf_perception.estimation.pose import (
    INITIAL_MASKS,
    REFINE_MASKS,
    TRACKING_MASKS,
    ObservedViews,
    PoseEstimate,
    PoseSearch,
    estimate_poses,
    refine_estimate,
)
from osf_perception.kiloosf.renderer import RenderLight


class EstimationError(RuntimeError):
    """An observation the estimator cannot use; the text says why."""


@dataclass
class TrackerSettings:
    initial: PoseSearch = INITIAL_MASKS
    refine: PoseSearch | None = REFINE_MASKS
    tracking: PoseSearch = TRACKING_MASKS
    light: LightSearch | None = SIM_LIGHT
    seed: int = 0
    min_mask_pixels: int = 20


@dataclass
class TrackerState:
    poses: np.ndarray | None = None
    light: RenderLight = field(default_factory=RenderLight)
    light_fit: LightFit | None = None
    last: PoseEstimate | None = None
    updates: int = 0


def _renumbered_masks(views: list[ViewArrays], names: list[str], shape) -> np.ndarray | None:
    """(V, H, W) labels with value k + 1 for ``names[k]``; None when no view has a mask."""
    if all(v.mask is None for v in views):
        return None
    labels = np.zeros(shape, np.uint8)
    for i, v in enumerate(views):
        if v.mask is None:
            continue
        for value, name in enumerate(v.labels, start=1):
            if name in names:
                labels[i][v.mask == value] = names.index(name) + 1
    return labels


def observation_from_views(views: list[ViewArrays], names: list[str], light: RenderLight,
                           need_masks: bool,
                           backgrounds: dict[str, np.ndarray] | None = None) -> ObservedViews:
    """Stack views into ObservedViews with mask values renumbered to ``names`` order, and the
    cameras' empty-table captures (resized to the views) when every view has one."""
    if not views:
        raise EstimationError("the observation holds no views")
    sizes = {v.rgb.shape[:2] for v in views}
    if len(sizes) != 1:
        raise EstimationError(f"views differ in size: {sorted(sizes)}")
    cams = [CameraArrays(v.camera_name, v.intrinsics, v.table_from_camera) for v in views]
    rgb = np.stack([v.rgb for v in views])
    labels = _renumbered_masks(views, names, rgb.shape[:3])
    if labels is None and need_masks:
        raise EstimationError("the observation carries no masks and the search needs them")
    background = None
    if backgrounds and all(v.camera_name in backgrounds for v in views):
        h, w = rgb.shape[1:3]
        background = np.stack([cv2.resize(backgrounds[v.camera_name], (w, h),
                                          interpolation=cv2.INTER_AREA) for v in views])
    return ObservedViews(cams, rgb, labels, light, background)


class Tracker:
    def __init__(self, models, settings: TrackerSettings | None = None,
                 backgrounds: dict[str, np.ndarray] | None = None):
        """``backgrounds``: per camera an RGB empty-table capture (any size of the camera's
        aspect), which the appearance loss composites renders over."""
        if not models:
            raise ValueError("the tracker needs at least one object model")
        self.models = list(models)
        self.backgrounds = backgrounds or {}
        self.names = [m.name for m in self.models]
        self.settings = settings or TrackerSettings()
        self.state = TrackerState()

    def _check_masks(self, obs: ObservedViews, search: PoseSearch) -> None:
        if search.loss == "mse" or obs.labels is None:
            return
        counts = [(obs.labels == k + 1).sum() for k in range(len(self.names))]
        empty = [n for n, c in zip(self.names, counts, strict=True)
                 if c < self.settings.min_mask_pixels]
        if len(empty) == len(self.names):
            raise EstimationError("every object's mask is empty in every view")
        if empty:
            raise EstimationError(f"no mask pixels for {', '.join(empty)} in any view")

    def update(self, views: list[ViewArrays]) -> PoseEstimate:
        """Estimate the poses from one observation (the initial search the first time)."""
        s, st = self.settings, self.state
        first = st.poses is None
        search = s.initial if first else s.tracking
        obs = observation_from_views(views, self.names, st.light, search.loss != "mse",
                                     self.backgrounds)
        self._check_masks(obs, search)
        result = (self._initial(obs) if first else
                  estimate_poses(self.models, obs, search, st.poses, seed=s.seed + st.updates))
        if not np.all(np.isfinite(result.poses)) or not np.isfinite(result.loss):
            raise EstimationError("the pose search returned NaN; keeping the last estimate")
        st.poses, st.last = result.poses, result
        st.updates += 1
        if first and s.light is not None:
            self.estimate_light(views)
        return result

    def estimate_light(self, views: list[ViewArrays]) -> LightFit:
        st = self.state
        if st.poses is None:
            raise EstimationError("the light is estimated at known poses: no poses yet")
        obs = observation_from_views(views, self.names, st.light, False, self.backgrounds)
        estimate = estimate_light(self.models, st.poses, obs, self.settings.light or SIM_LIGHT,
                                  seed=self.settings.seed)
        if not np.all(np.isfinite(estimate.light.direction)):
            raise EstimationError("the light search returned NaN; keeping the last light")
        st.light, st.light_fit = estimate.light, estimate
        return estimate

    def estimate_goal(self, views: list[ViewArrays]) -> PoseEstimate:
        """Poses of a goal arrangement from its images: the initial search, state untouched."""
        obs = observation_from_views(views, self.names, self.state.light,
                                     self.settings.initial.loss != "mse", self.backgrounds)
        self._check_masks(obs, self.settings.initial)
        return self._initial(obs)

    def _initial(self, obs: ObservedViews) -> PoseEstimate:
        s = self.settings
        result = estimate_poses(self.models, obs, s.initial, None, seed=s.seed)
        if s.refine is not None and (obs.labels is not None or s.refine.loss == "mse"):
            result = refine_estimate(result, self.models, obs, s.refine, seed=s.seed)
        return result

    def confidence(self, result: PoseEstimate, views: int) -> float:
        """1 for a perfect match, falling with the loss per object and view."""
        per = result.loss / max(1, len(self.models) * views)
        return float(np.clip(1.0 - per, 0.0, 1.0))
