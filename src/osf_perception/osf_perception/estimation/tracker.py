"""The estimator's loop without ROS: light once, poses on every observation, warm-started.

The first observation gets the initial search from the triangulated masks (IoU) and, ours, a
narrow per-object refinement (``refine``; None skips it), then the light is estimated at those
poses; every later observation is tracked from the last estimate.
An estimate that is not finite is refused and the last good one kept. The appendix's masks-in-
first-frame-only mode tracks with the appearance loss instead.

Ours, for pushes faster than tracking's sigma follows (the planner moves an object up to ~9 cm
per action): each object's tracking starts from its last pose, that pose moved as its masks'
triangulated centre moved, or the moved pose turned by ``start_turns`` (+-15 degrees), whichever
matches the masks best (replayed on closed-loop episodes, the turns cut the observations that
sent an object to the narrow search from 43 to 28 of 150 on the three they were chosen on, 16
to 4 of 100 on two others, and the error 0.36 -> 0.27 cm there); after tracking, an object
whose (1 - IoU) exceeds half of ``lost_after`` (a good track scores ~0.07) is a stray and gets
the narrow per-object search (the refinement with its yaw sweep, and tracking's rest prior),
the others held; an object the last initial search itself matched worse than that (a model that
fits its masks badly: the quick models at 128 px leave ~0.2) is a stray only a quarter of
``lost_after`` above that search's loss, or it would be searched again on every update for
nothing. The track is lost when that leaves an object above ``lost_after`` (the world was
reset, a person moved an object, a warm start was wrong), unless the last initial search could
do no better on its own scene; the initial search then runs again on the same observation. A
restarted estimator can be warm-started from its last published poses (``warm_start``) and so
skip the initial search. A detector's poses (``set_prior``) start the next estimate instead, as
the appendix's real images start from PoseCNN's (section 7: 125 iterations x 15 at sigma 0.05,
IoU), then the refinement. That 7N-D search often tilts an object, so with masks each object's
result competes with the estimate from its masks alone.

An object with no mask pixels in any view (hidden behind another or the arm, merged with a
neighbour's blob, pushed out of view) is held at its last pose while the others are tracked,
and reported with confidence 0 (``hidden``); where it shows again, its held pose leaves it off
its masks and the narrow search finds it. Only an estimate that starts from nothing needs every
object seen. A warm start is taken only where it matches the masks of the observation it
starts on; ``forget`` drops the estimate (a new episode), keeping the light.

Masks without names (no view's labels name a configured object: background subtraction's
``object_k``) are labelled by object before any search: by ``identify`` where the estimate
starts from nothing (the first observation, a lost track), else at the poses it starts from
(the last estimate, a prior).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from osf_common.atomic import atomic_write_json
from osf_interfaces.arrays import CameraArrays, ViewArrays
from osf_perception.estimation.identify import identify, label_blobs
from osf_perception.estimation.light import SIM_LIGHT, LightFit, LightSearch, estimate_light
from osf_perception.estimation.pose import (
    INITIAL_START,
    REAL_FROM_PRIOR,
    REFINE_MASKS,
    TRACKING_ON_TABLE,
    UNSEEN,
    ObservedViews,
    PoseEstimate,
    PoseSearch,
    estimate_poses,
    object_losses,
    refine_estimate,
    triangulate_masks,
)
from osf_perception.ingest import ROBOT_LABEL
from osf_perception.kiloosf.renderer import RenderLight


class EstimationError(RuntimeError):
    """An observation the estimator cannot use; the text says why."""


@dataclass
class TrackerSettings:
    initial: PoseSearch = INITIAL_START     # INITIAL_MASKS: the appendix's 500 x 10
    refine: PoseSearch | None = REFINE_MASKS         # free in 6-DoF
    tracking: PoseSearch = TRACKING_ON_TABLE  # TRACKING_MASKS: the appendix's, free
    prior: PoseSearch = REAL_FROM_PRIOR     # from a detector's poses (set_prior)
    light: LightSearch | None = SIM_LIGHT
    seed: int = 0
    min_mask_pixels: int = 20
    lost_after: float | None = 0.3   # (1 - IoU) per object; None: never search again
    start_turns: tuple[float, ...] = (-15.0, 15.0)  # degrees: tracking's start also tries
                                    # each object turned by these about the vertical (ours)
    still_below: float | None = 0.002   # m: an object whose masks' centre moved less since the
    still_sigma: float = 0.3            # last observation is tracked at this fraction of
                                        # tracking's sigma (ours; None: every object at it)


@dataclass
class TrackerState:
    poses: np.ndarray | None = None
    light: RenderLight = field(default_factory=RenderLight)
    light_fit: LightFit | None = None
    last: PoseEstimate | None = None
    updates: int = 0
    reinitialised: int = 0      # observations on which tracking left an object off its masks
    found_narrowly: int = 0     # of those, matched again by the narrow search alone
    strays: list[str] = field(default_factory=list)   # the last update's objects searched again
    warm: bool = False          # the poses came from warm_start, not from an observation
    centres: np.ndarray | None = None   # (N, 3) the last observation's mask centres (NaN unseen)
    floor: np.ndarray | None = None     # (N,) per-object losses of the last initial search
    prior: np.ndarray | None = None     # (N, 7) a detector's poses, for the next update only
    from_prior: int = 0         # updates started from a prior
    identified: int = 0         # masks without names matched to the objects from nothing
    hidden: list[str] = field(default_factory=list)   # the last update's objects held unseen
    warm_refused: int = 0       # warm starts dropped: they did not match their observation


def _renumbered_masks(views: list[ViewArrays], names: list[str], shape) -> np.ndarray | None:
    """(V, H, W) labels with value k + 1 for ``names[k]`` and UNSEEN where the robot shows;
    None when no view has a mask."""
    if all(v.mask is None for v in views):
        return None
    labels = np.zeros(shape, np.uint8)
    for i, v in enumerate(views):
        if v.mask is None:
            continue
        for value, name in enumerate(v.labels, start=1):
            if name in names:
                labels[i][v.mask == value] = names.index(name) + 1
            elif name == ROBOT_LABEL:
                labels[i][v.mask == value] = UNSEEN
    return labels


def unnamed_blobs(views: list[ViewArrays], names: list[str]) -> np.ndarray | None:
    """(V, H, W) the views' mask values as blobs when the masks name none of ``names`` (a view
    without a mask has none, the robot is none); None when they name objects or no view has a
    mask."""
    masked = [v for v in views if v.mask is not None]
    if not masked or any(label in names for v in masked for label in v.labels):
        return None
    shape = (len(views), *views[0].rgb.shape[:2])
    out = np.zeros(shape, np.uint8)
    for i, v in enumerate(views):
        if v.mask is not None:
            if v.mask.shape != shape[1:]:
                raise EstimationError(f"{v.camera_name}: mask is {v.mask.shape}, image "
                                      f"{shape[1:]}")
            out[i] = v.mask
            if ROBOT_LABEL in v.labels:
                out[i][v.mask == v.labels.index(ROBOT_LABEL) + 1] = 0
    return out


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
        self._blobs: np.ndarray | None = None   # this update's masks without names
        self._found: np.ndarray | None = None   # the poses their identification settled on
        self._held: list[int] = []              # this update's objects without mask pixels

    def _unseen(self, obs: ObservedViews, search: PoseSearch) -> list[int]:
        """The objects with too few mask pixels in every view to be searched for."""
        if search.loss == "mse" or obs.labels is None:
            return []
        counts = [(obs.labels == k + 1).sum() for k in range(len(self.names))]
        return [k for k, c in enumerate(counts) if c < self.settings.min_mask_pixels]

    def _check_masks(self, obs: ObservedViews, search: PoseSearch,
                     can_hold: bool = False) -> list[int]:
        """The objects to hold at their last pose (``can_hold``: there is one); an estimate
        from nothing needs every object seen."""
        empty = self._unseen(obs, search)
        if len(empty) == len(self.names) and not can_hold:
            raise EstimationError("every object's mask is empty in every view")
        if empty and not can_hold:
            names = ", ".join(self.names[k] for k in empty)
            raise EstimationError(f"no mask pixels for {names} in any view")
        return empty

    def _seen(self) -> list[int] | None:
        """The objects this update searches: None for all of them."""
        if not self._held:
            return None
        return [k for k in range(len(self.names)) if k not in self._held]

    def _checked(self, poses, what: str) -> np.ndarray:
        p = np.asarray(poses, dtype=np.float64)
        if p.shape != (len(self.names), 7) or not np.all(np.isfinite(p)):
            raise ValueError(f"{what} needs finite poses of shape ({len(self.names)}, 7), "
                             f"got {p.shape}" + ("" if p.shape != (len(self.names), 7)
                                                 else " with NaN or inf"))
        if np.any(np.linalg.norm(p[:, 3:], axis=1) < 1e-6):
            raise ValueError(f"{what} has a zero quaternion")
        return p

    def warm_start(self, poses) -> None:
        """Track the next observation from ``poses`` (N, 7) instead of searching anew; if the
        track turns out lost there, the initial search runs after all."""
        p = self._checked(poses, "warm start")
        self.state.poses, self.state.warm, self.state.centres = p, True, None

    def forget(self) -> None:
        """Drop the estimate (the world was reset to a new scene): the next update searches
        from nothing. The light, the room's, is kept."""
        st = self.state
        st.poses = st.last = st.centres = st.floor = st.prior = None
        st.warm, st.strays, st.hidden = False, [], []

    def set_prior(self, poses) -> None:
        """Start the next update from a detector's ``poses`` (N, 7): the prior search (IoU
        against the masks), then the refinement, in place of the initial search or of
        tracking. Used once; a later prior replaces one not yet used."""
        self.state.prior = self._checked(poses, "a pose prior")

    def update(self, views: list[ViewArrays]) -> PoseEstimate:
        """Estimate the poses from one observation (the initial search the first time, or when
        the track is lost); the light is the caller's to search when ``light_due``."""
        s, st = self.settings, self.state
        first = st.poses is None
        prior, st.prior = st.prior, None
        search = s.prior if prior is not None else s.initial if first else s.tracking
        self._blobs = blobs = unnamed_blobs(views, self.names)
        self._found = None
        obs = observation_from_views(views, self.names, st.light,
                                     search.loss != "mse" and blobs is None, self.backgrounds)
        if blobs is not None:
            obs = self._named(obs, prior if prior is not None else None if first else st.poses)
        if st.warm and not first and prior is None and not self._warm_fits(obs):
            first, search = True, s.initial
            if blobs is not None:
                obs = self._named(obs, None)
        self._held = self._check_masks(obs, search, can_hold=not first and prior is None)
        st.hidden = [self.names[k] for k in self._held]
        masks = search.loss == "iou" and obs.labels is not None
        centres = mask_centres(obs, len(self.names))
        st.strays = []
        if prior is not None:
            result = self._search_anew(obs, prior)
            st.from_prior += 1
        elif first:
            result = self._search_anew(obs)
        else:
            result = self._track(obs, search, centres, masks)
        if not np.all(np.isfinite(result.poses)) or not np.isfinite(result.loss):
            raise EstimationError("the pose search returned NaN; keeping the last estimate")
        st.poses, st.last, st.warm, st.centres = result.poses, result, False, centres
        st.updates += 1
        return result

    def _track(self, obs: ObservedViews, search: PoseSearch, centres: np.ndarray,
               masks: bool) -> PoseEstimate:
        """Tracking from the last estimate, the objects without mask pixels held; those it
        left off their masks searched again."""
        s, st = self.settings, self.state
        if len(self._held) == len(self.names):     # nothing seen: every object held
            return PoseEstimate(st.poses.copy(), float(len(self.names)), 0.0, 0, [])
        start = self._tracking_start(obs, centres) if masks else st.poses
        result = estimate_poses(self.models, obs, search, start, seed=s.seed + st.updates,
                                objects=self._seen(),
                                sigma_scale=self._sigma_scale(centres, search))
        if masks and s.lost_after is not None:
            losses = object_losses(self.models, result.poses[None], obs)[0]
            losses[self._held] = 0.0          # held, not astray
            strays = np.flatnonzero(losses > self._stray_bars())
            if strays.size:
                st.strays = [self.names[k] for k in strays]
                result = self._recover(obs, result, strays, centres)
                st.reinitialised += 1
        return result

    def _warm_fits(self, obs: ObservedViews) -> bool:
        """Whether the warm-start poses match this observation's masks as a track would (a
        kept estimate of another episode's scene does not); without masks there is nothing
        to judge by, and the warm start stands."""
        if obs.labels is None or self.settings.lost_after is None:
            return True
        losses = object_losses(self.models, self.state.poses[None], obs)[0]
        losses[self._unseen(obs, self.settings.tracking)] = 0.0
        if self._matches(losses):
            return True
        self.state.warm_refused += 1
        self.forget()
        return False

    def _sigma_scale(self, centres: np.ndarray, search) -> np.ndarray | None:
        """Per object, tracking's step size as a multiple of its sigma: ``still_sigma`` for an
        object whose masks' centre stayed within ``still_below`` (at rest, most of a push
        episode, and all of its end, its estimate then settles instead of jittering by the
        search's steps); 1 for the others and where either centre is unknown."""
        s, last = self.settings, self.state.centres
        if s.still_below is None or last is None or not search.separable:
            return None
        moved = np.linalg.norm(centres - last, axis=1)
        still = np.isfinite(moved) & (moved < s.still_below)
        return np.where(still, s.still_sigma, 1.0)

    def _tracking_start(self, obs: ObservedViews, centres: np.ndarray) -> np.ndarray:
        """Per object, whichever matches its masks best of the last pose, that pose moved as
        its masks' centre moved since the last observation, and the moved pose turned by each
        of ``start_turns`` about the vertical (a mask centre shifts when the pusher hides part
        of an object, so the move is a proposal, not a measurement; a push also turns a box
        further than tracking's sigma follows)."""
        last = self.state.poses
        if self.state.centres is None:
            return last
        motion = centres - self.state.centres
        known = np.all(np.isfinite(motion), axis=1)
        if not known.any():
            return last
        moved = last.copy()
        moved[known, :3] += motion[known]
        candidates = [last, moved]
        for degrees in self.settings.start_turns:
            if degrees:
                turned = moved.copy()
                turned[known, 3:] = (Rotation.from_euler("z", degrees, degrees=True)
                                     * Rotation.from_quat(moved[known, 3:])).as_quat()
                candidates.append(turned)
        return self._best_per_object(np.stack(candidates), obs)[0]

    def _best_per_object(self, candidates: np.ndarray,
                         obs: ObservedViews) -> tuple[np.ndarray, np.ndarray]:
        """Per object, its pose in whichever of the scenes ``candidates`` (C, N, 7) matches
        its masks best (the first of equals), and that pose's loss (N,); C scenes rendered."""
        losses = object_losses(self.models, candidates, obs)
        best, each = np.argmin(losses, axis=0), np.arange(candidates.shape[1])
        return candidates[best, each], losses[best, each]

    @property
    def light_due(self) -> bool:
        """The light is searched once, at the first poses: after the first scene is out (the
        mask loss does not need it) and before the next update (the appearance loss does)."""
        st = self.state
        return st.light_fit is None and self.settings.light is not None and st.poses is not None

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
        self._held = []
        blobs = unnamed_blobs(views, self.names)
        obs = observation_from_views(views, self.names, self.state.light,
                                     self.settings.initial.loss != "mse" and blobs is None,
                                     self.backgrounds)
        if blobs is not None:
            obs = replace(obs, labels=identify(self.models, obs, blobs,
                                               seed=self.settings.seed).labels)
        self._check_masks(obs, self.settings.initial)
        return self._initial(obs)

    def _recover(self, obs: ObservedViews, tracked: PoseEstimate, strays: np.ndarray,
                 centres: np.ndarray) -> PoseEstimate:
        """Objects tracking left off their masks (pushed further than its sigma reaches, or a
        reset world): the narrow per-object search of those (the refinement, about a second
        each), each from its tracked pose or its tracked orientation at its masks' centre,
        whichever matches better; the initial search (a few seconds; tens with the appendix's
        joint stage) only when the track is lost (see the module's docstring)."""
        s = self.settings
        if s.refine is not None and s.refine.loss == "iou":
            at_centres = tracked.poses.copy()
            seen = np.isfinite(centres[:, 0])
            at_centres[seen, :3] = centres[seen]
            start = self._best_per_object(np.stack([tracked.poses, at_centres]), obs)[0]
            # Part of tracking: its rest prior, not the first estimate's.
            search = replace(s.refine, rest_prior=s.tracking.rest_prior)
            found = refine_estimate(replace(tracked, poses=start), self.models, obs, search,
                                    seed=s.seed + self.state.updates, objects=strays)
            # A box found standing where it lies (a warm start across a reset) scored ~0.2
            # per object on average; objects pushed against each other, partly hidden by the
            # pusher, score up to ~0.2 each after this search (demo scenes, quick models).
            losses = object_losses(self.models, found.poses[None], obs)[0]
            losses[self._held] = 0.0
            if self._matches(losses):
                self.state.found_narrowly += 1
                return found
        if self._blobs is not None:  # labelled at poses now known wrong: match them anew
            obs = self._named(obs, None)
        return self._search_anew(obs)

    def _named(self, obs: ObservedViews, at: np.ndarray | None) -> ObservedViews:
        """This update's masks without names labelled by object: at the poses ``at`` (N, 7),
        or, when None, by matching the objects to them from nothing (the robot's pixels stay
        UNSEEN)."""
        if at is not None:
            labels = label_blobs(self.models, at, obs, self._blobs)
        else:
            found = identify(self.models, obs, self._blobs, seed=self.settings.seed)
            self.state.identified += 1
            self._found, labels = found.poses, found.labels
        return replace(obs, labels=np.where(obs.labels == UNSEEN, UNSEEN, labels)
                       .astype(np.uint8))

    def _stray_bars(self) -> np.ndarray | float:
        """The per-object loss above which a tracked object has left its masks (see the
        module's docstring)."""
        half = self.settings.lost_after / 2
        if self.state.floor is None:
            return half
        return np.maximum(half, self.state.floor + self.settings.lost_after / 4)

    def _matches(self, losses: np.ndarray) -> bool:
        """Whether per-object losses are those of a track, not of a lost one; a scene the
        initial search itself matched no better (a part hidden in every view, an object
        the model fits badly) sets the bar there instead."""
        floor = self.state.floor.max() if self.state.floor is not None else 0.0
        return losses.max() <= max(self.settings.lost_after, floor)

    def _initial(self, obs: ObservedViews, prior: np.ndarray | None = None) -> PoseEstimate:
        """The initial search, or the prior search from a detector's ``prior``; then the
        refinement. The appendix's 7N-D prior search often tilts an object (20-94 degrees in
        four of the estimation benchmark's scenes, which the refinement does not right), so
        with masks each object's refined result competes with the refined search from its
        masks alone, and the better match wins."""
        s = self.settings
        if prior is not None:
            searched = self._refined(estimate_poses(self.models, obs, s.prior, prior,
                                                    seed=s.seed), obs)
            if obs.labels is None:
                return searched
            return self._better_of(searched, self._initial(obs), obs)
        start = None
        if self._held:   # a lost track with objects unseen: those stay where they were
            start = triangulate_masks(obs, len(self.names), self.models)
            start[self._held] = self.state.poses[self._held]
        result = estimate_poses(self.models, obs, s.initial, start, seed=s.seed,
                                objects=self._seen())
        if self._found is not None:
            # A blob split between touching objects by the rendered label map can leave one
            # object's masks that triangulate far off (a potted meat can 17 cm away and 9 cm
            # up in one benchmark scene, identified within 1 cm): an object searched further
            # from where it was identified than its own footprint's half-diagonal takes the
            # identification's pose where that matches its masks better.
            found = self._found
            reach = np.array([np.linalg.norm((m.bbox[1] - m.bbox[0])[:2]) / 2
                              for m in self.models])
            far = np.linalg.norm(result.poses[:, :2] - found[:, :2], axis=1) > reach
            if far.any():
                better = self._best_per_object(np.stack([result.poses, found]), obs)[0]
                result = replace(result, poses=np.where(far[:, None], better, result.poses))
        return self._refined(result, obs)

    def _refined(self, result: PoseEstimate, obs: ObservedViews) -> PoseEstimate:
        s = self.settings
        if s.refine is not None and (obs.labels is not None or s.refine.loss == "mse"):
            result = refine_estimate(result, self.models, obs, s.refine, seed=s.seed,
                                     objects=self._seen())
        return result

    def _better_of(self, a: PoseEstimate, b: PoseEstimate, obs: ObservedViews) -> PoseEstimate:
        """Per object, its pose in estimate ``a`` or ``b``, whichever matches its masks better;
        one estimate of both searches' time and renders."""
        poses, losses = self._best_per_object(np.stack([a.poses, b.poses]), obs)
        return PoseEstimate(poses, float(losses.sum()), a.seconds + b.seconds,
                            a.renders + b.renders + 2, a.history + b.history)

    def _search_anew(self, obs: ObservedViews, prior: np.ndarray | None = None
                     ) -> PoseEstimate:
        """The initial (or prior) search on the tracked scene, its per-object losses kept as
        the floor ``_matches`` allows (a goal's search, ``estimate_goal``, leaves them as they
        are)."""
        result = self._initial(obs, prior)
        if obs.labels is not None:
            self.state.floor = object_losses(self.models, result.poses[None], obs)[0]
        return result

    def confidence(self, result: PoseEstimate, views: int) -> float:
        """1 for a perfect match, falling with the loss per object and view."""
        per = result.loss / max(1, len(self.models) * views)
        return float(np.clip(1.0 - per, 0.0, 1.0))

    def confidences(self, result: PoseEstimate, views: int) -> np.ndarray:
        """(N,) the estimate's confidence for each object; 0 for those held unseen (their
        pose is the last one seen, not a measurement)."""
        held = [self.names.index(n) for n in self.state.hidden]
        seen = len(self.names) - len(held)
        # Each unseen object adds a whole (1 - IoU) to the loss: not the seen ones' doing.
        per = max(result.loss - len(held), 0.0) / max(1, seen * views)
        conf = np.full(len(self.names), float(np.clip(1.0 - per, 0.0, 1.0)))
        conf[held] = 0.0
        return conf


def mask_centres(obs: ObservedViews, n: int) -> np.ndarray:
    """(N, 3) the triangulated centres of each object's masks; NaN for an object seen in fewer
    than two views (or without masks): where a lost track's narrow search starts."""
    centres = np.full((n, 3), np.nan)
    if obs.labels is None:
        return centres
    seen = np.array([sum(int((lab == k + 1).sum()) >= 5 for lab in obs.labels) >= 2
                     for k in range(n)])
    centres[seen] = triangulate_masks(obs, n)[seen, :3]
    return centres


def save_poses(path: str | Path, names: list[str], poses: np.ndarray, now: float) -> None:
    """The latest estimate, for a restarted estimator's warm start (written atomically)."""
    atomic_write_json(path, {"names": list(names), "poses": np.asarray(poses).tolist(),
                             "time": float(now)}, indent=None)


def saved_poses(path: str | Path, names: list[str], max_age: float,
                now: float) -> tuple[np.ndarray | None, str, float]:
    """The poses ``save_poses`` wrote, if they are of these objects and at most ``max_age``
    seconds old, else None; the text says which, for the log; when they were saved (-inf when
    not used)."""
    path = Path(path)
    if not path.is_file():
        return None, f"no saved estimate at {path}", -np.inf
    try:
        doc = json.loads(path.read_text())
        poses = np.asarray(doc["poses"], dtype=np.float64)
        saved_names, age = list(doc["names"]), now - float(doc["time"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        return None, f"the saved estimate {path} is unreadable ({err})", -np.inf
    if saved_names != list(names) or poses.shape != (len(names), 7):
        return None, f"the saved estimate {path} is of other objects ({saved_names})", -np.inf
    if not 0 <= age <= max_age:
        return (None, f"the saved estimate {path} is {age:.0f} s old (more than "
                      f"{max_age:.0f})", -np.inf)
    if not np.all(np.isfinite(poses)):
        return None, f"the saved estimate {path} holds NaN", -np.inf
    return poses, f"warm start from {path} ({age:.1f} s old)", now - age
